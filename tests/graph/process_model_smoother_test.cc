#include "graph/process_model_smoother.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "baseline/ekf.h"
#include "core/error.h"
#include "core/rig.h"
#include "core/se2.h"
#include "core/types.h"
#include "io/files.h"
#include "tests/cli_test_util.h"

namespace ofsfuse::graph {
namespace {

Rig TestRig(double count_sigma, double camera_sigma_xy, double camera_sigma_yaw) {
  Rig rig;
  rig.sensors = {
      {"ofs0", Eigen::Vector2d(0.0, 0.259), 0.0, 5.0e-4, +1},
      {"ofs1", Eigen::Vector2d(-0.226, -0.130), 1.9, 5.2e-4, +1},
      {"ofs2", Eigen::Vector2d(0.222, -0.128), -2.5, 4.9e-4, -1},
  };
  rig.count_sigma = count_sigma;
  rig.camera_sigma_x = rig.camera_sigma_y = camera_sigma_xy;
  rig.camera_sigma_yaw = camera_sigma_yaw;
  return rig;
}

struct Case {
  std::uint64_t seed = 1;
  double rate_hz = 50.0;
  double duration_s = 12.0;
  int fix_stride = 40;      // epochs between fixes
  int first_fix_epoch = 7;  // the first fix 0.4 of the way into the interval after it
  double count_sigma = 0.5;
  double camera_sigma_xy = 0.0025, camera_sigma_yaw = 0.0062;
  bool rotate = false;     // false: pure translation (yaw 0), the linear-Gaussian case
  double amplitude = 1.0;  // scales the truth's translation
  double bias = 1.0;       // scales the injected additive bias
};

struct SimRun {
  Rig rig;
  OfsLog ofs;
  std::vector<CameraFix> fixes;
  std::vector<SE2d> truth;
};

SE2d TruthAt(double t, bool rotate, double amplitude) {
  const double x = 0.3 * std::sin(0.31 * t) + 0.1 * std::sin(0.9 * t);
  const double y = 0.25 * std::sin(0.23 * t + 0.4) + 0.08 * std::cos(1.1 * t);
  return SE2d(amplitude * x, amplitude * y,
              rotate ? 1.2 * std::sin(0.19 * t) + 0.3 * std::sin(0.7 * t) : 0.0);
}

// Counts = PredictCounts(Log(T_k-1^-1 T_k)) + b dt + N(0, count_sigma^2), b a slowly drifting
// additive bias; fixes = the truth + N(0, sigma^2), on epochs and between them.
SimRun MakeRun(const Case& c) {
  SimRun run;
  run.rig = TestRig(c.count_sigma, c.camera_sigma_xy, c.camera_sigma_yaw);
  std::mt19937_64 rng(c.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  const int K = static_cast<int>(std::lround(c.duration_s * c.rate_hz)) + 1;
  run.ofs.num_sensors = 3;
  for (int k = 0; k < K; ++k) {
    OfsEpoch e;
    e.t = k / c.rate_hz;
    run.truth.push_back(TruthAt(e.t, c.rotate, c.amplitude));
    for (int i = 0; i < 3; ++i) {
      OfsReading r;
      r.valid = true;
      if (k > 0) {
        const double dt = e.t - run.ofs.epochs.back().t;
        const Eigen::Vector3d xi = run.truth[k - 1].Between(run.truth[k]).Log();
        const Eigen::Vector2d b =
            c.bias *
            Eigen::Vector2d(10.0 * (i - 1) + 2.0 * std::sin(0.3 * e.t + i), -6.0 + 4.0 * i);
        const Eigen::Vector2d counts = PredictCounts<double>(run.rig.sensors[i], xi) + b * dt +
                                       c.count_sigma * Eigen::Vector2d(gauss(rng), gauss(rng));
        r.dx = counts.x();
        r.dy = counts.y();
      }
      e.readings.push_back(r);
    }
    run.ofs.epochs.push_back(e);
  }
  int j = 0;
  for (int k = c.first_fix_epoch; k + 1 < K; k += c.fix_stride, ++j) {
    const double frac = (j % 2 == 0) ? 0.4 : 0.0;
    CameraFix f;
    f.t = run.ofs.epochs[k].t + frac * (run.ofs.epochs[k + 1].t - run.ofs.epochs[k].t);
    const SE2d T = Interpolate(run.truth[k], run.truth[k + 1], frac);
    f.T_GB = SE2d(T.x() + c.camera_sigma_xy * gauss(rng), T.y() + c.camera_sigma_xy * gauss(rng),
                  T.yaw() + c.camera_sigma_yaw * gauss(rng));
    f.has_cov = (j % 3 == 0);
    f.cov = Eigen::Vector3d(c.camera_sigma_xy * c.camera_sigma_xy,
                            c.camera_sigma_xy * c.camera_sigma_xy,
                            c.camera_sigma_yaw * c.camera_sigma_yaw)
                .asDiagonal();
    run.fixes.push_back(f);
  }
  return run;
}

// The EKF with the nonlinear extras off that the graph does not model (gate, count gate,
// re-init, the twist ceiling): the same model, the same priors. The count gate leaves out a
// consistent reading with probability 3.4e-4 (one of the ~1800 here in the gcc ASan build),
// which the graph would keep.
baseline::EkfOptions LinearGaussianOptions() {
  baseline::EkfOptions o;
  o.bias_model = BiasModel::kAdditive;
  o.bias_additive_rw = 0.5;
  o.bias_additive_sigma0 = 50.0;
  o.gate_chi2 = 0.0;
  o.count_gate_chi2 = 0.0;
  o.reinit_after_gated = 0;
  o.twist_sigma_max_xy = 0.0;
  o.twist_sigma_max_yaw = 0.0;
  o.rts = true;
  return o;
}

struct Gap {
  double pose = 0.0, yaw = 0.0, vel = 0.0, cov_rel = 0.0, bias = 0.0;
  double min_pos_sd = 1e9;  // smallest position sd along the run (the EKF's smoothed)
};

// Largest difference between EKF+RTS and the graph over every output epoch (cov_rel: Frobenius
// norm of the pose covariance difference over the EKF's) and every bias sample.
Gap Compare(const SimRun& run, const baseline::EkfOptions& o) {
  const baseline::EkfResult ekf = baseline::RunEkf(run.rig, run.ofs, run.fixes, o);
  const ProcessModelResult pm = RunProcessModelSmoother(run.rig, run.ofs, run.fixes, o);
  EXPECT_TRUE(pm.summary.converged);
  EXPECT_TRUE(pm.summary.covariance_ok);
  EXPECT_EQ(pm.summary.fixes_used, ekf.summary.fixes_used);
  EXPECT_EQ(pm.summary.readings_used, ekf.summary.readings_used);
  EXPECT_EQ(pm.smoothed.points.size(), ekf.smoothed.points.size());
  Gap g;
  for (size_t i = 0; i < ekf.smoothed.points.size() && i < pm.smoothed.points.size(); ++i) {
    const TrajectoryPoint &a = ekf.smoothed.points[i], &b = pm.smoothed.points[i];
    EXPECT_EQ(a.t, b.t);
    g.pose = std::max(g.pose, (a.T_GB.translation() - b.T_GB.translation()).norm());
    g.yaw = std::max(g.yaw, std::abs(WrapAngle(a.T_GB.yaw() - b.T_GB.yaw())));
    g.vel = std::max(g.vel, (a.vel_B - b.vel_B).norm());
    g.cov_rel = std::max(g.cov_rel, (a.cov - b.cov).norm() / a.cov.norm());
    g.min_pos_sd = std::min(g.min_pos_sd, std::sqrt(std::min(a.cov(0, 0), a.cov(1, 1))));
  }
  EXPECT_EQ(pm.bias.size(), ekf.bias_smoothed.size());
  for (size_t i = 0; i < pm.bias.size() && i < ekf.bias_smoothed.size(); ++i) {
    EXPECT_EQ(pm.bias[i].t, ekf.bias_smoothed[i].t);
    g.bias = std::max(g.bias, (pm.bias[i].b - ekf.bias_smoothed[i].b).norm());
  }
  return g;
}

Case SmallNoise(std::uint64_t seed, double scale) {
  Case c;
  c.seed = seed;
  c.bias = 0.0;  // zero-mean truth: the filter linearises near the MAP from the first epoch
  c.count_sigma *= scale;
  c.camera_sigma_xy *= scale;
  c.camera_sigma_yaw *= scale;
  return c;
}

// The linear-Gaussian limit. The model is linear but for the yaw in R(yaw) V(wz tau) v tau:
// with the truth at yaw 0 and the noise at 1/100 of the rig's (count 0.005 counts, camera
// 25 um / 62 urad), every estimate stays within the noise of the truth and the EKF's
// linearisation points coincide with the MAP's to second order, so EKF+RTS is the MAP smoother.
// Measured over seeds 1-3 (pure translation and rotating): pose <= 4.5e-9 m, yaw <= 2e-9 rad,
// twist <= 1.3e-8, bias <= 2.6e-5 counts/s (its sd here ~0.05), covariance <= 7.9e-6 relative.
TEST(ProcessModelSmoother, EqualsEkfRtsInTheLinearGaussianLimit) {
  for (bool rotate : {false, true}) {
    for (std::uint64_t seed : {1, 2, 3}) {
      Case c = SmallNoise(seed, 0.01);
      c.rotate = rotate;
      const Gap g = Compare(MakeRun(c), LinearGaussianOptions());
      EXPECT_LT(g.pose, 1e-6) << "seed " << seed << " rotate " << rotate;
      EXPECT_LT(g.yaw, 1e-6) << "seed " << seed;
      EXPECT_LT(g.vel, 1e-6) << "seed " << seed;
      EXPECT_LT(g.bias, 1e-4) << "seed " << seed;
      EXPECT_LT(g.cov_rel, 2e-5) << "seed " << seed;
    }
  }
}

// A model difference would leave a gap proportional to the noise (the estimates differ by a
// fixed fraction of their sd: noise / 4 shrinks the mean gap by 4 and leaves the relative
// covariance gap as it is); a linearisation difference is second order (16 and 4). Measured,
// noise 0.2 -> 0.05 of the rig's, seeds 1 / 2: pose 30x / 24x, twist 14x / 8.7x, covariance
// 5.1x / 4.2x (below 0.05 the gaps reach the ~1e-9 floor of the solve).
TEST(ProcessModelSmoother, GapToEkfRtsIsSecondOrderInTheNoise) {
  for (std::uint64_t seed : {1, 2}) {
    const Gap a = Compare(MakeRun(SmallNoise(seed, 0.2)), LinearGaussianOptions());
    const Gap b = Compare(MakeRun(SmallNoise(seed, 0.05)), LinearGaussianOptions());
    EXPECT_LT(b.pose, a.pose / 6.0) << "seed " << seed;
    EXPECT_LT(b.vel, a.vel / 6.0) << "seed " << seed;
    EXPECT_LT(b.cov_rel, a.cov_rel / 2.5) << "seed " << seed;
  }
}

// At the rig's noise, rotating, with a drifting additive bias the prior does not expect (the
// EKF linearises its first second far from the MAP): the two smoothers still agree to a few
// percent of the position sd. Measured seeds 1-3: pose gap 2.1-3.6e-5 m against a position sd
// >= ~1 mm; covariance within 0.55 %.
TEST(ProcessModelSmoother, CloseToEkfRtsAtTheRigNoiseWithRotationAndBias) {
  for (std::uint64_t seed : {1, 2, 3}) {
    Case c;
    c.seed = seed;
    c.rotate = true;
    const Gap g = Compare(MakeRun(c), LinearGaussianOptions());
    EXPECT_LT(g.pose, 0.05 * g.min_pos_sd) << "seed " << seed;
    EXPECT_LT(g.cov_rel, 0.011) << "seed " << seed;
  }
}

TEST(ProcessModelSmoother, RejectsWhatItDoesNotModel) {
  SimRun run = MakeRun(Case());
  baseline::EkfOptions o = LinearGaussianOptions();
  o.bias_model = BiasModel::kLostCount;
  EXPECT_THROW(RunProcessModelSmoother(run.rig, run.ofs, run.fixes, o), InputError);
  o = LinearGaussianOptions();
  o.pose_sigma_xy = 0.0;
  EXPECT_THROW(RunProcessModelSmoother(run.rig, run.ofs, run.fixes, o), InputError);
  // A 6 s hole in the log: a time gap (limits.max_gap_s 5 s).
  for (size_t k = 200; k < run.ofs.epochs.size(); ++k) run.ofs.epochs[k].t += 6.0;
  EXPECT_THROW(RunProcessModelSmoother(run.rig, run.ofs, run.fixes, LinearGaussianOptions()),
               InputError);
  EXPECT_THROW(RunProcessModelSmoother(run.rig, run.ofs, {}, LinearGaussianOptions()), InputError);
}

// ofsfuse ekf --map: the library's result in the file, with its sidecar; a time gap is an input
// error (exit 2, nothing written).
TEST(ProcessModelSmoother, EkfMapCommandWritesTheLibraryResult) {
  const std::filesystem::path dir = testutil::ScratchDir("pm_cli");
  Case c;
  c.duration_s = 6.0;
  SimRun run = MakeRun(c);
  for (OfsEpoch& e : run.ofs.epochs) {  // ofs.csv stores integer counts
    for (OfsReading& rd : e.readings) {
      rd.dx = std::round(rd.dx);
      rd.dy = std::round(rd.dy);
    }
  }
  io::WriteRigYaml((dir / "rig.yaml").string(), run.rig);
  io::WriteOfsCsv((dir / "ofs.csv").string(), run.ofs);
  io::WriteCameraCsv((dir / "camera.csv").string(), run.fixes);
  const std::vector<std::string> common = {"ekf",
                                           "--rig",
                                           (dir / "rig.yaml").string(),
                                           "--ofs",
                                           (dir / "ofs.csv").string(),
                                           "--camera",
                                           (dir / "camera.csv").string(),
                                           "--bias-model",
                                           "additive",
                                           "--map"};
  std::vector<std::string> args = common;
  args.insert(args.end(), {"--out", (dir / "map.csv").string()});
  const testutil::CliResult r = testutil::RunOfsfuse(args);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.err.find("the EKF's model as a factor graph"), std::string::npos) << r.err;
  const Trajectory traj = io::ReadTrajectoryCsv((dir / "map.csv").string());
  EXPECT_TRUE(traj.has_cov);
  EXPECT_TRUE(std::filesystem::exists(dir / "map.csv.json"));
  EXPECT_NE(testutil::Slurp(dir / "map.csv.json").find("\"ekf_model_map\""), std::string::npos);
  // The library on the same files with the EKF's defaults (the command's shared model is the
  // same numbers): equal to the file's precision.
  baseline::EkfOptions o;
  o.bias_model = BiasModel::kAdditive;
  const ProcessModelResult lib = RunProcessModelSmoother(
      io::ReadRigYaml((dir / "rig.yaml").string()), io::ReadOfsCsv((dir / "ofs.csv").string(), 3),
      io::ReadCameraCsv((dir / "camera.csv").string()), o);
  ASSERT_EQ(traj.points.size(), lib.smoothed.points.size());
  for (size_t i = 0; i < traj.points.size(); ++i) {
    ASSERT_NEAR(
        (traj.points[i].T_GB.translation() - lib.smoothed.points[i].T_GB.translation()).norm(), 0.0,
        1e-9)
        << i;
  }
  // A 6 s hole: exit 2, nothing written.
  for (size_t k = 150; k < run.ofs.epochs.size(); ++k) run.ofs.epochs[k].t += 6.0;
  io::WriteOfsCsv((dir / "ofs.csv").string(), run.ofs);
  args = common;
  args.insert(args.end(), {"--out", (dir / "gap.csv").string()});
  const testutil::CliResult g = testutil::RunOfsfuse(args);
  EXPECT_EQ(g.rc, 2) << g.err;
  EXPECT_NE(g.err.find("time gap"), std::string::npos) << g.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "gap.csv"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::graph
