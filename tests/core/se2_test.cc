#include "core/se2.h"

#include <random>

#include <ceres/jet.h>
#include <gtest/gtest.h>

namespace ofsfuse {
namespace {

SE2d RandomPose(std::mt19937_64& rng, double yaw_range = kPi) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  return SE2d(2.0 * u(rng), 2.0 * u(rng), yaw_range * u(rng));
}

void ExpectPoseNear(const SE2d& a, const SE2d& b, double tol) {
  EXPECT_NEAR(a.x(), b.x(), tol);
  EXPECT_NEAR(a.y(), b.y(), tol);
  EXPECT_NEAR(WrapAngle(a.yaw() - b.yaw()), 0.0, tol);
}

TEST(WrapAngle, MapsIntoHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(WrapAngle(kPi), kPi);
  EXPECT_DOUBLE_EQ(WrapAngle(-kPi), kPi);
  EXPECT_NEAR(WrapAngle(3.0 * kPi), kPi, 1e-12);
  EXPECT_NEAR(WrapAngle(2.0 * kPi + 0.25), 0.25, 1e-12);
  EXPECT_NEAR(WrapAngle(-2.0 * kPi - 0.25), -0.25, 1e-12);
  EXPECT_NEAR(WrapAngle(-kPi + 1e-9), -kPi + 1e-9, 1e-15);
  EXPECT_DOUBLE_EQ(WrapAngle(0.0), 0.0);
}

TEST(SE2, ExpLogRoundTrip) {
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int i = 0; i < 2000; ++i) {
    // Span the small-angle branch, its threshold and large angles.
    const double scales[] = {1e-9, 5e-4, 1e-3, 2e-3, 0.1, 3.1};
    const double theta = scales[i % 6] * u(rng);
    const Eigen::Vector3d xi(u(rng), u(rng), theta);
    const Eigen::Vector3d back = SE2d::Exp(xi).Log();
    EXPECT_NEAR((back - xi).norm(), 0.0, 1e-12) << "theta " << theta;
    const SE2d T = RandomPose(rng);
    ExpectPoseNear(SE2d::Exp(T.Log()), T, 1e-12);
  }
}

TEST(SE2, ExpMatchesIntegratedConstantTwist) {
  // Integrate p' = R(yaw) v, yaw' = w for unit time with a fine Euler-midpoint scheme: the
  // closed form Exp must match it, which pins down the left Jacobian V(theta).
  const Eigen::Vector3d xi(0.3, -0.2, 1.1);
  const int n = 200000;
  double x = 0, y = 0, yaw = 0;
  for (int i = 0; i < n; ++i) {
    const double mid = yaw + 0.5 * xi(2) / n;
    x += (std::cos(mid) * xi(0) - std::sin(mid) * xi(1)) / n;
    y += (std::sin(mid) * xi(0) + std::cos(mid) * xi(1)) / n;
    yaw += xi(2) / n;
  }
  ExpectPoseNear(SE2d::Exp(xi), SE2d(x, y, yaw), 1e-9);
}

TEST(SE2, ComposeInverseIdentities) {
  std::mt19937_64 rng(2);
  for (int i = 0; i < 500; ++i) {
    const SE2d a = RandomPose(rng), b = RandomPose(rng), c = RandomPose(rng);
    ExpectPoseNear(a * a.Inverse(), SE2d(), 1e-12);
    ExpectPoseNear(a.Inverse() * a, SE2d(), 1e-12);
    ExpectPoseNear((a * b) * c, a * (b * c), 1e-12);
    ExpectPoseNear((a * b).Inverse(), b.Inverse() * a.Inverse(), 1e-12);
    ExpectPoseNear(a * a.Between(b), b, 1e-12);
    const Eigen::Vector2d p(0.3, -1.2);
    EXPECT_NEAR(((a * b) * p - a * (b * p)).norm(), 0.0, 1e-12);
    EXPECT_NEAR((a.Inverse() * (a * p) - p).norm(), 0.0, 1e-12);
  }
}

TEST(SE2, ActsAsRotationThenTranslation) {
  const SE2d T(1.0, 2.0, kPi / 2);
  const Eigen::Vector2d q = T * Eigen::Vector2d(1.0, 0.0);
  EXPECT_NEAR(q.x(), 1.0, 1e-15);
  EXPECT_NEAR(q.y(), 3.0, 1e-15);
}

TEST(SE2, InterpolationEndPointsAndMidpoint) {
  const SE2d a(0.5, -0.3, 3.0), b(1.5, 0.7, -2.9);  // crosses +-pi: the short way round
  ExpectPoseNear(Interpolate(a, b, 0.0), a, 1e-12);
  ExpectPoseNear(Interpolate(a, b, 1.0), b, 1e-12);
  // Closed form of the midpoint: a * Exp(xi / 2), with xi = Log(a^-1 b). Check it as an arc:
  // the relative rotation is split in half and the chord of the arc is consistent.
  const SE2d m = Interpolate(a, b, 0.5);
  const double dyaw = WrapAngle(b.yaw() - a.yaw());
  EXPECT_NEAR(WrapAngle(m.yaw() - a.yaw()), dyaw / 2, 1e-12);
  EXPECT_LT(std::abs(dyaw), 0.5);
  // Constant twist: the motion from a to m equals the motion from m to b.
  ExpectPoseNear(a.Between(m), m.Between(b), 1e-12);
  // Pure translation: the midpoint is the arithmetic mean.
  const SE2d c(0.0, 0.0, 0.4), d(2.0, -1.0, 0.4);
  ExpectPoseNear(Interpolate(c, d, 0.5), SE2d(1.0, -0.5, 0.4), 1e-12);
  // Pure rotation about a point: a quarter turn about the origin from (1, 0).
  const SE2d e(1.0, 0.0, 0.0), f(0.0, 1.0, kPi / 2);
  const double h = std::sqrt(0.5);
  ExpectPoseNear(Interpolate(e, f, 0.5), SE2d(h, h, kPi / 4), 1e-12);
}

TEST(SE2, JetMatchesDoubleAndDifferentiates) {
  using J = ceres::Jet<double, 3>;
  const Eigen::Vector3d xi_d(0.2, -0.1, 4e-4);  // small-angle branch
  Vec3<J> xi;
  for (int i = 0; i < 3; ++i) xi(i) = J(xi_d(i), i);
  const SE2<J> T = SE2<J>::Exp(xi);
  const SE2d Td = SE2d::Exp(xi_d);
  EXPECT_NEAR(T.x().a, Td.x(), 1e-15);
  EXPECT_NEAR(T.y().a, Td.y(), 1e-15);
  EXPECT_NEAR(T.yaw().a, Td.yaw(), 1e-15);
  // d(Exp)/d(xi) against central differences, on both branches.
  for (double theta : {4e-4, 0.7}) {
    const Eigen::Vector3d x0(0.2, -0.1, theta);
    for (int i = 0; i < 3; ++i) xi(i) = J(x0(i), i);
    const SE2<J> Tj = SE2<J>::Exp(xi);
    const Vec3<J> log_j = Tj.Log();
    for (int k = 0; k < 3; ++k) {
      const double h = 1e-6;
      Eigen::Vector3d xp = x0, xm = x0;
      xp(k) += h;
      xm(k) -= h;
      const SE2d Tp = SE2d::Exp(xp), Tm = SE2d::Exp(xm);
      EXPECT_NEAR(Tj.x().v(k), (Tp.x() - Tm.x()) / (2 * h), 1e-8);
      EXPECT_NEAR(Tj.y().v(k), (Tp.y() - Tm.y()) / (2 * h), 1e-8);
      EXPECT_NEAR(Tj.yaw().v(k), (Tp.yaw() - Tm.yaw()) / (2 * h), 1e-8);
      // Log(Exp(xi)) = xi: its Jacobian is the identity.
      for (int r = 0; r < 3; ++r) EXPECT_NEAR(log_j(r).v(k), r == k ? 1.0 : 0.0, 1e-12);
    }
  }
}

TEST(SE2, CastRoundTrip) {
  const SE2d a(0.1, 0.2, -0.3);
  const SE2<ceres::Jet<double, 2>> j = a.cast<ceres::Jet<double, 2>>();
  EXPECT_EQ(j.yaw().a, a.yaw());
  EXPECT_EQ(j.x().v.norm(), 0.0);
}

}  // namespace
}  // namespace ofsfuse
