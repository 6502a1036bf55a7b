// count_noise quantised (factors/ofs_quantised_count_factor.h, graph/graph_builder.h): the
// quantiser with its carried remainder, on the simulator's independent data (sim/simulator.cc
// rounds an accumulator and keeps the rest; the estimators never see its remainders).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "graph/graph_builder.h"
#include "graph/multi_robot_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "sim/simulator.h"
#include "tests/graph/nees_over_seeds.h"

namespace ofsfuse::graph {
namespace {

sim::SimRun Phase2(std::uint64_t seed, double duration_s) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.duration_s = duration_s;
  c.seed = seed;
  return sim::Simulate(c);
}

BatchSmootherOptions Quantised() {
  BatchSmootherOptions o;
  o.count_noise = CountNoise::kQuantised;
  return o;
}

// The model's premise, checked on the simulator (which the model does not read): a reading's
// error against the motion that entered the chip (drifted_counts) summed over any stretch of
// consecutive valid readings is the remainder's change, within one count; and the per-reading
// error's variance in motion is that of a difference of two uniform remainders, 2/12 (measured
// on 18 k axis readings: 0.1685; the sample mean of e^2 has sd sqrt(1/15 - 1/36) / sqrt(18 k) =
// 0.9 % relative for independent readings; asserted 2/12 +- 5 %). The simulator's accumulator
// starts at zero (and is zeroed after an empty reading), so it measures 0.5 where the model
// allows 1.
TEST(CountNoiseQuantised, SimulatorReadingErrorsTelescopeToTheRemainder) {
  const sim::SimRun run = Phase2(7, 60.0);
  double worst = 0.0, sum2 = 0.0;
  int n = 0;
  for (size_t i = 0; i < run.rig.sensors.size(); ++i) {
    Eigen::Vector2d cum = Eigen::Vector2d::Zero();
    for (size_t k = 1; k < run.ofs.epochs.size(); ++k) {
      const OfsReading& r = run.ofs.epochs[k].readings[i];
      if (!r.valid) {
        cum.setZero();
        continue;
      }
      const Eigen::Vector2d e = Eigen::Vector2d(r.dx, r.dy) - run.drifted_counts[k][i];
      cum += e;
      worst = std::max(worst, cum.cwiseAbs().maxCoeff());
      if (run.drifted_counts[k][i].cwiseAbs().minCoeff() > 0.5) {  // the remainder moves
        sum2 += e.squaredNorm();
        n += 2;
      }
    }
  }
  const double var = sum2 / n;
  std::printf("quantisation: worst |summed error| %.3f counts, per-reading variance %.4f (%d)\n",
              worst, var, n);
  EXPECT_LE(worst, 1.0);
  EXPECT_GT(n, 10000);
  EXPECT_NEAR(var, 2.0 / 12.0, 0.05 * 2.0 / 12.0);
}

// The builder's rules: one remainder state per used reading plus one where a chain starts, each
// with its N(0, 1/12) prior; a reading's remainder before is the previous reading's after; a
// dropped reading (saturated, empty) ends the chain. The tally is the white model's.
TEST(CountNoiseQuantised, BuilderChainsRemaindersAndADroppedReadingEndsTheChain) {
  const sim::SimRun run = Phase2(3, 1.0);
  const Rig& rig = run.rig;
  BatchSmootherOptions o = Quantised();
  o.bias_model = BiasModel::kNone;
  const GraphBuilder builder(rig, o, "test");
  ASSERT_TRUE(builder.quantised());
  FactorGraph g;
  std::vector<StateId> pose;
  const double zero[3] = {0.0, 0.0, 0.0};
  for (int k = 0; k < 5; ++k) pose.push_back(g.AddState(StateKind::kPose, zero, 0.01 * k));
  OfsEpoch e;
  e.readings.assign(rig.sensors.size(), OfsReading{true, 1.0, -2.0, -1});
  OfsEpoch dropped = e;
  dropped.readings[0].dx = 127.0;  // saturated
  dropped.readings[1].valid = false;  // empty
  RemainderChain chain;
  ReadingTally tally, white_tally;
  BatchSmootherOptions ow;
  ow.bias_model = BiasModel::kNone;
  const GraphBuilder white(rig, ow, "test");
  FactorGraph gw;
  for (int k = 0; k < 5; ++k) gw.AddState(StateKind::kPose, zero, 0.01 * k);
  const OfsEpoch* seq[4] = {&e, &e, &dropped, &e};
  std::vector<std::vector<FactorId>> ofs(4);
  for (int k = 0; k < 4; ++k) {
    const FactorId before = g.next_factor_id();
    builder.AddReadings(&g, *seq[k], 0.01, pose[k], pose[k + 1], nullptr, &tally, &chain);
    white.AddReadings(&gw, *seq[k], 0.01, pose[k], pose[k + 1], nullptr, &white_tally);
    for (FactorId f = before; f < g.next_factor_id(); ++f) {
      if (g.factor(f).kind == FactorKind::kOfs) ofs[k].push_back(f);
    }
  }
  EXPECT_EQ(tally.used, white_tally.used);
  EXPECT_EQ(tally.saturated, 1);
  EXPECT_EQ(tally.empty, 1);
  const int n_s = static_cast<int>(rig.sensors.size());
  ASSERT_EQ(static_cast<int>(ofs[0].size()), n_s);
  ASSERT_EQ(static_cast<int>(ofs[2].size()), n_s - 2);
  int remainders = 0, priors = 0;
  for (StateId s : g.LiveStates()) remainders += g.state(s).kind == StateKind::kCountRemainder;
  for (FactorId f : g.LiveFactors()) priors += g.factor(f).kind == FactorKind::kRemainderPrior;
  // Chains: 2 per sensor at the first reading, +1 per further reading, +2 after a drop.
  EXPECT_EQ(remainders, 2 * n_s + n_s + (n_s - 2) + (2 * 2 + (n_s - 2)));
  EXPECT_EQ(priors, remainders);
  auto u_of = [&](FactorId f, int which) {  // 0: before, 1: after
    const StateList& st = g.factor(f).states;
    return st[st.size() - 2 + which];
  };
  for (int i = 0; i < n_s; ++i) {
    EXPECT_EQ(u_of(ofs[1][i], 0), u_of(ofs[0][i], 1)) << "sensor " << i;
    const StateId u_b = u_of(ofs[1][i], 1);
    const bool broken = i < 2;
    const StateId u_a3 = u_of(ofs[3][i], 0);
    if (broken) {
      EXPECT_GT(u_a3, u_b) << "sensor " << i << ": a new chain";
    } else {
      const FactorId f2 = ofs[2][i - 2];
      EXPECT_EQ(u_of(f2, 0), u_b);
      EXPECT_EQ(u_a3, u_of(f2, 1));
    }
  }
  for (const RemainderChain::Created& c : chain.created) {
    EXPECT_EQ(g.state(c.id).kind, StateKind::kCountRemainder);
  }
  EXPECT_EQ(static_cast<int>(chain.created.size()), remainders);
}

// NEES by DESIGN's method (8 seeds of phase 2, 30 s: per epoch the mean over the seeds, band
// chi2(3M)/M two-sided), for the batch and for the window's final and published estimates, with
// count_noise quantised. The procedure of BatchSmoother.NeesIsConsistentOverSeeds and
// SlidingWindowSmoother.FinalAndPublishedNeesConsistentOverSeeds (same seeds), so the figures
// compare with the white model's there (docs/testing.md).
// The quantiser with SQUAL drops (squal_min 30: the simulator's bursts of lost tracking, which
// no bias model follows, lower the SQUAL to ~5 against ~50; docs/model_study.md "Count noise:
// the quantiser"), against the white model with the same drops, on the same 8 seeds.
// Measured (2026-12-24): quantised batch 95.1 % of epochs in band, mean 2.454; final 96.0 %,
// 2.445; published 92.9 %, 2.503 (the window's propagator, graph/epoch_propagator.h, carries the
// remainders' cross-covariance; with the white count noise it gave 28.6 %, 1.345, below the
// band). White with the same
// drops: batch 24.3 % / 1.271, final 25.5 % / 1.303 (conservative: the white model's variance
// grows with the number of readings). Without the drops the quantised model is overconfident
// (batch 37.4 %, mean 6.01): the bursts are outside it.
// Asserted: batch, final and published >= 90 % (the issue-19 target; a consistent estimator
// gives ~95 %) and their means inside the band;
// the quantised batch's position RMSE below the white one's (measured 2.403 against 2.456 mm,
// mean of the 8 seeds; deterministic seeds, so not a chance pass).
TEST(CountNoiseQuantised, NeesOverSeedsMeetsTheBandWithSqualDrops) {
  BatchSmootherOptions q = Quantised();
  q.squal_min = 30;
  BatchSmootherOptions w;
  w.squal_min = 30;
  NeesScore batch, fin, pub, wb, wf, wp;
  NeesOverSeeds(q, &batch, &fin, &pub);
  NeesOverSeeds(w, &wb, &wf, &wp);
  const double lo = NeesBandLow(), hi = NeesBandHigh();
  for (const NeesScore* s : {&batch, &fin, &pub}) {
    EXPECT_GT(s->epochs, 2000);
    EXPECT_GE(s->fraction, 0.90);
    EXPECT_GT(s->mean, lo);
    EXPECT_LT(s->mean, hi);
  }
  EXPECT_LT(batch.rmse_mm, wb.rmse_mm);
}

// The same with the relative SQUAL rule (squal_relative 0.7, drop: no SQUAL scale), with the
// scale model and with lostcount (the held-out study's candidate default, docs/model_study.md
// "Relative SQUAL"), on phase 2 and on phase 1 (30 s, 301 epochs a seed). Measured (2026-12-24),
// in band / mean:
//   phase 2 scale:     batch 99.5 % / 2.83, final 100 % / 2.77, published 60.6 % / 1.78;
//   phase 2 lostcount: batch 88.8 % / 1.99, final 90.2 % / 2.01, published 32.3 % / 1.49;
//   phase 1 (both):    batch 100 % / 2.48,  final 86.0 % / 4.10, published 58.8 % / 2.63.
// The published estimates with these drops are conservative on phase 2 (mean below the band:
// dropped readings end the remainder chains; not the issue-19 target, docs/model_study.md).
// Asserted: every mean inside the band except the phase-2 published ones, which must not be
// overconfident (below the band's top); the scale model's phase-2 batch and final >= 90 %.
TEST(CountNoiseQuantised, NeesOverSeedsWithTheRelativeSqualRule) {
  BatchSmootherOptions q = Quantised();
  q.squal_relative = 0.7;
  q.squal_action = SqualAction::kDrop;
  BatchSmootherOptions lc = q;
  lc.bias_model = BiasModel::kLostCount;
  NeesScore batch, fin, pub, lb, lf, lp, b1, f1, p1, lb1, lf1, lp1;
  NeesOverSeeds(q, &batch, &fin, &pub);
  NeesOverSeeds(lc, &lb, &lf, &lp);
  NeesOverSeeds(q, &b1, &f1, &p1, sim::Scenario::kPhase1);
  NeesOverSeeds(lc, &lb1, &lf1, &lp1, sim::Scenario::kPhase1);
  const double lo = NeesBandLow(), hi = NeesBandHigh();
  for (const NeesScore* s : {&batch, &fin, &lb, &lf, &b1, &f1, &p1, &lb1, &lf1, &lp1}) {
    EXPECT_GT(s->epochs, 300);
    EXPECT_GT(s->mean, lo);
    EXPECT_LT(s->mean, hi);
  }
  EXPECT_GE(batch.fraction, 0.90);
  EXPECT_GE(fin.fraction, 0.90);
  EXPECT_LT(pub.mean, hi);
  EXPECT_LT(lp.mean, hi);
}

// The window marginalizes each epoch's remainders with its pose: its marginalization prior
// stays the white model's plus the remainders of the epoch the prior now holds (one per sensor,
// 2 rows each), however long the run; a leaked remainder would stay tied to the prior and grow
// it with every epoch. Measured: 12 rows white, 18 quantised (3 sensors x 2).
TEST(CountNoiseQuantised, WindowMarginalizesTheRemainders) {
  const sim::SimRun run = Phase2(5, 20.0);
  auto prior_rows = [&](const BatchSmootherOptions& model, int* max_rows) {
    SlidingWindowOptions wo;
    wo.batch = model;
    SlidingWindowSmoother w(run.rig, wo);
    size_t f = 0;
    *max_rows = 0;
    for (size_t k = 0; k < run.ofs.epochs.size(); ++k) {
      w.AddEpoch(run.ofs.epochs[k]);
      for (; f < run.camera.size() && run.camera[f].t <= run.ofs.epochs[k].t; ++f) {
        w.AddFix(run.camera[f]);
      }
      if (w.SolveDue()) w.Solve();
      *max_rows = std::max(*max_rows, w.stats().prior_rows);
    }
    w.Finish();
    return w.stats().marginalized_epochs;
  };
  int white_rows = 0, quantised_rows = 0;
  const int white_marg = prior_rows(BatchSmootherOptions{}, &white_rows);
  const int quantised_marg = prior_rows(Quantised(), &quantised_rows);
  std::printf("window prior rows: white %d, quantised %d (%d epochs marginalized)\n", white_rows,
              quantised_rows, quantised_marg);
  EXPECT_EQ(quantised_marg, white_marg);
  EXPECT_GT(quantised_marg, 500);  // measured 902 of 2001 (the window holds the rest)
  EXPECT_LE(quantised_rows, white_rows + 2 * static_cast<int>(run.rig.sensors.size()));
}

// The multi-robot smoother chains each robot's remainders as the batch does: without shared
// frames its joint solve is each robot's batch smoother with the same option, and the
// covariance (second factorisation, interleaved order) has every remainder in its order.
TEST(CountNoiseQuantised, MultiRobotSmootherWithoutFramesIsEachRobotsBatchSmoother) {
  const sim::SimRun a = Phase2(2, 10.0), b = Phase2(3, 10.0);
  const std::vector<RobotInput> robots{{"a", a.rig, a.ofs, a.camera}, {"b", b.rig, b.ofs, b.camera}};
  BatchSmootherOptions o = Quantised();
  o.function_tolerance = 1e-14;  // both to their minimum, not to LM's stopping point
  o.max_iterations = 100;
  o.covariance = true;
  const MultiRobotResult joint = SolveMultiRobot(robots, {}, o);
  ASSERT_TRUE(joint.solver.usable);
  ASSERT_TRUE(joint.trajectories[0].has_cov);
  for (int r = 0; r < 2; ++r) {
    const BatchSmootherResult alone =
        BatchSmoother(o).Solve(robots[r].rig, robots[r].log, robots[r].fixes);
    ASSERT_EQ(alone.trajectory.points.size(), joint.trajectories[r].points.size());
    double worst = 0.0, worst_sd = 0.0;
    for (size_t e = 0; e < alone.trajectory.points.size(); ++e) {
      const TrajectoryPoint &pj = joint.trajectories[r].points[e], &pa = alone.trajectory.points[e];
      worst = std::max(worst, (pj.T_GB.translation() - pa.T_GB.translation()).norm());
      worst_sd = std::max(worst_sd, std::abs(std::sqrt(pj.cov(0, 0)) / std::sqrt(pa.cov(0, 0)) - 1));
    }
    std::printf("robot %d: worst position difference %.3g m, worst x sd ratio - 1 %.3g\n", r, worst,
                worst_sd);
    // Same graphs, same minimum (the white-noise twin in multi_robot_smoother_test agrees to
    // 5e-9 m); the marginals come from two factorisations of one Hessian in different orders.
    EXPECT_LT(worst, 1e-8) << "robot " << r;
    EXPECT_LT(worst_sd, 1e-6) << "robot " << r;
  }
}

}  // namespace
}  // namespace ofsfuse::graph
