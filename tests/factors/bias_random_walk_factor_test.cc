#include "factors/bias_random_walk_factor.h"

#include <memory>
#include <random>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

namespace ofsfuse::factors {
namespace {

// Direct measurement of a 2-vector node, sd 1/w.
struct Meas {
  double z0, z1, w;
  template <typename T>
  bool operator()(const T* u, T* r) const {
    r[0] = (u[0] - T(z0)) * T(w);
    r[1] = (u[1] - T(z1)) * T(w);
    return true;
  }
};

// sigma_rw = 2 counts/s/sqrt(s), dt = 4 s: sd of the step 4 counts/s.
TEST(BiasRandomWalkFactor, ResidualOfHandComputedCase) {
  BiasRandomWalkFactorN<2> f(2.0, 4.0);
  const double b0[2] = {1.0, 5.0}, b1[2] = {2.0, 3.0};
  double r[2];
  f(b0, b1, r);
  EXPECT_DOUBLE_EQ(r[0], 0.25);
  EXPECT_DOUBLE_EQ(r[1], -0.5);
  // Size 1 (the turn loss): (1.0 - 0.2) / (0.1 sqrt(4)) = 4.
  std::unique_ptr<ceres::CostFunction> one(BiasRandomWalkFactor::Create(0.1, 4.0, 1));
  ASSERT_EQ(one->num_residuals(), 1);
  ASSERT_EQ(one->parameter_block_sizes(), (std::vector<int32_t>{1, 1}));
  const double k0[1] = {0.2}, k1[1] = {1.0};
  const double* p[] = {k0, k1};
  ASSERT_TRUE(one->Evaluate(p, r, nullptr));
  EXPECT_DOUBLE_EQ(r[0], 4.0);
}

TEST(BiasRandomWalkFactor, JacobiansMatchNumeric) {
  std::unique_ptr<ceres::CostFunction> cost(BiasRandomWalkFactor::Create(0.01, 1.0));
  const std::vector<const ceres::Manifold*>* no_manifolds = nullptr;
  ceres::GradientChecker checker(cost.get(), no_manifolds, ceres::NumericDiffOptions());
  const double b0[2] = {0.01, -0.02}, b1[2] = {0.0, 0.03};
  const double* params[] = {b0, b1};
  ceres::GradientChecker::ProbeResults res;
  EXPECT_TRUE(checker.Probe(params, 1e-8, &res)) << res.error_log;
}

// A chain of nodes with one noisy direct measurement per node (sd m): the random walk pools
// them, so the chain's error is below a single measurement's sd (and within 4 sd of the
// pooled estimate's sd, bounded here by m).
TEST(BiasRandomWalkFactor, TinySolvePoolsMeasurementsAlongTheWalk) {
  const int n = 40;
  const double m = 1.0, sigma_rw = 0.05;  // nearly constant bias, noisy measurements
  std::mt19937 rng(11);
  std::normal_distribution<double> n01;
  std::vector<std::array<double, 2>> b(n, {0.0, 0.0});
  ceres::Problem problem;
  const double truth[2] = {3.0, -2.0};
  for (int j = 0; j < n; ++j) {
    problem.AddResidualBlock(
        new ceres::AutoDiffCostFunction<Meas, 2, 2>(
            new Meas{truth[0] + m * n01(rng), truth[1] + m * n01(rng), 1.0 / m}),
        nullptr, b[j].data());
    if (j > 0) {
      problem.AddResidualBlock(BiasRandomWalkFactor::Create(sigma_rw, 1.0), nullptr,
                               b[j - 1].data(), b[j].data());
    }
  }
  ceres::Solver::Options opt;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  double mse = 0.0;
  for (const auto& u : b) mse += std::pow(u[0] - truth[0], 2) + std::pow(u[1] - truth[1], 2);
  const double rmse = std::sqrt(mse / (2 * n));
  // Pooling over the ~ (m / sigma_rw)^(1/2) ~ 4.5 node correlation length gives ~m/2; a single
  // measurement gives m. 0.75 m separates the two with margin.
  EXPECT_LT(rmse, 0.75 * m);
}

}  // namespace
}  // namespace ofsfuse::factors
