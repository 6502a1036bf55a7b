// Weak relative-pose factor across a time gap of the OFS log (docs/reliability.md "Time gaps").
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

// Between the poses T_a, T_b either side of a time gap (an OFS interval longer than the rig's
// limits.max_gap_s, whose readings are left out and across which no constant-twist factor is
// added), blocks [x, y, yaw] of T_GB:
//   e = (x_b - x_a, y_b - y_a, WrapAngle(yaw_b - yaw_a))   additive, in G
//   r = diag(1/sigma_xy, 1/sigma_xy, 1/sigma_yaw) e
// i.e. "the robot is somewhere near where it was": sigma_xy about a table (1 m), sigma_yaw pi.
// It keeps the problem well posed until a fix after the gap anchors the new segment, and then
// decides nothing (a fix's sigma is ~1e-3 of it). Additive in G, not a twist, so that its cost
// is bounded in yaw and never pulls the translation through a large rotation.
class PoseGapFactor {
 public:
  PoseGapFactor(double sigma_xy, double sigma_yaw)
      : w_xy_(1.0 / sigma_xy), w_yaw_(1.0 / sigma_yaw) {}

  template <typename T>
  bool operator()(const T* pose_a, const T* pose_b, T* residual) const {
    residual[0] = T(w_xy_) * (pose_b[0] - pose_a[0]);
    residual[1] = T(w_xy_) * (pose_b[1] - pose_a[1]);
    residual[2] = T(w_yaw_) * WrapAngle(pose_b[2] - pose_a[2]);
    return true;
  }

  static ceres::CostFunction* Create(double sigma_xy, double sigma_yaw) {
    return new ceres::AutoDiffCostFunction<PoseGapFactor, 3, 3, 3>(
        new PoseGapFactor(sigma_xy, sigma_yaw));
  }

 private:
  double w_xy_, w_yaw_;
};

}  // namespace ofsfuse::factors
