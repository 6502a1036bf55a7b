// The EKF's count gate (EkfOptions::count_gate_chi2, docs/model_study.md "The EKF's gate"): with
// fixes as sparse as the drift tool's held-out folds make them, the filter must use every good
// fix. The case: phase 1 seed 7 (sim/, independent of the EKF's model), the training fixes of
// each of the 5 interleaved folds with a guard of 1.5 median fix spacings (as `ofsfuse drift`
// and bench_model_study): 8-10 fixes in 111 s, up to 29 s apart. Without the count gate, a
// lost-count burst on sensor 0 (t = 18.2-18.7 s: SQUAL 5, half the counts) went into that
// sensor's scale; the counts coming back were then explained along the direction the counts
// cannot see (every scale -0.6, the twist x 2.3): 200 mm of drift before the next fix, 3 and 5
// of 8 good fixes gated in folds 0 and 1, a re-initialisation, 87 mm and 16.6 m RMSE.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "baseline/ekf.h"
#include "eval/metrics.h"
#include "sim/simulator.h"

namespace ofsfuse::baseline {
namespace {

struct Fold {
  std::vector<CameraFix> train;
};

// The training fixes of the 5 interleaved folds (fix j in fold j % 5; a training fix farther
// than guard from every fix of the fold), the fixes inside the OFS span.
std::vector<Fold> Folds(const sim::SimRun& run) {
  std::vector<CameraFix> fixes;
  for (const CameraFix& f : run.camera) {
    if (f.t >= run.ofs.epochs.front().t && f.t <= run.ofs.epochs.back().t) fixes.push_back(f);
  }
  std::vector<double> d;
  for (size_t j = 1; j < fixes.size(); ++j) d.push_back(fixes[j].t - fixes[j - 1].t);
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  const double guard = 1.5 * d[d.size() / 2];
  std::vector<Fold> folds(5);
  for (int f = 0; f < 5; ++f) {
    for (size_t j = 0; j < fixes.size(); ++j) {
      if (static_cast<int>(j % 5) == f) continue;
      double dmin = 1e9;
      for (size_t i = f; i < fixes.size(); i += 5) dmin = std::min(dmin, std::abs(fixes[i].t - fixes[j].t));
      if (dmin > guard) folds[f].train.push_back(fixes[j]);
    }
  }
  return folds;
}

sim::SimRun Phase1Seed7() {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase1;
  c.seed = 7;
  return sim::Simulate(c);
}

// Every good fix is used (the simulator made no outlier here), no restart, and the RMSE against
// the truth stays at the level of the full run's EKF+RTS. Measured per fold: 1.18, 2.29, 2.86,
// 2.77, 1.21 mm (the full run: 1.56 mm); bound 2x the worst fold, 6 mm. What the bound must
// catch: 87 mm and 16.6 m without the count gate (checked below, so the case stays the case).
TEST(EkfCountGate, SparseFixesOfTheHeldOutFoldsAreAllUsed) {
  const sim::SimRun run = Phase1Seed7();
  const std::vector<Fold> folds = Folds(run);
  int without_gate_gated = 0;
  for (size_t f = 0; f < folds.size(); ++f) {
    ASSERT_GE(folds[f].train.size(), 8u);
    EkfOptions o;
    o.rts = true;
    const EkfResult r = RunEkf(run.rig, run.ofs, folds[f].train, o);
    const double rmse = eval::Evaluate(run.truth, r.best()).rmse_pos_m;
    std::printf("fold %zu: %zu fixes, %d gated, %d readings count-gated, RMSE %.2f mm\n", f,
                folds[f].train.size(), r.summary.fixes_gated, r.summary.readings_gated,
                1e3 * rmse);
    EXPECT_EQ(r.summary.fixes_gated, 0) << "fold " << f;
    EXPECT_EQ(r.summary.reinitialisations, 0) << "fold " << f;
    EXPECT_EQ(r.summary.fixes_used, static_cast<int>(folds[f].train.size())) << "fold " << f;
    EXPECT_LT(rmse, 6e-3) << "fold " << f;
    // What the gate leaves out is little: measured 22-23 readings of ~3300 per fold (sensor 0's
    // burst at t = 18.2-18.7 s and the simulator's other bursts). Bound 2 %: the share of
    // readings inside a burst (0.5 per metre per sensor plus 0.3 per radian, mean 0.15 s; a few
    // metres and radians in this run: ~1 %) plus the gate's false alarms (3.4e-4).
    EXPECT_GT(r.summary.readings_gated, 0) << "fold " << f;
    EXPECT_LT(r.summary.readings_gated, 0.02 * r.summary.readings_used) << "fold " << f;
    o.count_gate_chi2 = 0.0;
    without_gate_gated += RunEkf(run.rig, run.ofs, folds[f].train, o).summary.fixes_gated;
  }
  // The bug this test holds: without the count gate good fixes are gated. How many depends on
  // where the diverging filter drifts, which the floating-point details of a build change:
  // measured 8 (folds 0 and 1) with gcc -O2, 5 in the gcc ASan build. Asserted: at least 3.
  EXPECT_GE(without_gate_gated, 3);
}

}  // namespace
}  // namespace ofsfuse::baseline
