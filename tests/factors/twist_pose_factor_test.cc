#include "factors/twist_pose_factor.h"

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include <memory>
#include <random>

#include "core/se2.h"
#include "factors/camera_pose_factor.h"
#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"

namespace ofsfuse::factors {
namespace {

// v = (0.2, 0, 0), tau = 0.5 s from (1, 2, pi/2): the body x axis is G's y, so the pose moves
// 0.1 m along y. pose_b off by (+1 mm, -2 mm, +0.01 rad), sigmas 1e-3 m/sqrt(s), 2e-2 rad/sqrt(s):
// the sds over 0.5 s are 7.07e-4 m and 1.414e-2 rad.
TEST(TwistPoseFactor, ResidualOfHandComputedCase) {
  TwistPoseFactor f(0.5, 1e-3, 2e-2);
  const double a[3] = {1.0, 2.0, kPi / 2}, v[3] = {0.2, 0.0, 0.0};
  const double b[3] = {1.001, 2.1 - 0.002, kPi / 2 + 0.01};
  const double* p[] = {a, v, b};
  double r[3];
  ASSERT_TRUE(f.Evaluate(p, r, nullptr));
  const double sd_xy = 1e-3 * std::sqrt(0.5), sd_yaw = 2e-2 * std::sqrt(0.5);
  EXPECT_NEAR(r[0], 0.001 / sd_xy, 1e-9);
  EXPECT_NEAR(r[1], -0.002 / sd_xy, 1e-9);
  EXPECT_NEAR(r[2], 0.01 / sd_yaw, 1e-9);
  // A turning twist lands on the SE(2) exponential: zero residual there.
  const double w[3] = {0.1, -0.05, 0.8};
  const SE2d T = SE2d(1.0, 2.0, 3.0) * SE2d::Exp(Eigen::Vector3d(w[0], w[1], w[2]) * 0.5);
  const double a2[3] = {1.0, 2.0, 3.0}, b2[3] = {T.x(), T.y(), T.yaw()};
  const double* p2[] = {a2, w, b2};
  ASSERT_TRUE(f.Evaluate(p2, r, nullptr));
  EXPECT_NEAR(Eigen::Vector3d(r[0], r[1], r[2]).norm(), 0.0, 1e-9);
}

TEST(TwistPoseFactor, JacobiansMatchNumericNearThetaZeroAndTheWrap) {
  Se2Manifold se2;
  std::vector<const ceres::Manifold*> manifolds{&se2, nullptr, &se2};
  for (double wz : {0.0, 1e-4, 0.7, -6.0}) {
    for (double yaw : {0.35, kPi - 1e-3}) {
      TwistPoseFactor f(0.1, 1e-3, 1e-3);
      ceres::GradientChecker checker(&f, &manifolds, ceres::NumericDiffOptions());
      const double a[3] = {0.2, -0.1, yaw}, v[3] = {0.15, -0.08, wz};
      const double b[3] = {0.21, -0.09, yaw + 0.02};
      const double* params[] = {a, v, b};
      ceres::GradientChecker::ProbeResults res;
      EXPECT_TRUE(checker.Probe(params, 1e-7, &res)) << wz << " " << yaw << res.error_log;
    }
  }
}

// Two fixed ends 1 s apart and one unknown twist: the twist is the one that joins them, the
// SE(2) log of the relative pose (to the fixes' sd / 1 s).
TEST(TwistPoseFactor, TinySolveRecoversTheJoiningTwist) {
  const Eigen::Vector3d xi(0.12, -0.05, 0.4);
  const SE2d A(0.5, -0.2, 1.0), B = A * SE2d::Exp(xi);
  double a[3] = {A.x(), A.y(), A.yaw()}, b[3] = {B.x(), B.y(), B.yaw()}, v[3] = {0, 0, 0};
  ceres::Problem problem;
  problem.AddParameterBlock(a, 3, new Se2Manifold);
  problem.AddParameterBlock(b, 3, new Se2Manifold);
  const Eigen::Matrix3d S = SqrtInformationFromSigmas<3>(Eigen::Vector3d(1e-4, 1e-4, 1e-4));
  problem.AddResidualBlock(CameraPoseFactor::Create(Eigen::Vector3d(a[0], a[1], a[2]), S), nullptr,
                           a);
  problem.AddResidualBlock(CameraPoseFactor::Create(Eigen::Vector3d(b[0], b[1], b[2]), S), nullptr,
                           b);
  problem.AddResidualBlock(new TwistPoseFactor(1.0, 1e-3, 1e-3), nullptr, a, v, b);
  ceres::Solver::Options o;
  ceres::Solver::Summary sum;
  ceres::Solve(o, &problem, &sum);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(v[i], xi(i), 1e-8) << i;
}

}  // namespace
}  // namespace ofsfuse::factors
