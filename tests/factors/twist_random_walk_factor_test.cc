#include "factors/twist_random_walk_factor.h"

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include <memory>
#include <random>

#include "factors/twist_prior_factor.h"

namespace ofsfuse::factors {
namespace {

// Direct measurement of a twist, sd 1/w.
struct Meas {
  Eigen::Vector3d z;
  double w;
  template <typename T>
  bool operator()(const T* x, T* r) const {
    for (int i = 0; i < 3; ++i) r[i] = (x[i] - T(z(i))) * T(w);
    return true;
  }
};

// q = (2 m/s^2/sqrt(Hz), 5 rad/s^2/sqrt(Hz)), dt = 0.04 s: step sds 0.4 m/s and 1 rad/s.
TEST(TwistRandomWalkFactor, ResidualOfHandComputedCase) {
  TwistRandomWalkFactor f(2.0, 5.0, 0.04);
  const double a[3] = {0.1, 0.2, 0.3}, b[3] = {0.5, 0.0, -0.7};
  const double* p[] = {a, b};
  double r[3];
  ASSERT_TRUE(f.Evaluate(p, r, nullptr));
  EXPECT_NEAR(r[0], 0.4 / 0.4, 1e-12);
  EXPECT_NEAR(r[1], -0.2 / 0.4, 1e-12);
  EXPECT_NEAR(r[2], -1.0 / 1.0, 1e-12);
}

TEST(TwistRandomWalkFactor, JacobiansMatchNumeric) {
  TwistRandomWalkFactor f(0.3, 1.5, 0.01);
  const std::vector<const ceres::Manifold*>* none = nullptr;
  ceres::GradientChecker checker(&f, none, ceres::NumericDiffOptions());
  const double a[3] = {0.1, -0.2, 0.3}, b[3] = {0.12, -0.25, 0.1};
  const double* params[] = {a, b};
  ceres::GradientChecker::ProbeResults res;
  EXPECT_TRUE(checker.Probe(params, 1e-8, &res)) << res.error_log;
}

// A walk of n twists with a noisy direct measurement each (sd m) and a wide prior on the first:
// a slow walk pools the measurements, so the error of the middle twist is well below m.
// Bound: 4 x the sd of the mean of n measurements, m / sqrt(n) (the walk is nearly constant).
TEST(TwistRandomWalkFactor, TinySolvePoolsMeasurements) {
  const int n = 50;
  const double m = 0.1;
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  const Eigen::Vector3d truth(0.2, -0.1, 0.5);
  std::vector<std::array<double, 3>> v(n, {0.0, 0.0, 0.0});
  ceres::Problem problem;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d z = truth + m * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    problem.AddResidualBlock(new ceres::AutoDiffCostFunction<Meas, 3, 3>(new Meas{z, 1.0 / m}),
                             nullptr, v[k].data());
    if (k > 0) {
      problem.AddResidualBlock(new TwistRandomWalkFactor(1e-4, 1e-4, 0.01), nullptr,
                               v[k - 1].data(), v[k].data());
    }
  }
  problem.AddResidualBlock(new TwistPriorFactor(10.0, 10.0), nullptr, v[0].data());
  ceres::Solver::Options o;
  ceres::Solver::Summary sum;
  ceres::Solve(o, &problem, &sum);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(v[n / 2][i], truth(i), 4.0 * m / std::sqrt(n)) << i;
}

}  // namespace
}  // namespace ofsfuse::factors
