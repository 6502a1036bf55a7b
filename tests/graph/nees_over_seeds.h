// NEES over seeds by DESIGN's method for the batch smoother and the sliding window (final and
// published estimates) with one model: 8 seeds of a 30 s phase-2 run (seeds 101-108, 0.2 Hz
// fixes), per epoch the mean over the seeds from each seed's first fix on, the two-sided 95 %
// band of chi2(3 x 8) / 8. Shared by the window's consistency test and the count-noise tests.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <utility>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {

inline constexpr int kNeesSeeds = 8;
inline double NeesBandLow() { return eval::ChiSquareQuantile(0.025, 3 * kNeesSeeds) / kNeesSeeds; }
inline double NeesBandHigh() { return eval::ChiSquareQuantile(0.975, 3 * kNeesSeeds) / kNeesSeeds; }

struct NeesScore {
  double fraction = 0.0, mean = 0.0;
  int epochs = 0;
  double rmse_mm = 0.0;  // position RMSE against the truth, mean over the seeds
};

inline NeesScore Score(const std::vector<double>& sum, const std::vector<int>& cnt, int seeds, double lo,
                double hi) {
  NeesScore s;
  int inside = 0;
  for (size_t k = 0; k < sum.size(); ++k) {
    if (cnt[k] != seeds) continue;  // every seed past its first fix
    const double v = sum[k] / seeds;
    inside += v >= lo && v <= hi;
    s.mean += v;
    ++s.epochs;
  }
  s.mean /= std::max(s.epochs, 1);
  s.fraction = static_cast<double>(inside) / std::max(s.epochs, 1);
  return s;
}

// scenario: phase 2 (the default) or phase 1 (30 s of its steps at 10 Hz, 301 epochs a seed).
inline void NeesOverSeeds(const BatchSmootherOptions& model, NeesScore* batch, NeesScore* fin,
                          NeesScore* pub, sim::Scenario scenario = sim::Scenario::kPhase2) {
  constexpr int kSeeds = kNeesSeeds;
  const double lo = NeesBandLow(), hi = NeesBandHigh();
  std::vector<double> nees_final, nees_pub, nees_batch;
  std::vector<int> n_final, n_pub, n_batch;
  double rmse_batch = 0.0;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    sim::SimConfig c;
    c.scenario = scenario;
    c.duration_s = 30.0;
    c.seed = 100 + seed;
    const sim::SimRun run = sim::Simulate(c);
    const size_t n = run.truth.points.size();
    if (nees_final.empty()) {
      for (auto* v : {&nees_final, &nees_pub, &nees_batch}) v->assign(n, 0.0);
      for (auto* v : {&n_final, &n_pub, &n_batch}) v->assign(n, 0);
    }
    ASSERT_EQ(nees_final.size(), n);
    auto nees_at = [&](const TrajectoryPoint& p, size_t k) {
      const SE2d& T = run.truth.points[k].T_GB;
      const Eigen::Vector3d e(p.T_GB.x() - T.x(), p.T_GB.y() - T.y(),
                              WrapAngle(p.T_GB.yaw() - T.yaw()));
      return e.dot(p.cov.ldlt().solve(e));
    };
    auto index_of = [&](double t) {
      const auto it = std::lower_bound(
          run.truth.points.begin(), run.truth.points.end(), t - 1e-9,
          [](const TrajectoryPoint& p, double v) { return p.t < v; });
      return static_cast<size_t>(it - run.truth.points.begin());
    };
    auto add = [&](const TrajectoryPoint& p, std::vector<double>* sum, std::vector<int>* cnt) {
      const size_t k = index_of(p.t);
      if (k >= n || std::abs(run.truth.points[k].t - p.t) > 1e-9) return;
      if (p.t < run.camera.front().t) return;
      (*sum)[k] += nees_at(p, k);
      ++(*cnt)[k];
    };
    BatchSmootherOptions bo = model;
    bo.covariance = true;
    const BatchSmootherResult b = BatchSmoother(bo).Solve(run.rig, run.ofs, run.camera);
    ASSERT_TRUE(b.covariance_ok);
    for (const TrajectoryPoint& p : b.trajectory.points) add(p, &nees_batch, &n_batch);
    rmse_batch += 1e3 * eval::Evaluate(run.truth, b.trajectory).rmse_pos_m / kSeeds;
    SlidingWindowOptions wo;
    wo.batch = model;
    SlidingWindowSmoother w(run.rig, wo);
    size_t f = 0;
    for (size_t k = 0; k < n; ++k) {
      const TrajectoryPoint published = w.AddEpoch(run.ofs.epochs[k]);
      for (; f < run.camera.size() && run.camera[f].t <= run.ofs.epochs[k].t; ++f) {
        w.AddFix(run.camera[f]);
      }
      if (w.SolveDue()) w.Solve();
      if (f > 0) {
        nees_pub[k] += nees_at(published, k);
        ++n_pub[k];
      }
      for (const TrajectoryPoint& p : w.TakeFinal()) add(p, &nees_final, &n_final);
    }
    w.Finish();
    for (const TrajectoryPoint& p : w.TakeFinal()) add(p, &nees_final, &n_final);
  }
  *batch = Score(nees_batch, n_batch, kSeeds, lo, hi);
  batch->rmse_mm = rmse_batch;
  *fin = Score(nees_final, n_final, kSeeds, lo, hi);
  *pub = Score(nees_pub, n_pub, kSeeds, lo, hi);
  std::printf("band [%.3f, %.3f]\n", lo, hi);
  for (auto [what, s] : {std::pair{"batch", *batch}, {"final", *fin}, {"published", *pub}}) {
    std::printf("%s NEES over %d seeds: %.1f %% of %d epochs in band, mean %.3f\n", what, kSeeds,
                100 * s.fraction, s.epochs, s.mean);
  }
  std::printf("batch position RMSE, mean over the seeds: %.3f mm\n", batch->rmse_mm);
}

}  // namespace ofsfuse::graph
