#include "baseline/ekf.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/rig.h"
#include "core/se2.h"
#include "core/types.h"
#include "io/files.h"
#include "sim/simulator.h"
#include "tests/cli_test_util.h"

namespace ofsfuse::baseline {
namespace {

// Three sensors at r ~ 0.26 m (seed tab. 5.1), mixed mount angles, one mirrored chip.
Rig TestRig() {
  Rig rig;
  rig.sensors = {
      {"ofs0", Eigen::Vector2d(0.0, 0.259), 0.0, 5.0e-4, +1},
      {"ofs1", Eigen::Vector2d(-0.226, -0.130), 1.9, 5.2e-4, +1},
      {"ofs2", Eigen::Vector2d(0.222, -0.128), -2.5, 4.9e-4, -1},
  };
  rig.count_sigma = 0.5;
  rig.camera_sigma_x = rig.camera_sigma_y = 0.0025;
  rig.camera_sigma_yaw = 0.0062;
  return rig;
}

// A smooth manual-like roto-translation: speeds ~0.1-0.2 m/s, yaw rates up to ~0.45 rad/s.
SE2d TruthAt(double t) {
  const double x = 0.3 * std::sin(0.31 * t) + 0.1 * std::sin(0.9 * t);
  const double y = 0.25 * std::sin(0.23 * t + 0.4) + 0.08 * std::cos(1.1 * t);
  const double yaw = 1.2 * std::sin(0.19 * t) + 0.3 * std::sin(0.7 * t);
  return SE2d(x, y, yaw);
}

struct SynthConfig {
  std::uint64_t seed = 1;
  double rate_hz = 100.0;
  double duration_s = 30.0;
  int fix_stride = 100;        // epochs between fixes
  int first_fix_epoch = 50;    // epochs before it are skipped by the EKF
  double between_frac = 0.37;  // odd fixes at this fraction of the following interval; 0: on epochs
  std::vector<Eigen::Vector2d> bias = {{15.0, -10.0}, {-8.0, 12.0}, {5.0, 7.0}};  // counts/s
  double camera_sigma_xy = 0.0025, camera_sigma_yaw = 0.0062;
};

struct SynthRun {
  Rig rig;
  OfsLog ofs;
  std::vector<CameraFix> fixes;
  std::vector<SE2d> truth;  // at every epoch
  std::vector<SE2d> fix_truth;
};

// Counts = PredictCounts(Log(T_{k-1}^-1 T_k)) + b dt + N(0, count_sigma^2): the DESIGN.md model
// with a constant additive bias. Fixes: the constant-twist pose at their time + N(0, sigma^2).
SynthRun MakeRun(const SynthConfig& c) {
  SynthRun run;
  run.rig = TestRig();
  std::mt19937_64 rng(c.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  const int K = static_cast<int>(std::lround(c.duration_s * c.rate_hz)) + 1;
  run.ofs.num_sensors = 3;
  for (int k = 0; k < K; ++k) {
    OfsEpoch e;
    e.t = k / c.rate_hz;
    run.truth.push_back(TruthAt(e.t));
    for (int i = 0; i < 3; ++i) {
      OfsReading r;
      r.valid = true;
      if (k == 0) {
        r.dx = 999.0;  // the first row's counts cover an unknown interval: must be ignored
        r.dy = -999.0;
      } else {
        const double dt = e.t - run.ofs.epochs.back().t;
        const Eigen::Vector3d xi = run.truth[k - 1].Between(run.truth[k]).Log();
        const Eigen::Vector2d counts =
            PredictCounts<double>(run.rig.sensors[i], xi) + c.bias[i] * dt +
            run.rig.count_sigma * Eigen::Vector2d(gauss(rng), gauss(rng));
        r.dx = counts.x();
        r.dy = counts.y();
      }
      e.readings.push_back(r);
    }
    run.ofs.epochs.push_back(e);
  }
  int j = 0;
  for (int k = c.first_fix_epoch; k + 1 < K; k += c.fix_stride, ++j) {
    const double frac = (j % 2 == 1) ? c.between_frac : 0.0;
    CameraFix f;
    f.t = run.ofs.epochs[k].t + frac * (run.ofs.epochs[k + 1].t - run.ofs.epochs[k].t);
    const SE2d T = Interpolate(run.truth[k], run.truth[k + 1], frac);
    run.fix_truth.push_back(T);
    f.T_GB = SE2d(T.x() + c.camera_sigma_xy * gauss(rng), T.y() + c.camera_sigma_xy * gauss(rng),
                  T.yaw() + c.camera_sigma_yaw * gauss(rng));
    // Half of the fixes carry their covariance, the others use the rig's sigmas (same values).
    f.has_cov = (j % 3 == 0);
    f.cov = Eigen::Vector3d(c.camera_sigma_xy * c.camera_sigma_xy,
                            c.camera_sigma_xy * c.camera_sigma_xy,
                            c.camera_sigma_yaw * c.camera_sigma_yaw)
                .asDiagonal();
    run.fixes.push_back(f);
  }
  run.rig.camera_sigma_x = run.rig.camera_sigma_y = c.camera_sigma_xy;
  run.rig.camera_sigma_yaw = c.camera_sigma_yaw;
  return run;
}

Eigen::Vector3d PoseError(const SE2d& est, const SE2d& truth) {
  return Eigen::Vector3d(est.x() - truth.x(), est.y() - truth.y(),
                         WrapAngle(est.yaw() - truth.yaw()));
}

struct Rmse {
  double pos_m = 0.0, yaw_rad = 0.0;
  double mean_var_pos = 0.0, mean_var_yaw = 0.0;  // mean reported variance (x + y, yaw)
};

// RMSE of a trajectory whose first point is epoch `offset` of the truth.
Rmse ComputeRmse(const Trajectory& traj, const std::vector<SE2d>& truth, int offset) {
  Rmse r;
  const int n = static_cast<int>(traj.points.size());
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d e = PoseError(traj.points[i].T_GB, truth[offset + i]);
    r.pos_m += e.head<2>().squaredNorm();
    r.yaw_rad += e.z() * e.z();
    r.mean_var_pos += traj.points[i].cov(0, 0) + traj.points[i].cov(1, 1);
    r.mean_var_yaw += traj.points[i].cov(2, 2);
  }
  r.pos_m = std::sqrt(r.pos_m / n);
  r.yaw_rad = std::sqrt(r.yaw_rad / n);
  r.mean_var_pos /= n;
  r.mean_var_yaw /= n;
  return r;
}

// chi2 quantile by Wilson-Hilferty (accurate to <0.1% for dof >= 30, which is where we use it).
double Chi2Quantile(double dof, double z) {
  const double a = 2.0 / (9.0 * dof);
  return dof * std::pow(1.0 - a + z * std::sqrt(a), 3.0);
}

EkfOptions MatchedOptions() {
  EkfOptions o;
  // The injected bias is additive and constant: the additive model with a small random walk
  // is the matching model.
  o.bias_model = BiasModel::kAdditive;
  o.bias_additive_rw = 0.05;
  // A prior that covers the injected biases (<= 15 counts/s) at about 3 sd. Pinned here since
  // issue 18 moved the default to the smoother's 100 (a prior that wide inflates the first
  // periods' reported sd, which the consistency check below averages over).
  o.bias_additive_sigma0 = 50.0;
  return o;
}

TEST(EkfPropagatePose, JacobiansMatchNumericDifferentiation) {
  const Eigen::Vector3d pose(0.3, -0.2, 2.9);
  for (const Eigen::Vector3d& v :
       {Eigen::Vector3d(0.1, -0.05, 1e-5), Eigen::Vector3d(0.2, 0.1, 0.5),
        Eigen::Vector3d(-0.3, 0.2, -8.0)}) {
    const double tau = 0.1;
    const PosePropagation p = PropagatePose(pose, v, tau);
    // Exp: T' = T Exp(v tau) from core SE2.
    const SE2d T1 = SE2d(pose.x(), pose.y(), pose.z()) * SE2d::Exp(v * tau);
    EXPECT_NEAR(p.pose.x(), T1.x(), 1e-14);
    EXPECT_NEAR(p.pose.y(), T1.y(), 1e-14);
    EXPECT_NEAR(WrapAngle(p.pose.z() - T1.yaw()), 0.0, 1e-14);
    const double h = 1e-6;
    for (int j = 0; j < 3; ++j) {
      const Eigen::Vector3d dj = Eigen::Vector3d::Unit(j) * h;
      const PosePropagation pp = PropagatePose(pose + dj, v, tau);
      const PosePropagation pm = PropagatePose(pose - dj, v, tau);
      Eigen::Vector3d d = pp.pose - pm.pose;
      d.z() = WrapAngle(d.z());
      EXPECT_LT((d / (2 * h) - p.J_pose.col(j)).norm(), 1e-8) << "pose col " << j;
      const PosePropagation vp = PropagatePose(pose, v + dj, tau);
      const PosePropagation vm = PropagatePose(pose, v - dj, tau);
      d = vp.pose - vm.pose;
      d.z() = WrapAngle(d.z());
      EXPECT_LT((d / (2 * h) - p.J_twist_rate.col(j)).norm(), 1e-8)
          << "twist col " << j << " v " << v.transpose();
    }
  }
}

TEST(Ekf, AccuracyAndBiasConvergence) {
  SynthConfig c;
  c.duration_s = 60.0;
  const SynthRun run = MakeRun(c);
  const EkfResult res = RunEkf(run.rig, run.ofs, run.fixes, MatchedOptions());
  const EkfSummary& s = res.summary;
  EXPECT_EQ(s.epochs_skipped, c.first_fix_epoch);
  EXPECT_EQ(s.epochs_out, static_cast<int>(run.ofs.epochs.size()) - c.first_fix_epoch);
  ASSERT_EQ(res.filtered.points.size(), static_cast<size_t>(s.epochs_out));
  EXPECT_DOUBLE_EQ(res.filtered.points.front().t, run.fixes.front().t);
  EXPECT_EQ(s.fixes_used, static_cast<int>(run.fixes.size()));
  EXPECT_EQ(s.fixes_gated, 0);

  const Rmse r = ComputeRmse(res.filtered, run.truth, c.first_fix_epoch);
  std::printf(
      "filtered RMSE pos %.3f mm (reported sd %.3f mm), yaw %.4f deg (sd %.4f deg), "
      "mean fix NIS %.2f\n",
      1e3 * r.pos_m, 1e3 * std::sqrt(r.mean_var_pos), r.yaw_rad * 180 / kPi,
      std::sqrt(r.mean_var_yaw) * 180 / kPi, s.mean_fix_nis);
  // Noise-derived bounds: "camera fix, then dead reckoning for a whole fix period" with a known
  // bias: sigma_cam^2 + N sigma^2 (A^T A)^-1 after N epochs (at the end of the period, the worst
  // point). The EKF fuses all fixes and must stay below that; its RMSE must also agree with its
  // own reported sd (consistency, +-40%).
  const Eigen::MatrixXd A = ThesisA(run.rig);
  const Eigen::Matrix3d step_cov =
      run.rig.count_sigma * run.rig.count_sigma * (A.transpose() * A).inverse();
  const double N = c.fix_stride;
  const double bound_pos = std::sqrt(2.0 * c.camera_sigma_xy * c.camera_sigma_xy +
                                     N * (step_cov(0, 0) + step_cov(1, 1)));
  const double bound_yaw = std::sqrt(c.camera_sigma_yaw * c.camera_sigma_yaw + N * step_cov(2, 2));
  std::printf("bounds: pos %.3f mm, yaw %.4f deg\n", 1e3 * bound_pos, bound_yaw * 180 / kPi);
  EXPECT_LT(r.pos_m, bound_pos);
  EXPECT_LT(r.yaw_rad, bound_yaw);
  EXPECT_LT(r.pos_m, 1.4 * std::sqrt(r.mean_var_pos));
  EXPECT_GT(r.pos_m, 0.6 * std::sqrt(r.mean_var_pos));
  EXPECT_LT(r.yaw_rad, 1.4 * std::sqrt(r.mean_var_yaw));
  EXPECT_GT(r.yaw_rad, 0.6 * std::sqrt(r.mean_var_yaw));

  // Velocity: the interval's twist rate against the truth's.
  double vel_err = 0.0;
  for (size_t i = 1; i < res.filtered.points.size(); ++i) {
    const int k = c.first_fix_epoch + static_cast<int>(i);
    const Eigen::Vector3d v_true = run.truth[k - 1].Between(run.truth[k]).Log() * c.rate_hz;
    vel_err += (res.filtered.points[i].vel_B.head<2>() - v_true.head<2>()).squaredNorm();
  }
  vel_err = std::sqrt(vel_err / (res.filtered.points.size() - 1));
  std::printf("velocity RMSE %.4f m/s\n", vel_err);
  // One epoch of counts gives the twist rate to ~k sigma / dt / sqrt(3) per axis ~ 0.015 m/s.
  EXPECT_LT(vel_err, 0.03);

  // Bias: the last sample of every sensor within 3 reported sd of the injected bias, and the sd
  // itself small against the bias (converged, not merely uncertain).
  ASSERT_EQ(res.bias_filtered.size() % 3, 0u);
  for (size_t q = res.bias_filtered.size() - 3; q < res.bias_filtered.size(); ++q) {
    const BiasSample& b = res.bias_filtered[q];
    ASSERT_TRUE(b.has_additive);
    EXPECT_FALSE(b.has_scale);
    for (int a = 0; a < 2; ++a) {
      std::printf("sensor %d axis %d: bias %.2f (true %.2f) sd %.2f counts/s\n", b.sensor, a,
                  b.b(a), c.bias[b.sensor](a), b.sd(a));
      EXPECT_LT(std::abs(b.b(a) - c.bias[b.sensor](a)), 3.0 * b.sd(a));
      EXPECT_LT(b.sd(a), 2.0);
    }
  }
}

// DESIGN.md "Consistency (NEES)": M seeds, per-epoch NEES averaged over the seeds against the
// chi2(3M)/M 95% band. Also RTS: smoothed RMSE below filtered, smoothed NEES consistent too.
TEST(Ekf, NeesConsistentOverSeedsAndRtsBeatsFilter) {
  const int M = 20;
  SynthConfig c;
  c.duration_s = 20.0;
  c.rate_hz = 50.0;
  c.fix_stride = 50;
  c.first_fix_epoch = 25;
  EkfOptions o = MatchedOptions();
  o.rts = true;
  std::vector<double> nees_f, nees_s;
  double sse_f = 0.0, sse_s = 0.0, sse_yaw_f = 0.0, sse_yaw_s = 0.0;
  int count = 0;
  int bias_inside = 0, bias_total = 0;
  for (int m = 0; m < M; ++m) {
    c.seed = 100 + m;
    const SynthRun run = MakeRun(c);
    const EkfResult res = RunEkf(run.rig, run.ofs, run.fixes, o);
    ASSERT_EQ(res.smoothed.points.size(), res.filtered.points.size());
    nees_f.resize(res.filtered.points.size(), 0.0);
    nees_s.resize(res.filtered.points.size(), 0.0);
    for (size_t i = 0; i < res.filtered.points.size(); ++i) {
      const SE2d& truth = run.truth[c.first_fix_epoch + i];
      const TrajectoryPoint& f = res.filtered.points[i];
      const TrajectoryPoint& sm = res.smoothed.points[i];
      EXPECT_DOUBLE_EQ(f.t, sm.t);
      const Eigen::Vector3d ef = PoseError(f.T_GB, truth), es = PoseError(sm.T_GB, truth);
      nees_f[i] += ef.dot(f.cov.ldlt().solve(ef)) / M;
      nees_s[i] += es.dot(sm.cov.ldlt().solve(es)) / M;
      sse_f += ef.head<2>().squaredNorm();
      sse_s += es.head<2>().squaredNorm();
      sse_yaw_f += ef.z() * ef.z();
      sse_yaw_s += es.z() * es.z();
      ++count;
    }
    // Bias at the end of each run within 2 sd (95%) of the injected one.
    for (size_t q = res.bias_filtered.size() - 3; q < res.bias_filtered.size(); ++q) {
      const BiasSample& b = res.bias_filtered[q];
      for (int a = 0; a < 2; ++a) {
        bias_inside += std::abs(b.b(a) - c.bias[b.sensor](a)) < 2.0 * b.sd(a);
        ++bias_total;
      }
    }
  }
  const double lo = Chi2Quantile(3.0 * M, -1.959964) / M;
  const double hi = Chi2Quantile(3.0 * M, 1.959964) / M;
  auto fraction_inside = [&](const std::vector<double>& v, double* mean) {
    int in = 0;
    *mean = 0.0;
    for (double x : v) {
      in += (x >= lo && x <= hi);
      *mean += x / v.size();
    }
    return double(in) / v.size();
  };
  double mean_f, mean_s;
  const double in_f = fraction_inside(nees_f, &mean_f);
  const double in_s = fraction_inside(nees_s, &mean_s);
  const double rmse_f = std::sqrt(sse_f / count), rmse_s = std::sqrt(sse_s / count);
  const double yaw_f = std::sqrt(sse_yaw_f / count), yaw_s = std::sqrt(sse_yaw_s / count);
  std::printf(
      "NEES band [%.3f, %.3f]: filtered inside %.1f%% mean %.3f; smoothed inside %.1f%% "
      "mean %.3f\n",
      lo, hi, 100 * in_f, mean_f, 100 * in_s, mean_s);
  std::printf(
      "RMSE pos filtered %.3f mm smoothed %.3f mm; yaw filtered %.4f deg smoothed "
      "%.4f deg; bias within 2 sd: %d/%d\n",
      1e3 * rmse_f, 1e3 * rmse_s, yaw_f * 180 / kPi, yaw_s * 180 / kPi, bias_inside, bias_total);
  EXPECT_GT(in_f, 0.8);
  EXPECT_GT(in_s, 0.8);
  EXPECT_NEAR(mean_f, 3.0, 0.45);
  EXPECT_NEAR(mean_s, 3.0, 0.45);
  // The smoother uses the fixes on both sides of every epoch: clearly better, not marginally.
  EXPECT_LT(rmse_s, 0.9 * rmse_f);
  EXPECT_LT(yaw_s, 0.9 * yaw_f);
  // 120 components at 95%: binomial sd ~2.4, so >= 100 is a 6-sd margin... loose enough.
  EXPECT_GE(bias_inside, 100);
}

TEST(Ekf, GrossOutlierFixIsGated) {
  SynthConfig c;
  c.duration_s = 15.0;
  SynthRun run = MakeRun(c);
  const int bad = 6;
  run.fixes[bad].T_GB = SE2d(run.fixes[bad].T_GB.x() + 0.05, run.fixes[bad].T_GB.y() - 0.03,
                             run.fixes[bad].T_GB.yaw() + 0.2);
  const EkfResult res = RunEkf(run.rig, run.ofs, run.fixes, MatchedOptions());
  EXPECT_EQ(res.summary.fixes_gated, 1);
  EXPECT_EQ(res.summary.fixes_used, static_cast<int>(run.fixes.size()) - 1);
  EXPECT_EQ(res.summary.reinitialisations, 0);
  // A gated fix leaves no trace: the output equals that of the run without it (to rounding).
  std::vector<CameraFix> without = run.fixes;
  without.erase(without.begin() + bad);
  const EkfResult clean = RunEkf(run.rig, run.ofs, without, MatchedOptions());
  ASSERT_EQ(clean.filtered.points.size(), res.filtered.points.size());
  double max_diff = 0.0;
  for (size_t i = 0; i < res.filtered.points.size(); ++i) {
    max_diff = std::max(
        max_diff, PoseError(res.filtered.points[i].T_GB, clean.filtered.points[i].T_GB).norm());
  }
  EXPECT_LT(max_diff, 1e-9);

  // Gating off: the same outlier is used and the error jumps.
  EkfOptions o = MatchedOptions();
  o.gate_chi2 = 0.0;
  const EkfResult ungated = RunEkf(run.rig, run.ofs, run.fixes, o);
  EXPECT_EQ(ungated.summary.fixes_gated, 0);
  double max_err_ungated = 0.0;
  for (size_t i = 0; i < ungated.filtered.points.size(); ++i) {
    max_err_ungated = std::max(max_err_ungated, PoseError(ungated.filtered.points[i].T_GB,
                                                          run.truth[c.first_fix_epoch + i])
                                                    .head<2>()
                                                    .norm());
  }
  EXPECT_GT(max_err_ungated, 0.02);
}

TEST(Ekf, GatedFixAfterAnUnconfirmedFirstFixReinitialises) {
  SynthConfig c;
  c.duration_s = 15.0;
  SynthRun run = MakeRun(c);
  // The first fix is wrong by 50 cm: the next (correct) fix is gated and, since no fix ever
  // confirmed the first one, re-initialises the filter at once (issue 17: a wrong first fix
  // costs one fix interval; before, three gated fixes). After that it tracks the truth again
  // and gates nothing. (Right after a start the bias is unknown, sd 50 counts/s ~ 2.5 cm/s of
  // drift: an error of a few times that could pass the gate and be learnt as bias, hence an
  // offset this large.)
  run.fixes[0].T_GB =
      SE2d(run.fixes[0].T_GB.x() + 0.5, run.fixes[0].T_GB.y(), run.fixes[0].T_GB.yaw());
  const EkfResult res = RunEkf(run.rig, run.ofs, run.fixes, MatchedOptions());
  EXPECT_EQ(res.summary.fixes_gated, 1);
  EXPECT_EQ(res.summary.reinitialisations, 1);
  // From the re-initialisation (the 2nd fix) on, the error is at the noise level.
  for (size_t i = 0; i < res.filtered.points.size(); ++i) {
    if (res.filtered.points[i].t < run.fixes[1].t) continue;
    const Eigen::Vector3d e =
        PoseError(res.filtered.points[i].T_GB, run.truth[c.first_fix_epoch + i]);
    ASSERT_LT(e.head<2>().norm(), 0.015) << res.filtered.points[i].t;
  }
}

TEST(Ekf, FixOnEpochAndBetweenEpochsBothHandled) {
  // 10 Hz OFS, fixes on epochs (even) and at 0.5 of an interval (odd): ~7 mm of motion between
  // the true fix time and the nearest epoch at 0.15 m/s.
  SynthConfig c;
  c.rate_hz = 10.0;
  c.duration_s = 60.0;
  c.fix_stride = 10;
  c.first_fix_epoch = 5;
  c.between_frac = 0.5;
  double sse_true = 0.0, sse_snap = 0.0;
  int n = 0, gated = 0;
  for (int m = 0; m < 10; ++m) {
    c.seed = 500 + m;
    const SynthRun run = MakeRun(c);
    const EkfResult res = RunEkf(run.rig, run.ofs, run.fixes, MatchedOptions());
    gated += res.summary.fixes_gated;
    // The same fixes snapped to the next epoch (the thesis-style shortcut).
    std::vector<CameraFix> snapped = run.fixes;
    for (CameraFix& f : snapped) {
      const int k = static_cast<int>(std::ceil(f.t * c.rate_hz - 1e-9));
      f.t = run.ofs.epochs[k].t;
    }
    const EkfResult res_snap = RunEkf(run.rig, run.ofs, snapped, MatchedOptions());
    ASSERT_EQ(res.filtered.points.size(), res_snap.filtered.points.size());
    for (size_t i = 0; i < res.filtered.points.size(); ++i) {
      const SE2d& truth = run.truth[c.first_fix_epoch + i];
      sse_true += PoseError(res.filtered.points[i].T_GB, truth).head<2>().squaredNorm();
      sse_snap += PoseError(res_snap.filtered.points[i].T_GB, truth).head<2>().squaredNorm();
      ++n;
    }
    // On-epoch fix: the output at that epoch is the updated state (error at the noise level).
    for (size_t j = 0; j < run.fixes.size(); j += 2) {
      const int k = c.first_fix_epoch + static_cast<int>(j) * c.fix_stride;
      const Eigen::Vector3d e =
          PoseError(res.filtered.points[k - c.first_fix_epoch].T_GB, run.truth[k]);
      EXPECT_LT(e.head<2>().norm(), 4.0 * c.camera_sigma_xy);
    }
  }
  const double rmse_true = std::sqrt(sse_true / n), rmse_snap = std::sqrt(sse_snap / n);
  std::printf("fixes at true time: RMSE %.3f mm; snapped to the next epoch: %.3f mm\n",
              1e3 * rmse_true, 1e3 * rmse_snap);
  EXPECT_LT(rmse_true, 0.85 * rmse_snap);
  // 600 good fixes, a 99.9% gate: 0.6 expected to be gated.
  EXPECT_LE(gated, 3);
}

TEST(Ekf, DropoutOfAllSensorsInflatesCovarianceAndStaysConsistent) {
  SynthConfig c;
  c.duration_s = 12.0;
  c.fix_stride = 200;  // fixes at 0.5, 2.5, 4.5, ... s
  SynthRun run = MakeRun(c);
  // No sensor reports in [3.0, 3.5) s; sensor 1 alone is also missing in [6, 8) s.
  for (OfsEpoch& e : run.ofs.epochs) {
    if (e.t >= 3.0 && e.t < 3.5) {
      for (OfsReading& r : e.readings) r.valid = false;
    }
    if (e.t >= 6.0 && e.t < 8.0) e.readings[1].valid = false;
  }
  const EkfResult res = RunEkf(run.rig, run.ofs, run.fixes, MatchedOptions());
  EXPECT_EQ(res.summary.epochs_no_reading, 50);
  auto at = [&](double t) -> const TrajectoryPoint& {
    const int k = static_cast<int>(std::lround(t * c.rate_hz));
    return res.filtered.points[k - c.first_fix_epoch];
  };
  // The position sd grows over the gap far beyond its level with readings (~1 mm).
  const double sd_before = std::sqrt(at(2.99).cov(0, 0));
  const double sd_end = std::sqrt(at(3.49).cov(0, 0));
  EXPECT_GT(sd_end, 10.0 * sd_before);
  // And the error at the end of the gap is inside it (3 sd per axis).
  const Eigen::Vector3d e = PoseError(at(3.49).T_GB, run.truth[349]);
  EXPECT_LT(std::abs(e.x()), 3.0 * sd_end);
  EXPECT_LT(std::abs(e.y()), 3.0 * std::sqrt(at(3.49).cov(1, 1)));
  // Two sensors (4 equations) still determine the twist: with sensor 1 missing the error stays
  // inside its covariance (chi2(2) 99.9 % bound 13.8 per sample; measured <= 1.6 with gcc; the fixed
  // 10 mm bound it replaces failed in the clang -O1 build at 10.7 mm), and
  // the sd grows only by the information of the missing sensor, compared with the same run with
  // every sensor: at most 2x (measured 1.06-1.29x), where no sensor at all gives > 10x in 0.5 s.
  SynthRun all = MakeRun(c);
  const EkfResult ref = RunEkf(all.rig, all.ofs, all.fixes, MatchedOptions());
  for (double t = 6.0; t < 8.0; t += 0.25) {
    const int k = static_cast<int>(std::lround(t * c.rate_hz));
    const Eigen::Vector2d exy = PoseError(at(t).T_GB, run.truth[k]).head<2>();
    const Eigen::Matrix2d pxy = at(t).cov.topLeftCorner<2, 2>();
    const Eigen::Matrix2d pref = ref.filtered.points[k - c.first_fix_epoch].cov.topLeftCorner<2, 2>();
    EXPECT_LT(exy.dot(pxy.ldlt().solve(exy)), 13.8) << t;
    EXPECT_LT(std::sqrt(pxy(0, 0) / pref(0, 0)), 2.0) << t;
    EXPECT_LT(std::sqrt(pxy(1, 1) / pref(1, 1)), 2.0) << t;
  }
}

TEST(Ekf, ScaleModelRecoversScaleErrors) {
  // Counts with scale errors instead of an additive bias: the scale model must find them.
  SynthConfig c;
  c.duration_s = 60.0;
  c.bias = {Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero()};
  SynthRun run = MakeRun(c);
  const std::vector<Eigen::Vector2d> s_true = {{-0.04, -0.02}, {-0.03, 0.0}, {-0.01, -0.05}};
  std::mt19937_64 rng(7);
  for (size_t k = 1; k < run.ofs.epochs.size(); ++k) {
    const Eigen::Vector3d xi = run.truth[k - 1].Between(run.truth[k]).Log();
    for (int i = 0; i < 3; ++i) {
      // Re-derive the noise-free counts, scale them, keep the noise already drawn.
      const Eigen::Vector2d exact = PredictCounts<double>(run.rig.sensors[i], xi);
      OfsReading& r = run.ofs.epochs[k].readings[i];
      r.dx += s_true[i].x() * exact.x();
      r.dy += s_true[i].y() * exact.y();
    }
  }
  EkfOptions o = MatchedOptions();
  o.bias_model = BiasModel::kScale;
  o.bias_scale_rw = 1e-4;
  const EkfResult res = RunEkf(run.rig, run.ofs, run.fixes, o);
  int inside = 0;
  for (size_t q = res.bias_filtered.size() - 3; q < res.bias_filtered.size(); ++q) {
    const BiasSample& b = res.bias_filtered[q];
    ASSERT_TRUE(b.has_scale);
    EXPECT_FALSE(b.has_additive);
    for (int a = 0; a < 2; ++a) {
      std::printf("sensor %d axis %d: scale %.4f (true %.4f) sd %.4f\n", b.sensor, a, b.s(a),
                  s_true[b.sensor](a), b.sd(a + 2));
      inside += std::abs(b.s(a) - s_true[b.sensor](a)) < 3.0 * b.sd(a + 2);
      EXPECT_LT(b.sd(a + 2), 0.01);
    }
  }
  EXPECT_GE(inside, 5);
  // Against the none model on the same data, the scale model is more accurate.
  EkfOptions none = MatchedOptions();
  none.bias_model = BiasModel::kNone;
  const EkfResult res_none = RunEkf(run.rig, run.ofs, run.fixes, none);
  EXPECT_TRUE(res_none.bias_filtered.empty());
  const Rmse r_scale = ComputeRmse(res.filtered, run.truth, c.first_fix_epoch);
  const Rmse r_none = ComputeRmse(res_none.filtered, run.truth, c.first_fix_epoch);
  std::printf("scale-error run: RMSE scale model %.3f mm, none model %.3f mm\n",
              1e3 * r_scale.pos_m, 1e3 * r_none.pos_m);
  EXPECT_LT(r_scale.pos_m, r_none.pos_m);
}

TEST(Ekf, RejectsBadInput) {
  SynthConfig c;
  c.duration_s = 2.0;
  const SynthRun run = MakeRun(c);
  EXPECT_THROW(RunEkf(run.rig, run.ofs, {}, EkfOptions()), InputError);
  std::vector<CameraFix> late = {run.fixes[0]};
  late[0].t = 100.0;
  EXPECT_THROW(RunEkf(run.rig, run.ofs, late, EkfOptions()), InputError);
  Rig two = run.rig;
  two.sensors.pop_back();
  EXPECT_THROW(RunEkf(two, run.ofs, run.fixes, EkfOptions()), InputError);
  EkfOptions bad;
  bad.count_iterations = 0;
  EXPECT_THROW(RunEkf(run.rig, run.ofs, run.fixes, bad), InputError);
  EXPECT_THROW(ParseBiasModel("multiplicative"), InputError);
  EXPECT_EQ(ParseBiasModel("additive+scale"), BiasModel::kAdditiveScale);
  EXPECT_EQ(ToString(BiasModel::kScale), "scale");
}

}  // namespace
}  // namespace ofsfuse::baseline

namespace ofsfuse::baseline {
namespace {

struct SimScore {
  double pos_f, yaw_f, pos_s, yaw_s, nees_f;
};

// The simulator's run (its own motion integration, quantised counts, its drift) through the EKF:
// errors at the truth epochs (the EKF outputs every epoch from the first fix on).
SimScore ScoreOnSim(const sim::SimRun& run, const EkfOptions& o) {
  const EkfResult res = RunEkf(run.rig, run.ofs, run.camera, o);
  const int offset = static_cast<int>(run.truth.points.size() - res.filtered.points.size());
  SimScore s{0, 0, 0, 0, 0};
  const int n = static_cast<int>(res.filtered.points.size());
  for (int i = 0; i < n; ++i) {
    const TrajectoryPoint& truth = run.truth.points[offset + i];
    EXPECT_DOUBLE_EQ(truth.t, res.filtered.points[i].t);
    const Eigen::Vector3d ef = PoseError(res.filtered.points[i].T_GB, truth.T_GB);
    const Eigen::Vector3d es = PoseError(res.smoothed.points[i].T_GB, truth.T_GB);
    s.pos_f += ef.head<2>().squaredNorm() / n;
    s.yaw_f += ef.z() * ef.z() / n;
    s.pos_s += es.head<2>().squaredNorm() / n;
    s.yaw_s += es.z() * es.z() / n;
    s.nees_f += ef.dot(res.filtered.points[i].cov.ldlt().solve(ef)) / n;
  }
  s.pos_f = std::sqrt(s.pos_f);
  s.yaw_f = std::sqrt(s.yaw_f);
  s.pos_s = std::sqrt(s.pos_s);
  s.yaw_s = std::sqrt(s.yaw_s);
  return s;
}

TEST(EkfOnSimulator, Phase2Sanity) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.duration_s = 60.0;
  EkfOptions o;
  o.rts = true;
  for (sim::Drift drift : {sim::Drift::kAdditive, sim::Drift::kLostCount}) {
    config.drift = drift;
    config.seed = 3;
    const sim::SimRun run = sim::Simulate(config);
    o.bias_model = drift == sim::Drift::kAdditive ? BiasModel::kAdditive : BiasModel::kScale;
    const SimScore s = ScoreOnSim(run, o);
    std::printf(
        "phase2 %s drift, %s model: filtered %.2f mm %.3f deg (mean NEES %.2f), "
        "smoothed %.2f mm %.3f deg\n",
        drift == sim::Drift::kAdditive ? "additive" : "lost-count", ToString(o.bias_model).c_str(),
        1e3 * s.pos_f, s.yaw_f * 180 / kPi, s.nees_f, 1e3 * s.pos_s, s.yaw_s * 180 / kPi);
    // ~2x the values measured on seed 3 (DESIGN.md's phase-2 KF level, 2.5 cm / 4 deg, was the
    // old bound: 3-8x these): additive drift + model: filtered 3.17 mm / 0.426 deg, RTS 1.51 mm
    // / 0.280 deg; lost counts + scale model: filtered 9.62 mm / 1.184 deg, RTS 4.16 mm /
    // 0.735 deg. The smoother must beat the filter.
    const bool additive = drift == sim::Drift::kAdditive;
    EXPECT_LT(s.pos_f, additive ? 6.5e-3 : 19.5e-3);
    EXPECT_LT(s.yaw_f, (additive ? 0.85 : 2.4) * kPi / 180);
    EXPECT_LT(s.pos_s, additive ? 3.0e-3 : 8.5e-3);
    EXPECT_LT(s.yaw_s, (additive ? 0.56 : 1.5) * kPi / 180);
    EXPECT_LT(s.pos_s, s.pos_f);
    EXPECT_LT(s.yaw_s, s.yaw_f);
  }
}

}  // namespace
}  // namespace ofsfuse::baseline

namespace ofsfuse::baseline {
namespace {

int RunCli(const std::string& args) { return testutil::Sh(testutil::Cli(args)); }

// The CLI as an outside client: files in, files out, exit code 2 on bad input.
TEST(EkfCli, WritesTrajectorySidecarAndTum) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("ofsfuse_ekf_cli_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  SynthConfig c;
  c.duration_s = 5.0;
  const SynthRun run = MakeRun(c);
  // Files hold integer counts: round (the white model still holds, sigma 0.5 > 1/sqrt(12)).
  OfsLog ofs = run.ofs;
  for (OfsEpoch& e : ofs.epochs) {
    for (OfsReading& r : e.readings) {
      r.dx = std::round(r.dx);
      r.dy = std::round(r.dy);
    }
  }
  io::WriteRigYaml((dir / "rig.yaml").string(), run.rig);
  io::WriteOfsCsv((dir / "ofs.csv").string(), ofs);
  io::WriteCameraCsv((dir / "camera.csv").string(), run.fixes);
  const std::string common = "ekf --rig " + (dir / "rig.yaml").string() + " --ofs " +
                             (dir / "ofs.csv").string() + " --camera " +
                             (dir / "camera.csv").string();
  ASSERT_EQ(RunCli(common + " --out " + (dir / "ekf.csv").string() + " --tum " +
                   (dir / "ekf.tum").string() + " --bias-out " + (dir / "bias.csv").string() +
                   " --bias-model additive --rts"),
            0);
  const Trajectory traj = io::ReadTrajectoryCsv((dir / "ekf.csv").string());
  EXPECT_TRUE(traj.has_cov);
  EXPECT_TRUE(traj.has_vel);
  ASSERT_EQ(traj.points.size(), run.ofs.epochs.size() - c.first_fix_epoch);
  // The same numbers as the library (RTS output), to the file's precision.
  EkfOptions o;
  o.bias_model = BiasModel::kAdditive;
  o.rts = true;
  const EkfResult res = RunEkf(run.rig, io::ReadOfsCsv((dir / "ofs.csv").string(), 3),
                               io::ReadCameraCsv((dir / "camera.csv").string()), o);
  for (size_t i = 0; i < traj.points.size(); i += 37) {
    EXPECT_NEAR(PoseError(traj.points[i].T_GB, res.smoothed.points[i].T_GB).norm(), 0.0, 1e-9);
  }
  EXPECT_TRUE(std::filesystem::exists(dir / "ekf.csv.json"));
  EXPECT_TRUE(std::filesystem::exists(dir / "ekf.tum"));
  EXPECT_FALSE(io::ReadBiasCsv((dir / "bias.csv").string()).empty());
  // Bad input: exit code 2.
  EXPECT_EQ(RunCli(common + " --out " + (dir / "x.csv").string() + " --bias-model lost"), 2);
  EXPECT_EQ(
      RunCli("ekf --rig " + (dir / "rig.yaml").string() + " --ofs " + (dir / "ofs.csv").string() +
             " --camera " + (dir / "nope.csv").string() + " --out " + (dir / "x.csv").string()),
      2);
  std::filesystem::remove_all(dir);
}

// The gate default (EkfOptions::gate_chi2, issue 18): on clean phase-2 runs where 30 gated good
// fixes in the first seconds (seed 7 with fixes at 0.5 Hz: 2; seed 12 at 0.2 Hz: 1 and a
// restart) the default gates none, and on a run with 5 % gross outliers (5-20 cm) it still gates
// exactly the outliers.
TEST(EkfGate, DefaultGatesNoGoodFixOnCleanRunsAndEveryGrossOutlier) {
  for (const auto& [seed, rate] : {std::pair{7, 0.5}, std::pair{12, 0.2}}) {
    sim::SimConfig c;
    c.scenario = sim::Scenario::kPhase2;
    c.seed = seed;
    c.camera_rate_hz = rate;
    const sim::SimRun run = sim::Simulate(c);
    EkfOptions o;
    const EkfResult r = RunEkf(run.rig, run.ofs, run.camera, o);
    EXPECT_EQ(r.summary.fixes_gated, 0) << "seed " << seed;
    EXPECT_EQ(r.summary.reinitialisations, 0) << "seed " << seed;
    o.gate_chi2 = 30.0;  // the old default: the case this test was written for
    EXPECT_GT(RunEkf(run.rig, run.ofs, run.camera, o).summary.fixes_gated, 0) << "seed " << seed;
  }
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = 1;
  c.camera_rate_hz = 1.0;
  c.camera_outlier_fraction = 0.05;
  const sim::SimRun run = sim::Simulate(c);
  int outliers = 0;
  for (bool b : run.camera_outlier) outliers += b ? 1 : 0;
  ASSERT_GE(outliers, 3);
  const EkfResult r = RunEkf(run.rig, run.ofs, run.camera, EkfOptions());
  EXPECT_EQ(r.summary.fixes_gated, outliers);
  ASSERT_EQ(r.fixes.size(), run.camera.size());  // every fix inside the log, in time order
  for (size_t j = 0; j < run.camera.size(); ++j) {
    EXPECT_EQ(r.fixes[j].t, run.camera[j].t);
    const bool gated = r.fixes[j].use == EkfFixRecord::Use::kGated;
    EXPECT_EQ(gated, static_cast<bool>(run.camera_outlier[j])) << "fix " << j << " NIS "
                                                                << r.fixes[j].nis;
    if (gated) {
      EXPECT_GT(r.fixes[j].nis, EkfOptions().gate_chi2);
    }
  }
}

}  // namespace
}  // namespace ofsfuse::baseline
