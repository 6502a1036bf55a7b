// The camera fix through a frame's shared correction and the correction's prior: the residual
// on hand-computed cases, delta = 0 equal to the interpolated camera factor, Jacobians against
// central differences, and a tiny solve in which two robots' fixes of one frame recover the
// correction.
#include "factors/shared_camera_fix_factor.h"

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include <memory>

#include "factors/camera_correction_prior_factor.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"

namespace ofsfuse::factors {
namespace {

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

TEST(SharedCameraFixFactor, ZeroCorrectionIsTheInterpolatedFactor) {
  const double p0[3] = {0.2, -0.1, 0.4}, p1[3] = {0.21, -0.095, 0.43}, zero[3] = {0, 0, 0};
  const Eigen::Vector3d z(0.204, -0.098, 0.41);
  const Eigen::Matrix3d S = SqrtInformationFromSigmas<3>(Eigen::Vector3d(0.0025, 0.001, 0.006));
  double a[3], b[3];
  SharedCameraFixFactor(z, 0.37, S)(p0, p1, zero, a);
  InterpolatedCameraPoseFactor(z, 0.37, S)(p0, p1, b);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(a[i], b[i]);
}

// A pose at (1, 0, 0.3) seen through delta = (0.01, -0.02, pi/2): R(pi/2) (1, 0) + (0.01,
// -0.02) = (0.01, 0.98), yaw 0.3 + pi/2.
TEST(SharedCameraFixFactor, ResidualOfHandComputedCorrection) {
  const double p[3] = {1.0, 0.0, 0.3}, delta[3] = {0.01, -0.02, kPi / 2};
  SharedCameraFixFactor f(Eigen::Vector3d(0.01, 0.98, 0.3 + kPi / 2), 0.0,
                          Eigen::Matrix3d::Identity());
  double r[3];
  f(p, p, delta, r);
  EXPECT_NEAR(r[0], 0.0, 1e-15);
  EXPECT_NEAR(r[1], 0.0, 1e-15);
  EXPECT_NEAR(r[2], 0.0, 1e-15);
  SharedCameraFixFactor g(Eigen::Vector3d(0.0, 1.0, 0.3), 0.0, Eigen::Matrix3d::Identity() * 2.0);
  g(p, p, delta, r);
  EXPECT_NEAR(r[0], 2.0 * 0.01, 1e-15);
  EXPECT_NEAR(r[1], 2.0 * -0.02, 1e-15);
  EXPECT_NEAR(r[2], 2.0 * kPi / 2, 1e-15);
}

TEST(SharedCameraFixFactor, JacobiansMatchNumeric) {
  Se2Manifold se2;
  const Eigen::Matrix3d S = SqrtInformationFromSigmas<3>(Eigen::Vector3d(0.0025, 0.001, 0.0062));
  for (double yaw0 : {0.4, kPi - 1e-4}) {
    for (double dyaw : {0.0, 0.003, -1.0}) {
      for (double s : {0.0, 0.37, 1.0}) {
        const double p0[3] = {0.2, -0.1, yaw0};
        const double p1[3] = {0.203, -0.098, WrapAngle(yaw0 + 0.02)};
        const double delta[3] = {0.002, -0.001, dyaw};
        std::unique_ptr<ceres::CostFunction> cost(
            SharedCameraFixFactor::Create(Eigen::Vector3d(0.19, -0.1, yaw0), s, S));
        std::vector<const ceres::Manifold*> manifolds{&se2, &se2, nullptr};
        ceres::GradientChecker checker(cost.get(), &manifolds, ceres::NumericDiffOptions());
        const double* params[] = {p0, p1, delta};
        ceres::GradientChecker::ProbeResults res;
        checker.Probe(params, 1e-6, &res);
        SCOPED_TRACE(testing::Message() << "yaw0 " << yaw0 << " dyaw " << dyaw << " s " << s);
        ExpectJacobiansMatch(res, 1e-6);
      }
    }
  }
}

TEST(CameraCorrectionPriorFactor, ResidualAndAnalyticJacobian) {
  Eigen::Matrix3d cov;
  cov << 4e-6, 1e-6, 0, 1e-6, 2e-6, 0, 0, 0, 3e-6;
  const Eigen::Matrix3d S = SqrtInformation<3>(cov);
  std::unique_ptr<ceres::CostFunction> cost(CameraCorrectionPriorFactor::Create(S));
  const double delta[3] = {0.001, -0.002, 0.0005};
  const double* params[] = {delta};
  double r[3];
  ASSERT_TRUE(cost->Evaluate(params, r, nullptr));
  const Eigen::Vector3d d(delta[0], delta[1], delta[2]);
  // |r|^2 is the Mahalanobis distance of delta under cov.
  EXPECT_NEAR(Eigen::Vector3d(r[0], r[1], r[2]).squaredNorm(), d.dot(cov.inverse() * d), 1e-9);
  const std::vector<const ceres::Manifold*>* no_manifolds = nullptr;
  ceres::GradientChecker checker(cost.get(), no_manifolds, ceres::NumericDiffOptions());
  ceres::GradientChecker::ProbeResults res;
  checker.Probe(params, 1e-9, &res);
  ExpectJacobiansMatch(res, 1e-9);
}

// Two robots at known poses (held constant), their fixes of one frame taken through delta: the
// fixes' own noise is zero, so the solve recovers delta to the prior's pull, which is far below
// the tolerance (prior sd 10 mm / 1 deg, own sd 0.1 mm / 0.01 deg: the pull is ~1e-4 of delta).
TEST(SharedCameraFixFactor, TwoRobotsOfOneFrameRecoverTheCorrection) {
  const Eigen::Vector3d delta_true(0.004, -0.003, 0.002);
  const SE2d D(delta_true(0), delta_true(1), delta_true(2));
  double a[3] = {0.5, 0.2, 0.1}, b[3] = {-0.4, -0.3, 2.0};
  double delta[3] = {0, 0, 0};
  const Eigen::Matrix3d S_own =
      SqrtInformationFromSigmas<3>(Eigen::Vector3d(1e-4, 1e-4, 1e-4 * kPi / 180 * 100));
  ceres::Problem problem;
  for (double* p : {a, b}) {
    const SE2d z = D * SE2d::FromArray(p);
    problem.AddResidualBlock(SharedCameraFixFactor::Create(Eigen::Vector3d(z.x(), z.y(), z.yaw()),
                                                           0.0, S_own),
                             nullptr, p, p == a ? b : a, delta);
  }
  problem.AddResidualBlock(CameraCorrectionPriorFactor::Create(SqrtInformationFromSigmas<3>(
                               Eigen::Vector3d(0.01, 0.01, kPi / 180))),
                           nullptr, delta);
  problem.SetParameterBlockConstant(a);
  problem.SetParameterBlockConstant(b);
  ceres::Solver::Options o;
  ceres::Solver::Summary s;
  ceres::Solve(o, &problem, &s);
  EXPECT_NEAR(delta[0], delta_true(0), 1e-6);
  EXPECT_NEAR(delta[1], delta_true(1), 1e-6);
  EXPECT_NEAR(delta[2], delta_true(2), 1e-6);
}

}  // namespace
}  // namespace ofsfuse::factors
