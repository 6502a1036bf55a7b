# Google Benchmark programs: every bench/<name>.cc becomes bench_<name>, linked against
# bench_libs_<name> when set, else all the ofsfuse libraries. OFSFUSE_SOURCE_DIR lets a benchmark
# find ../shared data.
find_package(benchmark REQUIRED)

set(bench_libs_apriltag_vs_aruco ofsfuse_frontend)

file(GLOB bench_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
foreach(src ${bench_srcs})
  get_filename_component(name ${src} NAME_WE)
  set(target bench_${name})
  add_executable(${target} ${src})
  if(DEFINED bench_libs_${name})
    set(libs ${bench_libs_${name}})
  else()
    set(libs ofsfuse_all)
  endif()
  target_link_libraries(${target} PRIVATE ${libs} benchmark::benchmark ofsfuse_warnings)
  target_compile_definitions(${target} PRIVATE OFSFUSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()

# OpenCV's contrib aruco module, only to benchmark libapriltag against (DESIGN.md).
if(TARGET bench_apriltag_vs_aruco)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs aruco)
  target_link_libraries(bench_apriltag_vs_aruco PRIVATE opencv_aruco)
endif()
