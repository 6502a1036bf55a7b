#include "factors/ofs_count_factor.h"

#include <memory>
#include <random>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include "factors/se2_manifold.h"
#include "tests/test_sensors.h"

namespace ofsfuse::factors {
namespace {

using testutil::Sensor;

// Pure rotation theta = 0.01 about B's origin, sensor at (0, 0.259), beta = 0, right-handed:
// counts = theta J p / k = 0.01 (-0.259, 0) / 5e-4 = (-5.18, 0).
TEST(OfsCountFactor, ResidualOfHandComputedCases) {
  const OfsSensor s = Sensor(0.0, 0.259, 0.0, +1);
  const Eigen::Matrix2d S = Eigen::Matrix2d::Identity() / 0.5;
  const double p0[3] = {0.0, 0.0, 0.0}, p1[3] = {0.0, 0.0, 0.01};
  const Eigen::Vector2d z(-5.0, 0.3);
  double r[2];
  OfsCountFactor(BiasModel::kNone, s, z, 0.01, S)(p0, p1, r);
  EXPECT_NEAR(r[0], 2.0 * (-5.0 + 5.18), 1e-12);
  EXPECT_NEAR(r[1], 2.0 * 0.3, 1e-12);
  const double b[2] = {1.0, 2.0};  // counts/s, dt 0.01 s -> (0.01, 0.02) counts
  OfsCountFactor(BiasModel::kAdditive, s, z, 0.01, S)(p0, p1, b, r);
  EXPECT_NEAR(r[0], 2.0 * (-5.0 + 5.18 - 0.01), 1e-12);
  EXPECT_NEAR(r[1], 2.0 * (0.3 - 0.02), 1e-12);
  const double sc[2] = {0.1, 0.0};
  OfsCountFactor(BiasModel::kScale, s, z, 0.01, S)(p0, p1, sc, r);
  EXPECT_NEAR(r[0], 2.0 * (-5.0 + 1.1 * 5.18), 1e-12);
  OfsCountFactor(BiasModel::kAdditiveScale, s, z, 0.01, S)(p0, p1, b, sc, r);
  EXPECT_NEAR(r[0], 2.0 * (-5.0 + 1.1 * 5.18 - 0.01), 1e-12);
  EXPECT_NEAR(r[1], 2.0 * (0.3 - 0.02), 1e-12);
  // Lost counts: 0.2 s/rad at ~1 rad/s loses ~20 % of the motion on both axes.
  const double k[1] = {0.2};
  const double lost = 0.2 * (std::hypot(0.01, kTurnLossEps) - kTurnLossEps) / 0.01;
  EXPECT_NEAR(lost, 0.19801, 1e-5);
  OfsCountFactor(BiasModel::kLostCount, s, z, 0.01, S)(p0, p1, sc, k, r);
  EXPECT_NEAR(r[0], 2.0 * (-5.0 + (1.1 - lost) * 5.18), 1e-12);
  EXPECT_NEAR(r[1], 2.0 * 0.3, 1e-12);

  // Mount angle pi/2, left-handed: body motion +1 mm along x_B is -2 counts along y_S, mirrored
  // to +2. The prediction is relative to T_k: the same motion started at yaw 1 rad.
  const OfsSensor s2 = Sensor(0.1, 0.0, kPi / 2, -1);
  const double q0[3] = {0.5, 0.5, 1.0};
  const double q1[3] = {0.5 + 1e-3 * std::cos(1.0), 0.5 + 1e-3 * std::sin(1.0), 1.0};
  OfsCountFactor(BiasModel::kNone, s2, Eigen::Vector2d(0.0, 0.0), 0.01, S)(q0, q1, r);
  EXPECT_NEAR(r[0], 0.0, 1e-9);
  EXPECT_NEAR(r[1], 2.0 * (0.0 - 2.0), 1e-9);
}

TEST(OfsCountFactor, MatchesCorePredictCountsForAGeneralMotion) {
  const OfsSensor s = Sensor(0.2, -0.15, 0.7, -1);
  const SE2d T0(0.3, -0.4, 2.9), T1(0.31, -0.395, -3.1);  // crosses yaw = pi
  const Eigen::Vector3d xi = T0.Between(T1).Log();
  const Eigen::Vector2d c = PredictCounts<double>(s, xi);
  double p0[3], p1[3], r[2];
  T0.ToArray(p0);
  T1.ToArray(p1);
  OfsCountFactor(BiasModel::kNone, s, c, 0.01, Eigen::Matrix2d::Identity())(p0, p1, r);
  EXPECT_NEAR(r[0], 0.0, 1e-9);
  EXPECT_NEAR(r[1], 0.0, 1e-9);
}

// Central differences of every Jacobian entry (each parameter +- 1e-6, yaw wrapped), to 1e-6
// relative. Used for the turn-loss layout: ceres' GradientChecker reports 802 for the yaw column
// of pose_k at theta = 9.9e-4 where these differences (h = 1e-5 ... 1e-8, all alike), the
// analytic Jacobian and autodiff give 659.4 -- its numeric path, not the factor, disagrees.
void ExpectCentralDifferences(const ceres::CostFunction& cost, std::vector<const double*> params,
                              const std::string& what) {
  const int n = static_cast<int>(params.size());
  std::vector<std::vector<double>> J(n);
  std::vector<double*> jp(n);
  for (int i = 0; i < n; ++i) {
    J[i].assign(2 * cost.parameter_block_sizes()[i], 0.0);
    jp[i] = J[i].data();
  }
  double r[2];
  ASSERT_TRUE(cost.Evaluate(params.data(), r, jp.data()));
  const double h = 1e-6;
  for (int i = 0; i < n; ++i) {
    const int size = cost.parameter_block_sizes()[i];
    const double* original = params[i];
    for (int c = 0; c < size; ++c) {
      std::vector<double> plus(params[i], params[i] + size), minus = plus;
      plus[c] += h;
      minus[c] -= h;
      if (i < 2 && c == 2) {
        plus[c] = WrapAngle(plus[c]);
        minus[c] = WrapAngle(minus[c]);
      }
      double rp[2], rm[2];
      params[i] = plus.data();
      ASSERT_TRUE(cost.Evaluate(params.data(), rp, nullptr));
      params[i] = minus.data();
      ASSERT_TRUE(cost.Evaluate(params.data(), rm, nullptr));
      params[i] = original;
      for (int row = 0; row < 2; ++row) {
        const double num = (rp[row] - rm[row]) / (2 * h), an = J[i][row * size + c];
        EXPECT_NEAR(an, num, 1e-6 * (1.0 + std::abs(num)))
            << what << " block " << i << " row " << row << " col " << c;
      }
    }
  }
}

// Autodiff Jacobians against central differences on the pose manifold, for every bias model, at
// theta = 0, inside and across the small-angle branch (1e-3), and with yaw across +-pi.
TEST(OfsCountFactor, JacobiansMatchNumericDifferentiation) {
  const OfsSensor s = Sensor(-0.22, 0.13, -2.0, +1);
  Se2Manifold se2;
  const double thetas[] = {0.0, 1e-7, 9.9e-4, 1.01e-3, 0.05, -0.3};
  const double yaws0[] = {0.2, kPi - 1e-4, -kPi + 1e-5};
  const double b[2] = {3.0, -1.5}, sc[2] = {-0.05, 0.02}, k[1] = {0.3};
  for (BiasModel m : {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                      BiasModel::kAdditiveScale, BiasModel::kLostCount}) {
    for (double yaw0 : yaws0) {
      for (double theta : thetas) {
        const double p0[3] = {0.1, 0.2, yaw0};
        const double p1[3] = {0.1 + 0.004, 0.2 - 0.003, WrapAngle(yaw0 + theta)};
        std::unique_ptr<ceres::CostFunction> cost(OfsCountFactor::Create(
            m, s, Eigen::Vector2d(3.0, -4.0), 0.01, Eigen::Matrix2d::Identity() / 0.5));
        std::vector<const ceres::Manifold*> manifolds{&se2, &se2};
        std::vector<const double*> params{p0, p1};
        if (HasAdditive(m)) {
          params.push_back(b);
          manifolds.push_back(nullptr);
        }
        if (HasScale(m)) {
          params.push_back(sc);
          manifolds.push_back(nullptr);
        }
        if (HasTurnLoss(m)) {
          params.push_back(k);
          manifolds.push_back(nullptr);
        }
        if (HasTurnLoss(m)) {
          ExpectCentralDifferences(*cost, params, ToString(m) + " yaw0 " + std::to_string(yaw0) +
                                                      " theta " + std::to_string(theta));
          continue;
        }
        ceres::NumericDiffOptions nd;
        ceres::GradientChecker checker(cost.get(), &manifolds, nd);
        ceres::GradientChecker::ProbeResults res;
        EXPECT_TRUE(checker.Probe(params.data(), 1e-6, &res))
            << ToString(m) << " yaw0 " << yaw0 << " theta " << theta << "\n" << res.error_log;
      }
    }
  }
}

// The builder's cost functions share C and S (OfsCountModel, one per sensor and sigma) instead of
// copying them: bit for bit the residuals and Jacobians of a cost function that owns its copy, for
// every bias model and a non-diagonal S; and two readings sharing one model stay independent.
TEST(OfsCountFactor, SharedModelGivesTheSameResidualsAndJacobiansBitForBit) {
  const OfsSensor s = Sensor(0.17, -0.09, 0.7, -1);
  Eigen::Matrix2d S;
  S << 2.0, 0.0, 0.4, 1.5;
  const auto shared = std::make_shared<const OfsCountModel>(
      OfsCountModel{OfsCountFactor::CountsPerTwist(s), S});
  const double p0[3] = {0.1, 0.2, 0.3}, p1[3] = {0.104, 0.197, 0.31};
  const double u[2] = {0.04, -0.03}, v[2] = {-0.02, 0.05};
  for (BiasModel m : {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                      BiasModel::kAdditiveScale, BiasModel::kLostCount}) {
    std::unique_ptr<ceres::CostFunction> own(
        OfsCountFactor::Create(m, s, Eigen::Vector2d(3.0, -4.0), 0.01, S));
    std::unique_ptr<ceres::CostFunction> other(
        OfsCountFactor::Create(m, shared, Eigen::Vector2d(-7.0, 2.0), 0.011));
    std::unique_ptr<ceres::CostFunction> with(
        OfsCountFactor::Create(m, shared, Eigen::Vector2d(3.0, -4.0), 0.01));
    const double* params[4] = {p0, p1, u, v};
    double r_own[2], r_with[2], r_other[2];
    std::vector<std::vector<double>> j_own(4, std::vector<double>(6)), j_with = j_own, j_other = j_own;
    double* jo[4] = {j_own[0].data(), j_own[1].data(), j_own[2].data(), j_own[3].data()};
    double* jw[4] = {j_with[0].data(), j_with[1].data(), j_with[2].data(), j_with[3].data()};
    double* jt[4] = {j_other[0].data(), j_other[1].data(), j_other[2].data(), j_other[3].data()};
    ASSERT_TRUE(own->Evaluate(params, r_own, jo));
    ASSERT_TRUE(other->Evaluate(params, r_other, jt));
    ASSERT_TRUE(with->Evaluate(params, r_with, jw));
    EXPECT_EQ(r_own[0], r_with[0]) << ToString(m);
    EXPECT_EQ(r_own[1], r_with[1]) << ToString(m);
    EXPECT_NE(r_own[0], r_other[0]) << ToString(m);  // its own counts and dt, not the first's
    const std::vector<int32_t>& sizes = own->parameter_block_sizes();
    for (size_t b = 0; b < sizes.size(); ++b) {
      for (int k = 0; k < 2 * sizes[b]; ++k) {
        EXPECT_EQ(j_own[b][k], j_with[b][k]) << ToString(m) << " block " << b << " entry " << k;
      }
    }
  }
}

// The analytic cost function (Create) against the autodiff reference (CreateAutoDiff): residuals
// and every Jacobian agree to rounding, for every bias model, across the small-angle branch and
// the yaw wrap, with a non-diagonal sqrt information.
TEST(OfsCountFactor, AnalyticJacobiansMatchAutoDiff) {
  const OfsSensor s = Sensor(0.18, -0.21, 2.4, -1);
  Eigen::Matrix2d S;
  S << 2.0, 0.3, 0.0, 1.7;
  const double b[2] = {-2.0, 0.7}, sc[2] = {0.04, -0.08}, k[1] = {-0.15};
  int compared = 0;
  for (BiasModel m : {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                      BiasModel::kAdditiveScale, BiasModel::kLostCount}) {
    std::unique_ptr<ceres::CostFunction> analytic(
        OfsCountFactor::Create(m, s, Eigen::Vector2d(-3.0, 5.0), 0.012, S));
    std::unique_ptr<ceres::CostFunction> autodiff(
        OfsCountFactor::CreateAutoDiff(m, s, Eigen::Vector2d(-3.0, 5.0), 0.012, S));
    ASSERT_EQ(analytic->parameter_block_sizes(), autodiff->parameter_block_sizes());
    for (double yaw0 : {0.3, kPi - 2e-4, -kPi + 1e-6}) {
      for (double theta : {0.0, 3e-8, -9.99e-4, 1.001e-3, 0.04, -0.7}) {
        const double p0[3] = {0.5, -0.2, yaw0};
        const double p1[3] = {0.5 - 0.006, -0.2 + 0.002, WrapAngle(yaw0 + theta)};
        std::vector<const double*> params{p0, p1};
        if (HasAdditive(m)) params.push_back(b);
        if (HasScale(m)) params.push_back(sc);
        if (HasTurnLoss(m)) params.push_back(k);
        const int n = static_cast<int>(params.size());
        std::vector<std::vector<double>> ja(n), jd(n);
        std::vector<double*> pa(n), pd(n);
        for (int i = 0; i < n; ++i) {
          ja[i].assign(2 * analytic->parameter_block_sizes()[i], 0.0);
          jd[i].assign(2 * analytic->parameter_block_sizes()[i], 1.0);
          pa[i] = ja[i].data();
          pd[i] = jd[i].data();
        }
        double ra[2], rd[2];
        ASSERT_TRUE(analytic->Evaluate(params.data(), ra, pa.data()));
        ASSERT_TRUE(autodiff->Evaluate(params.data(), rd, pd.data()));
        for (int r = 0; r < 2; ++r) EXPECT_NEAR(ra[r], rd[r], 1e-12 * (1.0 + std::abs(rd[r])));
        for (int i = 0; i < n; ++i) {
          for (size_t e = 0; e < ja[i].size(); ++e) {
            EXPECT_NEAR(ja[i][e], jd[i][e], 1e-10 * (1.0 + std::abs(jd[i][e])))
                << ToString(m) << " yaw0 " << yaw0 << " theta " << theta << " block " << i;
            ++compared;
          }
        }
        // Residual only (null Jacobians) gives the same residual.
        double r0[2];
        ASSERT_TRUE(analytic->Evaluate(params.data(), r0, nullptr));
        EXPECT_EQ(r0[0], ra[0]);
        EXPECT_EQ(r0[1], ra[1]);
      }
    }
  }
  EXPECT_EQ(compared, 18 * (12 + 16 + 16 + 20 + 18));
}

// Three sensors, one interval, T_0 held: the solve returns the truth within 4 sd of the
// least-squares twist, sd from sigma^2 (A^T A)^-1 (A the thesis matrix).
TEST(OfsCountFactor, TinySolveRecoversTheRelativePose) {
  Rig rig;
  rig.sensors = {Sensor(0.0, 0.26, 0.0, +1), Sensor(-0.225, -0.13, 2.1, +1),
                 Sensor(0.225, -0.13, -2.1, -1)};
  const double sigma = 0.5;
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, sigma);
  const SE2d T0(1.0, 2.0, 0.4);
  const Eigen::Vector3d xi_true(0.004, -0.002, 0.02);
  double p0[3], p1[3] = {1.0, 2.0, 0.4};
  T0.ToArray(p0);
  ceres::Problem problem;
  problem.AddParameterBlock(p0, 3, new Se2Manifold);
  problem.AddParameterBlock(p1, 3, new Se2Manifold);
  problem.SetParameterBlockConstant(p0);
  for (const OfsSensor& s : rig.sensors) {
    const Eigen::Vector2d c =
        PredictCounts<double>(s, xi_true) + Eigen::Vector2d(noise(rng), noise(rng));
    problem.AddResidualBlock(OfsCountFactor::Create(BiasModel::kNone, s, c, 0.01,
                                                    Eigen::Matrix2d::Identity() / sigma),
                             nullptr, p0, p1);
  }
  ceres::Solver::Options opt;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  const Eigen::MatrixXd A = ThesisA(rig);
  const Eigen::Matrix3d cov_xi = sigma * sigma * (A.transpose() * A).inverse();
  const Eigen::Vector3d xi_est = T0.Between(SE2d::FromArray(p1)).Log();
  for (int j = 0; j < 3; ++j) {
    EXPECT_NEAR(xi_est(j), xi_true(j), 4.0 * std::sqrt(cov_xi(j, j))) << j;
  }
  // And the noise did move it: the estimate is not the truth to 1e-9 (the test would pass
  // vacuously if the counts were ignored and the start happened to be the truth).
  EXPECT_GT((xi_est - xi_true).norm(), 1e-9);
}

}  // namespace
}  // namespace ofsfuse::factors
