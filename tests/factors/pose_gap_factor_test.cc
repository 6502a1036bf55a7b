#include "factors/pose_gap_factor.h"

#include <memory>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include "factors/se2_manifold.h"

namespace ofsfuse::factors {
namespace {

TEST(PoseGapFactor, ResidualIsTheWhitenedAdditiveDifferenceWithTheYawWrapped) {
  PoseGapFactor f(2.0, 0.5);
  const double a[3] = {1.0, -1.0, kPi - 0.1};
  const double b[3] = {2.0, 1.0, -kPi + 0.1};
  double r[3];
  f(a, b, r);
  EXPECT_NEAR(r[0], 0.5, 1e-12);   // 1 m / 2 m
  EXPECT_NEAR(r[1], 1.0, 1e-12);   // 2 m / 2 m
  EXPECT_NEAR(r[2], 0.4, 1e-9);    // +0.2 rad the short way, / 0.5
  f(a, a, r);
  EXPECT_EQ(r[0], 0.0);
  EXPECT_EQ(r[1], 0.0);
  EXPECT_EQ(r[2], 0.0);
}

TEST(PoseGapFactor, JacobianMatchesNumeric) {
  Se2Manifold se2;
  for (double yaw : {0.0, 1.0, -2.0, kPi - 0.2}) {
    std::unique_ptr<ceres::CostFunction> cost(PoseGapFactor::Create(1.0, kPi));
    std::vector<const ceres::Manifold*> manifolds{&se2, &se2};
    ceres::GradientChecker checker(cost.get(), &manifolds, ceres::NumericDiffOptions());
    const double a[3] = {0.1, -0.2, yaw};
    const double b[3] = {0.4, 0.3, 0.5};
    const double* params[] = {a, b};
    ceres::GradientChecker::ProbeResults res;
    EXPECT_TRUE(checker.Probe(params, 1e-7, &res)) << res.error_log;
  }
}

}  // namespace
}  // namespace ofsfuse::factors
