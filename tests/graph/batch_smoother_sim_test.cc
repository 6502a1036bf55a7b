// The batch smoother on the simulator's phase2 run (sim/ integrates the true motion and loses
// counts by its own model, so the smoother's count model can disagree with it).
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "graph/batch_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

struct Rmse {
  double xy = 0.0, yaw = 0.0;
  int n = 0;
  void Add(const SE2d& est, const SE2d& truth) {
    xy += (est.translation() - truth.translation()).squaredNorm();
    yaw += std::pow(WrapAngle(est.yaw() - truth.yaw()), 2);
    ++n;
  }
  Rmse Done() const { return {std::sqrt(xy / n), std::sqrt(yaw / n), n}; }
};

// "Camera alone": the fixes joined by constant-twist interpolation, at every epoch between the
// first and the last fix (what a system without OFS would know).
Rmse CameraAlone(const sim::SimRun& run, double t_lo, double t_hi) {
  Rmse r;
  size_t j = 0;
  for (const TrajectoryPoint& p : run.truth.points) {
    if (p.t < t_lo || p.t > t_hi) continue;
    while (j + 2 < run.camera.size() && run.camera[j + 1].t < p.t) ++j;
    const CameraFix &a = run.camera[j], &b = run.camera[j + 1];
    r.Add(Interpolate(a.T_GB, b.T_GB, (p.t - a.t) / (b.t - a.t)), p.T_GB);
  }
  return r.Done();
}

Rmse Smoother(const sim::SimRun& run, const Trajectory& est, double t_lo, double t_hi) {
  Rmse r;
  for (size_t k = 0; k < est.points.size(); ++k) {
    if (est.points[k].t < t_lo || est.points[k].t > t_hi) continue;
    r.Add(est.points[k].T_GB, run.truth.points[k].T_GB);
  }
  return r.Done();
}

// Phase2: 100 Hz OFS with lost counts (tens of % in combined roto-translation), camera at 0.2 Hz
// (sigma 2.5 / 1.0 mm, 0.35 deg). Thesis-free bounds: the camera alone (fixes joined by
// interpolation) is off by the motion between fixes (~5 cm); the OFS give the shape between
// fixes and the bias states take up the drift, so what remains is the fixes' noise, averaged
// along the run, plus unmodelled loss bursts: the default model must stay within 2.5 camera
// x-sigmas (6.25 mm) and 2 yaw sigmas, and below 0.2x the camera alone. The scale model must
// beat the bias-free one (lost counts are a scale error), or modelling them is pointless.
TEST(BatchSmootherSim, Phase2LostCountsBeatsTheCameraAlone) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.duration_s = 60.0;
  double worst_ratio = 0.0;
  for (std::uint64_t seed : {1, 2}) {
    config.seed = seed;
    const sim::SimRun run = sim::Simulate(config);
    ASSERT_GE(run.camera.size(), 3u);
    const double t_lo = run.camera.front().t, t_hi = run.camera.back().t;
    const Rmse cam = CameraAlone(run, t_lo, t_hi);
    double none_xy = 0.0;
    for (BiasModel m : {BiasModel::kNone, BiasModel::kAdditive,
                                 BiasModel::kScale,
                                 BiasModel::kAdditiveScale}) {
      BatchSmootherOptions o;
      o.bias_model = m;
      const BatchSmootherResult r = BatchSmoother(o).Solve(run.rig, run.ofs, run.camera);
      ASSERT_TRUE(r.solver.usable);
      const Rmse est = Smoother(run, r.trajectory, t_lo, t_hi);
      std::printf(
          "seed %d %-15s smoother %6.2f mm %6.3f deg | camera alone %6.2f mm %6.3f deg | "
          "%d it %.2f s, ofs chi2/dof %.2f\n",
          static_cast<int>(seed), ToString(m).c_str(), est.xy * 1e3,
          est.yaw * 180 / kPi, cam.xy * 1e3, cam.yaw * 180 / kPi, r.solver.iterations,
          r.solver.solve_time_s, r.factors.front().chi2_per_dof);
      if (m == BiasModel::kNone) none_xy = est.xy;
      if (m == BiasModel::kScale) {
        EXPECT_LT(est.xy, none_xy);
      }
      if (m == BatchSmootherOptions{}.bias_model) {
        EXPECT_LT(est.xy, 0.2 * cam.xy);
        EXPECT_LT(est.xy, 2.5 * run.rig.camera_sigma_x);
        EXPECT_LT(est.yaw, 2.0 * run.rig.camera_sigma_yaw);
        worst_ratio = std::max(worst_ratio, est.xy / cam.xy);
      }
    }
  }
  std::printf("worst smoother / camera-alone position RMSE ratio (default model) %.3f\n",
              worst_ratio);
}

// The scale bias states estimate the simulator's scale error, sign included (a sign flip of the
// scale in the count factor gives the same trajectory with -s, so only the bias values show it;
// scripts/mutate.sh factor-scale-bias-sign). Drift kScale at strength 10: per sensor and axis a
// scale error of sd 10 % (random walk 0.5 %/sqrt(s)); the realised error of each sensor axis over
// the run is the least-squares ratio of the drifted to the exact counts (SimRun's drift truth).
// The smoother's estimate, averaged over its bias nodes, must be within 4 of its reported sd
// plus 1 % (the random walk over 40 s, ~3 %, makes the mean over nodes differ from the mean of
// the realisation by ~1 %), with the right sign, on every axis whose error is > 3 %. Measured
// (seed 5): within 1.1 sd on all six axes; 5 of 6 estimates are 8-30 % smaller in magnitude
// than the realised error (a shrink towards the prior's zero).
TEST(BatchSmootherSim, ScaleBiasStatesRecoverTheSimulatedScaleError) {
  sim::SimConfig config;
  config.scenario = sim::Scenario::kPhase2;
  config.duration_s = 40.0;
  config.camera_rate_hz = 1.0;
  config.drift = sim::Drift::kScale;
  config.drift_strength = 10.0;
  config.seed = 5;
  const sim::SimRun run = sim::Simulate(config);
  BatchSmootherOptions o;
  o.bias_model = BiasModel::kScale;
  o.covariance = true;
  const BatchSmootherResult r = BatchSmoother(o).Solve(run.rig, run.ofs, run.camera);
  ASSERT_TRUE(r.solver.usable);
  ASSERT_TRUE(r.covariance_ok);
  const int n_sensors = static_cast<int>(run.rig.sensors.size());
  int checked = 0;
  for (int i = 0; i < n_sensors; ++i) {
    for (int a = 0; a < 2; ++a) {
      double num = 0.0, den = 0.0;
      for (size_t k = 1; k < run.exact_counts.size(); ++k) {
        num += run.drifted_counts[k][i](a) * run.exact_counts[k][i](a);
        den += run.exact_counts[k][i](a) * run.exact_counts[k][i](a);
      }
      const double s_true = num / den - 1.0;
      double s_est = 0.0, sd = 0.0;
      int nodes = 0;
      for (const BiasSample& b : r.bias) {
        if (b.sensor != i || !b.has_scale) continue;
        s_est += b.s(a);
        sd += b.has_sd ? b.sd(2 + a) : 0.0;
        ++nodes;
      }
      ASSERT_GT(nodes, 0);
      s_est /= nodes;
      sd /= nodes;
      std::printf("sensor %d axis %d: simulated scale error %+.4f, estimated %+.4f (sd %.4f)\n", i,
                  a, s_true, s_est, sd);
      if (std::abs(s_true) < 0.03) continue;
      ++checked;
      EXPECT_NEAR(s_est, s_true, 4.0 * sd + 0.01) << "sensor " << i << " axis " << a;
      EXPECT_GT(s_est * s_true, 0.0) << "sensor " << i << " axis " << a;  // the sign
    }
  }
  EXPECT_GE(checked, 2);
}

}  // namespace
}  // namespace ofsfuse::graph
