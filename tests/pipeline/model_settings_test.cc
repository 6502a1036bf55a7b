#include "pipeline/model_settings.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <vector>

#include "baseline/ekf.h"
#include "core/reading_use.h"
#include "graph/batch_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

// The relative SQUAL rule is one rule: the batch, the window (its builder and its propagator,
// fed epoch by epoch) and the EKF (through EkfWithSharedModel) leave out exactly the readings
// the core's level table says, on the simulator's phase-2 run whose SQUAL falls in the bursts of
// lost counts. Counted against core/reading_use.h directly, not against each other.
TEST(ModelSettings, RelativeSqualRuleIsTheSameInEveryEstimator) {
  sim::SimConfig sc;
  sc.scenario = sim::Scenario::kPhase2;
  sc.seed = 3;
  sc.duration_s = 30.0;
  const sim::SimRun run = sim::Simulate(sc);
  graph::BatchSmootherOptions o;
  o.squal_relative = 0.5;
  o.squal_action = graph::SqualAction::kDrop;
  const ReadingRules rules = graph::ReadingRulesOf(o);
  const size_t n = run.rig.sensors.size();
  const std::vector<int> levels = SqualLevels(run.ofs.epochs, n, rules);
  ASSERT_EQ(levels.size(), run.ofs.epochs.size() * n);
  const baseline::EkfResult ekf =
      baseline::RunEkf(run.rig, run.ofs, run.camera, pipeline::EkfWithSharedModel(o));
  ASSERT_FALSE(ekf.filtered.points.empty());
  const double t_ekf = ekf.filtered.points.front().t;  // the EKF starts at its first fix
  int low = 0, low_ekf = 0;
  for (size_t k = 1; k < run.ofs.epochs.size(); ++k) {
    for (size_t i = 0; i < n; ++i) {
      const ReadingUse u = ClassifyReading(run.ofs.epochs[k].readings[i], rules,
                                           run.rig.sensors[i], run.rig.limits,
                                           run.ofs.epochs[k].t - run.ofs.epochs[k - 1].t,
                                           SqualLevelAt(levels, k, i, n));
      if (u != ReadingUse::kLowSqualDropped) continue;
      ++low;
      if (run.ofs.epochs[k].t >= t_ekf) ++low_ekf;
    }
  }
  // The bursts (mean 0.15 s, SQUAL ~5 against ~50) must be there for the test to mean anything:
  // measured 140 of 9000 readings on this seed (all after the EKF's first fix).
  std::printf("relative SQUAL rule: %d low readings, %d after the EKF's start\n", low, low_ekf);
  ASSERT_GT(low, 50);
  const graph::BatchSmootherResult batch = graph::BatchSmoother(o).Solve(run.rig, run.ofs,
                                                                         run.camera);
  EXPECT_EQ(batch.readings_squal, low);
  EXPECT_EQ(batch.readings_saturated, 0);
  graph::SlidingWindowOptions wo;
  wo.batch = o;
  const graph::WindowReplay win = graph::ReplaySlidingWindow(run.rig, run.ofs, run.camera, wo);
  EXPECT_EQ(win.stats.readings_squal, low);
  EXPECT_EQ(ekf.summary.readings_dropped, low_ekf);  // squal and saturated; none saturated
  // Off: nobody drops anything for SQUAL (the simulator's SQUAL is never below squal_min 0).
  const graph::BatchSmootherResult off =
      graph::BatchSmoother(graph::BatchSmootherOptions()).Solve(run.rig, run.ofs, run.camera);
  EXPECT_EQ(off.readings_squal, 0);
}

// A flat SQUAL (the simulator with squal_uninformative: the bursts are there, SQUAL does not
// show them) and a log without SQUAL: the relative rule drops nothing.
TEST(ModelSettings, RelativeSqualRuleDropsNothingOnAFlatOrAbsentSqual) {
  sim::SimConfig sc;
  sc.scenario = sim::Scenario::kPhase2;
  sc.seed = 3;
  sc.duration_s = 30.0;
  sc.squal_uninformative = true;
  sim::SimRun run = sim::Simulate(sc);
  graph::BatchSmootherOptions o;
  o.squal_relative = 0.5;
  o.squal_action = graph::SqualAction::kDrop;
  const graph::BatchSmootherResult flat = graph::BatchSmoother(o).Solve(run.rig, run.ofs,
                                                                        run.camera);
  // SQUAL is base (45..55) + N(0, 2): below half the median takes a 12-sigma draw.
  EXPECT_EQ(flat.readings_squal, 0);
  EXPECT_GT(flat.readings_used, 8000);
  for (OfsEpoch& e : run.ofs.epochs) {
    for (OfsReading& r : e.readings) r.squal = -1;
  }
  run.ofs.has_squal = false;
  EXPECT_EQ(graph::BatchSmoother(o).Solve(run.rig, run.ofs, run.camera).readings_squal, 0);
}

}  // namespace
}  // namespace ofsfuse
