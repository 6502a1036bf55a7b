// Odometry factor of one OFS reading: one sensor, one epoch interval (t_k, t_k+1].
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <ceres/sized_cost_function.h>
#include <Eigen/Core>
#include <memory>

#include "core/rig.h"
#include "core/se2.h"
#include "core/bias_model.h"
#include "factors/relative_twist.h"

namespace ofsfuse::factors {

// Smoothing of |theta| in the turn-loss term, rad over one interval (0.01 rad/s at 100 Hz).
constexpr double kTurnLossEps = 1e-4;

// Residual of sensor i's counts z (in S_i, counts) over the interval between poses T_k, T_k+1
// (blocks [x, y, yaw] of T_GB), DESIGN.md "Frames and the OFS model" and "Bias models":
//   xi   = Log(T_k^-1 T_k+1)                        twist of the relative motion, in B_k
//   c(xi) = (1/k_i) H_i R(-beta_i) (rho + theta J p_i)   = PredictCounts(sensor_i, xi)
//   pred = (1 + s - k a(theta) / dt) . c(xi) + b dt   (b, s, k: this sensor's bias node,
//                                                      zero-order hold; absent terms per the
//                                                      bias model; k only in kLostCount)
//   a(theta) = sqrt(theta^2 + eps^2) - eps, a smooth |theta| (eps = kTurnLossEps): k is the
//   fraction of the motion the chip loses per rad/s of yaw rate, s/rad (lost counts grow under
//   rotation; the sign of k is left to the data, its prior is zero-mean).
//   r    = S (z - pred),  S = sqrt information of the count noise (counts^-1)
// c is linear in xi, so the 2x3 matrix C = [c(e1) c(e2) c(e3)] is taken from core's
// PredictCounts once in the constructor and reused (same model, no trig per evaluation).
// Parameter blocks: pose_k (3), pose_k1 (3), then b (2, counts/s) and/or s (2, dimensionless),
// then k (1, s/rad) for kLostCount.
// pred = (1 + s - k a(theta) / dt) . c + b dt (above) from the bias-free counts c and the
// interval's theta; b, s, k null when the bias model has no such term. The one form of the bias
// terms for the autodiff factors (this file's reference, factors/rig_ofs_count_factor.h's).
template <typename T>
Vec2<T> BiasedCounts(const Vec2<T>& c, const T& theta, const T* b, const T* s, const T* k,
                     double dt_s) {
  Vec2<T> pred = c;
  if (s != nullptr) {
    T loss(0.0);
    if (k != nullptr) {
      using std::sqrt;
      loss = k[0] / T(dt_s) * (sqrt(theta * theta + T(kTurnLossEps * kTurnLossEps)) -
                                T(kTurnLossEps));
    }
    pred.x() *= T(1.0) + s[0] - loss;
    pred.y() *= T(1.0) + s[1] - loss;
  }
  if (b != nullptr) {
    pred.x() += b[0] * T(dt_s);
    pred.y() += b[1] * T(dt_s);
  }
  return pred;
}

// What the readings of one sensor with one count sigma share: C (counts per unit twist) and S
// (sqrt information of the count noise). Held once by the builder and pointed to by each
// reading's cost function: 80 B less per reading (the 1-hour log: 1.08 M readings, 86 MB).
struct OfsCountModel {
  Eigen::Matrix<double, 2, 3> C;
  Eigen::Matrix2d sqrt_info;
};

class OfsCountFactor {
 public:
  OfsCountFactor(BiasModel model, const OfsSensor& sensor, const Eigen::Vector2d& counts,
                 double dt_s, const Eigen::Matrix2d& sqrt_info)
      : model_(model), C_(CountsPerTwist(sensor)), counts_(counts), dt_s_(dt_s),
        sqrt_info_(sqrt_info) {}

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
  // kAdditiveScale (b, s) or kLostCount (s, k).
  template <typename T>
  bool operator()(const T* pose_k, const T* pose_k1, const T* u, const T* v, T* residual) const {
    return model_ == BiasModel::kLostCount ? Evaluate<T>(pose_k, pose_k1, nullptr, u, residual, v)
                                           : Evaluate<T>(pose_k, pose_k1, u, v, residual);
  }

  // The analytic cost function (OfsCountCostFunction below), what the smoothers use.
  static ceres::CostFunction* Create(BiasModel model, const OfsSensor& sensor,
                                     const Eigen::Vector2d& counts, double dt_s,
                                     const Eigen::Matrix2d& sqrt_info);
  // The same with C and S shared by many readings (the builder's, one per sensor and sigma).
  static ceres::CostFunction* Create(BiasModel model,
                                     const std::shared_ptr<const OfsCountModel>& shared,
                                     const Eigen::Vector2d& counts, double dt_s);

  // The autodiff reference the analytic Jacobians are tested against (about 3x slower).
  static ceres::CostFunction* CreateAutoDiff(BiasModel model, const OfsSensor& sensor,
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
      case BiasModel::kLostCount:
        return new ceres::AutoDiffCostFunction<OfsCountFactor, 2, 3, 3, 2, 1>(f);
    }
    delete f;
    return nullptr;
  }

  // Counts per unit twist, C = [c(e1) c(e2) c(e3)].
  static Eigen::Matrix<double, 2, 3> CountsPerTwist(const OfsSensor& sensor) {
    Eigen::Matrix<double, 2, 3> C;
    for (int j = 0; j < 3; ++j) C.col(j) = PredictCounts<double>(sensor, Eigen::Vector3d::Unit(j));
    return C;
  }

 private:
  template <typename T>
  bool Evaluate(const T* pose_k, const T* pose_k1, const T* b, const T* s, T* residual,
                const T* k = nullptr) const {
    const SE2<T> T_k = SE2<T>::FromArray(pose_k);
    const SE2<T> T_k1 = SE2<T>::FromArray(pose_k1);
    const Vec3<T> xi = T_k.Between(T_k1).Log();
    const Vec2<T> pred = BiasedCounts<T>(C_.cast<T>() * xi, xi(2), b, s, k, dt_s_);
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

// The same residual as OfsCountFactor with hand-written Jacobians (factors/relative_twist.h):
//   dr/dpose = -S diag(g) C dxi/dpose + S c (k a'(theta) / dt) dtheta/dpose,
//   g = 1 + s - k a(theta) / dt,  dr/ds = -S diag(C xi),  dr/db = -S dt,
//   dr/dk = S c a(theta) / dt.
// Layout (the parameter blocks after the two poses): kNoBias, kOneBias (b or s, the model says
// which), kAdditiveScale (b then s), kScaleTurnLoss (s then k). Evaluating it costs about a
// third of the autodiff version (no Jets of 8-10 dual parts).
enum class OfsLayout { kNoBias, kOneBias, kAdditiveScale, kScaleTurnLoss };



template <OfsLayout L>
class OfsCountCostFunction;

// One reading's residual and Jacobians from the interval's twist xi (and its Jacobians J_a, J_b
// when a pose Jacobian is wanted): the arithmetic of OfsCountCostFunction, shared with the epoch
// factor (factors/ofs_epoch_factor.h) so that both give the same bits. b, s, k: the bias values
// (null when absent); r: 2 residuals; each Jacobian output (row-major, 2 rows) may be null.
template <bool kTurn>
inline void EvaluateOfsReading(const OfsCountModel& model, const Eigen::Vector2d& counts,
                               double dt_s, const Eigen::Vector3d& xi, const Eigen::Matrix3d& J_a,
                               const Eigen::Matrix3d& J_b, const double* b, const double* s,
                               const double* k, double* residuals, double* jac_a, double* jac_b,
                               double* jac_bias_b, double* jac_bias_s, double* jac_bias_k) {
  using RowMat23 = Eigen::Matrix<double, 2, 3, Eigen::RowMajor>;
  using RowMat22 = Eigen::Matrix<double, 2, 2, Eigen::RowMajor>;
  const Eigen::Matrix<double, 2, 3>& C_ = model.C;
  const Eigen::Matrix2d& sqrt_info_ = model.sqrt_info;
  const Eigen::Vector2d c = C_ * xi;
  Eigen::Vector2d pred = c;
  Eigen::Vector2d gain(1.0, 1.0);
  double a = 0.0, da = 0.0;  // a(theta) / dt and d(k a / dt) / dtheta
  if (s != nullptr) {
    gain << 1.0 + s[0], 1.0 + s[1];
    if constexpr (kTurn) {
      const double root = std::sqrt(xi(2) * xi(2) + kTurnLossEps * kTurnLossEps);
      a = (root - kTurnLossEps) / dt_s;
      da = k[0] * xi(2) / (root * dt_s);
      gain.array() -= k[0] * a;
    }
    pred = pred.cwiseProduct(gain);
  }
  if (b != nullptr) pred += dt_s * Eigen::Vector2d(b[0], b[1]);
  Eigen::Map<Eigen::Vector2d> r(residuals);
  r = sqrt_info_ * (counts - pred);
  if (jac_a != nullptr || jac_b != nullptr) {
    const RowMat23 SDC = -(sqrt_info_ * gain.asDiagonal() * C_);
    if (jac_a != nullptr) Eigen::Map<RowMat23>{jac_a} = SDC * J_a;
    if (jac_b != nullptr) Eigen::Map<RowMat23>{jac_b} = SDC * J_b;
    if (kTurn && da != 0.0) {
      const Eigen::Vector2d Sc = da * (sqrt_info_ * c);
      if (jac_a != nullptr) Eigen::Map<RowMat23>{jac_a} += Sc * J_a.row(2);
      if (jac_b != nullptr) Eigen::Map<RowMat23>{jac_b} += Sc * J_b.row(2);
    }
  }
  if (b != nullptr && jac_bias_b != nullptr) Eigen::Map<RowMat22>{jac_bias_b} = -dt_s * sqrt_info_;
  if (s != nullptr && jac_bias_s != nullptr) {
    Eigen::Map<RowMat22>{jac_bias_s} = -(sqrt_info_ * c.asDiagonal());
  }
  if constexpr (kTurn) {
    if (jac_bias_k != nullptr) Eigen::Map<Eigen::Vector2d>{jac_bias_k} = a * (sqrt_info_ * c);
  }
}

namespace internal {
template <OfsLayout L>
struct OfsCountSizedBase;
template <>
struct OfsCountSizedBase<OfsLayout::kNoBias> {
  using type = ceres::SizedCostFunction<2, 3, 3>;
};
template <>
struct OfsCountSizedBase<OfsLayout::kOneBias> {
  using type = ceres::SizedCostFunction<2, 3, 3, 2>;
};
template <>
struct OfsCountSizedBase<OfsLayout::kAdditiveScale> {
  using type = ceres::SizedCostFunction<2, 3, 3, 2, 2>;
};
template <>
struct OfsCountSizedBase<OfsLayout::kScaleTurnLoss> {
  using type = ceres::SizedCostFunction<2, 3, 3, 2, 1>;
};
}  // namespace internal

template <OfsLayout L>
class OfsCountCostFunction final : public internal::OfsCountSizedBase<L>::type {
 public:
  OfsCountCostFunction(BiasModel model, std::shared_ptr<const OfsCountModel> shared,
                       const Eigen::Vector2d& counts, double dt_s)
      : has_b_(HasAdditive(model)), has_s_(HasScale(model)), shared_(std::move(shared)),
        counts_(counts), dt_s_(dt_s) {}
  OfsCountCostFunction(BiasModel model, const Eigen::Matrix<double, 2, 3>& C,
                       const Eigen::Vector2d& counts, double dt_s, const Eigen::Matrix2d& sqrt_info)
      : OfsCountCostFunction(model, std::make_shared<const OfsCountModel>(OfsCountModel{C, sqrt_info}),
                             counts, dt_s) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    constexpr bool kTurn = L == OfsLayout::kScaleTurnLoss;
    constexpr int kS = L == OfsLayout::kAdditiveScale ? 3 : 2;  // block of s (when present)
    const bool want_j = jacobians != nullptr && (jacobians[0] != nullptr || jacobians[1] != nullptr);
    Eigen::Vector3d xi;
    Eigen::Matrix3d J_a, J_b;
    CachedRelativeTwist(parameters[0], parameters[1], &xi, want_j ? &J_a : nullptr,
                        want_j ? &J_b : nullptr);
    const double* b = L != OfsLayout::kNoBias && has_b_ ? parameters[2] : nullptr;
    const double* s = L != OfsLayout::kNoBias && has_s_ ? parameters[kS] : nullptr;
    const double* k = kTurn ? parameters[3] : nullptr;
    auto jac = [jacobians](int i) { return jacobians != nullptr ? jacobians[i] : nullptr; };
    EvaluateOfsReading<kTurn>(*shared_, counts_, dt_s_, xi, J_a, J_b, b, s, k, residuals, jac(0),
                              jac(1), b != nullptr ? jac(2) : nullptr,
                              s != nullptr ? jac(kS) : nullptr, kTurn ? jac(3) : nullptr);
    return true;
  }

 private:
  bool has_b_, has_s_;
  std::shared_ptr<const OfsCountModel> shared_;  // C and S, one per sensor and sigma
  Eigen::Vector2d counts_;
  double dt_s_;
};

inline ceres::CostFunction* OfsCountFactor::Create(
    BiasModel model, const std::shared_ptr<const OfsCountModel>& shared,
    const Eigen::Vector2d& counts, double dt_s) {
  switch (model) {
    case BiasModel::kNone:
      return new OfsCountCostFunction<OfsLayout::kNoBias>(model, shared, counts, dt_s);
    case BiasModel::kAdditive:
    case BiasModel::kScale:
      return new OfsCountCostFunction<OfsLayout::kOneBias>(model, shared, counts, dt_s);
    case BiasModel::kAdditiveScale:
      return new OfsCountCostFunction<OfsLayout::kAdditiveScale>(model, shared, counts, dt_s);
    case BiasModel::kLostCount:
      return new OfsCountCostFunction<OfsLayout::kScaleTurnLoss>(model, shared, counts, dt_s);
  }
  return nullptr;
}

inline ceres::CostFunction* OfsCountFactor::Create(BiasModel model, const OfsSensor& sensor,
                                                   const Eigen::Vector2d& counts, double dt_s,
                                                   const Eigen::Matrix2d& sqrt_info) {
  return Create(model, std::make_shared<const OfsCountModel>(
                           OfsCountModel{CountsPerTwist(sensor), sqrt_info}),
                counts, dt_s);
}

}  // namespace ofsfuse::factors
