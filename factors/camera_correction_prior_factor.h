// Zero-mean prior on a camera frame's shared correction delta (factors/shared_camera_fix_factor.h).
#pragma once

#include <ceres/sized_cost_function.h>
#include <Eigen/Core>

namespace ofsfuse::factors {

// delta = (dx, dy, dyaw) of one camera frame ~ N(0, cov_frame), cov_frame the frame's
// ground-tag fit covariance (camera_frames.csv):
//   r = S delta,  S^T S = cov_frame^-1;   dr / d delta = S (linear: analytic).
class CameraCorrectionPriorFactor : public ceres::SizedCostFunction<3, 3> {
 public:
  explicit CameraCorrectionPriorFactor(const Eigen::Matrix3d& sqrt_info) : sqrt_info_(sqrt_info) {}

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    const Eigen::Map<const Eigen::Vector3d> delta(parameters[0]);
    Eigen::Map<Eigen::Vector3d> r(residuals);
    r = sqrt_info_ * delta;
    if (jacobians != nullptr && jacobians[0] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J(jacobians[0]);
      J = sqrt_info_;
    }
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Matrix3d& sqrt_info) {
    return new CameraCorrectionPriorFactor(sqrt_info);
  }

 private:
  Eigen::Matrix3d sqrt_info_;
};

}  // namespace ofsfuse::factors
