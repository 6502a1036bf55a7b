#include "factors/twist_count_factor.h"

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include <memory>
#include <random>

#include "core/rig.h"

namespace ofsfuse::factors {
namespace {

Eigen::Matrix<double, 2, 3> CountsPerUnitTwist(const OfsSensor& s) {
  Eigen::Matrix<double, 2, 3> C;
  for (int j = 0; j < 3; ++j) C.col(j) = PredictCounts<double>(s, Eigen::Vector3d::Unit(j));
  return C;
}

// C = identity-like: z = (12, -3) counts; v = (10, -2, 0) counts/s per unit... chosen so that
// C v dt = (10, -2) counts at dt 1 s; b = (1, 0.5) counts/s; s = (0.1, -0.5): pred =
// (1.1 * 10 + 1, 0.5 * -2 + 0.5) = (12, -0.5); r = (z - pred) / 0.5 = (0, -5).
TEST(TwistCountFactor, ResidualOfHandComputedCase) {
  Eigen::Matrix<double, 2, 3> C;
  C << 1.0, 0.0, 0.0, 0.0, 1.0, 0.0;
  TwistCountFactor f(BiasModel::kAdditiveScale, C, Eigen::Vector2d(12.0, -3.0), 1.0, 0.5);
  ASSERT_EQ(f.parameter_block_sizes(), (std::vector<int32_t>{3, 2, 2}));
  const double v[3] = {10.0, -2.0, 0.7}, b[2] = {1.0, 0.5}, s[2] = {0.1, -0.5};
  const double* p[] = {v, b, s};
  double r[2];
  ASSERT_TRUE(f.Evaluate(p, r, nullptr));
  EXPECT_NEAR(r[0], 0.0, 1e-12);
  EXPECT_NEAR(r[1], -5.0, 1e-12);
  // The none model: pred = (10, -2), r = (4, -2).
  TwistCountFactor g(BiasModel::kNone, C, Eigen::Vector2d(12.0, -3.0), 1.0, 0.5);
  ASSERT_EQ(g.parameter_block_sizes(), (std::vector<int32_t>{3}));
  ASSERT_TRUE(g.Evaluate(p, r, nullptr));
  EXPECT_NEAR(r[0], 4.0, 1e-12);
  EXPECT_NEAR(r[1], -2.0, 1e-12);
}

TEST(TwistCountFactor, JacobiansMatchNumericForEveryModel) {
  const OfsSensor sensor{"ofs1", Eigen::Vector2d(-0.226, -0.130), 1.9, 5.2e-4, -1};
  const double v[3] = {0.12, -0.07, 0.4}, b[2] = {3.0, -2.0}, s[2] = {0.05, -0.02};
  for (BiasModel m :
       {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale, BiasModel::kAdditiveScale}) {
    TwistCountFactor f(m, CountsPerUnitTwist(sensor), Eigen::Vector2d(2.0, -3.0), 0.01, 0.5);
    std::vector<const double*> params = {v};
    if (HasAdditive(m)) params.push_back(b);
    if (HasScale(m)) params.push_back(s);
    const std::vector<const ceres::Manifold*>* none = nullptr;
    ceres::GradientChecker checker(&f, none, ceres::NumericDiffOptions());
    ceres::GradientChecker::ProbeResults res;
    EXPECT_TRUE(checker.Probe(params.data(), 1e-8, &res)) << ToString(m) << res.error_log;
  }
}

// Three sensors, n intervals of one constant twist with an additive bias per sensor: the
// redundant counts (6 per interval for 3 twist unknowns) observe the biases. The bias and the
// twist come back within 4 sd of the noise-limited estimate (sd from the Ceres covariance).
TEST(TwistCountFactor, TinySolveSeparatesTwistAndBias) {
  const std::vector<OfsSensor> sensors = {
      {"ofs0", Eigen::Vector2d(0.0, 0.259), 0.0, 5.0e-4, +1},
      {"ofs1", Eigen::Vector2d(-0.226, -0.130), 1.9, 5.2e-4, +1},
      {"ofs2", Eigen::Vector2d(0.222, -0.128), -2.5, 4.9e-4, -1}};
  const Eigen::Vector3d v_true(0.1, -0.05, 0.3);
  const std::vector<Eigen::Vector2d> b_true = {{10.0, -5.0}, {-4.0, 8.0}, {6.0, 2.0}};
  const double dt = 0.01, sigma = 0.5;
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  double v[3] = {0.0, 0.0, 0.0};
  std::vector<std::array<double, 2>> b(3, {0.0, 0.0});
  ceres::Problem problem;
  for (int k = 0; k < 2000; ++k) {
    for (int i = 0; i < 3; ++i) {
      const Eigen::Matrix<double, 2, 3> C = CountsPerUnitTwist(sensors[i]);
      const Eigen::Vector2d z =
          C * v_true * dt + b_true[i] * dt + sigma * Eigen::Vector2d(n01(rng), n01(rng));
      problem.AddResidualBlock(new TwistCountFactor(BiasModel::kAdditive, C, z, dt, sigma), nullptr,
                               v, b[i].data());
    }
  }
  ceres::Solver::Options o;
  ceres::Solver::Summary sum;
  ceres::Solve(o, &problem, &sum);
  ceres::Covariance::Options co;
  ceres::Covariance cov(co);
  std::vector<std::pair<const double*, const double*>> blocks{{v, v}, {b[0].data(), b[0].data()}};
  ASSERT_TRUE(cov.Compute(blocks, &problem));
  double cv[9], cb[4];
  cov.GetCovarianceBlock(v, v, cv);
  cov.GetCovarianceBlock(b[0].data(), b[0].data(), cb);
  for (int j = 0; j < 3; ++j) EXPECT_NEAR(v[j], v_true(j), 4.0 * std::sqrt(cv[4 * j])) << j;
  for (int j = 0; j < 2; ++j) EXPECT_NEAR(b[0][j], b_true[0](j), 4.0 * std::sqrt(cb[3 * j])) << j;
}

}  // namespace
}  // namespace ofsfuse::factors
