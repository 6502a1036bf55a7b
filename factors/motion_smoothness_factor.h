// Weak constant-twist prior between consecutive OFS intervals.
#pragma once

#include <cmath>

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

// Residual between the mean body velocities of two consecutive intervals, poses T_k, T_k+1,
// T_k+2 (blocks [x, y, yaw] of T_GB), dt_a = t_k+1 - t_k, dt_b = t_k+2 - t_k+1
// (DESIGN.md "Batch smoother"):
//   v_a = Log(T_k^-1 T_k+1) / dt_a,  v_b = Log(T_k+1^-1 T_k+2) / dt_b   (vx, vy, wz) in B
//   r   = diag(1/q_xy, 1/q_xy, 1/q_yaw) (v_b - v_a) / sqrt(dt_m),  dt_m = (dt_a + dt_b) / 2
// i.e. the body velocity is a random walk with density q_xy (m/s/sqrt(s)) and q_yaw
// (rad/s/sqrt(s)); dt_m is the time between the two intervals' centres. Compared in the body
// frame because a constant twist means a constant body velocity. Weak: it decides only the
// directions the OFS do not observe (fewer than two sensors reporting).
class MotionSmoothnessFactor {
 public:
  MotionSmoothnessFactor(double dt_a_s, double dt_b_s, double q_xy, double q_yaw)
      : dt_a_s_(dt_a_s), dt_b_s_(dt_b_s) {
    const double sqrt_dt_m = std::sqrt(0.5 * (dt_a_s + dt_b_s));
    w_xy_ = 1.0 / (q_xy * sqrt_dt_m);
    w_yaw_ = 1.0 / (q_yaw * sqrt_dt_m);
  }

  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* pose_k2, T* residual) const {
    const SE2<T> T_k = SE2<T>::FromArray(pose_k);
    const SE2<T> T_k1 = SE2<T>::FromArray(pose_k1);
    const SE2<T> T_k2 = SE2<T>::FromArray(pose_k2);
    const Vec3<T> v_a = T_k.Between(T_k1).Log() / T(dt_a_s_);
    const Vec3<T> v_b = T_k1.Between(T_k2).Log() / T(dt_b_s_);
    residual[0] = T(w_xy_) * (v_b(0) - v_a(0));
    residual[1] = T(w_xy_) * (v_b(1) - v_a(1));
    residual[2] = T(w_yaw_) * (v_b(2) - v_a(2));
    return true;
  }

  static ceres::CostFunction* Create(double dt_a_s, double dt_b_s, double q_xy, double q_yaw) {
    return new ceres::AutoDiffCostFunction<MotionSmoothnessFactor, 3, 3, 3, 3>(
        new MotionSmoothnessFactor(dt_a_s, dt_b_s, q_xy, q_yaw));
  }

 private:
  double dt_a_s_, dt_b_s_;
  double w_xy_, w_yaw_;  // sqrt information, s/m and s/rad times 1/sqrt(s)
};

}  // namespace ofsfuse::factors
