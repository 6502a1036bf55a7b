// SimConfig::drift_strength and the drift truth (SimRun::exact_counts, drifted_counts).
#include <cmath>

#include <gtest/gtest.h>

#include "core/error.h"
#include "sim/simulator.h"

namespace ofsfuse::sim {
namespace {

SimConfig Short(Drift drift, double strength) {
  SimConfig c;
  c.scenario = Scenario::kPhase2;
  c.seed = 3;
  c.duration_s = 10.0;
  c.ofs_rate_hz = 25.0;
  c.drift = drift;
  c.drift_strength = strength;
  return c;
}

// The gained/lost motion per reading, drifted - exact, summed over the run per sensor and axis.
Eigen::MatrixXd DriftSum(const SimRun& run) {
  Eigen::MatrixXd s = Eigen::MatrixXd::Zero(run.rig.sensors.size(), 2);
  for (size_t k = 0; k < run.exact_counts.size(); ++k) {
    for (size_t i = 0; i < run.rig.sensors.size(); ++i) {
      s.row(i) += (run.drifted_counts[k][i] - run.exact_counts[k][i]).transpose();
    }
  }
  return s;
}

// Strength 1 is the default run exactly (the same random draws, the same counts); the additive
// and scale drifts are linear in their parameters, so strength k scales the realised drift of
// every reading by k exactly (the motion and the draws do not change with the strength).
TEST(DriftStrength, ScalesAdditiveAndScaleDriftLinearly) {
  for (Drift d : {Drift::kAdditive, Drift::kScale}) {
    SimConfig def = Short(d, 1.0);
    const SimRun a = Simulate(def), b = Simulate(Short(d, 4.0));
    ASSERT_EQ(a.exact_counts.size(), a.ofs.epochs.size());
    const Eigen::MatrixXd sa = DriftSum(a), sb = DriftSum(b);
    EXPECT_GT(sa.cwiseAbs().maxCoeff(), 1.0);  // the drift is there (counts over 10 s)
    EXPECT_LT((sb - 4.0 * sa).cwiseAbs().maxCoeff(), 1e-9 * (1.0 + sb.cwiseAbs().maxCoeff()));
    for (size_t k = 0; k < a.exact_counts.size(); ++k) {
      for (size_t i = 0; i < a.rig.sensors.size(); ++i) {
        ASSERT_EQ(a.exact_counts[k][i], b.exact_counts[k][i]);  // same motion
      }
    }
  }
}

// Lost counts are one-sided (the drifted increment is never longer than the exact one along
// it) and a stronger loss loses more motion on every sensor.
TEST(DriftStrength, LostCountsAreOneSidedAndGrowWithStrength) {
  const SimRun a = Simulate(Short(Drift::kLostCount, 1.0));
  const SimRun b = Simulate(Short(Drift::kLostCount, 3.0));
  for (size_t i = 0; i < a.rig.sensors.size(); ++i) {
    double lost_a = 0, lost_b = 0;
    for (size_t k = 1; k < a.exact_counts.size(); ++k) {
      const Eigen::Vector2d &e = a.exact_counts[k][i], &da = a.drifted_counts[k][i],
                            &db = b.drifted_counts[k][i];
      for (int ax = 0; ax < 2; ++ax) {
        EXPECT_LE(std::abs(da[ax]), std::abs(e[ax]) + 1e-12);
        EXPECT_GE(da[ax] * e[ax], 0.0);
      }
      lost_a += e.norm() - da.norm();
      lost_b += e.norm() - db.norm();
    }
    EXPECT_GT(lost_a, 0.0);
    EXPECT_GT(lost_b, 1.5 * lost_a) << "sensor " << i;
  }
}

TEST(DriftStrength, NegativeIsBadInput) {
  EXPECT_THROW(Simulate(Short(Drift::kAdditive, -1.0)), InputError);
  EXPECT_THROW(Simulate(Short(Drift::kAdditive, NAN)), InputError);
}

}  // namespace
}  // namespace ofsfuse::sim
