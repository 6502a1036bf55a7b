#include "factors/camera_pose_factor.h"

#include <memory>
#include <random>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"

namespace ofsfuse::factors {
namespace {

TEST(CameraPoseFactor, ResidualIsWhitenedAdditiveErrorWithWrappedYaw) {
  const Eigen::Matrix3d S = SqrtInformationFromSigmas<3>(Eigen::Vector3d(0.002, 0.004, 0.01));
  CameraPoseFactor f(Eigen::Vector3d(1.0, 2.0, kPi - 0.01), S);
  const double pose[3] = {1.001, 1.996, -kPi + 0.01};  // 0.02 rad across the wrap
  double r[3];
  f(pose, r);
  EXPECT_NEAR(r[0], 0.001 / 0.002, 1e-9);
  EXPECT_NEAR(r[1], -0.004 / 0.004, 1e-9);
  EXPECT_NEAR(r[2], 0.02 / 0.01, 1e-9);
}

TEST(CameraPoseFactor, FullCovarianceWhitensToIdentity) {
  Eigen::Matrix3d cov;
  cov << 4e-6, 1e-6, 2e-6, 1e-6, 9e-6, -1e-6, 2e-6, -1e-6, 1e-4;
  const Eigen::Matrix3d S = SqrtInformation<3>(cov);
  EXPECT_TRUE((S * cov * S.transpose()).isApprox(Eigen::Matrix3d::Identity(), 1e-9));
  // r^T r = e^T cov^-1 e for a hand-picked e.
  CameraPoseFactor f(Eigen::Vector3d::Zero(), S);
  const Eigen::Vector3d e(0.001, -0.002, 0.01);
  double r[3];
  f(e.data(), r);
  EXPECT_NEAR(Eigen::Vector3d(r[0], r[1], r[2]).squaredNorm(), e.dot(cov.inverse() * e), 1e-6);
}

TEST(CameraPoseFactor, JacobianMatchesNumericNearTheWrap) {
  Se2Manifold se2;
  Eigen::Matrix3d cov;
  cov << 4e-6, 1e-6, 2e-6, 1e-6, 9e-6, -1e-6, 2e-6, -1e-6, 1e-4;
  for (double yaw : {0.3, kPi - 1e-5, -kPi + 1e-5, kPi}) {
    std::unique_ptr<ceres::CostFunction> cost(
        CameraPoseFactor::Create(Eigen::Vector3d(0.1, 0.2, kPi - 2e-3), SqrtInformation<3>(cov)));
    std::vector<const ceres::Manifold*> manifolds{&se2};
    ceres::GradientChecker checker(cost.get(), &manifolds, ceres::NumericDiffOptions());
    const double pose[3] = {0.11, 0.19, yaw};
    const double* params[] = {pose};
    ceres::GradientChecker::ProbeResults res;
    EXPECT_TRUE(checker.Probe(params, 1e-7, &res)) << yaw << res.error_log;
  }
}

// Many noisy fixes of one pose: the estimate is their mean, within 4 sd = 4 sigma / sqrt(n).
TEST(CameraPoseFactor, TinySolveAveragesFixes) {
  const Eigen::Vector3d sigma(0.0025, 0.0025, 0.0062);
  const Eigen::Vector3d truth(0.5, -0.3, kPi - 0.002);
  std::mt19937 rng(3);
  std::normal_distribution<double> n01;
  double pose[3] = {0.0, 0.0, 0.0};
  ceres::Problem problem;
  problem.AddParameterBlock(pose, 3, new Se2Manifold);
  const int n = 50;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d z(truth(0) + sigma(0) * n01(rng), truth(1) + sigma(1) * n01(rng),
                            WrapAngle(truth(2) + sigma(2) * n01(rng)));
    problem.AddResidualBlock(
        CameraPoseFactor::Create(z, SqrtInformationFromSigmas<3>(sigma)), nullptr, pose);
  }
  ceres::Solver::Options opt;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  EXPECT_NEAR(pose[0], truth(0), 4 * sigma(0) / std::sqrt(n));
  EXPECT_NEAR(pose[1], truth(1), 4 * sigma(1) / std::sqrt(n));
  EXPECT_NEAR(WrapAngle(pose[2] - truth(2)), 0.0, 4 * sigma(2) / std::sqrt(n));
}

}  // namespace
}  // namespace ofsfuse::factors
