// The command-line contract of DESIGN.md ("Command line"), one test per subcommand, with the
// binary run as a user runs it (tests/cli_test_util.h: fork/exec, no shell):
//   - exit 0 on a good run, its output files read back (our reader and, where the format is one
//     of DESIGN's, shared/tools/check_run.py as an outside reader) and compared with the truth;
//   - exit 2 on bad input, the message naming file:line (file alone where the input has no lines);
//   - exit 1 on an output that cannot be written. The tests run as root in CI, so a read-only
//     folder does not stop a write, and the writers create missing parent folders: the unwritable
//     output is a path below a regular file (ENOTDIR for every user).
// Data: one phase2 run of 20 s from sim::Simulate (its own motion integration, lost counts),
// fixes at 1 Hz, seed 7; phase1 for the slide calibration; rendered frames for detect; the real
// OpenCV chessboard images in ../shared/data for calibrate-camera.
//
// Accuracy bounds are ~2x the value measured on these fixed seeds (in the comment next to each):
// they catch a broken estimator behind the CLI (an error of the model is 10x, tests/graph and
// tests/baseline hold the derived statistical bounds), not a 10 % regression.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <Eigen/Dense>
#include <opencv2/core.hpp>

#include "core/se2.h"
#include "eval/metrics.h"
#include "io/files.h"
#include "sim/simulator.h"
#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testutil::CliResult;
using testutil::RunOfsfuse;

constexpr double kPi = 3.14159265358979323846;

class OfsfuseCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("ofsfuse_cli_contract_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    sim::SimConfig c;
    c.scenario = sim::Scenario::kPhase2;
    c.duration_s = 20.0;
    c.camera_rate_hz = 1.0;
    c.seed = 7;
    run_ = new sim::SimRun(sim::Simulate(c));
    io::WriteRigYaml(P("rig.yaml"), run_->rig);
    io::WriteOfsCsv(P("ofs.csv"), run_->ofs);
    io::WriteCameraCsv(P("camera.csv"), run_->camera);
    io::WriteTrajectoryCsv(P("truth.csv"), run_->truth);
    // ofs.csv with a non-integer count in line 5 (dy0 of the 4th data row).
    std::ifstream in(P("ofs.csv"));
    std::ofstream bad(P("bad_ofs.csv"));
    std::string line;
    for (int n = 1; std::getline(in, line); ++n) {
      if (n == 5) {
        std::vector<std::string> f;
        size_t a = 0;
        for (size_t b; (b = line.find(',', a)) != std::string::npos; a = b + 1)
          f.push_back(line.substr(a, b - a));
        f.push_back(line.substr(a));
        f[2] = "1.5x";
        line = f[0];
        for (size_t i = 1; i < f.size(); ++i) line += "," + f[i];
      }
      bad << line << "\n";
    }
    std::ofstream(P("afile")) << "a regular file, not a folder\n";
  }
  static void TearDownTestSuite() {
    fs::remove_all(dir_);
    delete run_;
  }
  static std::string P(const std::string& name) { return (dir_ / name).string(); }
  // An output path that no user can create: below a regular file.
  static std::string Unwritable(const std::string& name) { return P("afile/" + name); }
  static std::vector<std::string> Inputs(const std::string& ofs = "ofs.csv") {
    return {"--rig", P("rig.yaml"), "--ofs", P(ofs), "--camera", P("camera.csv")};
  }
  static std::vector<std::string> Cat(std::vector<std::string> a,
                                      const std::vector<std::string>& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
  }
  // The error of a trajectory file against the truth; the file passes check_run.py.
  static eval::Metrics CheckTrajectory(const std::string& path, int first_truth_epoch = 0) {
    if (testutil::CheckRunAvailable()) {
      std::string report;
      EXPECT_EQ(testutil::CheckRun("traj", path, &report), 0) << report;
    }
    Trajectory est = io::ReadTrajectoryCsv(path);
    Trajectory truth = run_->truth;
    truth.points.erase(truth.points.begin(), truth.points.begin() + first_truth_epoch);
    const eval::Metrics m = eval::Evaluate(truth, est);
    std::printf("%-40s RMSE %.2f mm max %.2f mm yaw %.3f deg NEES %.2f coverage %.3f\n",
                fs::path(path).filename().c_str(), 1e3 * m.rmse_pos_m, 1e3 * m.max_pos_m,
                m.rmse_yaw_deg, m.mean_nees, m.coverage);
    return m;
  }
  // Exit 2, and the message names bad_ofs.csv line 5.
  static void ExpectBadOfsNamed(const CliResult& r) {
    EXPECT_EQ(r.rc, 2) << r.err;
    EXPECT_NE(r.err.find("bad_ofs.csv:5:"), std::string::npos) << r.err;
  }
  // Exit 1, and the message names the path (the folder that cannot be made, or the file).
  static void ExpectUnwritable(const CliResult& r) {
    EXPECT_EQ(r.rc, 1) << r.err;
    EXPECT_NE(r.err.find(P("afile")), std::string::npos) << r.err;
  }

  static fs::path dir_;
  static sim::SimRun* run_;
};
fs::path OfsfuseCli::dir_;
sim::SimRun* OfsfuseCli::run_ = nullptr;

// Estimator subcommands on the same run. Measured (seed 7, 20 s, 1 Hz fixes): smooth 1.77 mm
// RMSE / 5.6 mm max; kf 2.95 / 13.3 mm; ekf 2.85 / 12.6 mm, mean NEES 2.06.
TEST_F(OfsfuseCli, Smooth) {
  const CliResult r = RunOfsfuse(Cat({"smooth"}, Cat(Inputs(), {"--out", P("smooth.csv"),
                                                                "--bias-out", P("smooth_bias.csv"),
                                                                "--tum", P("smooth.tum"),
                                                                "--covariance", "--quiet"})));
  ASSERT_EQ(r.rc, 0) << r.err;
  const eval::Metrics m = CheckTrajectory(P("smooth.csv"));
  EXPECT_EQ(m.coverage, 1.0);
  EXPECT_LT(m.rmse_pos_m, 3.5e-3);
  EXPECT_LT(m.max_pos_m, 11e-3);
  // NEES over the 2001 epochs of one run: correlated in time, so only a gross check here (the
  // band over seeds is tests/graph/batch_smoother_test.cc's): 3 is consistent, 10x is broken.
  EXPECT_GT(m.mean_nees, 0.3);
  EXPECT_LT(m.mean_nees, 30.0);
  EXPECT_FALSE(io::ReadBiasCsv(P("smooth_bias.csv")).empty());
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRun("bias", P("smooth_bias.csv"), &report), 0) << report;
  }
  const json side = json::parse(testutil::Slurp(P("smooth.csv.json")));
  EXPECT_TRUE(side.contains("version")) << side.dump();
  EXPECT_FALSE(testutil::Slurp(P("smooth.tum")).empty());

  ExpectBadOfsNamed(RunOfsfuse(Cat({"smooth"}, Cat(Inputs("bad_ofs.csv"), {"--out", P("x.csv")}))));
  ExpectUnwritable(RunOfsfuse(Cat({"smooth"}, Cat(Inputs(), {"--out", Unwritable("s.csv")}))));
}

TEST_F(OfsfuseCli, Kf) {
  const CliResult r =
      RunOfsfuse(Cat({"kf"}, Cat(Inputs(), {"--out", P("kf.csv"), "--tum", P("kf.tum")})));
  ASSERT_EQ(r.rc, 0) << r.err;
  const eval::Metrics m = CheckTrajectory(P("kf.csv"));
  EXPECT_GT(m.coverage, 0.99);
  EXPECT_LT(m.rmse_pos_m, 6e-3);
  EXPECT_LT(m.max_pos_m, 27e-3);
  ExpectBadOfsNamed(RunOfsfuse(Cat({"kf"}, Cat(Inputs("bad_ofs.csv"), {"--out", P("x.csv")}))));
  ExpectUnwritable(RunOfsfuse(Cat({"kf"}, Cat(Inputs(), {"--out", Unwritable("k.csv")}))));
}

TEST_F(OfsfuseCli, Ekf) {
  const CliResult r = RunOfsfuse(Cat({"ekf"}, Cat(Inputs(), {"--out", P("ekf.csv")})));
  ASSERT_EQ(r.rc, 0) << r.err;
  const eval::Metrics m = CheckTrajectory(P("ekf.csv"));
  EXPECT_GT(m.coverage, 0.99);
  EXPECT_LT(m.rmse_pos_m, 6e-3);
  EXPECT_LT(m.max_pos_m, 25e-3);
  EXPECT_GT(m.mean_nees, 0.3);  // one run: gross check only (see Smooth)
  EXPECT_LT(m.mean_nees, 30.0);
  ExpectBadOfsNamed(RunOfsfuse(Cat({"ekf"}, Cat(Inputs("bad_ofs.csv"), {"--out", P("x.csv")}))));
  ExpectUnwritable(RunOfsfuse(Cat({"ekf"}, Cat(Inputs(), {"--out", Unwritable("e.csv")}))));
}

// Published poses from the first fix on (before it, the prior's (0, 0, 0) is published with the
// prior's 1 m sd). Measured: final 1.61 mm RMSE / 5.1 mm max; published from the first fix
// 3.58 mm / 14.4 mm (bounds ~2x).
TEST_F(OfsfuseCli, Online) {
  const std::vector<std::string> base = Cat({"online"}, Inputs());
  const CliResult r = RunOfsfuse(
      Cat(base, {"--deterministic", "--out", P("online.csv"), "--final-out", P("final.csv")}));
  ASSERT_EQ(r.rc, 0) << r.err;
  const eval::Metrics fin = CheckTrajectory(P("final.csv"));
  EXPECT_EQ(fin.coverage, 1.0);
  EXPECT_LT(fin.rmse_pos_m, 3.5e-3);
  EXPECT_LT(fin.max_pos_m, 11e-3);
  const eval::Metrics pub = CheckTrajectory(P("online.csv"), 1);
  EXPECT_GT(pub.coverage, 0.99);
  EXPECT_LT(pub.rmse_pos_m, 7.5e-3);
  EXPECT_LT(pub.max_pos_m, 30e-3);
  ExpectBadOfsNamed(RunOfsfuse(Cat({"online"}, Cat(Inputs("bad_ofs.csv"),
                                                   {"--deterministic", "--out", P("x.csv")}))));
}

// An output online cannot open is exit 1 (DESIGN: 2 is for bad input only); it was exit 2 until
// pipeline/online_session.cc threw std::runtime_error for it.
TEST_F(OfsfuseCli, OnlineUnwritableOutputExits1) {
  const std::vector<std::string> base = Cat({"online"}, Inputs());
  ExpectUnwritable(RunOfsfuse(Cat(base, {"--deterministic", "--out", Unwritable("o.csv")})));
  ExpectUnwritable(RunOfsfuse(Cat(base, {"--deterministic", "--out", P("o2.csv"), "--final-out",
                                         Unwritable("f.csv")})));
}

// simulate: the run folder passes check_run.py; the fixes scatter about the truth as the
// configured sigmas say: mean NEES of the N fixes inside chi2(3N)/N's two-sided 99 % band (the
// fixes are independent draws, so a band over them is right).
TEST_F(OfsfuseCli, Simulate) {
  const std::string out = P("sim");
  const CliResult r = RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "3", "--duration",
                                  "30", "--camera-rate", "2", "--out", out});
  ASSERT_EQ(r.rc, 0) << r.err;
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRunDir(out, &report), 0) << report;
  }
  const Trajectory truth = io::ReadTrajectoryCsv(out + "/truth.csv");
  const std::vector<CameraFix> fixes = io::ReadCameraCsv(out + "/camera.csv");
  EXPECT_EQ(io::ReadOfsCsv(out + "/ofs.csv").epochs.size(), truth.points.size());
  ASSERT_GE(fixes.size(), 55u);
  double nees = 0.0;
  for (const CameraFix& f : fixes) {
    // Truth at the fix time: the nearest epoch (<= 5 ms away) moved along its body velocity.
    size_t k = 0;
    while (k + 1 < truth.points.size() && truth.points[k + 1].t <= f.t) ++k;
    const TrajectoryPoint& p = truth.points[k];
    const double dt = f.t - p.t, c = std::cos(p.T_GB.yaw()), s = std::sin(p.T_GB.yaw());
    const Eigen::Vector3d tr(p.T_GB.translation().x() + dt * (c * p.vel_B.x() - s * p.vel_B.y()),
                             p.T_GB.translation().y() + dt * (s * p.vel_B.x() + c * p.vel_B.y()),
                             p.T_GB.yaw() + dt * p.vel_B.z());
    Eigen::Vector3d e(f.T_GB.translation().x() - tr.x(), f.T_GB.translation().y() - tr.y(),
                      WrapAngle(f.T_GB.yaw() - tr.z()));
    nees += e.dot(f.cov.ldlt().solve(e));
  }
  const int n = static_cast<int>(fixes.size());
  nees /= n;
  const double lo = eval::ChiSquareQuantile(0.005, 3 * n) / n;
  const double hi = eval::ChiSquareQuantile(0.995, 3 * n) / n;
  std::printf("simulate: %d fixes, mean NEES %.2f, 99 %% band [%.2f, %.2f]\n", n, nees, lo, hi);
  EXPECT_GT(nees, lo);
  EXPECT_LT(nees, hi);

  const CliResult bad = RunOfsfuse({"simulate", "--scenario", "phase9", "--out", P("sim_bad")});
  EXPECT_EQ(bad.rc, 2) << bad.err;
  EXPECT_NE(bad.err.find("phase9"), std::string::npos) << bad.err;
  // A markers.yaml with a negative tag size in line 3: file:line named.
  std::ofstream(P("bad_markers.yaml")) << "family: tag36h11\ntags:\n  - {id: 0, size: -0.08, "
                                          "frame: body, pose: [0, 0, 0, 0]}\n";
  const CliResult badm = RunOfsfuse({"simulate", "--scenario", "phase2", "--duration", "1",
                                     "--images", "--markers", P("bad_markers.yaml"), "--out",
                                     P("sim_badm")});
  EXPECT_EQ(badm.rc, 2) << badm.err;
  EXPECT_NE(badm.err.find("bad_markers.yaml:3"), std::string::npos) << badm.err;
  ExpectUnwritable(RunOfsfuse({"simulate", "--scenario", "phase2", "--duration", "1", "--out",
                               Unwritable("simdir")}));
}

// evaluate --json: the numbers of the library's Evaluate on the same files.
TEST_F(OfsfuseCli, Evaluate) {
  io::WriteTrajectoryCsv(P("ev_est.csv"), run_->truth);  // a copy of the truth: zero error
  ASSERT_EQ(RunOfsfuse(Cat({"kf"}, Cat(Inputs(), {"--out", P("ev_kf.csv")}))).rc, 0);
  const CliResult r = RunOfsfuse({"evaluate", "--truth", P("truth.csv"), "--est", P("ev_est.csv"),
                                  "--est", P("ev_kf.csv"), "--json"});
  ASSERT_EQ(r.rc, 0) << r.err;
  const json j = json::parse(r.out);
  ASSERT_EQ(j.size(), 2u) << r.out;
  EXPECT_NEAR(j[0]["rmse_pos_m"].get<double>(), 0.0, 1e-9);
  const eval::Metrics m =
      eval::Evaluate(io::ReadTrajectoryCsv(P("truth.csv")), io::ReadTrajectoryCsv(P("ev_kf.csv")));
  EXPECT_NEAR(j[1]["rmse_pos_m"].get<double>(), m.rmse_pos_m, 1e-12);
  EXPECT_NEAR(j[1]["max_pos_m"].get<double>(), m.max_pos_m, 1e-12);
  EXPECT_NEAR(j[1]["coverage"].get<double>(), m.coverage, 1e-12);

  // truth.csv with a non-number in line 7.
  std::string text = testutil::Slurp(P("truth.csv"));
  size_t at = 0;
  for (int n = 1; n < 7; ++n) at = text.find('\n', at) + 1;
  text.insert(text.find(',', at) + 1, "abc");
  std::ofstream(P("bad_truth.csv")) << text;
  const CliResult bad =
      RunOfsfuse({"evaluate", "--truth", P("bad_truth.csv"), "--est", P("ev_kf.csv")});
  EXPECT_EQ(bad.rc, 2) << bad.err;
  EXPECT_NE(bad.err.find("bad_truth.csv:7:"), std::string::npos) << bad.err;
}

// evaluate writes only to stdout: a full stdout is its unwritable output.
// `evaluate > /dev/full` exited 0 with the table lost; apps/cmd_evaluate.cc now checks the
// stream after writing.
TEST_F(OfsfuseCli, EvaluateToAFullStdoutExits1) {
  ASSERT_EQ(RunOfsfuse(Cat({"kf"}, Cat(Inputs(), {"--out", P("ev_kf2.csv")}))).rc, 0);
  std::string err;
  const int rc = testutil::Sh("(" +
                                  testutil::Cli("evaluate --truth " + P("truth.csv") + " --est " +
                                                P("ev_kf2.csv") + " --json") +
                                  " > /dev/full)",
                              nullptr, &err);
  EXPECT_EQ(rc, 1) << err;
}

// calibrate-ofs slides on a phase1 run without drift (quantisation only), and self on the
// phase2 run. Measured slides (seed 2): scale within 0.073 %, |p - p_true| <= 3.11 mm (sensor 1),
// mount within 0.006 deg: bounds ~2x (scale 0.2 %, position 6.5 mm, mount 0.2 deg: a wrong
// sign or axis is tens of degrees).
TEST_F(OfsfuseCli, CalibrateOfs) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase1;
  c.drift = sim::Drift::kNone;
  c.seed = 2;
  const sim::SimRun p1 = sim::Simulate(c);
  ASSERT_FALSE(p1.motions.empty());
  io::WriteRigYaml(P("p1_rig.yaml"), p1.rig);
  io::WriteOfsCsv(P("p1_ofs.csv"), p1.ofs);
  {
    std::ofstream m(P("p1_motions.csv"));
    m.precision(17);
    m << "t_start,t_end,dx,dy,dyaw\n";
    for (const sim::SlideMotion& s : p1.motions)
      m << s.t_start << "," << s.t_end << "," << s.delta.translation().x() << ","
        << s.delta.translation().y() << "," << s.delta.yaw() << "\n";
  }
  // The guess: scales 5 % off, positions 1 cm off (what a tape measure gives).
  Rig guess = p1.rig;
  for (OfsSensor& s : guess.sensors) {
    s.scale_m_per_count *= 1.05;
    s.p_B += Eigen::Vector2d(0.01, -0.01);
  }
  io::WriteRigYaml(P("p1_guess.yaml"), guess);
  const CliResult r =
      RunOfsfuse({"calibrate-ofs", "--method", "slides", "--rig-guess", P("p1_guess.yaml"),
                  "--ofs", P("p1_ofs.csv"), "--motions", P("p1_motions.csv"), "--out",
                  P("p1_cal.yaml")});
  ASSERT_EQ(r.rc, 0) << r.err;
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRun("rig", P("p1_cal.yaml"), &report), 0) << report;
  }
  const Rig cal = io::ReadRigYaml(P("p1_cal.yaml"));
  ASSERT_EQ(cal.sensors.size(), p1.rig.sensors.size());
  // The sidecar and the "wrote" line (issue 18 item 7): the sidecar's sensors are the rig's.
  EXPECT_NE(r.err.find("calibrate-ofs: wrote " + P("p1_cal.yaml") + " and " +
                       P("p1_cal.yaml.json")),
            std::string::npos)
      << r.err;
  {
    const json side = json::parse(testutil::Slurp(P("p1_cal.yaml.json")));
    EXPECT_EQ(side["config"]["method"], "slides");
    ASSERT_EQ(side["summary"]["sensors"].size(), cal.sensors.size());
    for (size_t i = 0; i < cal.sensors.size(); ++i) {
      EXPECT_DOUBLE_EQ(side["summary"]["sensors"][i]["scale_m_per_count"].get<double>(),
                       cal.sensors[i].scale_m_per_count);
      EXPECT_GT(side["summary"]["sensors"][i]["sd"][3].get<double>(), 0.0);  // sd of k
    }
  }
  for (size_t i = 0; i < cal.sensors.size(); ++i) {
    const OfsSensor &e = cal.sensors[i], &t = p1.rig.sensors[i];
    std::printf("slides sensor %zu: scale %+.3f %%, position %.2f mm, mount %.3f deg\n", i,
                100 * (e.scale_m_per_count / t.scale_m_per_count - 1), 1e3 * (e.p_B - t.p_B).norm(),
                (e.mount_angle_rad - t.mount_angle_rad) * 180 / kPi);
    EXPECT_NEAR(e.scale_m_per_count / t.scale_m_per_count, 1.0, 2e-3) << i;
    EXPECT_LT((e.p_B - t.p_B).norm(), 6.5e-3) << i;
    EXPECT_NEAR(WrapAngle(e.mount_angle_rad - t.mount_angle_rad), 0.0, 0.2 * kPi / 180) << i;
    EXPECT_EQ(e.handedness, t.handedness);
  }
  // self on the 20 s phase2 run, from the guess: the contract only (a rig that both readers
  // accept). Not asserted, measured: scales +1.7/+4.2/+3.2 % (guess +5 %), positions 18-21 mm
  // off (guess 14 mm): 20 fixes do not pin the lever arms down (tests/calib has the accuracy).
  io::WriteRigYaml(P("p2_guess.yaml"), guess);
  const CliResult s = RunOfsfuse({"calibrate-ofs", "--method", "self", "--rig-guess",
                                  P("p2_guess.yaml"), "--ofs", P("ofs.csv"), "--camera",
                                  P("camera.csv"), "--out", P("p2_cal.yaml")});
  ASSERT_EQ(s.rc, 0) << s.err;
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRun("rig", P("p2_cal.yaml"), &report), 0) << report;
  }
  const Rig self = io::ReadRigYaml(P("p2_cal.yaml"));
  {
    const json side = json::parse(testutil::Slurp(P("p2_cal.yaml.json")));
    EXPECT_EQ(side["config"]["method"], "self");
    EXPECT_GT(side["summary"]["chi2_per_dof"].get<double>(), 0.0);
    // The default bias model is estimated with the rig; its scale term holds the rig scale.
    EXPECT_EQ(side["config"]["bias_model"], "scale");
    EXPECT_EQ(side["summary"]["bias_model"], "scale");
    EXPECT_TRUE(side["summary"]["scale_held_by_gauge"].get<bool>());
  }
  {
    const CliResult bad = RunOfsfuse({"calibrate-ofs", "--method", "self", "--rig-guess",
                                      P("p2_guess.yaml"), "--ofs", P("ofs.csv"), "--camera",
                                      P("camera.csv"), "--bias-model", "bogus", "--out",
                                      P("bogus_cal.yaml")});
    EXPECT_EQ(bad.rc, 2) << bad.err;
    EXPECT_NE(bad.err.find("--bias-model"), std::string::npos) << bad.err;
    EXPECT_FALSE(std::filesystem::exists(P("bogus_cal.yaml")));
  }
  ASSERT_EQ(self.sensors.size(), run_->rig.sensors.size());
  for (size_t i = 0; i < self.sensors.size(); ++i) {
    const double err = self.sensors[i].scale_m_per_count / run_->rig.sensors[i].scale_m_per_count;
    std::printf("self sensor %zu: scale %+.3f %% (guess +5 %%), position %.2f mm\n", i,
                100 * (err - 1), 1e3 * (self.sensors[i].p_B - run_->rig.sensors[i].p_B).norm());
  }

  ExpectBadOfsNamed(RunOfsfuse({"calibrate-ofs", "--method", "self", "--rig-guess",
                                P("p2_guess.yaml"), "--ofs", P("bad_ofs.csv"), "--camera",
                                P("camera.csv"), "--out", P("x.yaml")}));
  ExpectUnwritable(RunOfsfuse({"calibrate-ofs", "--method", "slides", "--rig-guess",
                               P("p1_guess.yaml"), "--ofs", P("p1_ofs.csv"), "--motions",
                               P("p1_motions.csv"), "--out", Unwritable("c.yaml")}));
}

// drift with two models and two planner intervals (the full default grid takes a minute): the
// lost-count truth is best explained by the scale model (tests/research/cross_validation_test.cc
// holds the model ranking over seeds; here: the files and the contract).
TEST_F(OfsfuseCli, Drift) {
  const std::vector<std::string> opts = {"--quiet", "--no-plots", "--models", "none", "scale",
                                         "--intervals", "1", "3", "--noise-multipliers", "1",
                                         "--count-multipliers", "1"};
  const CliResult r = RunOfsfuse(Cat(Cat({"drift"}, Inputs()), Cat({"--out", P("drift")}, opts)));
  ASSERT_EQ(r.rc, 0) << r.err;
  for (const char* f : {"models.csv", "planner.csv", "drift.json", "trajectory.csv", "bias.csv"})
    EXPECT_TRUE(fs::exists(P("drift/") + f)) << f;
  const json j = json::parse(testutil::Slurp(P("drift/drift.json")));
  EXPECT_TRUE(j.contains("summary")) << j.dump();
  const std::string models = testutil::Slurp(P("drift/models.csv"));
  EXPECT_NE(models.find("\nscale,1,1,"), std::string::npos) << models;  // rank 1, selected
  const eval::Metrics m = CheckTrajectory(P("drift/trajectory.csv"));
  EXPECT_LT(m.rmse_pos_m, 3.5e-3);  // the selected model's smoother (see Smooth)
  // The same track for evo: trajectory.tum holds every pose of trajectory.csv.
  const Trajectory csv = io::ReadTrajectoryCsv(P("drift/trajectory.csv"));
  const Trajectory tum = io::ReadTrajectory(P("drift/trajectory.tum"), "auto");
  ASSERT_EQ(tum.points.size(), csv.points.size());
  for (size_t k = 0; k < csv.points.size(); ++k) {
    EXPECT_NEAR(tum.points[k].t, csv.points[k].t, 1e-9);
    EXPECT_NEAR((tum.points[k].T_GB.translation() - csv.points[k].T_GB.translation()).norm(), 0.0,
                1e-9);
  }
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRun("bias", P("drift/bias.csv"), &report), 0) << report;
  }
  ExpectBadOfsNamed(
      RunOfsfuse(Cat(Cat({"drift"}, Inputs("bad_ofs.csv")), Cat({"--out", P("drift_bad")}, opts))));
  ExpectUnwritable(
      RunOfsfuse(Cat(Cat({"drift"}, Inputs()), Cat({"--out", Unwritable("driftdir")}, opts))));
}

// run on a folder with truth: every stage, metrics.json with the smoother first.
TEST_F(OfsfuseCli, Run) {
  const fs::path d = dir_ / "runfolder";
  fs::create_directories(d);
  for (const char* f : {"rig.yaml", "ofs.csv", "camera.csv", "truth.csv"})
    fs::copy_file(P(f), d / f, fs::copy_options::overwrite_existing);
  const CliResult r = RunOfsfuse({"run", d.string(), "--no-report", "--quiet", "--folds", "3"});
  ASSERT_EQ(r.rc, 0) << r.err;
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRunDir(d / "out", &report), 0) << report;
  }
  const eval::Metrics m = CheckTrajectory((d / "out/smooth.csv").string());
  EXPECT_LT(m.rmse_pos_m, 3.5e-3);  // the smooth subcommand's run (1.77 mm)
  EXPECT_TRUE(fs::exists(d / "out/metrics.json"));

  const fs::path b = dir_ / "runfolder_bad";
  fs::create_directories(b);
  for (const char* f : {"rig.yaml", "camera.csv"}) fs::copy_file(P(f), b / f);
  fs::copy_file(P("bad_ofs.csv"), b / "ofs.csv");
  const CliResult bad = RunOfsfuse({"run", b.string(), "--no-report", "--quiet"});
  EXPECT_EQ(bad.rc, 2) << bad.err;
  EXPECT_NE(bad.err.find("ofs.csv:5:"), std::string::npos) << bad.err;
  ExpectUnwritable(RunOfsfuse({"run", d.string(), "--out", Unwritable("runout"), "--no-report",
                               "--quiet", "--force"}));
}

// detect on frames rendered by simulate --images: one fix per frame, each within a few
// propagated sd of the rendered pose (frames_truth.csv).
TEST_F(OfsfuseCli, Detect) {
  const std::string img = P("img");
  ASSERT_EQ(RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "4", "--duration", "2",
                        "--camera-rate", "2", "--images", "--ideal-camera", "--out", img})
                .rc,
            0);
  const std::vector<std::string> in = {"detect", "--intrinsics", img + "/camera.yaml",
                                       "--markers", img + "/markers.yaml", "--frames",
                                       img + "/frames.csv"};
  const CliResult r = RunOfsfuse(Cat(in, {"--out", img + "/det.csv"}));
  ASSERT_EQ(r.rc, 0) << r.err;
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRun("camera", img + "/det.csv", &report), 0) << report;
  }
  const std::vector<CameraFix> det = io::ReadCameraCsv(img + "/det.csv");
  const Trajectory truth = io::ReadTrajectoryCsv(img + "/frames_truth.csv");
  ASSERT_EQ(det.size(), truth.points.size());
  double worst = 0.0, worst_yaw = 0.0;
  for (size_t i = 0; i < det.size(); ++i) {
    EXPECT_NEAR(det[i].t, truth.points[i].t, 1e-6);
    EXPECT_TRUE(det[i].has_cov);
    const Eigen::Vector2d d = det[i].T_GB.translation() - truth.points[i].T_GB.translation();
    worst = std::max(worst, d.norm());
    worst_yaw = std::max(worst_yaw, std::abs(WrapAngle(det[i].T_GB.yaw() - truth.points[i].T_GB.yaw())));
  }
  std::printf("detect: %zu fixes, worst error to the rendered pose %.3f mm, %.4f deg\n",
              det.size(), 1e3 * worst, worst_yaw * 180 / kPi);
  // Measured 0.032 mm / 0.0129 deg (the propagated sd is ~0.25 mm): bounds ~2x.
  EXPECT_LT(worst, 0.07e-3);
  EXPECT_LT(worst_yaw, 0.026 * kPi / 180);

  // frames.csv with a non-number time in line 3.
  std::string text = testutil::Slurp(img + "/frames.csv");
  const size_t l3 = text.find('\n', text.find('\n') + 1) + 1;
  text.replace(l3, text.find(',', l3) - l3, "zz");
  std::ofstream(img + "/bad_frames.csv") << text;
  const CliResult bad = RunOfsfuse({"detect", "--intrinsics", img + "/camera.yaml", "--markers",
                                    img + "/markers.yaml", "--frames", img + "/bad_frames.csv",
                                    "--out", img + "/x.csv"});
  EXPECT_EQ(bad.rc, 2) << bad.err;
  EXPECT_NE(bad.err.find("bad_frames.csv:3:"), std::string::npos) << bad.err;
  ExpectUnwritable(RunOfsfuse(Cat(in, {"--out", Unwritable("det.csv")})));
}

// calibrate-camera on the 13 real OpenCV chessboard images against OpenCV's published
// left_intrinsics.yml (fx = fy 535.92, cx 342.28, cy 235.57; README in the data folder).
// Measured with --fix-aspect-ratio: fx 531.88 (-4.04 px), cx 341.99 (-0.29), cy 233.06 (-2.51),
// RMS 0.256 px: bounds 2x the measured deviation; RMS below the README's 0.6 px.
TEST_F(OfsfuseCli, CalibrateCamera) {
  const fs::path data = fs::path(OFSFUSE_SOURCE_DIR) / "../shared/data/chessboard_left";
  if (!fs::exists(data)) GTEST_SKIP() << data << " absent";
  const CliResult r =
      RunOfsfuse({"calibrate-camera", "--images", data.string(), "--board", "9x6", "--square",
                  "0.025", "--fix-aspect-ratio", "--out", P("cam.yaml")});
  ASSERT_EQ(r.rc, 0) << r.err;
  cv::FileStorage fsr(P("cam.yaml"), cv::FileStorage::READ);
  ASSERT_TRUE(fsr.isOpened());
  cv::Mat K, dist;
  fsr["camera_matrix"] >> K;
  fsr["distortion_coefficients"] >> dist;
  ASSERT_EQ(K.rows, 3);
  ASSERT_EQ(dist.total(), 5u);
  EXPECT_EQ(static_cast<int>(fsr["image_width"]), 640);
  EXPECT_EQ(static_cast<int>(fsr["image_height"]), 480);
  EXPECT_NEAR(K.at<double>(0, 0), 535.92, 8.1);
  EXPECT_NEAR(K.at<double>(1, 1), K.at<double>(0, 0), 1e-9);  // aspect ratio fixed at 1
  EXPECT_NEAR(K.at<double>(0, 2), 342.28, 3.0);  // 0.29 measured; 3 px: the README's tolerance
  EXPECT_NEAR(K.at<double>(1, 2), 235.57, 5.0);
  EXPECT_NE(r.err.find("13 of 13 images used"), std::string::npos) << r.err;

  // A folder with one file that is no image: named.
  const fs::path bad = dir_ / "badimages";
  fs::create_directories(bad);
  std::ofstream(bad / "x.jpg") << "not a jpeg";
  const CliResult b = RunOfsfuse({"calibrate-camera", "--images", bad.string(), "--board", "9x6",
                                  "--square", "0.025", "--out", P("cam2.yaml")});
  EXPECT_EQ(b.rc, 2) << b.err;
  EXPECT_NE(b.err.find("x.jpg"), std::string::npos) << b.err;
  // Unwritable: on three of the images (a quarter of the time).
  const fs::path few = dir_ / "fewimages";
  fs::create_directories(few);
  for (const char* f : {"left01.jpg", "left03.jpg", "left04.jpg"})
    fs::copy_file(data / f, few / f, fs::copy_options::overwrite_existing);
  ExpectUnwritable(RunOfsfuse({"calibrate-camera", "--images", few.string(), "--board", "9x6",
                               "--square", "0.025", "--out", Unwritable("cam.yaml")}));
}

}  // namespace
}  // namespace ofsfuse
