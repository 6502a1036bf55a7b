// Odometry factor of one OFS reading with the sensor's rig parameters estimated (self-calibration,
// calib/self_calibration.h): the residual of factors/ofs_count_factor.h with C = C(rig) taken
// from the rig state instead of a constant rig, every bias model.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/bias_model.h"
#include "core/rig.h"
#include "core/se2.h"
#include "factors/ofs_count_factor.h"

namespace ofsfuse::factors {

// Sensor i's counts z over the interval between poses T_k, T_k+1 (blocks [x, y, yaw] of T_GB):
//   xi   = Log(T_k^-1 T_k+1)
//   c    = PredictCounts(xi; p, beta, k, h)    rig = [px, py, beta, k] (m, m, rad, m/count), the
//                                              handedness h fixed per factor (discrete)
//   pred = (1 + s - q a(theta) / dt) . c + b dt   as OfsCountFactor (q the turn loss, a the
//                                                 smoothed |theta|, kTurnLossEps)
//   r    = S (z - pred)
// Parameter blocks: pose_k (3), pose_k1 (3), the bias blocks of the model (OfsCountFactor's
// order: b and/or s, then q for kLostCount), then rig (4). Autodiff: a self-calibration solves
// a run once (36 k readings on 120 s at 100 Hz), no hot loop.
class RigOfsCountFactor {
 public:
  static constexpr int kRigSize = 4;

  RigOfsCountFactor(BiasModel model, const Eigen::Vector2d& counts, int handedness, double dt_s,
                    const Eigen::Matrix2d& sqrt_info)
      : model_(model), counts_(counts), h_(handedness), dt_s_(dt_s), sqrt_info_(sqrt_info) {}

  // kNone.
  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* rig, T* residual) const {
    return Evaluate<T>(pose_k, pose_k1, nullptr, nullptr, nullptr, rig, residual);
  }
  // kAdditive (u = b) or kScale (u = s).
  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* u, const T* rig, T* residual) const {
    return model_ == BiasModel::kAdditive
               ? Evaluate<T>(pose_k, pose_k1, u, nullptr, nullptr, rig, residual)
               : Evaluate<T>(pose_k, pose_k1, nullptr, u, nullptr, rig, residual);
  }
  // kAdditiveScale (b, s) or kLostCount (s, q).
  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* u, const T* v, const T* rig,
                  T* residual) const {
    return model_ == BiasModel::kLostCount
               ? Evaluate<T>(pose_k, pose_k1, nullptr, u, v, rig, residual)
               : Evaluate<T>(pose_k, pose_k1, u, v, nullptr, rig, residual);
  }

  static ceres::CostFunction* Create(BiasModel model, const Eigen::Vector2d& counts,
                                     int handedness, double dt_s,
                                     const Eigen::Matrix2d& sqrt_info) {
    auto* f = new RigOfsCountFactor(model, counts, handedness, dt_s, sqrt_info);
    switch (model) {
      case BiasModel::kNone:
        return new ceres::AutoDiffCostFunction<RigOfsCountFactor, 2, 3, 3, kRigSize>(f);
      case BiasModel::kAdditive:
      case BiasModel::kScale:
        return new ceres::AutoDiffCostFunction<RigOfsCountFactor, 2, 3, 3, 2, kRigSize>(f);
      case BiasModel::kAdditiveScale:
        return new ceres::AutoDiffCostFunction<RigOfsCountFactor, 2, 3, 3, 2, 2, kRigSize>(f);
      case BiasModel::kLostCount:
        return new ceres::AutoDiffCostFunction<RigOfsCountFactor, 2, 3, 3, 2, 1, kRigSize>(f);
    }
    delete f;
    return nullptr;
  }

 private:
  template <typename T>
  bool Evaluate(const T* pose_k, const T* pose_k1, const T* b, const T* s, const T* q,
                const T* rig, T* residual) const {
    const Vec3<T> xi = SE2<T>::FromArray(pose_k).Between(SE2<T>::FromArray(pose_k1)).Log();
    const Vec2<T> c =
        PredictCounts<T>(xi, Vec2<T>(rig[0], rig[1]), rig[2], rig[3], T(double(h_)));
    Vec2<T> pred = c;
    if (s != nullptr) {
      T loss(0.0);
      if (q != nullptr) {
        using std::sqrt;
        loss = q[0] / T(dt_s_) *
               (sqrt(xi(2) * xi(2) + T(kTurnLossEps * kTurnLossEps)) - T(kTurnLossEps));
      }
      pred.x() *= T(1.0) + s[0] - loss;
      pred.y() *= T(1.0) + s[1] - loss;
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
  Eigen::Vector2d counts_;
  int h_;
  double dt_s_;
  Eigen::Matrix2d sqrt_info_;
};

}  // namespace ofsfuse::factors
