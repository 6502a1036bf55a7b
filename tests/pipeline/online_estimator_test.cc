#include "pipeline/online_estimator.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

#include "core/error.h"
#include "sim/simulator.h"

namespace ofsfuse::pipeline {
namespace {

struct Output {
  Trajectory published, final;
  int solves = 0;
  size_t reports = 0;  // solves(): the window solves and Finish's
};

// Feeds a simulated run as `ofsfuse online` does (fixes once the OFS stream passes them).
// sync_every > 0 (asynchronous only): wait for the worker every sync_every epochs, so a
// solution reaches the publisher at most sync_every epochs after its epoch.
Output Feed(const sim::SimRun& run, const graph::SlidingWindowOptions& options, bool async,
            int sync_every) {
  OnlineEstimator est(run.rig, options, async);
  Output out;
  size_t next_fix = 0;
  int k = 0;
  for (const OfsEpoch& e : run.ofs.epochs) {
    while (next_fix < run.camera.size() && run.camera[next_fix].t <= e.t) {
      est.AddFix(run.camera[next_fix++]);
    }
    out.published.points.push_back(est.AddEpoch(e));
    est.AfterPublish();
    if (async && sync_every > 0 && ++k % sync_every == 0) est.WaitIdle();
    for (const TrajectoryPoint& p : est.TakeFinal()) out.final.points.push_back(p);
  }
  est.Finish();
  for (const TrajectoryPoint& p : est.TakeFinal()) out.final.points.push_back(p);
  out.solves = est.stats().solves;
  out.reports = est.solves().size();
  return out;
}

// A run whose solve number fail_at throws (through the test hook). given: the epochs given
// until the failure was reported; error: SolverError's message.
struct FailedRun {
  Output out;
  size_t given = 0;
  std::string error;
  size_t solves = 0;      // reports in solves()
  bool rethrows = false;  // later calls throw SolverError again
};

// Feeds as Feed() does; wait (asynchronous only): WaitIdle after every epoch, so the failure
// is reported at the epoch whose solve failed, as in the synchronous mode.
FailedRun FeedFailing(const sim::SimRun& run, const graph::SlidingWindowOptions& options,
                      bool async, bool wait, int fail_at, bool throw_int = false) {
  OnlineEstimator est(run.rig, options, async, [fail_at, throw_int](int solve_index) {
    if (solve_index != fail_at) return;
    if (throw_int) throw 42;
    throw std::runtime_error("injected fault in solve " + std::to_string(solve_index));
  });
  FailedRun r;
  size_t next_fix = 0;
  try {
    for (const OfsEpoch& e : run.ofs.epochs) {
      while (next_fix < run.camera.size() && run.camera[next_fix].t <= e.t) {
        est.AddFix(run.camera[next_fix++]);
      }
      ++r.given;
      r.out.published.points.push_back(est.AddEpoch(e));
      est.AfterPublish();
      if (async && wait) est.WaitIdle();
      for (const TrajectoryPoint& p : est.TakeFinal()) r.out.final.points.push_back(p);
    }
    est.Finish();
  } catch (const SolverError& ex) {
    r.error = ex.what();
  }
  for (const TrajectoryPoint& p : est.TakeFinal()) r.out.final.points.push_back(p);
  r.solves = est.solves().size();
  if (!r.error.empty()) {
    int thrown = 0;
    try {
      est.AfterPublish();
    } catch (const SolverError&) {
      ++thrown;
    }
    try {
      est.Finish();
    } catch (const SolverError&) {
      ++thrown;
    }
    r.rethrows = thrown == 2;
  }
  return r;
}

// The published and final points are the first epochs of the run, in order, once each.
void ExpectPrefix(const Trajectory& traj, const sim::SimRun& run, size_t n) {
  ASSERT_EQ(traj.points.size(), n);
  for (size_t k = 0; k < n; ++k) ASSERT_EQ(traj.points[k].t, run.ofs.epochs[k].t) << k;
}

// The epoch that delivers the first fix. That fix moves the dead-reckoned start rigidly onto
// the camera frame (SlidingWindowSmoother::AlignToFirstFix) at once in the synchronous mode and
// with the first solution in the asynchronous one: a start-up transient, left out below.
size_t FirstFixEpoch(const sim::SimRun& run) {
  size_t k = 0;
  while (k < run.ofs.epochs.size() && run.ofs.epochs[k].t < run.camera.front().t) ++k;
  return k;
}

double Rmse(const Trajectory& est, const Trajectory& truth, size_t from) {
  double s = 0.0;
  for (size_t k = from; k < est.points.size(); ++k) {
    s += (est.points[k].T_GB.translation() - truth.points[k].T_GB.translation()).squaredNorm();
  }
  return std::sqrt(s / (est.points.size() - from));
}

sim::SimRun Sim(std::uint64_t seed) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.duration_s = 40.0;
  c.seed = seed;
  return sim::Simulate(c);
}

graph::SlidingWindowOptions Options() {
  graph::SlidingWindowOptions o;
  o.window_s = 5.0;
  return o;
}

// The worker sees the same sequence of epochs and fixes as the synchronous mode, so the final
// estimates are the same numbers; every epoch is published exactly once, in order, whatever
// the worker's lag (here unpaced: the publisher runs far ahead of the solves).
TEST(OnlineEstimator, AsyncPublishesEveryEpochOnceAndFinalEqualsSync) {
  const sim::SimRun run = Sim(1);
  const Output sync = Feed(run, Options(), false, 0);
  const Output async = Feed(run, Options(), true, 0);
  ASSERT_EQ(async.published.points.size(), run.ofs.epochs.size());
  for (size_t k = 0; k < run.ofs.epochs.size(); ++k) {
    ASSERT_EQ(async.published.points[k].t, run.ofs.epochs[k].t) << k;
  }
  ASSERT_EQ(async.final.points.size(), sync.final.points.size());
  ASSERT_EQ(async.final.points.size(), run.ofs.epochs.size());
  double max_xy = 0.0, max_yaw = 0.0;
  for (size_t k = 0; k < sync.final.points.size(); ++k) {
    const TrajectoryPoint& a = async.final.points[k];
    const TrajectoryPoint& b = sync.final.points[k];
    ASSERT_EQ(a.t, b.t);
    max_xy = std::max(max_xy, (a.T_GB.translation() - b.T_GB.translation()).norm());
    max_yaw = std::max(max_yaw, std::abs(WrapAngle(a.T_GB.yaw() - b.T_GB.yaw())));
  }
  // Equal up to summation order (sets keyed by pointers order the marginalized factors).
  EXPECT_LT(max_xy, 1e-9);
  EXPECT_LT(max_yaw, 1e-9);
  EXPECT_EQ(async.solves, sync.solves);
}

// With the worker drained after every epoch a solution reaches the publisher one epoch after
// its solve, as in the synchronous mode: re-propagating from it then gives the synchronous
// published poses and covariances (after the first fix's alignment, see FirstFixEpoch).
TEST(OnlineEstimator, AsyncWithImmediateHandOverPublishesTheSyncPoses) {
  const sim::SimRun run = Sim(2);
  const Output sync = Feed(run, Options(), false, 0);
  const Output async = Feed(run, Options(), true, 1);
  ASSERT_EQ(async.published.points.size(), sync.published.points.size());
  double max_xy = 0.0, max_cov = 0.0;
  for (size_t k = 0; k < sync.published.points.size(); ++k) {
    if (k <= FirstFixEpoch(run)) continue;
    const TrajectoryPoint& a = async.published.points[k];
    const TrajectoryPoint& b = sync.published.points[k];
    max_xy = std::max(max_xy, (a.T_GB.translation() - b.T_GB.translation()).norm());
    max_cov = std::max(max_cov, (a.cov - b.cov).cwiseAbs().maxCoeff() / b.cov.norm());
  }
  EXPECT_LT(max_xy, 1e-9);
  EXPECT_LT(max_cov, 1e-9);
}

// Solutions 0.25 s late (25 epochs at 100 Hz, far more than a solve takes): the published
// accuracy stays at the synchronous level on every seed (the re-propagation from the solved
// epoch recovers what the lag cost) and far better than no solves at all.
TEST(OnlineEstimator, AsyncWithLateSolutionsKeepsThePublishedAccuracy) {
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    const sim::SimRun run = Sim(seed);
    const Output sync = Feed(run, Options(), false, 0);
    const Output async = Feed(run, Options(), true, 25);
    const size_t from = FirstFixEpoch(run) + 100;  // 1 s after the first fix
    const double a = Rmse(async.published, run.truth, from);
    const double b = Rmse(sync.published, run.truth, from);
    EXPECT_LT(a, 1.2 * b + 1e-4) << "seed " << seed << " async " << a << " sync " << b;
  }
}

TEST(OnlineEstimator, AsyncRejectsTimeGoingBackwardsUnchanged) {
  const sim::SimRun run = Sim(1);
  OnlineEstimator est(run.rig, Options(), true);
  est.AddEpoch(run.ofs.epochs[0]);
  est.AddEpoch(run.ofs.epochs[1]);
  EXPECT_THROW(est.AddEpoch(run.ofs.epochs[0]), InputError);
  EXPECT_NO_THROW(est.AddEpoch(run.ofs.epochs[2]));
  est.Finish();
  EXPECT_EQ(est.stats().epochs, 3);
  EXPECT_EQ(est.TakeFinal().size(), 3u);
}

// A solve that throws (here the 13th, once the first epochs have left the window) ends the run
// with SolverError naming the cause, synchronously and on the worker (no std::terminate): every
// epoch given before it was published, the final estimates produced before it are kept, no
// solve runs after it, and every later call reports it again. With the worker drained after
// each epoch, the failure is reported at the same epoch as in the synchronous mode, with the
// same final estimates.
TEST(OnlineEstimator, SolverFailureIsReportedAndKeepsEveryEpochBeforeIt) {
  const sim::SimRun run = Sim(1);
  const int fail_at = 12;
  const FailedRun sync = FeedFailing(run, Options(), false, false, fail_at);
  const FailedRun async = FeedFailing(run, Options(), true, true, fail_at);
  const FailedRun unpaced = FeedFailing(run, Options(), true, false, fail_at);
  for (const FailedRun* r : {&sync, &async, &unpaced}) {
    EXPECT_EQ(r->error, "injected fault in solve 12");
    EXPECT_TRUE(r->rethrows);
    EXPECT_EQ(r->solves, static_cast<size_t>(fail_at));
    ExpectPrefix(r->out.published, run, r->given);
    ExpectPrefix(r->out.final, run, r->out.final.points.size());
    EXPECT_LT(r->out.final.points.size(), r->given);
  }
  EXPECT_LT(sync.given, run.ofs.epochs.size());  // input stopped at the failure
  EXPECT_GT(sync.out.final.points.size(), 0u);
  EXPECT_EQ(async.given, sync.given);
  EXPECT_EQ(async.out.final.points.size(), sync.out.final.points.size());
}

// The final solve (Finish) fails: every epoch was published, Finish throws, the estimates that
// left the window before it are kept. An exception that is no std::exception is reported too.
TEST(OnlineEstimator, FailureInTheFinalSolveOrWithoutAMessageIsReported) {
  const sim::SimRun run = Sim(2);
  for (const bool async : {false, true}) {
    const int last = static_cast<int>(Feed(run, Options(), async, 0).reports) - 1;  // Finish's
    const FailedRun r = FeedFailing(run, Options(), async, false, last);
    EXPECT_EQ(r.error, "injected fault in solve " + std::to_string(last)) << async;
    ExpectPrefix(r.out.published, run, run.ofs.epochs.size());
    ExpectPrefix(r.out.final, run, r.out.final.points.size());
    EXPECT_LT(r.out.final.points.size(), run.ofs.epochs.size());

    const FailedRun n = FeedFailing(run, Options(), async, true, 1, /*throw_int=*/true);
    EXPECT_EQ(n.error, "unknown exception (not a std::exception)") << async;
    ExpectPrefix(n.out.published, run, n.given);
  }
}

}  // namespace
}  // namespace ofsfuse::pipeline
