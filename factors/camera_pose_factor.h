// Absolute pose factor of a camera fix taken at an OFS epoch.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

// Residual of a camera fix z = (x, y, yaw) of T_GB against the pose block [x, y, yaw] at the
// same time (DESIGN.md "Camera model", "Files"):
//   e = (x - z_x, y - z_y, WrapAngle(yaw - z_yaw))   additive errors in G
//   r = S e,  S^T S = cov^-1                          (cov of the fix, or the rig sigmas)
// Fixes between epochs use InterpolatedCameraPoseFactor instead. Fixes share one T_GC error
// (ground markers measured once), which independent factors ignore: slightly overconfident.
class CameraPoseFactor {
 public:
  CameraPoseFactor(const Eigen::Vector3d& z_GB, const Eigen::Matrix3d& sqrt_info)
      : z_GB_(z_GB), sqrt_info_(sqrt_info) {}

  template <typename T>
  bool operator()(const T* pose, T* residual) const {
    Vec3<T> e;
    e(0) = pose[0] - T(z_GB_(0));
    e(1) = pose[1] - T(z_GB_(1));
    e(2) = WrapAngle(pose[2] - T(z_GB_(2)));
    Eigen::Map<Vec3<T>> r(residual);
    r = sqrt_info_.cast<T>() * e;
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& z_GB,
                                     const Eigen::Matrix3d& sqrt_info) {
    return new ceres::AutoDiffCostFunction<CameraPoseFactor, 3, 3>(
        new CameraPoseFactor(z_GB, sqrt_info));
  }

 private:
  Eigen::Vector3d z_GB_;
  Eigen::Matrix3d sqrt_info_;
};

}  // namespace ofsfuse::factors
