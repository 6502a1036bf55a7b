#include "factors/ofs_quantised_count_factor.h"

#include <array>
#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include <ceres/ceres.h>
#include <gtest/gtest.h>

#include "core/se2.h"
#include "factors/bias_prior_factor.h"
#include "tests/test_sensors.h"

namespace ofsfuse::factors {
namespace {

using testutil::Sensor;

std::shared_ptr<const OfsCountModel> Model(const OfsSensor& s, double sigma_w) {
  return std::make_shared<const OfsCountModel>(
      OfsCountModel{OfsCountFactor::CountsPerTwist(s), Eigen::Matrix2d::Identity() / sigma_w});
}

// The residual is the white model's (same sqrt information) plus S_w (u_b - u_a): hand values.
TEST(OfsQuantisedCountFactor, ResidualIsTheCountResidualPlusTheRemainderChange) {
  const OfsSensor s = Sensor(0.0, 0.259, 0.0, +1);
  const auto model = Model(s, 0.05);
  // Pure rotation 0.01 rad: counts (-5.18, 0) (tests/factors/ofs_count_factor_test.cc).
  const double p0[3] = {0.0, 0.0, 0.0}, p1[3] = {0.0, 0.0, 0.01};
  const double sc[2] = {0.1, 0.0};
  const double u_a[2] = {0.3, -0.2}, u_b[2] = {-0.1, 0.4};
  const Eigen::Vector2d z(-6.0, 1.0);
  OfsQuantisedCountCostFunction f(BiasModel::kScale, model, z, 0.01);
  ASSERT_EQ(f.num_count_blocks(), 3);
  ASSERT_EQ(f.parameter_block_sizes().size(), 5u);
  const double* params[] = {p0, p1, sc, u_a, u_b};
  double r[2];
  ASSERT_TRUE(f.Evaluate(params, r, nullptr));
  // z = pred + u_a - u_b + w  ->  w = z - pred - u_a + u_b.
  EXPECT_NEAR(r[0], (-6.0 + 1.1 * 5.18 - 0.3 - 0.1) / 0.05, 1e-9);
  EXPECT_NEAR(r[1], (1.0 - 0.0 + 0.2 + 0.4) / 0.05, 1e-9);
}

// A reading made by the quantiser from its remainders has residual zero at the true states.
TEST(OfsQuantisedCountFactor, QuantisedReadingFitsExactlyWithItsRemainders) {
  const OfsSensor s = Sensor(-0.22, 0.13, -2.0, -1);
  const auto model = Model(s, 0.05);
  const double p0[3] = {0.1, 0.2, 0.3}, p1[3] = {0.1 + 0.004, 0.2 - 0.003, 0.3 + 0.02};
  const Eigen::Vector3d xi = SE2d::FromArray(p0).Between(SE2d::FromArray(p1)).Log();
  const Eigen::Vector2d c = OfsCountFactor::CountsPerTwist(s) * xi;
  const Eigen::Vector2d u_a(0.37, -0.41);
  const Eigen::Vector2d acc = u_a + c;
  const Eigen::Vector2d z(std::round(acc.x()), std::round(acc.y()));
  const Eigen::Vector2d u_b = acc - z;
  ASSERT_LE(u_b.cwiseAbs().maxCoeff(), 0.5);
  OfsQuantisedCountCostFunction f(BiasModel::kNone, model, z, 0.01);
  const double* params[] = {p0, p1, u_a.data(), u_b.data()};
  double r[2];
  ASSERT_TRUE(f.Evaluate(params, r, nullptr));
  EXPECT_NEAR(r[0], 0.0, 1e-9);
  EXPECT_NEAR(r[1], 0.0, 1e-9);
}

// Every Jacobian block (analytic: the count factor's plus -S, +S) against central differences,
// for every bias model, with yaw across +-pi. Tolerance 1e-6 relative (h = 1e-6: truncation
// ~h^2 |r'''| and rounding ~1e-16 |r| / h, both far below).
TEST(OfsQuantisedCountFactor, JacobiansMatchCentralDifferences) {
  const OfsSensor s = Sensor(-0.22, 0.13, -2.0, +1);
  const auto model = Model(s, 0.1);
  const double b[2] = {3.0, -1.5}, sc[2] = {-0.05, 0.02}, k[1] = {0.3};
  const double u_a[2] = {0.2, -0.3}, u_b[2] = {-0.45, 0.1};
  for (BiasModel m : {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                      BiasModel::kAdditiveScale, BiasModel::kLostCount}) {
    for (double yaw0 : {0.2, kPi - 1e-4}) {
      for (double theta : {0.0, 0.05, -0.3}) {
        const double p0[3] = {0.1, 0.2, yaw0};
        const double p1[3] = {0.1 + 0.004, 0.2 - 0.003, WrapAngle(yaw0 + theta)};
        OfsQuantisedCountCostFunction f(m, model, Eigen::Vector2d(3.0, -4.0), 0.01);
        std::vector<const double*> params{p0, p1};
        if (HasAdditive(m)) params.push_back(b);
        if (HasScale(m)) params.push_back(sc);
        if (HasTurnLoss(m)) params.push_back(k);
        params.push_back(u_a);
        params.push_back(u_b);
        const int n = static_cast<int>(params.size());
        ASSERT_EQ(n, static_cast<int>(f.parameter_block_sizes().size()));
        std::vector<std::vector<double>> J(n);
        std::vector<double*> jp(n);
        for (int i = 0; i < n; ++i) {
          J[i].assign(2 * f.parameter_block_sizes()[i], 0.0);
          jp[i] = J[i].data();
        }
        double r[2];
        ASSERT_TRUE(f.Evaluate(params.data(), r, jp.data()));
        const double h = 1e-6;
        for (int i = 0; i < n; ++i) {
          const int size = f.parameter_block_sizes()[i];
          const double* original = params[i];
          for (int col = 0; col < size; ++col) {
            std::vector<double> plus(original, original + size), minus = plus;
            plus[col] += h;
            minus[col] -= h;
            if (i < 2 && col == 2) {
              plus[col] = WrapAngle(plus[col]);
              minus[col] = WrapAngle(minus[col]);
            }
            double rp[2], rm[2];
            params[i] = plus.data();
            ASSERT_TRUE(f.Evaluate(params.data(), rp, nullptr));
            params[i] = minus.data();
            ASSERT_TRUE(f.Evaluate(params.data(), rm, nullptr));
            params[i] = original;
            for (int row = 0; row < 2; ++row) {
              const double numeric = (rp[row] - rm[row]) / (2.0 * h);
              const double analytic = J[i][row * size + col];
              EXPECT_NEAR(analytic, numeric, 1e-6 * std::max(1.0, std::abs(numeric)))
                  << ToString(m) << " yaw0 " << yaw0 << " theta " << theta << " block " << i
                  << " col " << col << " row " << row;
            }
          }
        }
      }
    }
  }
}

// The model's claim in a tiny linear solve: n readings of one sensor (at B's origin, yaw held at
// 0: it sees the translation, 1.42 and 0.86 counts per reading) made by the quantiser with the
// carried remainder, every pose after the first free. The solved last position is sum(z) scaled
// whatever the model; what the model changes is its variance: the white model says
// n sigma^2 (n = 100, sigma 0.5: 25 counts^2), the quantised one 2/12 + n sigma_w^2 (the sum's
// error telescopes to u_0 - u_n). Asserted: Ceres' marginal covariance of the last position
// equals that to 1e-6 relative (a linear problem: exact), and the actual error is within the
// quantiser's bound, |u_0 - u_n| <= 1 count.
TEST(OfsQuantisedCountFactor, ChainOfReadingsBoundsTheSummedErrorToOneCount) {
  const OfsSensor s = Sensor(0.0, 0.0, 0.0, +1);
  const double sigma_w = 0.01, scale = s.scale_m_per_count;
  const auto model = Model(s, sigma_w);
  const int n = 100;
  const Eigen::Vector3d xi_true(1.42 * scale, 0.86 * scale, 0.0);
  const Eigen::Matrix<double, 2, 3> C = OfsCountFactor::CountsPerTwist(s);
  std::vector<std::array<double, 3>> pose(n + 1);
  std::vector<std::array<double, 2>> u(n + 1, std::array<double, 2>{0.0, 0.0});
  Eigen::Vector2d acc(0.123, -0.217);  // the chip's remainder before the first reading
  ceres::Problem problem;
  for (int k = 0; k <= n; ++k) pose[k] = {k * 0.0006, k * 0.0005, 0.0};  // a wrong start
  pose[0] = {0.0, 0.0, 0.0};
  for (int k = 0; k < n; ++k) {
    acc += C * xi_true;
    const Eigen::Vector2d z(std::round(acc.x()), std::round(acc.y()));
    acc -= z;
    problem.AddResidualBlock(new OfsQuantisedCountCostFunction(BiasModel::kNone, model, z, 0.01),
                             nullptr, pose[k].data(), pose[k + 1].data(), u[k].data(),
                             u[k + 1].data());
  }
  for (int k = 0; k <= n; ++k) {
    problem.AddResidualBlock(BiasPriorFactor::Create(kRemainderSigma, 2), nullptr, u[k].data());
    problem.SetManifold(pose[k].data(), new ceres::SubsetManifold(3, {2}));  // yaw held at 0
  }
  problem.SetParameterBlockConstant(pose[0].data());
  ceres::Solver::Options opt;
  opt.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  opt.function_tolerance = 1e-14;
  opt.gradient_tolerance = 1e-14;
  opt.parameter_tolerance = 1e-14;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  ASSERT_TRUE(sum.IsSolutionUsable()) << sum.BriefReport();
  const double err_x = (pose[n][0] - n * xi_true.x()) / scale;  // counts
  const double err_y = (pose[n][1] - n * xi_true.y()) / scale;
  EXPECT_LE(std::abs(err_x), 1.0);
  EXPECT_LE(std::abs(err_y), 1.0);
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::DENSE_SVD;
  ceres::Covariance cov(co);
  std::vector<std::pair<const double*, const double*>> blocks{{pose[n].data(), pose[n].data()}};
  ASSERT_TRUE(cov.Compute(blocks, &problem));
  double c[9];
  ASSERT_TRUE(cov.GetCovarianceBlock(pose[n].data(), pose[n].data(), c));
  const double expected = (2.0 / 12.0 + n * sigma_w * sigma_w) * scale * scale;
  EXPECT_NEAR(c[0], expected, 1e-6 * expected);
  EXPECT_NEAR(c[4], expected, 1e-6 * expected);
  EXPECT_NEAR(c[1], 0.0, 1e-6 * expected);
}

}  // namespace
}  // namespace ofsfuse::factors
