// Camera fix taken between two OFS epochs, against the constant-twist interpolation.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

// Residual of a camera fix z = (x, y, yaw) at time t_c, t_k <= t_c <= t_k+1, against the poses
// T_k, T_k+1 (blocks [x, y, yaw] of T_GB) (DESIGN.md "Batch smoother"):
//   s      = (t_c - t_k) / (t_k+1 - t_k)
//   T_pred = Interpolate(T_k, T_k+1, s) = T_k Exp(s Log(T_k^-1 T_k+1))
//            (constant body twist over the interval: the assumption of the OFS count model)
//   e      = (x_pred - z_x, y_pred - z_y, WrapAngle(yaw_pred - z_yaw))   additive errors in G
//   r      = S e,  S^T S = cov^-1
// Never snapped to the nearest epoch: at 100 Hz and 0.3 m/s snapping costs up to 1.5 mm.
// The residual above for poses a, b at fraction s (shared with the time-offset camera factor).
template <typename T>
void InterpolatedFixResidual(const T* pose_k, const T* pose_k1, const T& s,
                             const Eigen::Vector3d& z_GB, const Eigen::Matrix3d& sqrt_info,
                             T* residual) {
  const SE2<T> T_pred = Interpolate(SE2<T>::FromArray(pose_k), SE2<T>::FromArray(pose_k1), s);
  Vec3<T> e;
  e(0) = T_pred.x() - T(z_GB(0));
  e(1) = T_pred.y() - T(z_GB(1));
  e(2) = WrapAngle(T_pred.yaw() - T(z_GB(2)));
  Eigen::Map<Vec3<T>> r(residual);
  r = sqrt_info.cast<T>() * e;
}

class InterpolatedCameraPoseFactor {
 public:
  InterpolatedCameraPoseFactor(const Eigen::Vector3d& z_GB, double s,
                               const Eigen::Matrix3d& sqrt_info)
      : z_GB_(z_GB), s_(s), sqrt_info_(sqrt_info) {}

  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, T* residual) const {
    InterpolatedFixResidual(pose_k, pose_k1, T(s_), z_GB_, sqrt_info_, residual);
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& z_GB, double s,
                                     const Eigen::Matrix3d& sqrt_info) {
    return new ceres::AutoDiffCostFunction<InterpolatedCameraPoseFactor, 3, 3, 3>(
        new InterpolatedCameraPoseFactor(z_GB, s, sqrt_info));
  }

 private:
  Eigen::Vector3d z_GB_;
  double s_;  // interpolation fraction in [0, 1]
  Eigen::Matrix3d sqrt_info_;
};

}  // namespace ofsfuse::factors
