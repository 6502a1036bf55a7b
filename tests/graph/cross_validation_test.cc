// k-fold model comparison and the camera-rate planner on simulated runs with a known drift.
#include "graph/cross_validation.h"

#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

sim::SimConfig ShortRun(sim::Drift drift, std::uint64_t seed) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = seed;
  c.duration_s = 60.0;
  c.ofs_rate_hz = 50.0;
  c.camera_rate_hz = 1.0;
  c.drift = drift;
  return c;
}

TEST(CrossValidation, Explore) {
  for (sim::Drift drift : {sim::Drift::kAdditive, sim::Drift::kScale}) {
    for (std::uint64_t seed : {1}) {
      const sim::SimRun run = sim::Simulate(ShortRun(drift, seed));
      CrossValidationOptions o;
      for (auto scheme : {eval::FoldScheme::kInterleaved, eval::FoldScheme::kContiguous}) {
        o.scheme = scheme;
        const std::vector<ModelEvaluation> ev = CrossValidateModels(run.rig, run.ofs, run.camera, o);
        for (const ModelEvaluation& e : ev) {
          std::printf("drift %d seed %d %s %-15s rmse %.3f mm nll %.3f nees %.2f rank %d emp %.4g %.4g  %.2f s\n",
                      int(drift), int(seed), eval::ToString(scheme).c_str(),
                      ToString(e.model).c_str(), e.score.rmse_pos_m * 1e3, e.score.mean_nll,
                      e.score.mean_nees, e.rank, e.empirical.additive_sd_per_sqrt_s,
                      e.empirical.scale_sd_per_sqrt_s, e.time_s);
        }
      }
    }
  }
}

}  // namespace
}  // namespace ofsfuse::graph
