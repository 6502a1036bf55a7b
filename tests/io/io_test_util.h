// Shared helpers of the io tests: a fresh scratch folder per test, and the independent format
// checker shared/tools/check_run.py as an outside reader of what the writers write.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "tests/cli_test_util.h"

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

// The checker's location and availability: tests/cli_test_util.h (one helper for every test).
using testutil::CheckRunAvailable;
using testutil::CheckRunScript;
inline int CheckRun(const std::string& kind, const fs::path& file) {
  const std::string cmd = "/usr/bin/python3 " + CheckRunScript() + " --kind " + kind + " " +
                          file.string() + " > " + file.string() + ".check 2>&1";
  return std::system(cmd.c_str());
}

}  // namespace ofsfuse::io
