#include "baseline/thesis_kf.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "eval/metrics.h"
#include "sim/simulator.h"

namespace ofsfuse::baseline {
namespace {

constexpr double kRadToDeg = 180.0 / kPi;

// A thesis-like rig (tab. 5.1: r ~ 0.26 m): three sensors 120 deg apart, different mount angles,
// one mirrored.
Rig TestRig() {
  Rig rig;
  const double r[3] = {0.259, 0.261, 0.257};
  const double beta[3] = {0.3, -1.2, 2.5};
  for (int i = 0; i < 3; ++i) {
    OfsSensor s;
    s.name = "ofs" + std::to_string(i);
    const double a = kPi / 2 + i * 2 * kPi / 3;
    s.p_B = r[i] * Eigen::Vector2d(std::cos(a), std::sin(a));
    s.mount_angle_rad = beta[i];
    s.scale_m_per_count = 5e-5 * (1.0 + 0.05 * i);
    s.handedness = i == 1 ? -1 : +1;
    rig.sensors.push_back(s);
  }
  rig.count_sigma = 0.5;
  return rig;
}

struct Synthetic {
  OfsLog ofs;
  Trajectory truth;
  std::vector<CameraFix> fixes;
};

// Constant body twist rate v_B (m/s, m/s, rad/s) from T0, OFS at rate_hz with exact (noiseless,
// unrounded) counts from PredictCounts, exact camera fixes at fix_times.
Synthetic MakeConstantTwist(const Rig& rig, const Eigen::Vector3d& v_B, double duration_s,
                            double rate_hz, const std::vector<double>& fix_times) {
  const SE2d T0(0.4, -0.3, 0.8);
  auto pose = [&](double t) { return T0 * SE2d::Exp(v_B * t); };
  Synthetic s;
  s.ofs.num_sensors = static_cast<int>(rig.sensors.size());
  const int n = static_cast<int>(std::lround(duration_s * rate_hz));
  for (int k = 0; k <= n; ++k) {
    OfsEpoch e;
    e.t = k / rate_hz;
    for (const OfsSensor& sensor : rig.sensors) {
      OfsReading r;
      r.valid = true;
      if (k > 0) {
        const Eigen::Vector2d c = PredictCounts<double>(sensor, Eigen::Vector3d(v_B / rate_hz));
        r.dx = c.x();
        r.dy = c.y();
      }
      e.readings.push_back(r);
    }
    s.ofs.epochs.push_back(e);
    TrajectoryPoint p;
    p.t = e.t;
    p.T_GB = pose(e.t);
    s.truth.points.push_back(p);
  }
  for (double t : fix_times) {
    CameraFix f;
    f.t = t;
    f.T_GB = pose(t);
    f.has_cov = true;
    f.cov = Cov3::Identity() * 1e-6;
    f.cov(2, 2) = 1e-4;
    s.fixes.push_back(f);
  }
  return s;
}

TEST(ThesisKf, BodyIncrementIsExactWithTwoOrMoreSensors) {
  const Rig rig = TestRig();
  const Eigen::Vector3d xi(1e-3, -2e-3, 4e-3);
  OfsEpoch e;
  for (const OfsSensor& sensor : rig.sensors) {
    const Eigen::Vector2d c = PredictCounts<double>(sensor, xi);
    e.readings.push_back({true, c.x(), c.y(), -1});
  }
  EXPECT_LT((ThesisBodyIncrement(rig, e) - xi).norm(), 1e-15);
  // Sensor 1 empty: 4 equations, 3 unknowns, still exact (its counts must not be used).
  e.readings[1].valid = false;
  e.readings[1].dx = 1e6;
  EXPECT_LT((ThesisBodyIncrement(rig, e) - xi).norm(), 1e-15);
  // One sensor: 2 equations; the minimum-norm solution reproduces that sensor's counts.
  e.readings[2].valid = false;
  const Eigen::Vector3d one = ThesisBodyIncrement(rig, e);
  EXPECT_LT((PredictCounts<double>(rig.sensors[0], one) - PredictCounts<double>(rig.sensors[0], xi))
                .norm(),
            1e-9);
  e.readings[0].valid = false;
  EXPECT_EQ(ThesisBodyIncrement(rig, e), Eigen::Vector3d::Zero());
}

TEST(ThesisKf, NoiselessTranslationIsFollowedExactly) {
  // Pure translation: the incremental OFS pose is exact (no rotation, so p += R(yaw) rho is the
  // exact composition) and a constant-velocity KF has no steady-state error on it.
  const Rig rig = TestRig();
  const Synthetic s = MakeConstantTwist(rig, Eigen::Vector3d(0.05, -0.02, 0.0), 20.0, 50.0,
                                        {0.0, 5.0, 10.03, 15.0});
  const ThesisKfResult r = RunThesisKfDetailed(rig, s.ofs, s.fixes);
  ASSERT_EQ(r.trajectory.points.size(), s.truth.points.size());
  for (size_t k = 0; k < s.truth.points.size(); ++k) {
    const SE2d& T = s.truth.points[k].T_GB;
    ASSERT_LT((r.ofs_track.points[k].T_GB.translation() - T.translation()).norm(), 1e-12) << k;
  }
  // KF: converges from its zero initial velocity (prior sigma 0.1 m/s) within a few seconds
  // (time constant ~ (R / q)^(1/3) ~ 0.1 s here); after 5 s it is on truth to ~1e-6 m.
  Trajectory kf_late, truth_late;
  for (size_t k = 0; k < s.truth.points.size(); ++k) {
    if (s.truth.points[k].t < 5.0) continue;
    kf_late.points.push_back(r.trajectory.points[k]);
    truth_late.points.push_back(s.truth.points[k]);
  }
  const eval::Metrics m = eval::Evaluate(truth_late, kf_late);
  EXPECT_LT(m.max_pos_m, 1e-6);
  EXPECT_LT(m.max_yaw_deg, 1e-6);
  // Velocity in B: (0.05, -0.02, 0).
  EXPECT_NEAR(r.trajectory.points.back().vel_B.x(), 0.05, 1e-6);
  EXPECT_NEAR(r.trajectory.points.back().vel_B.y(), -0.02, 1e-6);
}

TEST(ThesisKf, NoiselessRotoTranslationFollowsTruth) {
  // v = 0.1 m/s, w = 0.5 rad/s, OFS at 100 Hz, fixes every 1 s. The incremental OFS pose uses
  // the yaw at the start of each step where the exact composition rotates rho by ~theta/2: an
  // error of |theta| |rho| / 2 = 5e-3 * 1e-3 / 2 = 2.5e-6 m per step, 2.5e-4 m after the 100
  // steps between fixes. The yaw integrates exactly.
  const Rig rig = TestRig();
  std::vector<double> fixes;
  for (int i = 0; i < 20; ++i) fixes.push_back(i * 1.0);
  const Synthetic s = MakeConstantTwist(rig, Eigen::Vector3d(0.1, 0.0, 0.5), 20.0, 100.0, fixes);
  const ThesisKfResult r = RunThesisKfDetailed(rig, s.ofs, s.fixes);
  const eval::Metrics ofs = eval::Evaluate(s.truth, r.ofs_track);
  EXPECT_LT(ofs.max_pos_m, 2.6e-4);
  EXPECT_GT(ofs.max_pos_m, 2.0e-4);  // the small-step approximation is really there
  EXPECT_LT(ofs.max_yaw_deg, 1e-9);
  // The KF follows its measurement plus a lag from the velocity turning at w (centripetal
  // acceleration v w = 0.05 m/s^2); allow 2x the OFS bound after the first 2 s of transient.
  Trajectory kf_late, truth_late;
  for (size_t k = 0; k < s.truth.points.size(); ++k) {
    if (s.truth.points[k].t < 2.0) continue;
    kf_late.points.push_back(r.trajectory.points[k]);
    truth_late.points.push_back(s.truth.points[k]);
  }
  const eval::Metrics kf = eval::Evaluate(truth_late, kf_late);
  std::printf("roto-translation: OFS max %.3g m, KF max %.3g m %.3g deg\n", ofs.max_pos_m,
              kf.max_pos_m, kf.max_yaw_deg);
  EXPECT_LT(kf.max_pos_m, 5e-4);
  EXPECT_LT(kf.max_yaw_deg, 0.01);
}

TEST(ThesisKf, BiasResetPutsOfsPoseOnCameraPose) {
  // Pure translation (OFS track exact), camera fixes deliberately offset by a known d: the reset
  // must measure bias = S_OFS - S_CAM = -d and put the track exactly on the camera pose.
  const Rig rig = TestRig();
  Synthetic s =
      MakeConstantTwist(rig, Eigen::Vector3d(0.05, 0.01, 0.0), 6.0, 10.0, {0.0, 2.0, 4.05});
  const Eigen::Vector3d d(0.003, -0.002, 0.01);
  for (size_t j = 1; j < s.fixes.size(); ++j) {
    const SE2d& T = s.fixes[j].T_GB;
    s.fixes[j].T_GB = SE2d(T.x() + d.x(), T.y() + d.y(), T.yaw() + d.z());
  }
  const ThesisKfResult r = RunThesisKfDetailed(rig, s.ofs, s.fixes);
  ASSERT_EQ(r.resets.size(), 2u);
  // First reset: the OFS pose is truth there; the bias is -d.
  EXPECT_LT((r.resets[0].bias + d).norm(), 1e-12);
  // Fix at an epoch (t = 2.0 is epoch 20): OFS pose and KF pose equal the camera pose exactly.
  const int k = 20;
  ASSERT_DOUBLE_EQ(r.trajectory.points[k].t, 2.0);
  const SE2d& cam = s.fixes[1].T_GB;
  EXPECT_LT((r.ofs_track.points[k].T_GB.translation() - cam.translation()).norm(), 1e-15);
  EXPECT_EQ(r.ofs_track.points[k].T_GB.yaw(), cam.yaw());
  EXPECT_LT((r.trajectory.points[k].T_GB.translation() - cam.translation()).norm(), 1e-15);
  EXPECT_TRUE(r.trajectory.points[k].cov == s.fixes[1].cov);
  // Second reset: between epochs 40 (t = 4.0) and 41. The first reset put the track on
  // truth(2) + d, yaw included, so it then moved along the camera's yaw: at 4.05 it is
  // cam1 + R(yaw + d_yaw) v_B 2.05 while the fix is truth(4.05) + d = cam1 + R(yaw) v_B 2.05.
  const Eigen::Vector2d v_B(0.05, 0.01);
  const double yaw = s.truth.points[0].T_GB.yaw();
  const Eigen::Vector2d expected_bias = (Rotation2(yaw + d.z()) - Rotation2(yaw)) * v_B * 2.05;
  EXPECT_LT((r.resets[1].bias.head<2>() - expected_bias).norm(), 1e-12);
  EXPECT_LT(std::abs(r.resets[1].bias.z()), 1e-15);
  // The track is re-anchored there and continues with the remaining half of epoch 41's step.
  EXPECT_DOUBLE_EQ(r.resets[1].t, 4.05);
  const SE2d& cam2 = s.fixes[2].T_GB;
  const Eigen::Vector2d half_step = cam2.rotation() * v_B * 0.05;  // v_B dt / 2 in G
  EXPECT_LT((r.ofs_track.points[41].T_GB.translation() - (cam2.translation() + half_step)).norm(),
            1e-12);
}

TEST(ThesisKf, CumulativeIntegrationIsWorseUnderRotation) {
  const Rig rig = TestRig();
  const Synthetic s =
      MakeConstantTwist(rig, Eigen::Vector3d(0.08, 0.0, 0.3), 20.0, 50.0, {0.0, 5.0, 10.0, 15.0});
  ThesisKfOptions inc, cum;
  cum.integration = OfsIntegration::kCumulative;
  const eval::Metrics mi = eval::Evaluate(s.truth, RunThesisKf(rig, s.ofs, s.fixes, inc));
  const eval::Metrics mc = eval::Evaluate(s.truth, RunThesisKf(rig, s.ofs, s.fixes, cum));
  std::printf("incremental %.3g m, cumulative %.3g m\n", mi.rmse_pos_m, mc.rmse_pos_m);
  // Cumulative: rho summed in the anchor's frame while the body turns 1.5 rad between fixes, a
  // chord error of order |v| T (1 - sinc) ~ 0.1 m; incremental stays at the ~1e-4 m level.
  EXPECT_GT(mc.rmse_pos_m, 20 * mi.rmse_pos_m);
  // Yaw integrates identically in both modes.
  EXPECT_NEAR(mc.rmse_yaw_deg, mi.rmse_yaw_deg, 1e-6);
}

TEST(ThesisKf, OutputStartsAtFirstFixAndRejectsBadInput) {
  const Rig rig = TestRig();
  const Synthetic s =
      MakeConstantTwist(rig, Eigen::Vector3d(0.05, 0.0, 0.1), 3.0, 10.0, {-1.0, 1.25, 2.0, 9.0});
  const ThesisKfResult r = RunThesisKfDetailed(rig, s.ofs, s.fixes);
  ASSERT_FALSE(r.trajectory.points.empty());
  EXPECT_DOUBLE_EQ(r.trajectory.points.front().t, 1.3);  // first epoch after the 1.25 s fix
  EXPECT_EQ(r.fixes_ignored, 2);
  EXPECT_EQ(r.resets.size(), 1u);
  EXPECT_TRUE(r.trajectory.has_cov && r.trajectory.has_vel);
  EXPECT_THROW(RunThesisKf(rig, s.ofs, {s.fixes[0], s.fixes[3]}), InputError);
  Rig two = rig;
  two.sensors.pop_back();
  EXPECT_THROW(RunThesisKf(two, s.ofs, s.fixes), InputError);
  EXPECT_THROW(ParseOfsIntegration("literal"), InputError);
}

// The seed's phase-1 level (sec. 5.5.2): errors under 5 mm per axis and 0.5 deg with the reset.
// (Dead reckoning is not compared here: the simulated slide steps drift by a few mm, the camera
// noise level, so a reset can trade a small drift for camera noise; phase2 below shows the gain.)
TEST(ThesisKf, SimPhase1MeetsTheSeedLevel) {
  for (int seed = 1; seed <= 5; ++seed) {
    sim::SimConfig config;
    config.scenario = sim::Scenario::kPhase1;
    config.seed = seed;
    const sim::SimRun run = sim::Simulate(config);
    const eval::Metrics kf = eval::Evaluate(run.truth, RunThesisKf(run.rig, run.ofs, run.camera));
    std::printf("phase1 seed %d: KF rmse x %.2f y %.2f mm yaw %.3f deg (max %.2f mm %.3f deg)\n",
                seed, 1e3 * kf.rmse_x_m, 1e3 * kf.rmse_y_m, kf.rmse_yaw_deg, 1e3 * kf.max_pos_m,
                kf.max_yaw_deg);
    EXPECT_LT(kf.rmse_x_m, 5e-3) << seed;
    EXPECT_LT(kf.rmse_y_m, 5e-3) << seed;
    EXPECT_LT(kf.rmse_yaw_deg, 0.5) << seed;
    EXPECT_GT(kf.coverage, 0.95) << seed;
  }
}

// Phase2 (120 s of manual-like roto-translation, fixes at 0.2 Hz): the resets must beat dead
// reckoning (the same OFS track anchored at the first fix only) by a wide margin, and the
// literal cumulative integration must be worse than the incremental one.
TEST(ThesisKf, SimPhase2ResetsBeatDeadReckoning) {
  for (int seed = 1; seed <= 5; ++seed) {
    sim::SimConfig config;
    config.scenario = sim::Scenario::kPhase2;
    config.seed = seed;
    const sim::SimRun run = sim::Simulate(config);
    const eval::Metrics kf = eval::Evaluate(run.truth, RunThesisKf(run.rig, run.ofs, run.camera));
    const eval::Metrics dr =
        eval::Evaluate(run.truth, RunThesisKf(run.rig, run.ofs, {run.camera.front()}));
    ThesisKfOptions cumulative;
    cumulative.integration = OfsIntegration::kCumulative;
    const eval::Metrics cu =
        eval::Evaluate(run.truth, RunThesisKf(run.rig, run.ofs, run.camera, cumulative));
    std::printf(
        "phase2 seed %d: KF rmse x %.2f y %.2f mm yaw %.3f deg (max %.2f mm %.3f deg); "
        "dead reckoning %.2f mm %.3f deg; cumulative %.2f mm\n",
        seed, 1e3 * kf.rmse_x_m, 1e3 * kf.rmse_y_m, kf.rmse_yaw_deg, 1e3 * kf.max_pos_m,
        kf.max_yaw_deg, 1e3 * dr.rmse_pos_m, dr.rmse_yaw_deg, 1e3 * cu.rmse_pos_m);
    EXPECT_LT(kf.rmse_pos_m, dr.rmse_pos_m / 3) << seed;
    EXPECT_LT(kf.rmse_yaw_deg, dr.rmse_yaw_deg) << seed;
    EXPECT_GT(cu.rmse_pos_m, 2 * kf.rmse_pos_m) << seed;
    // The seed's phase-2 level is 2.5 cm / 4 deg maxima for its run; the simulated lost counts
    // are harsher in places (maxima 29.5-68.1 mm, 4.0-9.3 deg on seeds 1-5), so bound the RMSE
    // only: measured 8.7-12.0 mm, 1.01-1.78 deg; bounds 2 cm, 2 deg (1.7x and 1.1x the worst
    // seed; the yaw bound is the tight one).
    EXPECT_LT(kf.rmse_pos_m, 0.02) << seed;
    EXPECT_LT(kf.rmse_yaw_deg, 2.0) << seed;
  }
}

}  // namespace
}  // namespace ofsfuse::baseline
