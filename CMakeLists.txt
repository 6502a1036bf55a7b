cmake_minimum_required(VERSION 3.18)
project(ofsfuse VERSION 0.1.0 LANGUAGES CXX)

# ccache (Debian package, scripts/setup.sh) when present: CI runs on the same machine, so the
# cache carries over between fresh-clone runs. OFSFUSE_CCACHE=OFF builds without it.
option(OFSFUSE_CCACHE "Compile through ccache when it is installed" ON)
find_program(OFSFUSE_CCACHE_PROGRAM ccache)
if(OFSFUSE_CCACHE AND OFSFUSE_CCACHE_PROGRAM)
  # base_dir: paths under the source tree enter the hash relative, so a clone in another
  # folder (CI's fresh clone) hits the entries an earlier build left.
  set(CMAKE_CXX_COMPILER_LAUNCHER env CCACHE_BASEDIR=${CMAKE_SOURCE_DIR} CCACHE_NOHASHDIR=1
      ${OFSFUSE_CCACHE_PROGRAM})
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(OFSFUSE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(OFSFUSE_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(OFSFUSE_FUZZ "Build fuzz/ (libFuzzer with clang, replay programs otherwise)" OFF)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Ceres REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(fmt REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc calib3d imgcodecs videoio)
find_package(apriltag REQUIRED PATHS /usr/share/apriltag/cmake)

# Warnings are per target, not global flags.
add_library(ofsfuse_warnings INTERFACE)
target_compile_options(ofsfuse_warnings INTERFACE -Wall -Wextra -Wpedantic)

# One library per folder of DESIGN.md's layout (DIR: a subfolder, graph/solver). Sources are the
# folder's *.cc files; a folder without sources yet is a header-only (INTERFACE) library.
function(ofsfuse_library name)
  cmake_parse_arguments(ARG "" "DIR" "DEPS" ${ARGN})
  set(folder ${name})
  if(ARG_DIR)
    set(folder ${ARG_DIR})
  endif()
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cc)
  set(target ofsfuse_${name})
  if(srcs)
    add_library(${target} STATIC ${srcs})
    target_include_directories(${target} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(${target} PUBLIC ${ARG_DEPS} PRIVATE ofsfuse_warnings)
  else()
    add_library(${target} INTERFACE)
    target_include_directories(${target} INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})
    target_link_libraries(${target} INTERFACE ${ARG_DEPS})
  endif()
endfunction()

ofsfuse_library(core     DEPS Eigen3::Eigen)
ofsfuse_library(io       DEPS ofsfuse_core yaml-cpp nlohmann_json::nlohmann_json)
ofsfuse_library(factors  DEPS ofsfuse_core Ceres::ceres)
ofsfuse_library(solver   DIR graph/solver DEPS ofsfuse_core ofsfuse_factors Ceres::ceres)
ofsfuse_library(graph    DEPS ofsfuse_core ofsfuse_factors ofsfuse_solver ofsfuse_baseline Ceres::ceres
                         yaml-cpp)
ofsfuse_library(baseline DEPS ofsfuse_core)
ofsfuse_library(sim      DEPS ofsfuse_core)
ofsfuse_library(eval     DEPS ofsfuse_core)
ofsfuse_library(research DEPS ofsfuse_core ofsfuse_io ofsfuse_graph ofsfuse_eval fmt::fmt)
ofsfuse_library(calib    DEPS ofsfuse_core ofsfuse_io ofsfuse_factors ofsfuse_graph Ceres::ceres fmt::fmt)
ofsfuse_library(frontend DEPS ofsfuse_core ofsfuse_io ${OpenCV_LIBS} apriltag::apriltag yaml-cpp)
ofsfuse_library(pipeline DEPS ofsfuse_core ofsfuse_io ofsfuse_graph ofsfuse_baseline ofsfuse_eval
                         ofsfuse_frontend ofsfuse_sim fmt::fmt)

target_compile_definitions(ofsfuse_io PRIVATE OFSFUSE_VERSION="${PROJECT_VERSION}")
target_compile_definitions(ofsfuse_pipeline PRIVATE OFSFUSE_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

add_library(ofsfuse_all INTERFACE)
target_link_libraries(ofsfuse_all INTERFACE ofsfuse_core ofsfuse_io ofsfuse_factors ofsfuse_solver
                      ofsfuse_graph ofsfuse_research
                      ofsfuse_baseline ofsfuse_sim ofsfuse_eval ofsfuse_frontend
                      ofsfuse_calib ofsfuse_pipeline)

add_subdirectory(apps)
if(OFSFUSE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(OFSFUSE_BUILD_BENCH AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/bench/CMakeLists.txt)
  add_subdirectory(bench)
endif()
if(OFSFUSE_FUZZ)
  add_subdirectory(fuzz)
endif()
