// Formation simulator (sim/formation.h): robots never collide, each has its own rig and drift,
// the one-robot simulator is unchanged, and the camera error has the documented structure: one
// frame's fixes, with the run's survey error taken off, are N(0, joint covariance) with the
// cross-covariance J_a Sigma_f J_b^T.
#include "sim/formation.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <cmath>

#include "core/error.h"

namespace ofsfuse::sim {
namespace {

FormationConfig Config(int robots, double duration = 60.0, std::uint64_t seed = 3) {
  FormationConfig c;
  c.base.seed = seed;
  c.base.duration_s = duration;
  c.base.camera_rate_hz = 1.0;
  c.robots = robots;
  return c;
}

TEST(Formation, RobotsKeepApartAndDifferInRigAndDrift) {
  for (int n : {2, 3, 4}) {
    const FormationRun run = SimulateFormation(Config(n, 120.0, 5));
    SCOPED_TRACE(n);
    ASSERT_EQ(run.robots.size(), static_cast<size_t>(n));
    // Two 0.3 m-radius bodies (sensors at r ~ 0.26 m) touch at 0.6 m.
    EXPECT_GT(run.min_distance_m, 0.6) << n << " robots";
    for (int r = 1; r < n; ++r) {
      EXPECT_NE(run.robots[r].rig.sensors[0].scale_m_per_count,
                run.robots[0].rig.sensors[0].scale_m_per_count);
      EXPECT_EQ(run.robots[r].ofs.epochs.size(), run.robots[0].ofs.epochs.size());
      EXPECT_EQ(run.robots[r].camera.size(), run.frames.size());
      // Different drift realisations: the lost motion of sensor 0 differs.
      const auto& ea = run.robots[0].exact_counts[500][0];
      const auto& da = run.robots[0].drifted_counts[500][0];
      const auto& eb = run.robots[r].exact_counts[500][0];
      const auto& db = run.robots[r].drifted_counts[500][0];
      EXPECT_NE((ea - da).x(), (eb - db).x());
    }
  }
}

// The formation motion's body velocity is the derivative of its pose (the OFS counts are
// integrated from it): central differences over 1 ms agree to 1e-6 m/s.
TEST(Formation, BodyVelocityIsTheDerivativeOfThePose) {
  const FormationConfig c = Config(3);
  for (int r = 0; r < 3; ++r) {
    const FormationMotion m(c, r);
    for (double t : {4.0, 17.3, 42.0}) {
      const double h = 1e-4;
      const SE2d a = m.At(t - h).T_GB, b = m.At(t + h).T_GB;
      const Eigen::Vector3d xi = a.Between(b).Log() / (2 * h);
      EXPECT_NEAR((xi - m.At(t).vel_B).norm(), 0.0, 1e-6) << r << " " << t;
    }
  }
}

TEST(Formation, OneFramesFixesFollowTheJointCovariance) {
  // Mean NEES of the stacked 9-vector (3 robots) over frames and seeds is 9; 4 seeds x 120
  // frames: sd of the mean sqrt(2 * 9 / 480) = 0.19, bound 4 sd. Block-diagonal (ignoring the
  // cross-covariance) would still average ~9 (the trace), so the cross terms are checked by the
  // mean product of two robots' x errors against J_a Sigma J_b^T.
  double nees = 0.0, cross = 0.0, cross_expected = 0.0;
  int n = 0;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const FormationRun run = SimulateFormation(Config(3, 120.0, seed));
    const SE2d Ds_inv =
        SE2d(run.survey_delta(0), run.survey_delta(1), run.survey_delta(2)).Inverse();
    for (size_t j = 0; j < run.frames.size(); ++j) {
      Eigen::Matrix<double, 9, 1> e;
      Eigen::Matrix<double, 9, 9> P = Eigen::Matrix<double, 9, 9>::Zero();
      Eigen::Matrix3d J[3];
      for (int r = 0; r < 3; ++r) {
        const CameraFix& f = run.robots[r].camera[j];
        const SE2d z = Ds_inv * f.T_GB;
        const SE2d& T = run.robots[r].camera_truth[j];
        e.segment<3>(3 * r) << z.x() - T.x(), z.y() - T.y(), WrapAngle(z.yaw() - T.yaw());
        J[r] = Eigen::Matrix3d::Identity();
        J[r](0, 2) = -f.T_GB.y();
        J[r](1, 2) = f.T_GB.x();
        P.block<3, 3>(3 * r, 3 * r) = f.cov;
      }
      for (int a = 0; a < 3; ++a) {
        for (int b = 0; b < 3; ++b) {
          if (a != b) P.block<3, 3>(3 * a, 3 * b) = J[a] * run.frames[j].cov * J[b].transpose();
        }
      }
      nees += e.dot(P.ldlt().solve(e));
      cross += e(0) * e(3);
      cross_expected += P(0, 3);
      ++n;
    }
  }
  EXPECT_NEAR(nees / n, 9.0, 4 * std::sqrt(18.0 / n));
  // E[e_x,a e_x,b] = Sigma_xx + y_a y_b Sigma_yaw ~ (1.5 mm)^2; its estimate's sd is about
  // sigma_a sigma_b / sqrt(n) with sigma ~ 3 mm: 4 sd = 4 * 9e-6 / sqrt(480) = 1.6e-6.
  EXPECT_NEAR(cross / n, cross_expected / n, 1.7e-6);
  EXPECT_GT(cross_expected / n, 1.5e-6);
}

TEST(Formation, RejectsBadConfigurations) {
  EXPECT_THROW(SimulateFormation(Config(1)), InputError);
  EXPECT_THROW(SimulateFormation(Config(5)), InputError);
  FormationConfig c = Config(2);
  c.base.scenario = Scenario::kPhase1;
  EXPECT_THROW(SimulateFormation(c), InputError);
  c = Config(2);
  c.frame_sigma_xy_m = -1.0;
  EXPECT_THROW(SimulateFormation(c), InputError);
}

}  // namespace
}  // namespace ofsfuse::sim
