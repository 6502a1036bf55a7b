#include "factors/interpolated_camera_pose_factor.h"

#include <algorithm>
#include <memory>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"

namespace ofsfuse::factors {
namespace {

// Jacobians against central differences, element-wise with a tolerance relative to the block's
// largest entry: entries that are zero analytically come out as 1e-14 numerically, which
// GradientChecker's purely relative test flags.
void ExpectJacobiansMatch(const ceres::GradientChecker::ProbeResults& res, double rel_tol) {
  ASSERT_TRUE(res.return_value);
  for (size_t b = 0; b < res.local_jacobians.size(); ++b) {
    const ceres::Matrix& J = res.local_jacobians[b];
    const ceres::Matrix& N = res.local_numeric_jacobians[b];
    const double scale = std::max(1.0, J.cwiseAbs().maxCoeff());
    EXPECT_LE((J - N).cwiseAbs().maxCoeff(), rel_tol * scale) << "block " << b << "\n"
                                                              << J << "\n vs \n" << N;
  }
}

// T_k = identity, T_k+1 = pure rotation by 0.2 rad about a point: at s = 0.5 the constant-twist
// pose is the rotation by 0.1 about the same point (a chord midpoint would be off the arc).
TEST(InterpolatedCameraPoseFactor, ResidualOfHandComputedArc) {
  const Eigen::Vector2d c(0.0, 1.0);  // centre of rotation in G
  auto rot_about_c = [&](double a) {
    const Eigen::Vector2d t = c - Rotation2(a) * c;
    return Eigen::Vector3d(t.x(), t.y(), a);
  };
  const Eigen::Vector3d p0(0.0, 0.0, 0.0), p1 = rot_about_c(0.2), mid = rot_about_c(0.1);
  InterpolatedCameraPoseFactor f(mid, 0.5, Eigen::Matrix3d::Identity());
  double r[3];
  f(p0.data(), p1.data(), r);
  EXPECT_NEAR(r[0], 0.0, 1e-12);
  EXPECT_NEAR(r[1], 0.0, 1e-12);
  EXPECT_NEAR(r[2], 0.0, 1e-12);
  // Against the chord midpoint the residual is the sagitta 1 - cos(0.1) along the radius.
  const Eigen::Vector3d chord = 0.5 * (p0 + p1);
  InterpolatedCameraPoseFactor g(chord, 0.5, Eigen::Matrix3d::Identity());
  g(p0.data(), p1.data(), r);
  EXPECT_NEAR(Eigen::Vector2d(r[0], r[1]).norm(), 1.0 - std::cos(0.1), 1e-12);
  // s = 0 and s = 1 reproduce the end poses.
  double r0[3], r1[3];
  InterpolatedCameraPoseFactor(p0, 0.0, Eigen::Matrix3d::Identity())(p0.data(), p1.data(), r0);
  InterpolatedCameraPoseFactor(p1, 1.0, Eigen::Matrix3d::Identity())(p0.data(), p1.data(), r1);
  EXPECT_NEAR(Eigen::Vector3d(r0[0], r0[1], r0[2]).norm(), 0.0, 1e-12);
  EXPECT_NEAR(Eigen::Vector3d(r1[0], r1[1], r1[2]).norm(), 0.0, 1e-12);
}

TEST(InterpolatedCameraPoseFactor, JacobiansMatchNumericNearThetaZeroAndTheWrap) {
  Se2Manifold se2;
  const Eigen::Matrix3d S = SqrtInformationFromSigmas<3>(Eigen::Vector3d(0.0025, 0.0025, 0.0062));
  for (double yaw0 : {0.4, kPi - 1e-4, -kPi + 1e-6}) {
    for (double theta : {0.0, 1e-6, 9.99e-4, 1.001e-3, 0.1}) {
      for (double s : {0.0, 0.37, 1.0}) {
        const double p0[3] = {0.2, -0.1, yaw0};
        const double p1[3] = {0.203, -0.098, WrapAngle(yaw0 + theta)};
        std::unique_ptr<ceres::CostFunction> cost(InterpolatedCameraPoseFactor::Create(
            Eigen::Vector3d(0.201, -0.099, WrapAngle(yaw0 + 0.5 * theta + 1e-3)), s, S));
        std::vector<const ceres::Manifold*> manifolds{&se2, &se2};
        ceres::GradientChecker checker(cost.get(), &manifolds, ceres::NumericDiffOptions());
        const double* params[] = {p0, p1};
        ceres::GradientChecker::ProbeResults res;
        checker.Probe(params, 1e-6, &res);
        SCOPED_TRACE(testing::Message() << "yaw0 " << yaw0 << " theta " << theta << " s " << s);
        ExpectJacobiansMatch(res, 1e-6);
      }
    }
  }
}

// T_k held, one noise-free fix at s = 0.3: the solve returns T_k+1.
TEST(InterpolatedCameraPoseFactor, TinySolveRecoversTheNextPose) {
  const SE2d T0(0.5, 0.5, 3.0), T1 = T0 * SE2d::Exp(Eigen::Vector3d(0.05, 0.01, 0.4));
  const SE2d Ts = Interpolate(T0, T1, 0.3);
  double p0[3], p1[3] = {0.5, 0.5, 3.0};
  T0.ToArray(p0);
  ceres::Problem problem;
  problem.AddParameterBlock(p0, 3, new Se2Manifold);
  problem.AddParameterBlock(p1, 3, new Se2Manifold);
  problem.SetParameterBlockConstant(p0);
  const Eigen::Matrix3d S = SqrtInformationFromSigmas<3>(Eigen::Vector3d(0.0025, 0.0025, 0.0062));
  problem.AddResidualBlock(InterpolatedCameraPoseFactor::Create(
                               Eigen::Vector3d(Ts.x(), Ts.y(), Ts.yaw()), 0.3, S),
                           nullptr, p0, p1);
  ceres::Solver::Options opt;
  opt.function_tolerance = 1e-14;
  opt.parameter_tolerance = 1e-14;
  opt.gradient_tolerance = 1e-14;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  // One fix of 3 DoF at s = 0.3 determines the 3 DoF of T_k+1 (the map s -> pose is invertible).
  EXPECT_NEAR(p1[0], T1.x(), 1e-8);
  EXPECT_NEAR(p1[1], T1.y(), 1e-8);
  EXPECT_NEAR(WrapAngle(p1[2] - T1.yaw()), 0.0, 1e-8);
}

}  // namespace
}  // namespace ofsfuse::factors
