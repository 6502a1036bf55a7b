// The rendered run shared by the live tests (tests/pipeline/live_*_test.cc).
#pragma once

#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "tests/cli_test_util.h"

namespace ofsfuse::testutil {

namespace fs = std::filesystem;

// One rendered 3 s run (15 frames at 5 Hz) with its FFV1 video, shared by the tests of this
// program and reused across the processes ctest starts (built once per binary, in a folder
// named after the binary's mtime; made in a private folder and renamed into place).
inline const fs::path& RenderedRun() {
  static const fs::path dir = [] {
    struct stat st {};
    ::stat(OFSFUSE_BINARY, &st);
    const fs::path d = fs::temp_directory_path() /
                       ("ofsfuse_live_run_" + std::to_string(static_cast<long>(st.st_mtime)));
    if (fs::exists(d / "done")) return d;
    const fs::path tmp = fs::temp_directory_path() / ("ofsfuse_live_run_tmp_" + std::to_string(::getpid()));
    fs::remove_all(tmp);
    const testutil::CliResult r =
        testutil::RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "5", "--duration", "3",
                    "--camera-rate", "5", "--images", "--ideal-camera", "--out", (tmp / "run").string(), "--video",
                    (tmp / "run" / "video.mkv").string()},
                   600);
    EXPECT_EQ(r.rc, 0) << r.err;
    Put(tmp / "done", "");
    std::error_code ec;
    fs::rename(tmp, d, ec);  // another process may have won: use its copy
    if (ec) fs::remove_all(tmp);
    return d;
  }();
  return dir;
}
inline fs::path RunDir() { return RenderedRun() / "run"; }


}  // namespace ofsfuse::testutil
