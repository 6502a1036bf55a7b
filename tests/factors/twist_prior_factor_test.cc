#include "factors/twist_prior_factor.h"

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

namespace ofsfuse::factors {
namespace {

TEST(TwistPriorFactor, ResidualOfHandComputedCase) {
  TwistPriorFactor f(0.5, 2.0);
  const double v[3] = {0.1, -0.25, 1.0};
  const double* p[] = {v};
  double r[3];
  ASSERT_TRUE(f.Evaluate(p, r, nullptr));
  EXPECT_NEAR(r[0], 0.2, 1e-12);
  EXPECT_NEAR(r[1], -0.5, 1e-12);
  EXPECT_NEAR(r[2], 0.5, 1e-12);
}

TEST(TwistPriorFactor, JacobianMatchesNumeric) {
  TwistPriorFactor f(0.5, 2.0);
  const std::vector<const ceres::Manifold*>* none = nullptr;
  ceres::GradientChecker checker(&f, none, ceres::NumericDiffOptions());
  const double v[3] = {0.1, -0.25, 1.0};
  const double* params[] = {v};
  ceres::GradientChecker::ProbeResults res;
  EXPECT_TRUE(checker.Probe(params, 1e-8, &res)) << res.error_log;
}

// Alone, the prior's minimum is v = 0 and its covariance is diag(sigma^2): the solve returns 0
// from anywhere, and the Hessian J^T J is the inverse of diag(0.25, 0.25, 4).
TEST(TwistPriorFactor, TinySolveReturnsZeroWithThePriorCovariance) {
  double v[3] = {0.3, -0.7, 2.0};
  ceres::Problem problem;
  problem.AddResidualBlock(new TwistPriorFactor(0.5, 2.0), nullptr, v);
  ceres::Solver::Options o;
  ceres::Solver::Summary sum;
  ceres::Solve(o, &problem, &sum);
  for (double x : v) EXPECT_NEAR(x, 0.0, 1e-12);
  ceres::Covariance::Options co;
  ceres::Covariance cov(co);
  std::vector<std::pair<const double*, const double*>> blocks{{v, v}};
  ASSERT_TRUE(cov.Compute(blocks, &problem));
  double c[9];
  cov.GetCovarianceBlock(v, v, c);
  EXPECT_NEAR(c[0], 0.25, 1e-12);
  EXPECT_NEAR(c[4], 0.25, 1e-12);
  EXPECT_NEAR(c[8], 4.0, 1e-12);
}

}  // namespace
}  // namespace ofsfuse::factors
