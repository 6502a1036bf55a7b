#include "factors/motion_smoothness_factor.h"

#include <memory>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include "factors/se2_manifold.h"

namespace ofsfuse::factors {
namespace {

// Straight motion at 0.1 m/s then 0.12 m/s along x_B, dt 0.01 s each, q_xy = 1 m/s/sqrt(s):
// r_x = (0.12 - 0.1) / (1 sqrt(0.01)) = 0.2.
TEST(MotionSmoothnessFactor, ResidualOfHandComputedCase) {
  MotionSmoothnessFactor f(0.01, 0.01, 1.0, 2.0);
  const double p0[3] = {0.0, 0.0, 0.5};
  const double p1[3] = {0.001 * std::cos(0.5), 0.001 * std::sin(0.5), 0.5};
  const double p2[3] = {0.0022 * std::cos(0.5), 0.0022 * std::sin(0.5), 0.5};
  double r[3];
  f(p0, p1, p2, r);
  EXPECT_NEAR(r[0], 0.2, 1e-9);
  EXPECT_NEAR(r[1], 0.0, 1e-9);
  EXPECT_NEAR(r[2], 0.0, 1e-9);
  // A constant twist (here a circle, with unequal dt) has zero residual.
  const SE2d T0(0.1, 0.2, kPi - 0.01);
  const Eigen::Vector3d v(0.2, -0.05, 0.8);  // body velocity
  const SE2d T1 = T0 * SE2d::Exp(v * 0.01), T2 = T1 * SE2d::Exp(v * 0.02);
  double q0[3], q1[3], q2[3];
  T0.ToArray(q0);
  T1.ToArray(q1);
  T2.ToArray(q2);
  MotionSmoothnessFactor(0.01, 0.02, 1.0, 2.0)(q0, q1, q2, r);
  EXPECT_NEAR(Eigen::Vector3d(r[0], r[1], r[2]).norm(), 0.0, 1e-9);
}

TEST(MotionSmoothnessFactor, JacobiansMatchNumericNearThetaZeroAndTheWrap) {
  Se2Manifold se2;
  for (double yaw0 : {0.1, kPi - 1e-4}) {
    for (double theta : {0.0, 1e-6, 1.0005e-3, 0.03}) {
      const double p0[3] = {0.0, 0.0, yaw0};
      const double p1[3] = {0.002, 0.001, WrapAngle(yaw0 + theta)};
      const double p2[3] = {0.0041, 0.0018, WrapAngle(yaw0 + 2.1 * theta)};
      std::unique_ptr<ceres::CostFunction> cost(
          MotionSmoothnessFactor::Create(0.01, 0.012, 1.0, 2.0));
      std::vector<const ceres::Manifold*> manifolds{&se2, &se2, &se2};
      ceres::GradientChecker checker(cost.get(), &manifolds, ceres::NumericDiffOptions());
      const double* params[] = {p0, p1, p2};
      ceres::GradientChecker::ProbeResults res;
      EXPECT_TRUE(checker.Probe(params, 1e-6, &res))
          << "yaw0 " << yaw0 << " theta " << theta << res.error_log;
    }
  }
}

// The analytic cost function (Create) against the autodiff reference (CreateAutoDiff).
TEST(MotionSmoothnessFactor, AnalyticJacobiansMatchAutoDiff) {
  std::unique_ptr<ceres::CostFunction> analytic(
      MotionSmoothnessFactor::Create(0.01, 0.013, 0.7, 1.9));
  std::unique_ptr<ceres::CostFunction> autodiff(
      MotionSmoothnessFactor::CreateAutoDiff(0.01, 0.013, 0.7, 1.9));
  int compared = 0;
  for (double yaw0 : {-0.4, kPi - 1e-4, -kPi + 1e-6}) {
    for (double theta : {0.0, 2e-7, 9.995e-4, -1.0005e-3, 0.03, -0.5}) {
      const double p0[3] = {0.3, 0.1, yaw0};
      const double p1[3] = {0.302, 0.101, WrapAngle(yaw0 + theta)};
      const double p2[3] = {0.3041, 0.1018, WrapAngle(yaw0 + 1.7 * theta + 1e-4)};
      const double* params[] = {p0, p1, p2};
      double ja[3][9] = {}, jd[3][9];
      double* pa[] = {ja[0], ja[1], ja[2]};
      double* pd[] = {jd[0], jd[1], jd[2]};
      double ra[3], rd[3];
      ASSERT_TRUE(analytic->Evaluate(params, ra, pa));
      ASSERT_TRUE(autodiff->Evaluate(params, rd, pd));
      for (int r = 0; r < 3; ++r) EXPECT_NEAR(ra[r], rd[r], 1e-9 * (1.0 + std::abs(rd[r])));
      for (int b = 0; b < 3; ++b) {
        for (int e = 0; e < 9; ++e) {
          EXPECT_NEAR(ja[b][e], jd[b][e], 1e-9 * (1.0 + std::abs(jd[b][e])))
              << "yaw0 " << yaw0 << " theta " << theta << " block " << b << " entry " << e;
          ++compared;
        }
      }
    }
  }
  EXPECT_EQ(compared, 18 * 27);
}

// T_0, T_1 held: the factor alone extrapolates the constant twist, T_2 = T_1 Exp(v dt_b).
TEST(MotionSmoothnessFactor, TinySolveExtrapolatesTheTwist) {
  const Eigen::Vector3d v(0.3, 0.1, -1.2);
  const SE2d T0(1.0, 1.0, -kPi + 0.005), T1 = T0 * SE2d::Exp(v * 0.01);
  const SE2d T2 = T1 * SE2d::Exp(v * 0.015);
  double p0[3], p1[3], p2[3];
  T0.ToArray(p0);
  T1.ToArray(p1);
  T1.ToArray(p2);
  ceres::Problem problem;
  for (double* p : {p0, p1, p2}) problem.AddParameterBlock(p, 3, new Se2Manifold);
  problem.SetParameterBlockConstant(p0);
  problem.SetParameterBlockConstant(p1);
  problem.AddResidualBlock(MotionSmoothnessFactor::Create(0.01, 0.015, 1.0, 2.0), nullptr, p0,
                           p1, p2);
  ceres::Solver::Options opt;
  opt.function_tolerance = opt.parameter_tolerance = opt.gradient_tolerance = 1e-15;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  EXPECT_NEAR(p2[0], T2.x(), 1e-9);
  EXPECT_NEAR(p2[1], T2.y(), 1e-9);
  EXPECT_NEAR(WrapAngle(p2[2] - T2.yaw()), 0.0, 1e-9);
}

}  // namespace
}  // namespace ofsfuse::factors
