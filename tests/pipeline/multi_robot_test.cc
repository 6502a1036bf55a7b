// Multi-robot run folders (pipeline/multi_robot.h) through the CLI: `simulate --robots 3`
// writes the documented layout, `run` writes relative.csv, the per-robot trajectories (joint,
// alone, thesis KF, EKF+RTS), the corrections and metrics.json; the outside checker (shared/tools/check_run.py) reads every
// per-robot file as its one-robot kind; missing or malformed files exit 2 naming the file.
#include "pipeline/multi_robot.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "core/error.h"
#include "io/files.h"
#include "io/robots.h"
#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {
namespace fs = std::filesystem;
using testutil::RunOfsfuse;
using testutil::ScratchDir;
using testutil::Slurp;

TEST(MultiRobotCli, SimulateThenRunWritesRelativeAndMetrics) {
  const fs::path d = ScratchDir("multi");
  const std::string run = (d / "run").string(), out = (d / "out").string();
  const auto sim = RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "2", "--robots", "3",
                               "--duration", "20", "--camera-rate", "1", "--out", run, "--quiet"});
  ASSERT_EQ(sim.rc, 0) << sim.err;
  for (const char* f : {"rig_r0.yaml", "ofs_r2.csv", "truth_r1.csv", "camera.csv",
                        "camera_frames.csv", "formation.json"}) {
    EXPECT_TRUE(fs::exists(d / "run" / f)) << f;
  }
  EXPECT_FALSE(fs::exists(d / "run" / "rig.yaml"));
  const auto r = RunOfsfuse({"run", run, "--out", out, "--quiet"}, 300);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.out.find("relative xy RMSE"), std::string::npos) << r.out;
  // relative.csv: 6 ordered pairs per epoch (2001 epochs), covariance columns.
  const std::string rel = Slurp(d / "out" / "relative.csv");
  EXPECT_EQ(rel.substr(0, rel.find('\n')),
            "t,from,to,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw");
  EXPECT_EQ(std::count(rel.begin(), rel.end(), '\n'), 1 + 6 * 2001);
  const nlohmann::json m = nlohmann::json::parse(Slurp(d / "out" / "metrics.json"));
  ASSERT_EQ(m["pairs"].size(), 3u);
  for (const auto& p : m["pairs"]) {
    // The relative position in `from`'s frame carries from's yaw error times the 0.78 m
    // spacing: 0.35 deg (tab. 5.4) x 0.78 m = 4.8 mm per fix, smoothed over 20 fixes and the
    // OFS (measured 4.3-5.5 mm over the 3 pairs); bound 2x.
    EXPECT_GT(p["relative_rmse_xy_mm"].get<double>(), 0.0);
    EXPECT_LT(p["relative_rmse_xy_mm"].get<double>(), 11.0);
    EXPECT_GT(p["independent_relative_rmse_xy_mm"].get<double>(), 0.0);
    EXPECT_TRUE(p.contains("relative_nees"));
    // The baselines' difference (each robot's thesis KF, EKF+RTS): the smoother beats the KF,
    // the project's yardstick (measured joint 2.4-5.5 mm against KF 4.7-7.5 mm).
    EXPECT_LT(p["relative_rmse_xy_mm"].get<double>(), p["kf_relative_rmse_xy_mm"].get<double>());
    // and is within 1.25x of EKF+RTS's difference (measured 0.98-1.03x).
    EXPECT_LT(p["relative_rmse_xy_mm"].get<double>(),
              1.25 * p["ekf_rts_relative_rmse_xy_mm"].get<double>());
  }
  ASSERT_EQ(m["robots"].size(), 3u);
  for (const auto& r : m["robots"]) {
    // Measured joint 2.8-4.1 mm against the thesis KF 4.1-5.5 mm and EKF+RTS 2.7-4.2 mm.
    EXPECT_LT(r["absolute_rmse_xy_mm"].get<double>(), r["kf_absolute_rmse_xy_mm"].get<double>());
    EXPECT_LT(r["absolute_rmse_xy_mm"].get<double>(),
              1.25 * r["ekf_rts_absolute_rmse_xy_mm"].get<double>());  // measured 0.99-1.01x
  }
  EXPECT_NE(r.out.find("thesis KF"), std::string::npos) << r.out;
  // The outside checker reads every per-robot file as its one-robot kind.
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRun("rig", d / "run" / "rig_r1.yaml", &report), 0) << report;
    EXPECT_EQ(testutil::CheckRun("ofs", d / "run" / "ofs_r1.csv", &report), 0) << report;
    EXPECT_EQ(testutil::CheckRun("traj", d / "run" / "truth_r1.csv", &report), 0) << report;
    for (const char* f : {"traj_r2.csv", "kf_r0.csv", "ekf_r1.csv"}) {
      EXPECT_EQ(testutil::CheckRun("traj", d / "out" / f, &report), 0) << f << report;
    }
    EXPECT_EQ(testutil::CheckRun("traj", d / "out" / "camera_correction.csv", &report), 0)
        << report;
    // camera.csv with its robot column: each robot's rows, the column dropped, are a
    // one-robot camera.csv.
    const auto fixes = io::ReadRobotCameraCsv((d / "run" / "camera.csv").string());
    std::vector<CameraFix> r1;
    for (const io::RobotFix& f : fixes) {
      if (f.robot == "r1") r1.push_back(f.fix);
    }
    const fs::path c1 = d / "camera_r1.csv";
    testutil::Put(c1, io::CameraCsvText(c1.string(), r1));
    EXPECT_EQ(testutil::CheckRun("camera", c1, &report), 0) << report;
  }
  fs::remove_all(d);
}

TEST(MultiRobotFolder, MissingAndMalformedFilesExit2NamingTheFile) {
  const fs::path d = ScratchDir("multi_bad");
  const std::string run = (d / "run").string();
  ASSERT_EQ(RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "1", "--robots", "2",
                        "--duration", "5", "--camera-rate", "1", "--out", run, "--quiet"})
                .rc,
            0);
  // An unknown robot in camera.csv.
  std::string cam = Slurp(d / "run" / "camera.csv");
  const std::string good = cam;
  cam.replace(cam.rfind(",r1\n"), 4, ",r9\n");
  testutil::Put(d / "run" / "camera.csv", cam);
  auto r = RunOfsfuse({"run", run, "--quiet"});
  EXPECT_EQ(r.rc, 2);
  // At the row's robot field (column: after the 10 numbers of the row).
  EXPECT_NE(r.err.find("camera.csv:" + std::to_string(1 + 2 * 5) + ":"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("field 'robot': expected a robot of the run (r0, r1: rig_<robot>.yaml), "
                       "got 'r9'"),
            std::string::npos)
      << r.err;
  // A malformed row names line and column.
  cam = good;
  cam.replace(cam.find("\n") + 1, 1, "x");
  testutil::Put(d / "run" / "camera.csv", cam);
  r = RunOfsfuse({"run", run, "--quiet"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("camera.csv:2:1: field 't'"), std::string::npos) << r.err;
  testutil::Put(d / "run" / "camera.csv", good);
  // camera_frames.csv that does not describe this run's frames: a row at a time with no fix
  // (line 2 moved to t = 0.5), then a frame's fixes without a row (line 3 removed). Before, the
  // first gave exit 0 with those fixes silently independent.
  const std::string frames = Slurp(d / "run" / "camera_frames.csv");
  std::string moved = frames;
  const size_t row2 = moved.find('\n') + 1;
  moved.replace(row2, moved.find(',', row2) - row2, "0.5");
  testutil::Put(d / "run" / "camera_frames.csv", moved);
  r = RunOfsfuse({"run", run, "--quiet"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("camera_frames.csv:2:1: field 't': 0.5 is the time of no fix"),
            std::string::npos)
      << r.err;
  std::string dropped = frames;
  const size_t row3 = dropped.find('\n', row2) + 1;
  dropped.erase(row3, dropped.find('\n', row3) + 1 - row3);
  testutil::Put(d / "run" / "camera_frames.csv", dropped);
  r = RunOfsfuse({"run", run, "--quiet"});
  EXPECT_EQ(r.rc, 2);
  // The second frame's first fix: camera.csv line 2 + 2 robots.
  EXPECT_NE(r.err.find("camera.csv:4:1: field 't': the fix at"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("has no row in"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d / "run" / "out" / "relative.csv"));
  testutil::Put(d / "run" / "camera_frames.csv", frames);
  // A missing OFS log.
  fs::remove(d / "run" / "ofs_r1.csv");
  r = RunOfsfuse({"run", run, "--quiet"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("ofs_r1.csv: missing"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d / "run" / "out" / "relative.csv"));
  // rig.yaml beside rig_<robot>.yaml.
  fs::copy_file(d / "run" / "rig_r0.yaml", d / "run" / "rig.yaml");
  EXPECT_THROW(pipeline::ScanMultiRobotFolder(run), InputError);
  fs::remove_all(d);
}

// `smooth --folder` on a one-robot folder (what `simulate` writes) says it is not a multi-robot
// folder (it said "a one-robot rig beside rig_<robot>.yaml files" where there were none).
TEST(MultiRobotFolder, SmoothFolderOnAOneRobotFolderSaysItIsNotMultiRobot) {
  const fs::path d = testutil::ScratchDir("mr_one");
  const std::string run = (d / "run").string();
  ASSERT_EQ(RunOfsfuse({"simulate", "--scenario", "phase2", "--duration", "2", "--out", run,
                        "--quiet"}).rc, 0);
  const auto r = RunOfsfuse({"smooth", "--folder", run, "--out", (d / "out").string()});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find(run + ": no rig_<robot>.yaml: not a multi-robot folder"),
            std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d / "out"));
  fs::remove_all(d);
}

}  // namespace
}  // namespace ofsfuse
