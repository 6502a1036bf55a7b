#include "calib/self_calibration.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "graph/batch_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::calib {
namespace {

constexpr double kDeg = kPi / 180.0;

Rig PerturbedGuess(const Rig& truth) {
  Rig g = truth;
  for (OfsSensor& s : g.sensors) {
    s.p_B += Eigen::Vector2d(0.02, -0.02);
    s.mount_angle_rad = WrapAngle(s.mount_angle_rad + 5.0 * kDeg);
    s.scale_m_per_count *= 1.05;
    s.handedness = +1;
  }
  return g;
}

sim::SimRun Phase2(int seed, sim::Drift drift, int left_handed = -1) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.seed = seed;
  config.duration_s = 40.0;
  config.ofs_rate_hz = 50.0;
  config.camera_rate_hz = 1.0;
  config.drift = drift;
  config.left_handed_sensor = left_handed;
  return sim::Simulate(config);
}

double PositionRmse(const Trajectory& truth, const Trajectory& est) {
  double s = 0.0;
  for (size_t k = 0; k < truth.points.size(); ++k) {
    s += (truth.points[k].T_GB.translation() - est.points[k].T_GB.translation()).squaredNorm();
  }
  return std::sqrt(s / truth.points.size());
}

void Print(const SelfCalibrationResult& r, const Rig& truth) {
  for (size_t i = 0; i < truth.sensors.size(); ++i) {
    const OfsSensor& e = r.rig.sensors[i];
    const OfsSensor& t = truth.sensors[i];
    std::printf("%s: k %+.3f%% (sd %.3f%%) mount %+.3f deg (sd %.3f) p err %.2f mm (sd %.2f, %.2f)"
                " hand %d (true %d), mirrored cost %.4g\n",
                t.name.c_str(), 100 * (e.scale_m_per_count / t.scale_m_per_count - 1.0),
                100 * r.sd[i](3) / t.scale_m_per_count,
                WrapAngle(e.mount_angle_rad - t.mount_angle_rad) / kDeg, r.sd[i](2) / kDeg,
                (e.p_B - t.p_B).norm() * 1e3, r.sd[i](0) * 1e3, r.sd[i](1) * 1e3, e.handedness,
                t.handedness, r.cost_mirrored[i]);
  }
  std::printf("cost %.6g chi2/dof %.3f condition %.3g\n", r.final_cost, r.chi2_per_dof,
              r.identifiability.condition);
  for (const std::string& w : r.warnings) std::printf("warning: %s\n", w.c_str());
}

// Phase 2 motion (turns and translates), quantised counts only, a mirrored sensor 1 that the
// guess calls right-handed (guess 2.8 cm, 5 deg and 5 % off). Posterior sd (count_sigma 0.5,
// conservative: chi2/dof ~0.4): k 0.5 %, mount 0.3 deg, position 3 mm per axis; tolerances ~4 sd:
// k 2 %, mount 1 deg, position 12 mm.
TEST(SelfCalibration, RecoversRigAndHandednessFromQuantisedCounts) {
  const sim::SimRun run = Phase2(3, sim::Drift::kNone, /*left_handed=*/1);
  const SelfCalibrationResult r = SelfCalibrate(PerturbedGuess(run.rig), run.ofs, run.camera);
  Print(r, run.rig);
  for (size_t i = 0; i < 3; ++i) {
    const OfsSensor& e = r.rig.sensors[i];
    const OfsSensor& t = run.rig.sensors[i];
    EXPECT_EQ(e.handedness, t.handedness) << i;
    EXPECT_LT(std::abs(e.scale_m_per_count / t.scale_m_per_count - 1.0), 0.02) << i;
    EXPECT_LT(std::abs(WrapAngle(e.mount_angle_rad - t.mount_angle_rad)), 1.0 * kDeg) << i;
    EXPECT_LT((e.p_B - t.p_B).norm(), 0.012) << i;
  }
  EXPECT_TRUE(r.identifiability.warnings.empty());
}

// Lost counts: the fitted scale is the effective one, larger than the true k by the mean lost
// fraction (counts are only ever lost; at phase-2 speeds and yaw rates a few %, up to ~10 % for a
// susceptible sensor), so k/k_true in [0.99, 1.15]; geometry as above, position 15 mm.
TEST(SelfCalibration, LostCountsThenSmoothsAsWellAsTrueRig) {
  const sim::SimRun run = Phase2(3, sim::Drift::kLostCount, /*left_handed=*/1);
  const SelfCalibrationResult r = SelfCalibrate(PerturbedGuess(run.rig), run.ofs, run.camera);
  Print(r, run.rig);
  for (size_t i = 0; i < 3; ++i) {
    const OfsSensor& e = r.rig.sensors[i];
    const OfsSensor& t = run.rig.sensors[i];
    EXPECT_EQ(e.handedness, t.handedness) << i;
    EXPECT_GT(e.scale_m_per_count / t.scale_m_per_count, 0.99) << i;
    EXPECT_LT(e.scale_m_per_count / t.scale_m_per_count, 1.15) << i;
    EXPECT_LT(std::abs(WrapAngle(e.mount_angle_rad - t.mount_angle_rad)), 1.0 * kDeg) << i;
    EXPECT_LT((e.p_B - t.p_B).norm(), 0.015) << i;
  }
  EXPECT_TRUE(r.identifiability.warnings.empty());

  // A held-apart run (another seed, same rig): the smoother with the self-calibrated rig is
  // within 10 % of the smoother with the true rig.
  const sim::SimRun test = Phase2(4, sim::Drift::kLostCount, 1);
  graph::BatchSmootherOptions o;
  const graph::BatchSmoother smoother(o);
  const double rmse_true = PositionRmse(test.truth, smoother.Solve(test.rig, test.ofs,
                                                                   test.camera).trajectory);
  const double rmse_cal = PositionRmse(test.truth, smoother.Solve(r.rig, test.ofs,
                                                                  test.camera).trajectory);
  std::printf("held-apart run: position RMSE true rig %.3f mm, self-calibrated %.3f mm\n",
              rmse_true * 1e3, rmse_cal * 1e3);
  EXPECT_LT(rmse_cal, 1.10 * rmse_true);
}

// The issue-13 test: lost counts (the simulator's default lost-count model), a guess 2.8 cm,
// 5 deg and 5 % off with sensor 1 mirrored, 5 seeds. With the default bias model (scale) the
// bias states are estimated with the rig: every parameter the fit recovers (px, py, mount
// angle; the scale is held at stage 1's effective scale by the gauge, larger than the true k by
// the mean lost fraction, so it is checked against [0.99, 1.15] as above) lies within 3
// posterior sd of the truth, and the smoother with the self-calibrated rig is within 1.1x of the
// smoother with the true rig on a held-apart run of the same rig.
TEST(SelfCalibration, WithBiasStatesOnLostCountsWithin3SdOverFiveSeeds) {
  double worst_z = 0.0, worst_ratio = 0.0;
  for (int seed = 11; seed <= 15; ++seed) {
    const sim::SimRun run = Phase2(seed, sim::Drift::kLostCount, /*left_handed=*/1);
    const SelfCalibrationResult r = SelfCalibrate(PerturbedGuess(run.rig), run.ofs, run.camera);
    std::printf("seed %d\n", seed);
    Print(r, run.rig);
    EXPECT_TRUE(r.usable);
    EXPECT_TRUE(r.scale_held_by_gauge);
    EXPECT_FALSE(r.bias.empty());
    EXPECT_TRUE(r.identifiability.warnings.empty());
    for (size_t i = 0; i < 3; ++i) {
      const OfsSensor& e = r.rig.sensors[i];
      const OfsSensor& t = run.rig.sensors[i];
      EXPECT_EQ(e.handedness, t.handedness) << seed << " " << i;
      const double z[3] = {(e.p_B.x() - t.p_B.x()) / r.sd[i](0),
                           (e.p_B.y() - t.p_B.y()) / r.sd[i](1),
                           WrapAngle(e.mount_angle_rad - t.mount_angle_rad) / r.sd[i](2)};
      for (int j = 0; j < 3; ++j) {
        EXPECT_LT(std::abs(z[j]), 3.0) << "seed " << seed << " sensor " << i << " param " << j;
        worst_z = std::max(worst_z, std::abs(z[j]));
      }
      EXPECT_GT(e.scale_m_per_count / t.scale_m_per_count, 0.99) << seed << " " << i;
      EXPECT_LT(e.scale_m_per_count / t.scale_m_per_count, 1.15) << seed << " " << i;
    }
    const sim::SimRun test = Phase2(seed + 100, sim::Drift::kLostCount, 1);
    const graph::BatchSmoother smoother{graph::BatchSmootherOptions{}};
    const double rmse_true =
        PositionRmse(test.truth, smoother.Solve(test.rig, test.ofs, test.camera).trajectory);
    const double rmse_cal =
        PositionRmse(test.truth, smoother.Solve(r.rig, test.ofs, test.camera).trajectory);
    std::printf("seed %d held-apart run: position RMSE true rig %.3f mm, self-calibrated %.3f mm\n",
                seed, rmse_true * 1e3, rmse_cal * 1e3);
    EXPECT_LT(rmse_cal, 1.10 * rmse_true) << seed;
    worst_ratio = std::max(worst_ratio, rmse_cal / rmse_true);
  }
  std::printf("worst |error| / sd %.2f, worst RMSE ratio %.3f\n", worst_z, worst_ratio);
}

// Translation only (phase 1's first 9 slides, fixes at each step end): yaw never changes, so the
// positions do not enter the counts; the warning names them and they stay at the guess.
TEST(SelfCalibration, TranslationOnlyWarnsPositionsUnobservable) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase1;
  config.seed = 1;
  config.duration_s = 89.0;  // before the first rotation step
  config.drift = sim::Drift::kNone;
  const sim::SimRun run = sim::Simulate(config);
  const Rig guess = PerturbedGuess(run.rig);
  const SelfCalibrationResult r = SelfCalibrate(guess, run.ofs, run.camera);
  Print(r, run.rig);
  for (size_t i = 0; i < 3; ++i) {
    const std::string& name = guess.sensors[i].name;
    bool px = false, py = false;
    for (const std::string& w : r.identifiability.warnings) {
      px |= w.find(name + ".px") != std::string::npos;
      py |= w.find(name + ".py") != std::string::npos;
    }
    EXPECT_TRUE(px && py) << name;
    EXPECT_EQ(r.rig.sensors[i].p_B, guess.sensors[i].p_B);
    EXPECT_TRUE(std::isnan(r.sd[i](0)));
  }
}

}  // namespace
}  // namespace ofsfuse::calib
