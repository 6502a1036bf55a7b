// ofsfuse simulate --images stages frames.csv, frames_truth.csv, camera.yaml and markers.yaml
// with the run's other files (io/output_set.h): a run stopped while it renders leaves every one
// of them as it was (before, camera.yaml and markers.yaml were written first, so a stopped run
// left a new camera beside the old camera.csv). Only the images in frames/ are written directly.
#include <signal.h>

#include <chrono>
#include <filesystem>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using testutil::Leftovers;
using testutil::Put;
using testutil::Slurp;

const char* kStaged[] = {"rig.yaml",    "ofs.csv",          "camera.csv",  "truth.csv",
                         "frames.csv",  "frames_truth.csv", "camera.yaml", "markers.yaml",
                         "truth.csv.json", "truth.tum"};

TEST(SimulateImagesCli, SigtermWhileRenderingLeavesEveryStagedFileAsItWas) {
  if (!fs::exists(OFSFUSE_BINARY)) GTEST_SKIP() << OFSFUSE_BINARY << " not built";
  const fs::path dir = testutil::ScratchDir("simulate_images_cli");
  const fs::path out = dir / "run";
  fs::create_directories(out);
  for (const char* f : kStaged) Put(out / f, std::string("old ") + f + "\n");
  // 20 frames of 1280x720 at 4x4 supersampling: ~0.25 s each here (ideal frames: the lab's
  // motion blur renders each frame up to 16 times, past the timeout under ASan).
  const testutil::ChildProcess child = testutil::StartOfsfuse(
      {"simulate", "--scenario", "phase2", "--seed", "3", "--duration", "10", "--camera-rate",
       "2", "--images", "--ideal-camera", "--out", out.string()},
      false, (dir / "sim.err").string());
  ASSERT_GT(child.pid, 0);
  // Stop it once the second image exists: rendering has begun, 18 frames remain.
  const fs::path second = out / "frames" / "000001.png";
  for (int i = 0; i < 6000 && !fs::exists(second); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_TRUE(fs::exists(second)) << Slurp(dir / "sim.err");
  ::kill(child.pid, SIGTERM);
  EXPECT_EQ(testutil::WaitChild(child.pid), -1) << "not stopped by the signal: "
                                                << Slurp(dir / "sim.err");
  EXPECT_FALSE(fs::exists(out / "frames" / "000019.png"));  // the run did not finish
  for (const char* f : kStaged) {
    EXPECT_EQ(Slurp(out / f), std::string("old ") + f + "\n") << f << " was replaced";
  }
  EXPECT_TRUE(Leftovers(dir).empty());

  // The same run to the end: the whole new set, which detect reads.
  const testutil::CliResult r = testutil::RunOfsfuse(
      {"simulate", "--scenario", "phase2", "--seed", "3", "--duration", "10", "--camera-rate",
       "2", "--images", "--ideal-camera", "--out", out.string()});
  ASSERT_EQ(r.rc, 0) << r.err;
  for (const char* f : kStaged) {
    EXPECT_NE(Slurp(out / f), std::string("old ") + f + "\n") << f << " was not written";
  }
  EXPECT_NE(Slurp(out / "camera.yaml").find("camera_matrix"), std::string::npos);
  EXPECT_NE(Slurp(out / "markers.yaml").find("tag36h11"), std::string::npos);
  EXPECT_EQ(Slurp(out / "frames.csv").rfind("frames/000019.png"),
            Slurp(out / "frames.csv").size() - std::string("frames/000019.png\n").size());
  EXPECT_TRUE(Leftovers(dir).empty());
  if (!HasFailure()) fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse
