// `ofsfuse run` on run folders made with sim::Simulate + the io writers: without truth (the
// camera cross-validation), with missing files (clear errors, exit 2), and --force.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "io/files.h"
#include "tests/cli_test_util.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

using testutil::Cli;  // tests/cli_test_util.h
using testutil::Sh;

class RunCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("ofsfuse_run_cli_" + std::to_string(getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override { fs::remove_all(root_); }

  // A run folder with rig.yaml, ofs.csv, camera.csv (and truth.csv when asked).
  std::string MakeRun(const std::string& name, bool truth, double duration_s = 20.0) {
    sim::SimConfig c;
    c.scenario = sim::Scenario::kPhase2;
    c.duration_s = duration_s;
    c.camera_rate_hz = 0.5;
    c.seed = 11;
    const sim::SimRun run = sim::Simulate(c);
    const fs::path d = root_ / name;
    fs::create_directories(d);
    io::WriteRigYaml((d / "rig.yaml").string(), run.rig);
    io::WriteOfsCsv((d / "ofs.csv").string(), run.ofs);
    io::WriteCameraCsv((d / "camera.csv").string(), run.camera);
    if (truth) io::WriteTrajectoryCsv((d / "truth.csv").string(), run.truth);
    num_fixes_ = static_cast<int>(run.camera.size());
    return d.string();
  }
  fs::path root_;
  int num_fixes_ = 0;
};

TEST_F(RunCliTest, WithoutTruthEvaluatesLeaveOneOutOnTheFixes) {
  const std::string d = MakeRun("no_truth", false);
  std::string out, err;
  ASSERT_EQ(Sh(Cli("run " + d), &out, &err), 0) << err;
  const json m = json::parse(io::ReadFile(d + "/out/metrics.json"));
  EXPECT_EQ(m["reference"], "camera fixes, leave-one-out");
  EXPECT_EQ(m["folds"], num_fixes_);
  ASSERT_EQ(m["estimators"].size(), 3u);
  const json& s = m["estimators"][0]["metrics"];
  EXPECT_EQ(m["estimators"][0]["name"], "smoother");
  EXPECT_EQ(s["num_truth"], num_fixes_);
  EXPECT_DOUBLE_EQ(s["coverage"].get<double>(), 1.0);
  // The held-out error includes the camera noise (x 2.5 mm, y 1.0 mm): above 0.6 sigma, and the
  // smoother 2 s away from the nearest used fix is within a few mm. Measured 5.107 mm (camera
  // 2.5 mm and a prediction error of ~4.4 mm in quadrature): bound ~2x, 10 mm (was 20 mm).
  std::printf("run without truth: smoother LOO rmse_x %.3f mm\n", 1e3 * s["rmse_x_m"].get<double>());
  EXPECT_GT(s["rmse_x_m"].get<double>(), 0.6 * 2.5e-3);
  EXPECT_LT(s["rmse_x_m"].get<double>(), 10e-3);
  // The cross-validation errors: one row per estimator per held-out fix it spans.
  const std::string cv = io::ReadFile(d + "/out/cv_errors.csv");
  const int rows = static_cast<int>(std::count(cv.begin(), cv.end(), '\n')) - 1;
  int evaluated = 0;
  for (const json& e : m["estimators"]) evaluated += e["metrics"]["num_evaluated"].get<int>();
  EXPECT_EQ(rows, evaluated);
  EXPECT_GE(evaluated, 3 * num_fixes_ - 3);  // the filters cannot span a held-out first fix
  // The report renders without truth too.
  ASSERT_EQ(Sh("/usr/bin/python3 " OFSFUSE_SOURCE_DIR "/scripts/report.py --check " + d +
                   "/out/report.html",
               &out, &err),
            0)
      << out << err;
  const json page = json::parse(out);
  EXPECT_EQ(page["images"].size(), 7u);  // xy, pose, errors, nees (NIS), fixes, bias, ofs_drift
  EXPECT_NE(io::ReadFile(d + "/out/report.html").find("NIS"), std::string::npos);

  // K-fold: only the evaluation reruns.
  ASSERT_EQ(Sh(Cli("run " + d + " --folds 3 --no-report"), &out, &err), 0) << err;
  EXPECT_EQ(json::parse(io::ReadFile(d + "/out/metrics.json"))["reference"],
            "camera fixes, 3-fold");
  EXPECT_NE(err.find("] smooth: inputs unchanged, skipped"), std::string::npos) << err;
  EXPECT_NE(err.find("] evaluate ..."), std::string::npos) << err;
  // --force reruns everything.
  ASSERT_EQ(Sh(Cli("run " + d + " --folds 3 --no-report --force"), &out, &err), 0) << err;
  EXPECT_NE(err.find("run: 5 of 5 stages ran"), std::string::npos) << err;
}

// --skip-bad-lines: a malformed ofs.csv row stops `run` with exit 2 naming file:line; with the
// flag it is reported, listed among the run's warnings, and the run goes on without that epoch.
TEST_F(RunCliTest, SkipBadLinesReportsAndSkipsAMalformedRow) {
  const std::string d = MakeRun("badline", true, 10.0);
  std::string text = io::ReadFile(d + "/ofs.csv");
  size_t at = 0;
  for (int n = 1; n < 20; ++n) at = text.find('\n', at) + 1;  // the start of line 20
  text.insert(text.find(',', at) + 1, "x");                   // dx0 of line 20: "x..."
  testutil::Put(d + "/ofs.csv", text);
  const int epochs = static_cast<int>(std::count(text.begin(), text.end(), '\n')) - 1;
  std::string out, err;
  EXPECT_EQ(Sh(Cli("run " + d + " --no-report"), &out, &err), 2) << err;
  EXPECT_NE(err.find("ofs.csv:20:"), std::string::npos) << err;
  ASSERT_EQ(Sh(Cli("run " + d + " --no-report --skip-bad-lines"), &out, &err), 0) << err;
  EXPECT_NE(err.find("ofs.csv:20:"), std::string::npos) << err;
  EXPECT_NE(err.find("(line skipped)"), std::string::npos) << err;
  EXPECT_EQ(err.find(" 1 warnings"), std::string::npos) << err;  // the plural right
  EXPECT_EQ(err.find("\n1 warnings"), std::string::npos) << err;
  const Trajectory smooth = io::ReadTrajectoryCsv(d + "/out/smooth.csv");
  EXPECT_EQ(static_cast<int>(smooth.points.size()), epochs - 1);
}

TEST_F(RunCliTest, MissingRequiredFileIsNamed) {
  const std::string d = MakeRun("missing", true, 6.0);
  fs::remove(d + "/ofs.csv");
  std::string out, err;
  EXPECT_EQ(Sh(Cli("run " + d), &out, &err), 2);
  EXPECT_NE(err.find(d + "/ofs.csv: missing"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(d + "/out"));  // nothing written

  const std::string e = MakeRun("no_camera", true, 6.0);
  fs::remove(e + "/camera.csv");
  std::ofstream(e + "/frames.csv") << "t,file\n0.5,frames/000000.png\n";
  std::ofstream(e + "/camera.yaml") << "%YAML:1.0\n";
  EXPECT_EQ(Sh(Cli("run " + e), &out, &err), 2);
  EXPECT_NE(err.find(e + "/markers.yaml: missing"), std::string::npos) << err;
  std::ofstream(e + "/markers.yaml") << "family: tag36h11\n";
  EXPECT_EQ(Sh(Cli("run " + e), &out, &err), 2);
  EXPECT_NE(err.find(e + "/frames/000000.png: missing"), std::string::npos) << err;

  // A malformed required file: the reader's FILE:LINE:COLUMN message, exit 2.
  const std::string f = MakeRun("bad_rig", false, 6.0);
  std::ofstream(f + "/rig.yaml", std::ios::app) << "typo_key: 1\n";
  EXPECT_EQ(Sh(Cli("run " + f), &out, &err), 2);
  EXPECT_NE(err.find(f + "/rig.yaml:"), std::string::npos) << err;
  EXPECT_NE(err.find("typo_key"), std::string::npos) << err;
}

}  // namespace
}  // namespace ofsfuse
