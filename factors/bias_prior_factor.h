// Zero-mean prior on a sensor's first bias node.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

namespace ofsfuse::factors {

// Residual of a bias node u (2-vector: additive b in counts/s, or scale s dimensionless) against
// a zero-mean Gaussian prior with per-axis sigma (DESIGN.md "Bias models"):
//   r = u / sigma   (component-wise)
// Placed on the first bias node of each sensor only; the random walk carries it forward. It
// keeps the bias observable through spans where the OFS redundancy and the camera cannot.
class BiasPriorFactor {
 public:
  explicit BiasPriorFactor(double sigma) : sqrt_info_(1.0 / sigma) {}

  template <typename T>
  bool operator()(const T* u, T* residual) const {
    residual[0] = T(sqrt_info_) * u[0];
    residual[1] = T(sqrt_info_) * u[1];
    return true;
  }

  static ceres::CostFunction* Create(double sigma) {
    return new ceres::AutoDiffCostFunction<BiasPriorFactor, 2, 2>(new BiasPriorFactor(sigma));
  }

 private:
  double sqrt_info_;
};

}  // namespace ofsfuse::factors
