// The lost-count bias model (BiasModel::kLostCount, issue 14 item 3) on the simulator's
// independent data: sim/ loses a fraction of each reading's motion that grows with the body yaw
// rate and the sensor speed (sim/simulator.h LostCountParams), never gains counts, and the
// estimators never see those parameters.
#include <cmath>
#include <cstdio>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

struct Fit {
  BatchSmootherResult res;
  eval::Metrics err;
};

Fit Smooth(const sim::SimRun& run, BiasModel model) {
  BatchSmootherOptions o;
  o.bias_model = model;
  Fit f;
  f.res = BatchSmoother(o).Solve(run.rig, run.ofs, run.camera);
  f.err = eval::Evaluate(run.truth, f.res.trajectory);
  return f;
}

sim::SimRun Phase2(std::uint64_t seed) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = seed;
  return sim::Simulate(c);
}

// What the simulator lost, per sensor: the least-squares line f = f0 + k |wz| through the
// realised loss fraction of each reading (the exact increment against the one that entered the
// accumulator, readings of more than 1 count), wz the true body yaw rate.
std::vector<double> RealisedTurnLoss(const sim::SimRun& run) {
  const int n = static_cast<int>(run.rig.sensors.size());
  std::vector<double> k(n, 0.0);
  for (int i = 0; i < n; ++i) {
    Eigen::Matrix2d N = Eigen::Matrix2d::Zero();
    Eigen::Vector2d v = Eigen::Vector2d::Zero();
    for (size_t e = 1; e < run.exact_counts.size(); ++e) {
      const Eigen::Vector2d& x = run.exact_counts[e][i];
      if (x.squaredNorm() < 1.0) continue;
      const double f = 1.0 - run.drifted_counts[e][i].dot(x) / x.squaredNorm();
      const Eigen::Vector2d a(1.0, std::abs(run.truth.points[e].vel_B(2)));
      N += a * a.transpose();
      v += a * f;
    }
    k[i] = N.ldlt().solve(v)(1);
  }
  return k;
}

// Three phase-2 seeds (120 s, fixes at 0.2 Hz): the lost-count model beats the scale model it
// extends in position on each seed and in yaw over the three, and the turn losses it estimates
// have the sign and the size of what the simulator lost. Measured: position 2.34 / 2.80 / 2.24
// mm against 2.59 / 3.13 / 2.88 with scale; yaw 0.29 / 0.30 / 0.38 deg against 0.25 / 0.35 /
// 0.44 (seed 1 is worse in yaw); k per sensor against the simulator's line: pooled mean 0.241
// against 0.279 s/rad, single sensors off by up to 0.29 (one sensor's k trades against the
// others' and against its scale nodes; the line also averages the speed term and the bursts).
// Bounds: the pooled mean within 0.08 s/rad of the simulator's (a sign error or an inert term
// gives ~ -0.28 or 0), each sensor within 0.35.
TEST(LostCountModel, BeatsTheScaleModelAndFindsTheTurnLoss) {
  double yaw_scale = 0.0, yaw_lost = 0.0, k_est = 0.0, k_sim = 0.0;
  int n_k = 0;
  for (std::uint64_t seed : {1, 2, 3}) {
    const sim::SimRun run = Phase2(seed);
    const Fit scale = Smooth(run, BiasModel::kScale);
    const Fit lost = Smooth(run, BiasModel::kLostCount);
    const std::vector<double> truth_k = RealisedTurnLoss(run);
    ASSERT_EQ(lost.res.turn_loss.size(), run.rig.sensors.size());
    EXPECT_TRUE(scale.res.turn_loss.empty());
    std::printf("seed %d: scale %.3f mm %.3f deg, lostcount %.3f mm %.3f deg; k", int(seed),
                1e3 * scale.err.rmse_pos_m, scale.err.rmse_yaw_deg, 1e3 * lost.err.rmse_pos_m,
                lost.err.rmse_yaw_deg);
    for (size_t i = 0; i < truth_k.size(); ++i) {
      std::printf(" %.3f (sim %.3f)", lost.res.turn_loss[i], truth_k[i]);
    }
    std::printf("\n");
    EXPECT_LT(lost.err.rmse_pos_m, scale.err.rmse_pos_m) << "seed " << seed;
    yaw_scale += scale.err.rmse_yaw_deg;
    yaw_lost += lost.err.rmse_yaw_deg;
    for (size_t i = 0; i < truth_k.size(); ++i) {
      EXPECT_GT(truth_k[i], 0.0) << "the simulator loses counts under rotation";
      EXPECT_NEAR(lost.res.turn_loss[i], truth_k[i], 0.35) << "seed " << seed << " sensor " << i;
      k_est += lost.res.turn_loss[i];
      k_sim += truth_k[i];
      ++n_k;
    }
  }
  EXPECT_LT(yaw_lost, yaw_scale);
  EXPECT_NEAR(k_est / n_k, k_sim / n_k, 0.08);
}

// Without rotation-dependent loss (the simulator's scale drift) the turn-loss states have
// nothing to explain: the estimates stay near zero (measured |k| <= 0.104 s/rad, against
// 0.13-0.5 where counts are lost) and the track within 10 % of the scale model's (measured 3 %).
TEST(LostCountModel, StaysNearZeroWhenNothingIsLostUnderRotation) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = 4;
  c.drift = sim::Drift::kScale;
  const sim::SimRun run = sim::Simulate(c);
  const Fit scale = Smooth(run, BiasModel::kScale);
  const Fit lost = Smooth(run, BiasModel::kLostCount);
  std::printf("scale drift: scale %.3f mm, lostcount %.3f mm; k", 1e3 * scale.err.rmse_pos_m,
              1e3 * lost.err.rmse_pos_m);
  for (double k : lost.res.turn_loss) std::printf(" %.3f", k);
  std::printf("\n");
  for (double k : lost.res.turn_loss) EXPECT_LT(std::abs(k), 0.15);
  EXPECT_LT(lost.err.rmse_pos_m, 1.1 * scale.err.rmse_pos_m);
}

// Gross outlier fixes (20 % of a 1 Hz run, 5-10 cm off): the turn-loss states are held at zero
// until the camera gate has removed them (graph/batch_steps.h HoldTurnLoss). Free from the
// start they went to ~1.2 s/rad on this run (the odometry switched off under rotation, the track
// following the outliers: 23 mm RMSE against 1.8 mm with scale). Measured with the hold: every
// outlier gated, 1.53 mm, k 0.60 / 0.15 / 0.14 (the same as on the clean run: 0.60 / 0.14 /
// 0.14). Bounds: the outliers gated, RMSE no worse than the scale model's, each k within 0.1 of
// its value on the same run without outliers.
TEST(LostCountModel, OutlierFixesDoNotPullTheTurnLoss) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = 3;
  c.duration_s = 60.0;
  c.camera_rate_hz = 1.0;
  const sim::SimRun clean = sim::Simulate(c);
  c.camera_outlier_fraction = 0.2;
  const sim::SimRun run = sim::Simulate(c);
  const Fit scale = Smooth(run, BiasModel::kScale);
  const Fit lost = Smooth(run, BiasModel::kLostCount);
  const Fit lost_clean = Smooth(clean, BiasModel::kLostCount);
  int outliers = 0;
  for (bool b : run.camera_outlier) outliers += b ? 1 : 0;
  ASSERT_GT(outliers, 5);
  EXPECT_GE(lost.res.camera_gated, outliers);
  std::printf("20 %% outliers: scale %.3f mm, lostcount %.3f mm (%d gated of %d outliers)\n",
              1e3 * scale.err.rmse_pos_m, 1e3 * lost.err.rmse_pos_m, lost.res.camera_gated,
              outliers);
  EXPECT_LE(lost.err.rmse_pos_m, scale.err.rmse_pos_m);
  for (size_t i = 0; i < lost.res.turn_loss.size(); ++i) {
    EXPECT_NEAR(lost.res.turn_loss[i], lost_clean.res.turn_loss[i], 0.1) << "sensor " << i;
  }
}

}  // namespace
}  // namespace ofsfuse::graph
