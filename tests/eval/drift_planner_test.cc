#include "eval/drift_planner.h"

#include <cmath>

#include <gtest/gtest.h>

namespace ofsfuse::eval {
namespace {

TEST(DriftPlanner, DecimateKeepsOneFixPerInterval) {
  std::vector<CameraFix> fixes(11);
  for (int j = 0; j < 11; ++j) fixes[j].t = j * 1.0 + (j % 2 ? 0.01 : -0.01) + 0.02;
  EXPECT_EQ(DecimateFixes(fixes, 0.0).size(), 11u);
  EXPECT_EQ(DecimateFixes(fixes, 3.0), (std::vector<int>{0, 3, 6, 9}));
  EXPECT_EQ(DecimateFixes(fixes, 2.0), (std::vector<int>{0, 2, 4, 6, 8, 10}));
}

// Error = c * interval^1.5 (a power law): the log-log interpolation finds the crossing exactly.
TEST(DriftPlanner, LowestRateInterpolatesThePowerLaw) {
  std::vector<PlannerPoint> pts;
  for (double d : {8.0, 1.0, 2.0, 4.0}) {
    PlannerPoint p;
    p.interval_s = d;
    p.predicted_rms_pos_m = 1e-3 * std::pow(d, 1.5);
    pts.push_back(p);
  }
  const double target = 1e-3 * std::pow(3.0, 1.5);
  const PlannerAnswer a = LowestRate(pts, target);
  EXPECT_TRUE(a.bounded);
  EXPECT_NEAR(a.max_interval_s, 3.0, 1e-9);
  EXPECT_NEAR(a.min_rate_hz, 1.0 / 3.0, 1e-9);
  const PlannerAnswer never = LowestRate(pts, 1.0);
  EXPECT_FALSE(never.bounded);
  EXPECT_DOUBLE_EQ(never.max_interval_s, 8.0);
  EXPECT_TRUE(std::isnan(LowestRate(pts, 1e-4).min_rate_hz));
}

}  // namespace
}  // namespace ofsfuse::eval
