// Prior on one pose (the first epoch's): weak by default, or the user's --initial-pose.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

// Residual of the pose block [x, y, yaw] of T_GB against a prior mean m with sqrt information S
// (DESIGN.md "Batch smoother": a weak prior on the first pose fixes the gauge when no fix
// constrains it, e.g. before the first fix or in a run without fixes):
//   e = (x - m_x, y - m_y, WrapAngle(yaw - m_yaw))   additive errors in G
//   r = S e
class PosePriorFactor {
 public:
  PosePriorFactor(const Eigen::Vector3d& mean_GB, const Eigen::Matrix3d& sqrt_info)
      : mean_GB_(mean_GB), sqrt_info_(sqrt_info) {}

  template <typename T>
  bool operator()(const T* pose, T* residual) const {
    Vec3<T> e;
    e(0) = pose[0] - T(mean_GB_(0));
    e(1) = pose[1] - T(mean_GB_(1));
    e(2) = WrapAngle(pose[2] - T(mean_GB_(2)));
    Eigen::Map<Vec3<T>> r(residual);
    r = sqrt_info_.cast<T>() * e;
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& mean_GB,
                                     const Eigen::Matrix3d& sqrt_info) {
    return new ceres::AutoDiffCostFunction<PosePriorFactor, 3, 3>(
        new PosePriorFactor(mean_GB, sqrt_info));
  }

 private:
  Eigen::Vector3d mean_GB_;
  Eigen::Matrix3d sqrt_info_;
};

}  // namespace ofsfuse::factors
