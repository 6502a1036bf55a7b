// Odometry factor of one OFS reading with the sensor's rig parameters estimated (self-calibration,
// calib/self_calibration.h): the residual of factors/ofs_count_factor.h with C = C(rig) taken
// from the rig state instead of a constant rig, every bias model.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/cost_function.h>
#include <Eigen/Core>
#include <cmath>
#include <type_traits>

#include "core/bias_model.h"
#include "core/rig.h"
#include "core/se2.h"
#include "factors/ofs_count_factor.h"
#include "factors/relative_twist.h"

namespace ofsfuse::factors {

// Sensor i's counts z over the interval between poses T_k, T_k+1 (blocks [x, y, yaw] of T_GB):
//   xi   = Log(T_k^-1 T_k+1)
//   c    = PredictCounts(xi; p, beta, k, h)    rig = [px, py, beta, k] (m, m, rad, m/count), the
//                                              handedness h fixed per factor (discrete)
//   pred = (1 + s - q a(theta) / dt) . c + b dt   as OfsCountFactor (q the turn loss, a the
//                                                 smoothed |theta|, kTurnLossEps)
//   r    = S (z - pred)
// Parameter blocks: pose_k (3), pose_k1 (3), the bias blocks of the model (OfsCountFactor's
// order: b and/or s, then q for kLostCount), then rig (4).
// Create() gives the analytic cost function (RigOfsCountCostFunction below), CreateAutoDiff()
// the templated functor it is tested against.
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
                                     const Eigen::Matrix2d& sqrt_info);
  static ceres::CostFunction* CreateAutoDiff(BiasModel model, const Eigen::Vector2d& counts,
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
    const Vec2<T> pred = BiasedCounts<T>(c, xi(2), b, s, q, dt_s_);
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

// The same residual with hand-written Jacobians. With M = diag(1, h) R(-beta) / k and
// u = rho + theta J p (J p = (-py, px)): c = M u, so C = dc/dxi = M [I | J p] is the fixed-rig
// factor's matrix and the residual, pose and bias Jacobians are EvaluateOfsReading's with it;
//   dc/dpx = theta M e2,  dc/dpy = -theta M e1,  dc/dbeta = M (u_y, -u_x),  dc/dk = -c / k,
//   dr/drig = -S diag(g) dc/drig,  g = 1 + s - q a(theta) / dt  (1 without s).
class RigOfsCountCostFunction final : public ceres::CostFunction {
 public:
  RigOfsCountCostFunction(BiasModel model, const Eigen::Vector2d& counts, int handedness,
                          double dt_s, const Eigen::Matrix2d& sqrt_info)
      : has_b_(HasAdditive(model)), has_s_(HasScale(model)), has_q_(HasTurnLoss(model)),
        counts_(counts), h_(handedness), dt_s_(dt_s), sqrt_info_(sqrt_info) {
    set_num_residuals(2);
    auto* sizes = mutable_parameter_block_sizes();
    *sizes = {3, 3};
    if (has_b_) sizes->push_back(2);
    if (has_s_) sizes->push_back(2);
    if (has_q_) sizes->push_back(1);
    sizes->push_back(4);
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const int n = static_cast<int>(parameter_block_sizes().size());
    auto jac = [jacobians](int i) { return jacobians != nullptr ? jacobians[i] : nullptr; };
    const bool want_pose = jac(0) != nullptr || jac(1) != nullptr;
    Eigen::Vector3d xi;
    Eigen::Matrix3d J_a, J_b;
    CachedRelativeTwist(parameters[0], parameters[1], &xi, want_pose ? &J_a : nullptr,
                        want_pose ? &J_b : nullptr);
    int next = 2;
    const double* b = has_b_ ? parameters[next++] : nullptr;
    const int i_b = has_b_ ? next - 1 : -1;
    const double* s = has_s_ ? parameters[next++] : nullptr;
    const int i_s = has_s_ ? next - 1 : -1;
    const double* q = has_q_ ? parameters[next++] : nullptr;
    const int i_q = has_q_ ? next - 1 : -1;
    const double* rig = parameters[n - 1];
    const double cb = std::cos(rig[2]), sb = std::sin(rig[2]);
    Eigen::Matrix2d M;  // diag(1, h) R(-beta) / k
    M << cb, sb, -sb, cb;
    M.row(1) *= static_cast<double>(h_);
    M /= rig[3];
    const Eigen::Vector2d Jp(-rig[1], rig[0]);
    OfsCountModel model;
    model.C.leftCols<2>() = M;
    model.C.col(2) = M * Jp;
    model.sqrt_info = sqrt_info_;
    auto eval = [&](auto turn) {
      EvaluateOfsReading<decltype(turn)::value>(
          model, counts_, dt_s_, xi, J_a, J_b, b, s, q, residuals, jac(0), jac(1),
          i_b >= 0 ? jac(i_b) : nullptr, i_s >= 0 ? jac(i_s) : nullptr,
          i_q >= 0 ? jac(i_q) : nullptr);
    };
    if (has_q_) {
      eval(std::true_type{});
    } else {
      eval(std::false_type{});
    }
    if (double* jr = jac(n - 1)) {
      Eigen::Vector2d g(1.0, 1.0);
      if (s != nullptr) {
        g << 1.0 + s[0], 1.0 + s[1];
        if (q != nullptr) {
          g.array() -= q[0] *
                       (std::sqrt(xi(2) * xi(2) + kTurnLossEps * kTurnLossEps) - kTurnLossEps) /
                       dt_s_;
        }
      }
      const Eigen::Vector2d u = xi.head<2>() + xi(2) * Jp;
      Eigen::Matrix<double, 2, 4> dc;
      dc.col(0) = xi(2) * M.col(1);
      dc.col(1) = -xi(2) * M.col(0);
      dc.col(2) = M * Eigen::Vector2d(u.y(), -u.x());
      dc.col(3) = -(M * u) / rig[3];
      Eigen::Map<Eigen::Matrix<double, 2, 4, Eigen::RowMajor>>{jr} =
          -(sqrt_info_ * g.asDiagonal() * dc);
    }
    return true;
  }

 private:
  bool has_b_, has_s_, has_q_;
  Eigen::Vector2d counts_;
  int h_;
  double dt_s_;
  Eigen::Matrix2d sqrt_info_;
};

inline ceres::CostFunction* RigOfsCountFactor::Create(BiasModel model,
                                                      const Eigen::Vector2d& counts,
                                                      int handedness, double dt_s,
                                                      const Eigen::Matrix2d& sqrt_info) {
  return new RigOfsCountCostFunction(model, counts, handedness, dt_s, sqrt_info);
}

}  // namespace ofsfuse::factors
