// The constant-twist pose propagation of the EKF's process model (baseline/ekf.h) and of its
// factor-graph form (factors/twist_pose_factor.h): one rule, both estimators call it.
//   T' = T * Exp(v tau) on the (x, y, yaw) state: p' = p + R(yaw) V(theta) rho, yaw' = yaw +
//   theta, with rho = v_xy tau, theta = v_z tau (DESIGN.md's constant-twist assumption).
#pragma once

#include <Eigen/Core>

namespace ofsfuse {

// The propagated pose and its Jacobians with respect to the pose (3x3) and to the twist rate v
// (3x3), both on the additive (x, y, yaw) chart.
struct PosePropagation {
  Eigen::Vector3d pose;  // (x, y, yaw) of T', yaw wrapped
  Eigen::Matrix3d J_pose;
  Eigen::Matrix3d J_twist_rate;
};
PosePropagation PropagatePose(const Eigen::Vector3d& pose, const Eigen::Vector3d& v_B,
                              double tau_s);

}  // namespace ofsfuse
