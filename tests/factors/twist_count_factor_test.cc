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

// Three sensors, four segments of 500 intervals at four different twists, an additive bias per
// sensor. The counts alone never separate a common twist u from the biases A u (A the stacked
// counts per unit twist: b_i = C_i u mimics the robot moving by u): that is what the camera
// observes in the estimators. Here a direct measurement of the first segment's twist (sd 1e-3)
// stands in for it; then the redundant sensors give every twist and bias, within 4 sd of the
// Ceres covariance.
struct TwistMeasurement {
  Eigen::Vector3d z;
  template <typename T>
  bool operator()(const T* v, T* r) const {
    for (int j = 0; j < 3; ++j) r[j] = (v[j] - T(z(j))) / T(1e-3);
    return true;
  }
};

TEST(TwistCountFactor, TinySolveSeparatesTwistAndBias) {
  const std::vector<OfsSensor> sensors = {
      {"ofs0", Eigen::Vector2d(0.0, 0.259), 0.0, 5.0e-4, +1},
      {"ofs1", Eigen::Vector2d(-0.226, -0.130), 1.9, 5.2e-4, +1},
      {"ofs2", Eigen::Vector2d(0.222, -0.128), -2.5, 4.9e-4, -1}};
  const std::vector<Eigen::Vector3d> v_true = {
      {0.1, -0.05, 0.3}, {-0.08, 0.02, -0.5}, {0.0, 0.12, 0.1}, {0.15, 0.1, 0.0}};
  const std::vector<Eigen::Vector2d> b_true = {{10.0, -5.0}, {-4.0, 8.0}, {6.0, 2.0}};
  const double dt = 0.01, sigma = 0.5;
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  std::vector<std::array<double, 3>> v(v_true.size(), {0.0, 0.0, 0.0});
  std::vector<std::array<double, 2>> b(3, {0.0, 0.0});
  ceres::Problem problem;
  for (size_t seg = 0; seg < v_true.size(); ++seg) {
    for (int k = 0; k < 500; ++k) {
      for (int i = 0; i < 3; ++i) {
        const Eigen::Matrix<double, 2, 3> C = CountsPerUnitTwist(sensors[i]);
        const Eigen::Vector2d z =
            C * v_true[seg] * dt + b_true[i] * dt + sigma * Eigen::Vector2d(n01(rng), n01(rng));
        problem.AddResidualBlock(new TwistCountFactor(BiasModel::kAdditive, C, z, dt, sigma),
                                 nullptr, v[seg].data(), b[i].data());
      }
    }
  }
  problem.AddResidualBlock(
      new ceres::AutoDiffCostFunction<TwistMeasurement, 3, 3>(new TwistMeasurement{v_true[0]}),
      nullptr, v[0].data());
  ceres::Solver::Options o;
  ceres::Solver::Summary sum;
  ceres::Solve(o, &problem, &sum);
  ceres::Covariance::Options co;
  ceres::Covariance cov(co);
  std::vector<std::pair<const double*, const double*>> blocks;
  for (auto& x : v) blocks.emplace_back(x.data(), x.data());
  for (auto& x : b) blocks.emplace_back(x.data(), x.data());
  ASSERT_TRUE(cov.Compute(blocks, &problem));
  for (size_t seg = 0; seg < v.size(); ++seg) {
    double cv[9];
    cov.GetCovarianceBlock(v[seg].data(), v[seg].data(), cv);
    for (int j = 0; j < 3; ++j) {
      EXPECT_NEAR(v[seg][j], v_true[seg](j), 4.0 * std::sqrt(cv[4 * j])) << seg << " " << j;
    }
  }
  for (int i = 0; i < 3; ++i) {
    double cb[4];
    cov.GetCovarianceBlock(b[i].data(), b[i].data(), cb);
    for (int j = 0; j < 2; ++j) {
      EXPECT_NEAR(b[i][j], b_true[i](j), 4.0 * std::sqrt(cb[3 * j])) << i << " " << j;
    }
    EXPECT_LT(std::sqrt(cb[0]), 5.0);  // the bias is observed, not left at its scale
  }
}

}  // namespace
}  // namespace ofsfuse::factors
