// A camera fix of one robot through its frame's shared camera-to-ground correction (several
// robots under one camera; docs/file_formats.md "Several robots").
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

// Every fix of one camera frame is taken through the same ground-tag estimate of the camera
// pose, so the fixes of that frame share its error: the frame's correction delta = (dx, dy,
// dyaw), a 3-vector state per frame (a left perturbation of G, io/robots.h), moves every robot's
// fix as one rigid motion of the table frame. Residual of robot r's fix z at fraction s of the
// epoch interval [T_k, T_k+1] of r's poses (blocks [x, y, yaw] of T_GB):
//   T_r    = Interpolate(T_k, T_k+1, s)       (interpolated_camera_pose_factor.h, DESIGN.md)
//   p_pred = R(dyaw) p_r + (dx, dy),  yaw_pred = yaw_r + dyaw     (Exp_G(delta) T_r)
//   e      = (p_pred - z_p, WrapAngle(yaw_pred - z_yaw))          additive errors in G
//   r      = S e,  S^T S = cov_own^-1   (the fix's own error, without the shared part)
// With s = 0 and T_k+1 = T_k it is the on-epoch fix. delta = 0 gives the residual of
// InterpolatedCameraPoseFactor exactly.
class SharedCameraFixFactor {
 public:
  SharedCameraFixFactor(const Eigen::Vector3d& z_GB, double s, const Eigen::Matrix3d& sqrt_info)
      : z_GB_(z_GB), s_(s), sqrt_info_(sqrt_info) {}

  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* delta, T* residual) const {
    const SE2<T> T_r = Interpolate(SE2<T>::FromArray(pose_k), SE2<T>::FromArray(pose_k1), T(s_));
    using std::cos;
    using std::sin;
    const T c = cos(delta[2]), sn = sin(delta[2]);
    Vec3<T> e;
    e(0) = c * T_r.x() - sn * T_r.y() + delta[0] - T(z_GB_(0));
    e(1) = sn * T_r.x() + c * T_r.y() + delta[1] - T(z_GB_(1));
    e(2) = WrapAngle(T_r.yaw() + delta[2] - T(z_GB_(2)));
    Eigen::Map<Vec3<T>> r(residual);
    r = sqrt_info_.cast<T>() * e;
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& z_GB, double s,
                                     const Eigen::Matrix3d& sqrt_info) {
    return new ceres::AutoDiffCostFunction<SharedCameraFixFactor, 3, 3, 3, 3>(
        new SharedCameraFixFactor(z_GB, s, sqrt_info));
  }

 private:
  Eigen::Vector3d z_GB_;
  double s_;  // interpolation fraction in [0, 1]
  Eigen::Matrix3d sqrt_info_;
};

}  // namespace ofsfuse::factors
