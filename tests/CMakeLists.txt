# tests/<folder>/<header>_test.cc mirrors the library folders; every file is one test program.
# Tests run from the repo root; they find the repo (and ../shared) through OFSFUSE_SOURCE_DIR and
# the CLI through OFSFUSE_BINARY.
find_package(GTest REQUIRED)
include(GoogleTest)

# Libraries each folder's tests link (its own library plus what its tests use to make data).
set(test_libs_core     ofsfuse_core)
set(test_libs_io       ofsfuse_io)
set(test_libs_factors  ofsfuse_factors)
set(test_libs_solver   ofsfuse_solver)
set(test_libs_sim      ofsfuse_sim ofsfuse_io)
set(test_libs_eval     ofsfuse_eval ofsfuse_io ofsfuse_sim)
set(test_libs_baseline ofsfuse_baseline ofsfuse_sim ofsfuse_io ofsfuse_eval)
set(test_libs_calib    ofsfuse_calib ofsfuse_sim ofsfuse_io ofsfuse_eval ofsfuse_graph)
set(test_libs_pipeline ofsfuse_all)
set(test_libs_frontend ofsfuse_frontend ofsfuse_io)
set(test_libs_graph    ofsfuse_graph ofsfuse_sim ofsfuse_io ofsfuse_eval ofsfuse_baseline)
set(test_libs_research ofsfuse_research ofsfuse_sim ofsfuse_io ofsfuse_eval)

file(GLOB_RECURSE test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src ${test_srcs})
  get_filename_component(name ${src} NAME_WE)
  get_filename_component(dir ${src} DIRECTORY)
  get_filename_component(folder ${dir} NAME)
  set(target test_${folder}_${name})
  add_executable(${target} ${src})
  if(DEFINED test_libs_${folder})
    set(libs ${test_libs_${folder}})
  else()
    set(libs ofsfuse_all)
  endif()
  target_link_libraries(${target} PRIVATE ${libs} Ceres::ceres GTest::gtest_main GTest::gmock
                        ofsfuse_warnings)
  target_compile_definitions(${target} PRIVATE
    OFSFUSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    OFSFUSE_BINARY="$<TARGET_FILE:ofsfuse>")
  gtest_discover_tests(${target} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} DISCOVERY_TIMEOUT 60)
endforeach()
