// Zero-mean prior on a sensor's first bias node.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

namespace ofsfuse::factors {

// Residual of a bias node u (size N: additive b in counts/s or scale s dimensionless, N = 2; the
// turn loss k in s/rad, N = 1) against
// a zero-mean Gaussian prior with per-axis sigma (DESIGN.md "Bias models"):
//   r = u / sigma   (component-wise)
// Placed on the first bias node of each sensor only; the random walk carries it forward. It
// keeps the bias observable through spans where the OFS redundancy and the camera cannot.
template <int N>
class BiasPriorFactorN {
 public:
  explicit BiasPriorFactorN(double sigma) : sqrt_info_(1.0 / sigma) {}

  template <typename T>
  bool operator()(const T* u, T* residual) const {
    for (int i = 0; i < N; ++i) residual[i] = T(sqrt_info_) * u[i];
    return true;
  }

 private:
  double sqrt_info_;
};

class BiasPriorFactor {
 public:
  // size: 2 (additive, scale) or 1 (turn loss).
  static ceres::CostFunction* Create(double sigma, int size = 2) {
    if (size == 1) {
      return new ceres::AutoDiffCostFunction<BiasPriorFactorN<1>, 1, 1>(
          new BiasPriorFactorN<1>(sigma));
    }
    return new ceres::AutoDiffCostFunction<BiasPriorFactorN<2>, 2, 2>(
        new BiasPriorFactorN<2>(sigma));
  }
};

}  // namespace ofsfuse::factors
