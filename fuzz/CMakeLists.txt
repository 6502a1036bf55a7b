# Fuzz targets of every reader (docs/reliability.md). Added from the top level with
#   option(OFSFUSE_FUZZ "Build the fuzz targets in fuzz/" OFF)
#   if(OFSFUSE_FUZZ) add_subdirectory(fuzz) endif()
# after the libraries are defined.
#
# With clang (CMAKE_CXX_COMPILER=clang++-14) every fuzz_<name> is a libFuzzer program
# (-fsanitize=fuzzer,address,undefined) and the libraries it exercises (ofsfuse_core, ofsfuse_io,
# ofsfuse_frontend) are compiled with coverage, ASan and UBSan; consumers of those libraries in
# this build tree link the sanitizer runtimes through their INTERFACE link options. UB aborts
# (-fno-sanitize-recover=all) so that libFuzzer sees it as a crash.
# With another compiler the same sources link replay_main.cc instead: each program runs its
# input files once (no fuzzing), which keeps seeds and regression inputs tested under gcc and
# under the gcc ASan build of scripts/sanitize.sh.
#
# When testing is enabled, test fuzz_<name>_corpus replays tests/fuzz_corpus/<name>/ and
# tests/regression/<name>/ (when present) through the program.

set(OFSFUSE_FUZZ_TARGETS
    ofs_csv          # io::ParseOfsCsv
    ofs_csv_stream   # io::OfsCsvParser, row by row
    camera_csv       # io::ParseCameraCsv
    trajectory_csv   # io::ParseTrajectoryCsv
    pose_csv_stream  # io::PoseCsvParser, row by row (camera / trajectory rows)
    bias_csv         # io::ParseBiasCsv
    rig_yaml         # io::ParseRigYaml
    markers_yaml     # frontend::ParseMarkersYaml
    camera_yaml      # frontend::ParseCameraYaml
    robot_camera_csv # io::ParseRobotCameraCsv (multi-robot camera.csv)
    camera_frames_csv) # io::ParseCameraFramesCsv
set(ofsfuse_fuzz_lib_ofs_csv         ofsfuse_io)
set(ofsfuse_fuzz_lib_ofs_csv_stream  ofsfuse_io)
set(ofsfuse_fuzz_lib_camera_csv      ofsfuse_io)
set(ofsfuse_fuzz_lib_trajectory_csv  ofsfuse_io)
set(ofsfuse_fuzz_lib_pose_csv_stream ofsfuse_io)
set(ofsfuse_fuzz_lib_bias_csv        ofsfuse_io)
set(ofsfuse_fuzz_lib_rig_yaml        ofsfuse_io)
set(ofsfuse_fuzz_lib_markers_yaml    ofsfuse_frontend)
set(ofsfuse_fuzz_lib_camera_yaml     ofsfuse_frontend)
set(ofsfuse_fuzz_lib_robot_camera_csv ofsfuse_io)
set(ofsfuse_fuzz_lib_camera_frames_csv ofsfuse_io)

# The repository root: this file is also added from scratch projects outside the tree.
get_filename_component(ofsfuse_fuzz_root ${CMAKE_CURRENT_LIST_DIR} DIRECTORY)

if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  set(OFSFUSE_LIBFUZZER ON)
  set(ofsfuse_fuzz_sanitizers -fsanitize=address,undefined -fno-sanitize-recover=all
                              -fno-omit-frame-pointer)
  foreach(lib ofsfuse_core ofsfuse_io ofsfuse_frontend)
    get_target_property(type ${lib} TYPE)
    if(type STREQUAL "STATIC_LIBRARY")
      target_compile_options(${lib} PRIVATE -fsanitize=fuzzer-no-link ${ofsfuse_fuzz_sanitizers})
      target_link_options(${lib} INTERFACE -fsanitize=address,undefined)
    endif()
  endforeach()
else()
  set(OFSFUSE_LIBFUZZER OFF)
  message(STATUS "fuzz: ${CMAKE_CXX_COMPILER_ID} has no libFuzzer; building replay programs")
endif()

add_custom_target(fuzz_all)
foreach(name ${OFSFUSE_FUZZ_TARGETS})
  set(target fuzz_${name})
  if(OFSFUSE_LIBFUZZER)
    add_executable(${target} ${name}_fuzz.cc)
    target_compile_options(${target} PRIVATE -fsanitize=fuzzer ${ofsfuse_fuzz_sanitizers})
    target_link_options(${target} PRIVATE -fsanitize=fuzzer,address,undefined)
  else()
    add_executable(${target} ${name}_fuzz.cc replay_main.cc)
  endif()
  target_compile_features(${target} PRIVATE cxx_std_17)
  target_include_directories(${target} PRIVATE ${ofsfuse_fuzz_root})
  target_link_libraries(${target} PRIVATE ${ofsfuse_fuzz_lib_${name}} ofsfuse_warnings)
  add_dependencies(fuzz_all ${target})

  set(inputs)
  foreach(dir tests/fuzz_corpus/${name} tests/regression/${name})
    if(EXISTS ${ofsfuse_fuzz_root}/${dir})
      list(APPEND inputs ${ofsfuse_fuzz_root}/${dir})
    endif()
  endforeach()
  if(inputs)
    # -runs=0: run every input once and stop (libFuzzer); the replay main ignores the flag.
    add_test(NAME ${target}_corpus COMMAND ${target} -runs=0 ${inputs})
  endif()
endforeach()
