#include "factors/pose_prior_factor.h"

#include <memory>

#include <ceres/ceres.h>
#include <ceres/gradient_checker.h>
#include <gtest/gtest.h>

#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"

namespace ofsfuse::factors {
namespace {

TEST(PosePriorFactor, ResidualWrapsYaw) {
  PosePriorFactor f(Eigen::Vector3d(0.0, 1.0, -kPi + 0.1),
                    SqrtInformationFromSigmas<3>(Eigen::Vector3d(1.0, 0.5, 0.1)));
  const double pose[3] = {0.5, 0.0, kPi - 0.1};
  double r[3];
  f(pose, r);
  EXPECT_NEAR(r[0], 0.5, 1e-12);
  EXPECT_NEAR(r[1], -2.0, 1e-12);
  EXPECT_NEAR(r[2], -2.0, 1e-9);  // -0.2 rad the short way, / 0.1
}

TEST(PosePriorFactor, JacobianMatchesNumericAcrossTheWrap) {
  Se2Manifold se2;
  for (double yaw : {0.0, kPi - 1e-6, -kPi + 1e-6}) {
    std::unique_ptr<ceres::CostFunction> cost(PosePriorFactor::Create(
        Eigen::Vector3d(0.0, 0.0, kPi - 0.5), SqrtInformationFromSigmas<3>(Eigen::Vector3d(1, 1, 3))));
    std::vector<const ceres::Manifold*> manifolds{&se2};
    ceres::GradientChecker checker(cost.get(), &manifolds, ceres::NumericDiffOptions());
    const double pose[3] = {0.1, -0.2, yaw};
    const double* params[] = {pose};
    ceres::GradientChecker::ProbeResults res;
    EXPECT_TRUE(checker.Probe(params, 1e-7, &res)) << res.error_log;
  }
}

// Alone, the prior puts the pose on its mean (the short way round across +-pi).
TEST(PosePriorFactor, TinySolveReachesTheMeanAcrossTheWrap) {
  double pose[3] = {1.0, 1.0, kPi - 0.2};
  ceres::Problem problem;
  problem.AddParameterBlock(pose, 3, new Se2Manifold);
  problem.AddResidualBlock(
      PosePriorFactor::Create(Eigen::Vector3d(0.2, 0.3, -kPi + 0.2),
                              SqrtInformationFromSigmas<3>(Eigen::Vector3d(0.01, 0.01, 0.01))),
      nullptr, pose);
  ceres::Solver::Options opt;
  opt.function_tolerance = opt.parameter_tolerance = opt.gradient_tolerance = 1e-15;
  ceres::Solver::Summary sum;
  ceres::Solve(opt, &problem, &sum);
  EXPECT_NEAR(pose[0], 0.2, 1e-9);
  EXPECT_NEAR(pose[1], 0.3, 1e-9);
  EXPECT_NEAR(pose[2], -kPi + 0.2, 1e-9);
}

}  // namespace
}  // namespace ofsfuse::factors
