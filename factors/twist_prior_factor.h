// Zero-mean prior on the first twist-rate state (the EKF's initial twist uncertainty).
#pragma once

#include <ceres/sized_cost_function.h>

#include <Eigen/Core>

namespace ofsfuse::factors {

// Residual of the twist-rate state v = (vx, vy, wz) against a zero-mean Gaussian prior with sds
// (sigma_xy, sigma_xy, sigma_yaw) (EkfOptions::initial_twist_sigma_*; baseline/ekf.h
// "Initialisation": v = 0 at the first fix):
//   r = S v,  S = diag(1 / sigma_xy, 1 / sigma_xy, 1 / sigma_yaw);  dr/dv = S.
class TwistPriorFactor final : public ceres::SizedCostFunction<3, 3> {
 public:
  TwistPriorFactor(double sigma_xy, double sigma_yaw)
      : s_(1.0 / sigma_xy, 1.0 / sigma_xy, 1.0 / sigma_yaw) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
    for (int i = 0; i < 3; ++i) residuals[i] = s_(i) * parameters[0][i];
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      Eigen::Map<RowMat3>{jacobians[0]} = RowMat3(s_.asDiagonal());
    }
    return true;
  }

 private:
  Eigen::Vector3d s_;
};

}  // namespace ofsfuse::factors
