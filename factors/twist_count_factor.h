// One sensor's counts over one OFS interval against the interval's twist-rate state (the EKF's
// count measurement in graph form).
#pragma once

#include <ceres/cost_function.h>

#include <Eigen/Core>

#include "core/bias_model.h"

namespace ofsfuse::factors {

// Residual of one sensor's counts z (2) over an interval of dt_s against the twist-rate state v
// of that interval and the sensor's bias states at it (baseline/ekf.h "Count measurement";
// DESIGN.md exact model, C = the columns of core PredictCounts, counts per unit twist):
//   pred = g . (C v dt) + b dt,  g = 1 + s (scale models), b (additive models)
//   r = S (z - pred),  S^T S = count_sigma^-2 I
// Parameter blocks: v (3), then b (2) when the model is additive, then s (2) when it has scale.
// Jacobians: dr/dv = -S diag(g) C dt, dr/db = -S dt, dr/ds = -S diag(C v dt).
// The lost-count model is the smoothers' (its turn loss needs the pose pair): not here.
class TwistCountFactor final : public ceres::CostFunction {
 public:
  TwistCountFactor(BiasModel model, const Eigen::Matrix<double, 2, 3>& C,
                   const Eigen::Vector2d& counts, double dt_s, double count_sigma)
      : has_b_(HasAdditive(model)),
        has_s_(HasScale(model)),
        C_(C),
        counts_(counts),
        dt_s_(dt_s),
        s_(1.0 / count_sigma) {
    set_num_residuals(2);
    mutable_parameter_block_sizes()->push_back(3);
    if (has_b_) mutable_parameter_block_sizes()->push_back(2);
    if (has_s_) mutable_parameter_block_sizes()->push_back(2);
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    using RowMat23 = Eigen::Matrix<double, 2, 3, Eigen::RowMajor>;
    using RowMat22 = Eigen::Matrix<double, 2, 2, Eigen::RowMajor>;
    const Eigen::Map<const Eigen::Vector3d> v(parameters[0]);
    const int ib = has_b_ ? 1 : -1;
    const int is = has_s_ ? (has_b_ ? 2 : 1) : -1;
    const Eigen::Vector2d c = C_ * v * dt_s_;
    Eigen::Vector2d gain(1.0, 1.0);
    if (is >= 0) gain += Eigen::Vector2d(parameters[is][0], parameters[is][1]);
    Eigen::Vector2d pred = gain.cwiseProduct(c);
    if (ib >= 0) pred += dt_s_ * Eigen::Vector2d(parameters[ib][0], parameters[ib][1]);
    Eigen::Map<Eigen::Vector2d> r(residuals);
    r = s_ * (counts_ - pred);
    if (jacobians == nullptr) return true;
    if (jacobians[0] != nullptr) {
      Eigen::Map<RowMat23>{jacobians[0]} = -s_ * dt_s_ * (gain.asDiagonal() * C_);
    }
    if (ib >= 0 && jacobians[ib] != nullptr) {
      Eigen::Map<RowMat22>{jacobians[ib]} = RowMat22::Identity() * (-s_ * dt_s_);
    }
    if (is >= 0 && jacobians[is] != nullptr) {
      Eigen::Map<RowMat22>{jacobians[is]} = RowMat22(-s_ * c.asDiagonal());
    }
    return true;
  }

 private:
  bool has_b_, has_s_;
  Eigen::Matrix<double, 2, 3> C_;  // counts per unit twist (rho_x, rho_y, theta)
  Eigen::Vector2d counts_;
  double dt_s_;
  double s_;  // 1 / count_sigma
};

}  // namespace ofsfuse::factors
