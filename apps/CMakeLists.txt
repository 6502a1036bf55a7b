# The ofsfuse CLI: main.cc plus one cmd_*.cc per subcommand (compiled into the executable so
# that their static registration is kept by the linker).
file(GLOB cmd_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cc)
add_executable(ofsfuse main.cc ${cmd_srcs})
target_compile_definitions(ofsfuse PRIVATE OFSFUSE_VERSION="${PROJECT_VERSION}")
target_link_libraries(ofsfuse PRIVATE ofsfuse_all CLI11::CLI11 fmt::fmt ofsfuse_warnings)
set_target_properties(ofsfuse PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
