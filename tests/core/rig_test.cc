#include "core/rig.h"

#include <Eigen/Dense>
#include <gtest/gtest.h>

namespace ofsfuse {
namespace {

Rig TestRig() {
  Rig rig;
  rig.sensors = {
      {"ofs0", Eigen::Vector2d(0.0, 0.259), 0.0, 5.0e-4, +1},
      {"ofs1", Eigen::Vector2d(-0.226, -0.130), 1.9, 5.2e-4, +1},
      {"ofs2", Eigen::Vector2d(0.222, -0.128), -2.5, 4.9e-4, -1},
  };
  return rig;
}

// Counts a chip would report for the body motion T(tau) = Exp(tau xi), tau in [0, 1]: the
// displacement of the sensor point over the table, accumulated in the sensor's instantaneous
// frame, one chord per step. Independent of PredictCounts' algebra.
Eigen::Vector2d IntegrateCounts(const OfsSensor& s, const Eigen::Vector3d& xi, int steps) {
  Eigen::Vector2d counts = Eigen::Vector2d::Zero();
  for (int i = 0; i < steps; ++i) {
    const SE2d a = SE2d::Exp(xi * (double(i) / steps));
    const SE2d b = SE2d::Exp(xi * (double(i + 1) / steps));
    const SE2d m = SE2d::Exp(xi * ((i + 0.5) / steps));
    const Eigen::Vector2d d_G = b * s.p_B - a * s.p_B;
    Eigen::Vector2d d_S = Rotation2(-(m.yaw() + s.mount_angle_rad)) * d_G;
    d_S.y() *= s.handedness;
    counts += d_S / s.scale_m_per_count;
  }
  return counts;
}

TEST(PredictCounts, MatchesFinelyIntegratedMotion) {
  const Rig rig = TestRig();
  const Eigen::Vector3d twists[] = {{0.002, -0.001, 0.0},
                                    {0.0, 0.0, 0.003},
                                    {0.05, 0.02, 0.4},
                                    {-0.1, 0.03, -1.2}};
  for (const Eigen::Vector3d& xi : twists) {
    for (const OfsSensor& s : rig.sensors) {
      const Eigen::Vector2d exact = PredictCounts<double>(s, xi);
      // The chord-per-step integration has an O(1/steps^2) error (~1e-8 counts at 10 kHz for
      // the largest twist); one Richardson step with 20 kHz removes it.
      const Eigen::Vector2d integrated =
          (4.0 * IntegrateCounts(s, xi, 20000) - IntegrateCounts(s, xi, 10000)) / 3.0;
      EXPECT_NEAR((exact - integrated).norm(), 0.0, 1e-9) << s.name << " xi " << xi.transpose();
    }
  }
}

TEST(PredictCounts, HandednessMirrorsY) {
  OfsSensor s{"s", Eigen::Vector2d(0.1, 0.2), 0.3, 5e-4, +1};
  const Eigen::Vector3d xi(0.01, 0.02, 0.1);
  const Eigen::Vector2d right = PredictCounts<double>(s, xi);
  s.handedness = -1;
  const Eigen::Vector2d left = PredictCounts<double>(s, xi);
  EXPECT_DOUBLE_EQ(left.x(), right.x());
  EXPECT_DOUBLE_EQ(left.y(), -right.y());
}

TEST(ThesisA, StacksTheExactModelAndItsPseudoInverseRecoversTheTwist) {
  const Rig rig = TestRig();
  const Eigen::MatrixXd A = ThesisA(rig);
  const Eigen::MatrixXd A_pinv = ThesisAPseudoInverse(rig);
  ASSERT_EQ(A.rows(), 6);
  ASSERT_EQ(A_pinv.rows(), 3);
  EXPECT_NEAR((A_pinv * A - Eigen::Matrix3d::Identity()).norm(), 0.0, 1e-12);
  const Eigen::Vector3d xi(0.03, -0.02, 0.15);
  Eigen::VectorXd z(6);
  for (int i = 0; i < 3; ++i) z.segment<2>(2 * i) = PredictCounts<double>(rig.sensors[i], xi);
  EXPECT_NEAR((A * xi - z).norm(), 0.0, 1e-9);
  EXPECT_NEAR((A_pinv * z - xi).norm(), 0.0, 1e-12);
}

TEST(ThesisA, ThesisParametersMatchEquation510) {
  // A sensor on +y of the body, mount angle 0: tau = pi/2, r = |p|, sigma = 0.
  OfsSensor s{"s", Eigen::Vector2d(0.0, 0.26), 0.0, 5e-4, +1};
  const ThesisSensorParams p = ToThesisParams(s);
  EXPECT_NEAR(p.tau_rad, kPi / 2, 1e-15);
  EXPECT_NEAR(p.r_m, 0.26, 1e-15);
  EXPECT_EQ(p.sigma_rad, 0.0);
  Rig rig;
  rig.sensors = {s};
  const Eigen::MatrixXd A = ThesisA(rig);
  // Pure rotation theta moves this sensor along -x_B by r theta.
  EXPECT_NEAR(A(0, 2), -0.26 / 5e-4, 1e-9);
  EXPECT_NEAR(A(1, 2), 0.0, 1e-9);
}

TEST(ThesisA, LinearisedFormConvergesToExactModelAsStepShrinks) {
  // The thesis uses the relative translation t_rel in place of rho (DESIGN.md): the relative
  // error of A [t_rel; theta] is O(theta), so it must shrink linearly with the step.
  const Rig rig = TestRig();
  const Eigen::MatrixXd A = ThesisA(rig);
  const Eigen::Vector3d xi_unit(0.1, 0.05, 0.5);
  double previous = 0.0;
  for (int k = 0; k < 5; ++k) {
    const double h = std::pow(0.1, k);
    const Eigen::Vector3d xi = h * xi_unit;
    const SE2d T = SE2d::Exp(xi);
    const Eigen::Vector3d thesis_input(T.x(), T.y(), T.yaw());
    Eigen::VectorXd exact(6);
    for (int i = 0; i < 3; ++i) exact.segment<2>(2 * i) = PredictCounts<double>(rig.sensors[i], xi);
    const double rel = (A * thesis_input - exact).norm() / exact.norm();
    if (k > 0) {
      EXPECT_NEAR(rel / previous, 0.1, 0.01) << "step " << h;
    }
    previous = rel;
  }
  EXPECT_LT(previous, 1e-4);
}

TEST(ThesisA, PseudoInverseOfOneSensorIsMinimumNorm) {
  Rig rig = TestRig();
  rig.sensors.resize(1);
  const Eigen::MatrixXd A = ThesisA(rig);
  const Eigen::MatrixXd A_pinv = ThesisAPseudoInverse(rig);
  // Moore-Penrose conditions.
  EXPECT_NEAR((A * A_pinv * A - A).norm() / A.norm(), 0.0, 1e-12);
  EXPECT_NEAR((A_pinv * A * A_pinv - A_pinv).norm() / A_pinv.norm(), 0.0, 1e-12);
}

}  // namespace
}  // namespace ofsfuse
