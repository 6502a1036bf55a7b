#include "factors/bias_prior_factor.h"

#include <memory>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

namespace ofsfuse::factors {
namespace {

// Direct measurement (z, -z) of a 2-vector node, sd 1/w.
struct Meas {
  double z, w;
  template <typename T>
  bool operator()(const T* u, T* r) const {
    r[0] = (u[0] - T(z)) * T(w);
    r[1] = (u[1] + T(z)) * T(w);
    return true;
  }
};

TEST(BiasPriorFactor, ResidualIsBiasOverSigma) {
  BiasPriorFactorN<2> f(50.0);
  const double b[2] = {25.0, -100.0};
  double r[2];
  f(b, r);
  EXPECT_DOUBLE_EQ(r[0], 0.5);
  EXPECT_DOUBLE_EQ(r[1], -2.0);
  // Size 1 (the turn loss): one residual, the block's size 1.
  std::unique_ptr<ceres::CostFunction> one(BiasPriorFactor::Create(0.5, 1));
  ASSERT_EQ(one->num_residuals(), 1);
  ASSERT_EQ(one->parameter_block_sizes(), std::vector<int32_t>{1});
  const double k[1] = {0.2};
  const double* p[] = {k};
  ASSERT_TRUE(one->Evaluate(p, r, nullptr));
  EXPECT_DOUBLE_EQ(r[0], 0.4);
}

TEST(BiasPriorFactor, JacobianMatchesNumeric) {
  std::unique_ptr<ceres::CostFunction> cost(BiasPriorFactor::Create(0.2));
  const std::vector<const ceres::Manifold*>* no_manifolds = nullptr;
  ceres::GradientChecker checker(cost.get(), no_manifolds, ceres::NumericDiffOptions());
  const double s[2] = {0.03, -0.01};
  const double* params[] = {s};
  ceres::GradientChecker::ProbeResults res;
  EXPECT_TRUE(checker.Probe(params, 1e-8, &res)) << res.error_log;
}

// Prior (sigma p) plus one measurement z (sd m): the posterior mean is z p^2 / (p^2 + m^2).
TEST(BiasPriorFactor, TinySolveShrinksTowardZero) {
  const double p = 2.0, m = 1.0, z = 5.0;
  double b[2] = {0.0, 0.0};
  ceres::Problem problem;
  problem.AddResidualBlock(BiasPriorFactor::Create(p), nullptr, b);
  problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Meas, 2, 2>(new Meas{z, 1.0 / m}),
                           nullptr, b);
  ceres::Solver::Options opt;
  opt.function_tolerance = opt.parameter_tolerance = opt.gradient_tolerance = 1e-15;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  EXPECT_NEAR(b[0], z * p * p / (p * p + m * m), 1e-6);  // LM stops within ~1e-8
  EXPECT_NEAR(b[1], -z * p * p / (p * p + m * m), 1e-6);
}

}  // namespace
}  // namespace ofsfuse::factors
