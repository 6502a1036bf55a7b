# tests/<folder>/<header>_test.cc mirrors the library folders; every file is one test program
# linked against all libraries. Tests find the repo (and ../shared) through OFSFUSE_SOURCE_DIR
# and the CLI through OFSFUSE_BINARY.
find_package(GTest REQUIRED)
include(GoogleTest)
file(GLOB_RECURSE test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src ${test_srcs})
  get_filename_component(name ${src} NAME_WE)
  get_filename_component(dir ${src} DIRECTORY)
  get_filename_component(folder ${dir} NAME)
  set(target test_${folder}_${name})
  add_executable(${target} ${src})
  target_link_libraries(${target} PRIVATE ofsfuse_all GTest::gtest_main GTest::gmock ofsfuse_warnings)
  target_compile_definitions(${target} PRIVATE
    OFSFUSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    OFSFUSE_BINARY="$<TARGET_FILE:ofsfuse>")
  add_dependencies(${target} ofsfuse)
  gtest_discover_tests(${target} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} DISCOVERY_TIMEOUT 60)
endforeach()
