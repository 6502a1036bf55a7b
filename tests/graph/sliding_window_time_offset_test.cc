// The camera clock offset td in the sliding-window smoother (issue 14 item 4): one constant state
// with the batch's prior, carried through the marginalization, on the simulator's independent
// data (sim/ draws each fix from the true motion at t + td and stamps it t).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

sim::SimRun OneHzPhase2(std::uint64_t seed, double td) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = seed;
  c.duration_s = 120.0;
  c.camera_rate_hz = 1.0;
  c.camera_time_offset_s = td;
  return sim::Simulate(c);
}

struct Online {
  Trajectory final;
  OnlineStats stats;
};

// The stream as `ofsfuse online` replays a file: each fix once the OFS stream has reached it.
Online RunWindow(const sim::SimRun& run, bool estimate) {
  SlidingWindowOptions o;
  o.batch.estimate_time_offset = estimate;
  SlidingWindowSmoother s(run.rig, o);
  Online out;
  out.final.has_cov = out.final.has_vel = true;
  size_t next = 0;
  for (const OfsEpoch& e : run.ofs.epochs) {
    s.AddEpoch(e);
    while (next < run.camera.size() && run.camera[next].t <= e.t) s.AddFix(run.camera[next++]);
    if (s.SolveDue()) s.Solve();
    for (const TrajectoryPoint& p : s.TakeFinal()) out.final.points.push_back(p);
  }
  while (next < run.camera.size()) s.AddFix(run.camera[next++]);
  s.Finish();
  for (const TrajectoryPoint& p : s.TakeFinal()) out.final.points.push_back(p);
  out.stats = s.stats();
  return out;
}

double RmseMm(const sim::SimRun& run, const Trajectory& t) {
  return 1e3 * eval::Evaluate(run.truth, t).rmse_pos_m;
}

// A 50 ms late stamp on a 120 s phase-2 run with 1 Hz fixes, 10 s window. Bounds as the batch's
// (tests/graph/time_offset_test.cc): the estimate within 3 of its sds of the truth (the issue's
// 3 ms is below what the data allow: the batch's sd is 4.3 ms here), the final RMSE within +10 %
// of the window without offset and without the state, and ignoring the offset must cost. Window
// against batch on td: within one batch sd (the window's td is the same state with the
// information of the fixes it marginalized kept in its prior, linearised at first estimates).
// Measured: seed 1 window -46.96 +- 4.19 ms, batch -48.60 +- 4.26, RMSE 1.52 mm (no offset
// 1.53, ignored 2.89); seed 2 -52.45 +- 4.33 vs -54.87 +- 4.30, 1.62 mm (1.51, 3.17).
TEST(WindowTimeOffset, FiftyMillisecondsRecoveredAndAgreesWithTheBatch) {
  for (std::uint64_t seed : {1, 2}) {
    const sim::SimRun shifted_run = OneHzPhase2(seed, -0.05);
    const Online shifted = RunWindow(shifted_run, true);
    const Online ignored = RunWindow(shifted_run, false);
    const sim::SimRun clean_run = OneHzPhase2(seed, 0.0);
    const Online clean = RunWindow(clean_run, false);
    BatchSmootherOptions bo;
    bo.estimate_time_offset = true;
    const BatchSmootherResult batch =
        BatchSmoother(bo).Solve(shifted_run.rig, shifted_run.ofs, shifted_run.camera);
    ASSERT_TRUE(shifted.stats.time_offset_estimated);
    const double td = shifted.stats.time_offset_s, sd = shifted.stats.time_offset_sd_s;
    const double rmse = RmseMm(shifted_run, shifted.final);
    std::printf(
        "seed %d: window td %.2f +- %.2f ms, batch %.2f +- %.2f ms; RMSE %.2f mm (no "
        "offset %.2f, offset ignored %.2f)\n",
        static_cast<int>(seed), 1e3 * td, 1e3 * sd, 1e3 * batch.time_offset_s,
        1e3 * batch.time_offset_sd_s, rmse, RmseMm(clean_run, clean.final),
        RmseMm(shifted_run, ignored.final));
    EXPECT_EQ(shifted.final.points.size(), shifted_run.ofs.epochs.size());
    EXPECT_GT(shifted.stats.marginalized_epochs, 10000);  // td carried through the window
    EXPECT_LT(std::abs(td + 0.05), 3.0 * sd) << "seed " << seed;
    EXPECT_LT(sd, 0.5 * bo.time_offset_sigma_s) << "seed " << seed;
    EXPECT_LT(std::abs(td - batch.time_offset_s), batch.time_offset_sd_s) << "seed " << seed;
    EXPECT_LT(rmse, 1.10 * RmseMm(clean_run, clean.final)) << "seed " << seed;
    EXPECT_GT(RmseMm(shifted_run, ignored.final), 1.2 * rmse) << "seed " << seed;
  }
}

// No offset: the estimate is noise around 0, within 2 sds on all but at most one of 6 seeds
// (P(more) = 3 % for a consistent sd). Measured z: 0.64, 0.11, -1.10, -0.01, 1.82, -0.75 (sd
// 3.6-4.4 ms).
TEST(WindowTimeOffset, ZeroOffsetEstimatedAsNoise) {
  int beyond = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const Online with = RunWindow(OneHzPhase2(seed, 0.0), true);
    const double z = with.stats.time_offset_s / with.stats.time_offset_sd_s;
    std::printf("seed %d: window td %.2f +- %.2f ms (z %.2f)\n", static_cast<int>(seed),
                1e3 * with.stats.time_offset_s, 1e3 * with.stats.time_offset_sd_s, z);
    if (std::abs(z) > 2.0) ++beyond;
  }
  EXPECT_LE(beyond, 1);
}

}  // namespace
}  // namespace ofsfuse::graph
