// k-fold model comparison, maneuver segmentation of a smoothed run, and the camera-rate planner,
// on simulated runs whose drift mechanism is known (sim/ loses counts by its own model).
#include "graph/cross_validation.h"

#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "eval/drift_maneuver.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

// Short phase2 runs (40 s, OFS 25 Hz, camera 1 Hz) with a drift ten times the simulator's
// default, so that the mechanism, not the count noise, decides: additive bias 5 counts/s
// (2.5 mm/s) +- 0.2 counts/s/sqrt(s); scale error 5 % +- 0.2 %/sqrt(s).
sim::SimConfig ShortRun(sim::Drift drift, std::uint64_t seed) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = seed;
  c.duration_s = 40.0;
  c.ofs_rate_hz = 25.0;
  c.camera_rate_hz = 1.0;
  c.drift = drift;
  c.additive.initial_sd = 5.0;
  c.additive.random_walk_per_sqrt_s = 0.2;
  c.scale.initial_sd = 0.05;
  c.scale.random_walk_per_sqrt_s = 0.002;
  return c;
}

// The smoother's random-walk densities at twice the simulated ones: both models get a process
// noise of the right order, so the ranking tests the mechanism, not a mistuned prior.
CrossValidationOptions TestCv() {
  CrossValidationOptions o;
  o.folds = 3;
  o.smoother.bias_rw_sigma_additive = 0.4;
  o.smoother.bias_rw_sigma_scale = 0.004;
  return o;
}

// Additive-bias truth: the additive model has the lowest held-out NLL; scale truth: the scale
// model. Over three seeds each (interleaved folds, the default). The bias-free model must lose
// in both (the drift is visible), and each winner's held-out NEES must be near 3 (between 1 and
// 6: 40 held-out fixes, chi2(120)/40 has a 99 % range of [2.2, 4.0]; the white count model is
// conservative, which lowers it).
TEST(CrossValidation, HeldOutNllPicksTheSimulatedDriftModel) {
  CrossValidationOptions o = TestCv();
  o.full_fit = false;
  for (sim::Drift drift : {sim::Drift::kAdditive, sim::Drift::kScale}) {
    const BiasModel want = drift == sim::Drift::kAdditive ? BiasModel::kAdditive : BiasModel::kScale;
    for (std::uint64_t seed : {1, 2, 3}) {
      const sim::SimRun run = sim::Simulate(ShortRun(drift, seed));
      const std::vector<ModelEvaluation> ev = CrossValidateModels(run.rig, run.ofs, run.camera, o);
      ASSERT_EQ(ev.size(), 4u);
      for (const ModelEvaluation& e : ev) {
        std::printf("truth %-8s seed %d  %-15s held-out RMSE %.3f mm  NLL %.3f  NEES %.2f  rank %d\n",
                    drift == sim::Drift::kAdditive ? "additive" : "scale", int(seed),
                    ToString(e.model).c_str(), e.score.rmse_pos_m * 1e3, e.score.mean_nll,
                    e.score.mean_nees, e.rank);
        EXPECT_EQ(e.score.n, static_cast<int>(run.camera.size()));
        if (e.model == want) {
          EXPECT_EQ(e.rank, 1) << "seed " << seed;
          EXPECT_GT(e.score.mean_nees, 1.0);
          EXPECT_LT(e.score.mean_nees, 6.0);
        }
        if (e.model == BiasModel::kNone) {
          EXPECT_GT(e.rank, 1);
        }
      }
    }
  }
}

// The smoothed twist of a phase1 run (thesis slide steps, OFS 10 Hz, a fix per pause) labels the
// middle 60 % of every step with its class and the pauses still.
TEST(CrossValidation, SegmentsTheStepsOfASmoothedPhase1Run) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase1;
  c.seed = 4;
  const sim::SimRun run = sim::Simulate(c);
  const BatchSmootherResult r = BatchSmoother({}).Solve(run.rig, run.ofs, run.camera);
  ASSERT_TRUE(r.solver.usable);
  const std::vector<eval::MotionClass> labels = eval::ClassifyMotion(r.trajectory);
  auto fraction = [&](double t0, double t1, eval::MotionClass want) {
    int n = 0, ok = 0;
    for (size_t k = 0; k < labels.size(); ++k) {
      if (r.trajectory.points[k].t < t0 || r.trajectory.points[k].t > t1) continue;
      ++n;
      ok += labels[k] == want;
    }
    return n > 0 ? double(ok) / n : 1.0;
  };
  int steps = 0;
  for (size_t s = 0; s < run.motions.size(); ++s) {
    const sim::SlideMotion& m = run.motions[s];
    const bool rot = std::abs(m.delta.yaw()) > 1e-9;
    const double len = m.t_end - m.t_start;
    const double f = fraction(m.t_start + 0.2 * len, m.t_end - 0.2 * len,
                              rot ? eval::MotionClass::kRotation : eval::MotionClass::kTranslation);
    EXPECT_GE(f, 0.9) << "step " << s << (rot ? " (rotation)" : " (translation)");
    const double next =
        s + 1 < run.motions.size() ? run.motions[s + 1].t_start : r.trajectory.points.back().t;
    EXPECT_GE(fraction(m.t_end + 0.5, next - 0.5, eval::MotionClass::kStill), 0.9)
        << "pause after step " << s;
    ++steps;
  }
  EXPECT_GE(steps, 4);
}

// Planner: the noise fitted by held-out NLL on all fixes (1 Hz; count sigma, then the random
// walk), then the fixes decimated to one per 2 s and 4 s. The model's predicted RMS position
// error (marginal covariance over the epochs) is within 30 % of the error measured against truth.
// (With the count sigma of the chi2 alone, 0.29 counts, the prediction is 2.1x the truth: the
// simulator's quantisation error is bounded over a span, not white.)
TEST(CrossValidation, PlannerPredictsTheDecimatedError) {
  const sim::SimRun run = sim::Simulate(ShortRun(sim::Drift::kScale, 5));
  CrossValidationOptions cv = TestCv();
  PlannerOptions po;
  const ProcessNoiseFit fit = FitProcessNoise(run.rig, run.ofs, run.camera, cv, BiasModel::kScale,
                                              {0.1, 0.2, 0.5, 1.0}, {0.0625, 0.25, 1.0});
  po.smoother = fit.options;
  const std::vector<double>& nll = fit.rw_nll;
  po.intervals_s = {2.0, 4.0};
  po.keep_trajectories = true;
  for (double v : fit.count_nll) std::printf("count NLL %.3f\n", v);
  std::printf("fitted: count sigma %.3f (chi2: %.3f), rw scale %.4g; NLL by rw multiplier "
              "%.3f %.3f %.3f\n",
              po.smoother.count_sigma, fit.count_sigma_chi2, po.smoother.bias_rw_sigma_scale,
              nll[0], nll[1], nll[2]);
  const std::vector<PlannerRun> runs = PlanCameraRate(run.rig, run.ofs, run.camera, po);
  ASSERT_EQ(runs.size(), 2u);
  for (const PlannerRun& pr : runs) {
    const double ta = run.camera[pr.kept.front()].t, tb = run.camera[pr.kept.back()].t;
    double e2 = 0;
    int n = 0;
    for (size_t k = 0; k < pr.trajectory.points.size(); ++k) {
      const TrajectoryPoint& p = pr.trajectory.points[k];
      if (p.t < ta || p.t > tb) continue;
      e2 += (p.T_GB.translation() - run.truth.points[k].T_GB.translation()).squaredNorm();
      ++n;
    }
    const double truth_rms = std::sqrt(e2 / n);
    std::printf("interval %.0f s: predicted %.3f mm, truth %.3f mm, at dropped fixes %.3f mm "
                "(predicted there %.3f mm)\n",
                pr.point.interval_s, pr.point.predicted_rms_pos_m * 1e3, truth_rms * 1e3,
                pr.point.measured_rms_pos_m * 1e3, pr.point.predicted_at_dropped_rms_pos_m * 1e3);
    EXPECT_NEAR(pr.point.predicted_rms_pos_m / truth_rms, 1.0, 0.3);
  }
}

}  // namespace
}  // namespace ofsfuse::graph
