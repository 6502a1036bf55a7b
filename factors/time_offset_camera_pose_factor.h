// Camera fix at an unknown camera clock offset td: the fix stamped t_c was taken at t_c + td on
// the OFS clock (VINS-Mono's and OpenVINS' time-offset state, in the plane).
#pragma once

#include <ceres/autodiff_cost_function.h>

#include <Eigen/Core>

#include "core/se2.h"
#include "factors/interpolated_camera_pose_factor.h"

namespace ofsfuse::factors {

// Residual of a camera fix z = (x, y, yaw) stamped t_c against the poses T_k, T_k+1 (blocks
// [x, y, yaw] of T_GB at t_k < t_k+1) and the offset td (block [td], s) (DESIGN.md "Batch
// smoother", camera factors):
//   s      = (t_c + td - t_k) / (t_k+1 - t_k)
//   T_pred = T_k Exp(s Log(T_k^-1 T_k+1))     (the constant-twist interpolation of the
//                                             interpolated camera factor, at the shifted time)
//   e      = (x_pred - z_x, y_pred - z_y, WrapAngle(yaw_pred - z_yaw)),  r = S e,  S^T S = cov^-1
// The interval is chosen where t_c + td falls at the current td (graph/graph_builder.h); a
// solve that moves td across an epoch re-places the fix (s stays a little outside [0, 1] until
// then: the same twist extrapolated). dr/dtd = S dT_pred/ds / (t_k+1 - t_k): the robot's
// velocity, so td is observable only while the robot moves at the fixes.
class TimeOffsetCameraPoseFactor {
 public:
  TimeOffsetCameraPoseFactor(const Eigen::Vector3d& z_GB, double t_c_minus_t_k, double dt_k,
                             const Eigen::Matrix3d& sqrt_info)
      : z_GB_(z_GB), tc_(t_c_minus_t_k), dt_(dt_k), sqrt_info_(sqrt_info) {}

  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* td, T* residual) const {
    InterpolatedFixResidual(pose_k, pose_k1, (T(tc_) + td[0]) / T(dt_), z_GB_, sqrt_info_,
                            residual);
    return true;
  }

  // t_c_minus_t_k: the stamp relative to t_k (kept relative so that s is exact at large t).
  static ceres::CostFunction* Create(const Eigen::Vector3d& z_GB, double t_c_minus_t_k,
                                     double dt_k, const Eigen::Matrix3d& sqrt_info) {
    return new ceres::AutoDiffCostFunction<TimeOffsetCameraPoseFactor, 3, 3, 3, 1>(
        new TimeOffsetCameraPoseFactor(z_GB, t_c_minus_t_k, dt_k, sqrt_info));
  }

 private:
  Eigen::Vector3d z_GB_;
  double tc_, dt_;  // t_c - t_k and t_k+1 - t_k, s
  Eigen::Matrix3d sqrt_info_;
};

}  // namespace ofsfuse::factors
