// Weak constant-twist prior between consecutive OFS intervals.
#pragma once

#include <cmath>

#include <ceres/autodiff_cost_function.h>
#include <ceres/sized_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"
#include "factors/relative_twist.h"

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

  // The analytic cost function (MotionSmoothnessCostFunction below), what the smoothers use.
  static ceres::CostFunction* Create(double dt_a_s, double dt_b_s, double q_xy, double q_yaw);

  // The autodiff reference the analytic Jacobians are tested against.
  static ceres::CostFunction* CreateAutoDiff(double dt_a_s, double dt_b_s, double q_xy,
                                             double q_yaw) {
    return new ceres::AutoDiffCostFunction<MotionSmoothnessFactor, 3, 3, 3, 3>(
        new MotionSmoothnessFactor(dt_a_s, dt_b_s, q_xy, q_yaw));
  }

 private:
  double dt_a_s_, dt_b_s_;
  double w_xy_, w_yaw_;  // sqrt information, s/m and s/rad times 1/sqrt(s)
};

// The same residual with hand-written Jacobians (factors/relative_twist.h), W = diag(w):
//   dr/dpose_k = -W J_a(xi_a) / dt_a,   dr/dpose_k2 = W J_b(xi_b) / dt_b,
//   dr/dpose_k1 = W (J_a(xi_b) / dt_b - J_b(xi_a) / dt_a).
class MotionSmoothnessCostFunction final : public ceres::SizedCostFunction<3, 3, 3, 3> {
 public:
  MotionSmoothnessCostFunction(double dt_a_s, double dt_b_s, double q_xy, double q_yaw)
      : inv_dt_a_(1.0 / dt_a_s), inv_dt_b_(1.0 / dt_b_s) {
    const double sqrt_dt_m = std::sqrt(0.5 * (dt_a_s + dt_b_s));
    w_ << 1.0 / (q_xy * sqrt_dt_m), 1.0 / (q_xy * sqrt_dt_m), 1.0 / (q_yaw * sqrt_dt_m);
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
    const bool want_j = jacobians != nullptr;
    Eigen::Vector3d xi_a, xi_b;
    Eigen::Matrix3d Ja_a, Jb_a, Ja_b, Jb_b;  // J<block>_<interval>
    CachedRelativeTwist(parameters[0], parameters[1], &xi_a, want_j ? &Ja_a : nullptr,
                        want_j ? &Jb_a : nullptr);
    CachedRelativeTwist(parameters[1], parameters[2], &xi_b, want_j ? &Ja_b : nullptr,
                        want_j ? &Jb_b : nullptr);
    Eigen::Map<Eigen::Vector3d> r(residuals);
    r = w_.cwiseProduct(xi_b * inv_dt_b_ - xi_a * inv_dt_a_);
    if (!want_j) return true;
    if (jacobians[0] != nullptr) {
      Eigen::Map<RowMat3>{jacobians[0]} = -(inv_dt_a_ * w_.asDiagonal() * Ja_a);
    }
    if (jacobians[1] != nullptr) {
      Eigen::Map<RowMat3>{jacobians[1]} = w_.asDiagonal() * (inv_dt_b_ * Ja_b - inv_dt_a_ * Jb_a);
    }
    if (jacobians[2] != nullptr) {
      Eigen::Map<RowMat3>{jacobians[2]} = inv_dt_b_ * w_.asDiagonal() * Jb_b;
    }
    return true;
  }

 private:
  double inv_dt_a_, inv_dt_b_;
  Eigen::Vector3d w_;  // sqrt information (w_xy, w_xy, w_yaw)
};

inline ceres::CostFunction* MotionSmoothnessFactor::Create(double dt_a_s, double dt_b_s,
                                                           double q_xy, double q_yaw) {
  return new MotionSmoothnessCostFunction(dt_a_s, dt_b_s, q_xy, q_yaw);
}

}  // namespace ofsfuse::factors
