// Random walk of the body twist rate between consecutive OFS intervals (the EKF's process model).
#pragma once

#include <ceres/sized_cost_function.h>

#include <Eigen/Core>
#include <cmath>

namespace ofsfuse::factors {

// Residual between the twist-rate states v_a, v_b (vx, vy in m/s, wz in rad/s) of two
// consecutive OFS intervals dt_s apart (baseline/ekf.h "Process model"):
//   v_b = v_a + w,  w ~ N(0, diag(q_xy^2, q_xy^2, q_yaw^2) dt)
//   r = S (v_b - v_a),  S = diag(1 / (q_xy sqrt(dt)), 1 / (q_xy sqrt(dt)), 1 / (q_yaw sqrt(dt)))
// q_*: the densities EkfOptions::twist_rate_sigma_* (m/s^2/sqrt(Hz), rad/s^2/sqrt(Hz)).
// Jacobians: dr/dv_a = -S, dr/dv_b = S.
class TwistRandomWalkFactor final : public ceres::SizedCostFunction<3, 3, 3> {
 public:
  TwistRandomWalkFactor(double q_xy, double q_yaw, double dt_s)
      : s_(1.0 / (q_xy * std::sqrt(dt_s)), 1.0 / (q_xy * std::sqrt(dt_s)),
           1.0 / (q_yaw * std::sqrt(dt_s))) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
    for (int i = 0; i < 3; ++i) residuals[i] = s_(i) * (parameters[1][i] - parameters[0][i]);
    if (jacobians == nullptr) return true;
    if (jacobians[0] != nullptr) Eigen::Map<RowMat3>{jacobians[0]} = -RowMat3(s_.asDiagonal());
    if (jacobians[1] != nullptr) Eigen::Map<RowMat3>{jacobians[1]} = RowMat3(s_.asDiagonal());
    return true;
  }

 private:
  Eigen::Vector3d s_;
};

}  // namespace ofsfuse::factors
