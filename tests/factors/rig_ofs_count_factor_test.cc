#include "factors/rig_ofs_count_factor.h"

#include <cmath>
#include <memory>
#include <vector>

#include <ceres/ceres.h>
#include <gtest/gtest.h>

#include "factors/ofs_count_factor.h"
#include "factors/rig_prior_factor.h"
#include "tests/test_sensors.h"

namespace ofsfuse::factors {
namespace {

using testutil::Sensor;

constexpr BiasModel kModels[] = {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                                 BiasModel::kAdditiveScale, BiasModel::kLostCount};

// The bias blocks of a model (OfsCountFactor's order).
std::vector<std::vector<double>> BiasBlocks(BiasModel m) {
  switch (m) {
    case BiasModel::kNone: return {};
    case BiasModel::kAdditive: return {{3.0, -2.0}};
    case BiasModel::kScale: return {{0.02, -0.03}};
    case BiasModel::kAdditiveScale: return {{3.0, -2.0}, {0.02, -0.03}};
    case BiasModel::kLostCount: return {{0.02, -0.03}, {0.15}};
  }
  return {};
}

// With the rig state at a sensor's values, the residual and the pose and bias Jacobians are
// the fixed-rig factor's (the same model, one rule): to 1e-12 relative (different arithmetic
// order: PredictCounts per evaluation against C once).
TEST(RigOfsCountFactor, EqualsTheFixedRigFactorAtTheRigValues) {
  const OfsSensor s = Sensor(0.18, -0.21, 2.4, -1);
  const double rig[4] = {s.p_B.x(), s.p_B.y(), s.mount_angle_rad, s.scale_m_per_count};
  const double pa[3] = {0.3, -0.2, 0.4}, pb[3] = {0.31, -0.195, 0.43};
  const Eigen::Vector2d z(17.0, -9.0);
  const Eigen::Matrix2d S = Eigen::Matrix2d::Identity() / 0.5;
  for (BiasModel m : kModels) {
    std::unique_ptr<ceres::CostFunction> fixed(OfsCountFactor::Create(m, s, z, 0.01, S));
    std::unique_ptr<ceres::CostFunction> with_rig(
        RigOfsCountFactor::Create(m, z, s.handedness, 0.01, S));
    std::vector<std::vector<double>> bias = BiasBlocks(m);
    std::vector<const double*> p = {pa, pb};
    for (const auto& b : bias) p.push_back(b.data());
    std::vector<const double*> p_rig = p;
    p_rig.push_back(rig);
    ASSERT_EQ(with_rig->parameter_block_sizes().size(), p_rig.size());
    const size_t nb = p.size();
    std::vector<std::vector<double>> ja(nb), jb(nb + 1);
    std::vector<double*> pa_j(nb), pb_j(nb + 1);
    for (size_t i = 0; i < nb; ++i) {
      ja[i].resize(2 * fixed->parameter_block_sizes()[i]);
      jb[i].resize(ja[i].size());
      pa_j[i] = ja[i].data();
      pb_j[i] = jb[i].data();
    }
    jb[nb].resize(8);
    pb_j[nb] = jb[nb].data();
    double ra[2], rb[2];
    ASSERT_TRUE(fixed->Evaluate(p.data(), ra, pa_j.data()));
    ASSERT_TRUE(with_rig->Evaluate(p_rig.data(), rb, pb_j.data()));
    for (int d = 0; d < 2; ++d) EXPECT_NEAR(ra[d], rb[d], 1e-12 * (1.0 + std::abs(ra[d])));
    for (size_t i = 0; i < nb; ++i) {
      for (size_t e = 0; e < ja[i].size(); ++e) {
        EXPECT_NEAR(ja[i][e], jb[i][e], 1e-9 * (1.0 + std::abs(ja[i][e])))
            << ToString(m) << " block " << i << " entry " << e;
      }
    }
  }
}

// Every Jacobian (the rig's too) against central differences with a step relative to each
// parameter (ceres::GradientChecker's step is too coarse for k ~ 5e-4 m/count: it flips c's
// sign), every model and both handedness values. The truncation error of central differences
// is O(h^2) ~ 1e-12 relative here; 1e-6 leaves room for round-off (h = 1e-6 |x|).
TEST(RigOfsCountFactor, JacobiansMatchNumericDifferentiation) {
  for (int h : {+1, -1}) {
    for (BiasModel m : kModels) {
      std::unique_ptr<ceres::CostFunction> cost(RigOfsCountFactor::Create(
          m, Eigen::Vector2d(40.0, -25.0), h, 0.01, Eigen::Matrix2d::Identity() / 0.5));
      std::vector<std::vector<double>> x = {{0.1, 0.2, -0.3}, {0.115, 0.21, -0.27}};
      for (const auto& b : BiasBlocks(m)) x.push_back(b);
      x.push_back({-0.12, 0.2, 0.9, 4.8e-4});
      const auto& sizes = cost->parameter_block_sizes();
      ASSERT_EQ(sizes.size(), x.size());
      std::vector<const double*> p;
      std::vector<std::vector<double>> jac(x.size());
      std::vector<double*> jp;
      for (size_t i = 0; i < x.size(); ++i) {
        p.push_back(x[i].data());
        jac[i].resize(2 * sizes[i]);
        jp.push_back(jac[i].data());
      }
      double r[2];
      ASSERT_TRUE(cost->Evaluate(p.data(), r, jp.data()));
      for (size_t i = 0; i < x.size(); ++i) {
        for (int j = 0; j < sizes[i]; ++j) {
          const double x0 = x[i][j];
          const double step = 1e-6 * (x0 != 0.0 ? std::abs(x0) : 1.0);
          double rp[2], rm[2];
          x[i][j] = x0 + step;
          ASSERT_TRUE(cost->Evaluate(p.data(), rp, nullptr));
          x[i][j] = x0 - step;
          ASSERT_TRUE(cost->Evaluate(p.data(), rm, nullptr));
          x[i][j] = x0;
          for (int d = 0; d < 2; ++d) {
            const double num = (rp[d] - rm[d]) / (2.0 * step);
            const double an = jac[i][d * sizes[i] + j];
            EXPECT_NEAR(an, num, 1e-6 * (std::abs(an) + 1.0))
                << ToString(m) << " h " << h << " block " << i << " param " << j << " row " << d;
          }
        }
      }
    }
  }
}

// The analytic cost function against the autodiff functor: residuals and every Jacobian, every
// model, both handedness values, to 1e-10 relative (the same formulas, other rounding).
TEST(RigOfsCountFactor, AnalyticJacobiansMatchAutoDiff) {
  for (int h : {+1, -1}) {
    for (BiasModel m : kModels) {
      const Eigen::Vector2d z(-31.0, 12.0);
      const Eigen::Matrix2d S = (Eigen::Matrix2d() << 2.0, 0.3, 0.0, 1.7).finished();
      std::unique_ptr<ceres::CostFunction> an(RigOfsCountFactor::Create(m, z, h, 0.01, S));
      std::unique_ptr<ceres::CostFunction> ad(
          RigOfsCountFactor::CreateAutoDiff(m, z, h, 0.01, S));
      ASSERT_EQ(an->parameter_block_sizes(), ad->parameter_block_sizes());
      std::vector<std::vector<double>> x = {{-0.4, 0.7, 3.0}, {-0.41, 0.69, -3.1}};
      for (const auto& b : BiasBlocks(m)) x.push_back(b);
      x.push_back({0.23, -0.11, -2.5, 5.2e-4});
      const auto& sizes = an->parameter_block_sizes();
      std::vector<const double*> p;
      std::vector<std::vector<double>> ja(x.size()), jd(x.size());
      std::vector<double*> pa, pd;
      for (size_t i = 0; i < x.size(); ++i) {
        p.push_back(x[i].data());
        ja[i].resize(2 * sizes[i]);
        jd[i].resize(2 * sizes[i]);
        pa.push_back(ja[i].data());
        pd.push_back(jd[i].data());
      }
      double ra[2], rd[2];
      ASSERT_TRUE(an->Evaluate(p.data(), ra, pa.data()));
      ASSERT_TRUE(ad->Evaluate(p.data(), rd, pd.data()));
      for (int d = 0; d < 2; ++d) EXPECT_NEAR(ra[d], rd[d], 1e-10 * (1.0 + std::abs(rd[d])));
      for (size_t i = 0; i < x.size(); ++i) {
        for (size_t e = 0; e < ja[i].size(); ++e) {
          EXPECT_NEAR(ja[i][e], jd[i][e], 1e-10 * (1.0 + std::abs(jd[i][e])))
              << ToString(m) << " h " << h << " block " << i << " entry " << e;
        }
      }
    }
  }
}

// The prior: r = (rig - mean) / sigma with the angle wrapped across +-pi.
TEST(RigPriorFactor, ResidualWrapsTheMountAngle) {
  std::unique_ptr<ceres::CostFunction> cost(RigPriorFactor::Create(
      Eigen::Vector4d(0.1, -0.2, kPi - 0.01, 5e-4), Eigen::Vector4d(0.01, 0.02, 0.1, 5e-5)));
  const double rig[4] = {0.12, -0.2, -kPi + 0.01, 4.5e-4};
  const double* p[] = {rig};
  double r[4];
  ASSERT_TRUE(cost->Evaluate(p, r, nullptr));
  EXPECT_NEAR(r[0], 2.0, 1e-12);
  EXPECT_NEAR(r[1], 0.0, 1e-12);
  EXPECT_NEAR(r[2], 0.2, 1e-9);
  EXPECT_NEAR(r[3], -1.0, 1e-9);
}

}  // namespace
}  // namespace ofsfuse::factors
