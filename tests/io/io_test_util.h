// Shared helpers of the io tests: a fresh scratch folder per test, and the independent format
// checker shared/tools/check_run.py as an outside reader of what the writers write.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace ofsfuse::io {

namespace fs = std::filesystem;

inline fs::path TempDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  fs::path d = fs::temp_directory_path() / ("ofsfuse_io_" + std::string(info->test_suite_name()) +
                                            "_" + info->name() + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

inline std::string CheckRunScript() {
  return std::string(OFSFUSE_SOURCE_DIR) + "/../shared/tools/check_run.py";
}
// The checker needs Debian's python3 with python3-yaml; without them the test is skipped.
inline bool CheckRunAvailable() {
  return fs::exists("/usr/bin/python3") && fs::exists(CheckRunScript()) &&
         std::system("/usr/bin/python3 -c 'import yaml' > /dev/null 2>&1") == 0;
}
inline int CheckRun(const std::string& kind, const fs::path& file) {
  const std::string cmd = "/usr/bin/python3 " + CheckRunScript() + " --kind " + kind + " " +
                          file.string() + " > " + file.string() + ".check 2>&1";
  return std::system(cmd.c_str());
}

}  // namespace ofsfuse::io
