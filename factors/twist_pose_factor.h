// Constant-twist pose propagation between two pose states (the EKF's process model in graph form).
#pragma once

#include <ceres/sized_cost_function.h>

#include <Eigen/Core>
#include <cmath>

#include "core/se2.h"
#include "core/twist_propagation.h"

namespace ofsfuse::factors {

// Residual of pose_b (at t + tau) against pose_a (at t) propagated by the twist-rate state v of
// the OFS interval containing (t, t + tau] (baseline/ekf.h "Process model";
// core/twist_propagation.h):
//   e = pose_b [-] PropagatePose(pose_a, v, tau)   (x, y additive in G, yaw wrapped)
//   r = S e,  S = diag(1 / (sigma_xy sqrt(tau)), 1 / (sigma_xy sqrt(tau)), 1 / (sigma_yaw
//   sqrt(tau)))
// sigma_*: the pose process-noise densities (EkfOptions::pose_sigma_*), m/sqrt(s), rad/sqrt(s).
// Jacobians: dr/dpose_a = -S J_pose, dr/dv = -S J_twist_rate, dr/dpose_b = S (the SE(2) chart
// of factors/se2_manifold.h has the identity plus-Jacobian).
class TwistPoseFactor final : public ceres::SizedCostFunction<3, 3, 3, 3> {
 public:
  TwistPoseFactor(double tau_s, double sigma_xy, double sigma_yaw)
      : tau_s_(tau_s),
        s_xy_(1.0 / (sigma_xy * std::sqrt(tau_s))),
        s_yaw_(1.0 / (sigma_yaw * std::sqrt(tau_s))) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
    const Eigen::Map<const Eigen::Vector3d> pose_a(parameters[0]), v(parameters[1]),
        pose_b(parameters[2]);
    const PosePropagation pp = PropagatePose(pose_a, v, tau_s_);
    const Eigen::Vector3d S(s_xy_, s_xy_, s_yaw_);
    residuals[0] = S(0) * (pose_b(0) - pp.pose(0));
    residuals[1] = S(1) * (pose_b(1) - pp.pose(1));
    residuals[2] = S(2) * WrapAngle(pose_b(2) - pp.pose(2));
    if (jacobians == nullptr) return true;
    if (jacobians[0] != nullptr) Eigen::Map<RowMat3>{jacobians[0]} = -(S.asDiagonal() * pp.J_pose);
    if (jacobians[1] != nullptr) {
      Eigen::Map<RowMat3>{jacobians[1]} = -(S.asDiagonal() * pp.J_twist_rate);
    }
    if (jacobians[2] != nullptr) Eigen::Map<RowMat3>{jacobians[2]} = RowMat3(S.asDiagonal());
    return true;
  }

 private:
  double tau_s_;
  double s_xy_, s_yaw_;  // 1 / (sigma sqrt(tau))
};

}  // namespace ofsfuse::factors
