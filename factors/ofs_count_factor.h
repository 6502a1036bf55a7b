// Odometry factor of one OFS reading: one sensor, one epoch interval (t_k, t_k+1].
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/rig.h"
#include "core/se2.h"
#include "factors/bias_model.h"

namespace ofsfuse::factors {

// Residual of sensor i's counts z (in S_i, counts) over the interval between poses T_k, T_k+1
// (blocks [x, y, yaw] of T_GB), DESIGN.md "Frames and the OFS model" and "Bias models":
//   xi   = Log(T_k^-1 T_k+1)                        twist of the relative motion, in B_k
//   c(xi) = (1/k_i) H_i R(-beta_i) (rho + theta J p_i)   = PredictCounts(sensor_i, xi)
//   pred = (1 + s) . c(xi) + b dt                     (b, s: this sensor's bias node, zero-order
//                                                      hold; absent terms per the bias model)
//   r    = S (z - pred),  S = sqrt information of the count noise (counts^-1)
// c is linear in xi, so the 2x3 matrix C = [c(e1) c(e2) c(e3)] is taken from core's
// PredictCounts once in the constructor and reused (same model, no trig per evaluation).
// Parameter blocks: pose_k (3), pose_k1 (3), then b (2, counts/s) and/or s (2, dimensionless).
class OfsCountFactor {
 public:
  OfsCountFactor(BiasModel model, const OfsSensor& sensor, const Eigen::Vector2d& counts,
                 double dt_s, const Eigen::Matrix2d& sqrt_info)
      : model_(model), counts_(counts), dt_s_(dt_s), sqrt_info_(sqrt_info) {
    for (int j = 0; j < 3; ++j) {
      C_.col(j) = PredictCounts<double>(sensor, Eigen::Vector3d::Unit(j));
    }
  }

  // BiasModel::kNone.
  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, T* residual) const {
    return Evaluate<T>(pose_k, pose_k1, nullptr, nullptr, residual);
  }
  // kAdditive (bias = b) or kScale (bias = s).
  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* bias, T* residual) const {
    return model_ == BiasModel::kAdditive ? Evaluate<T>(pose_k, pose_k1, bias, nullptr, residual)
                                          : Evaluate<T>(pose_k, pose_k1, nullptr, bias, residual);
  }
  // kAdditiveScale.
  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* b, const T* s, T* residual) const {
    return Evaluate<T>(pose_k, pose_k1, b, s, residual);
  }

  static ceres::CostFunction* Create(BiasModel model, const OfsSensor& sensor,
                                     const Eigen::Vector2d& counts, double dt_s,
                                     const Eigen::Matrix2d& sqrt_info) {
    auto* f = new OfsCountFactor(model, sensor, counts, dt_s, sqrt_info);
    switch (model) {
      case BiasModel::kNone:
        return new ceres::AutoDiffCostFunction<OfsCountFactor, 2, 3, 3>(f);
      case BiasModel::kAdditive:
      case BiasModel::kScale:
        return new ceres::AutoDiffCostFunction<OfsCountFactor, 2, 3, 3, 2>(f);
      case BiasModel::kAdditiveScale:
        return new ceres::AutoDiffCostFunction<OfsCountFactor, 2, 3, 3, 2, 2>(f);
    }
    delete f;
    return nullptr;
  }

 private:
  template <typename T>
  bool Evaluate(const T* pose_k, const T* pose_k1, const T* b, const T* s, T* residual) const {
    const SE2<T> T_k = SE2<T>::FromArray(pose_k);
    const SE2<T> T_k1 = SE2<T>::FromArray(pose_k1);
    const Vec3<T> xi = T_k.Between(T_k1).Log();
    Vec2<T> pred = C_.cast<T>() * xi;
    if (s != nullptr) {
      pred.x() *= T(1.0) + s[0];
      pred.y() *= T(1.0) + s[1];
    }
    if (b != nullptr) {
      pred.x() += b[0] * T(dt_s_);
      pred.y() += b[1] * T(dt_s_);
    }
    Eigen::Map<Vec2<T>> r(residual);
    r = sqrt_info_.cast<T>() * (counts_.cast<T>() - pred);
    return true;
  }

  BiasModel model_;
  Eigen::Matrix<double, 2, 3> C_;  // counts per unit twist (rho_x, rho_y, theta)
  Eigen::Vector2d counts_;
  double dt_s_;
  Eigen::Matrix2d sqrt_info_;
};

}  // namespace ofsfuse::factors
