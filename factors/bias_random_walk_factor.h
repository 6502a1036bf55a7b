// Random walk between consecutive bias nodes of one sensor.
#pragma once

#include <cmath>

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

namespace ofsfuse::factors {

// Residual between bias nodes u_j, u_j+1 (size N, one sensor, dt_s apart) of a random walk
// u(t + dt) = u(t) + w, w ~ N(0, sigma_rw^2 dt I) (DESIGN.md "Bias models"):
//   r = (u_j+1 - u_j) / (sigma_rw sqrt(dt))
// Units of sigma_rw (its process noise density): additive bias b (counts/s) -> counts/s/sqrt(s);
// scale error s (dimensionless) -> 1/sqrt(s); turn loss k (s/rad, N = 1) -> s/rad/sqrt(s). The
// same functor serves every bias kind.
template <int N>
class BiasRandomWalkFactorN {
 public:
  BiasRandomWalkFactorN(double sigma_rw, double dt_s)
      : sqrt_info_(1.0 / (sigma_rw * std::sqrt(dt_s))) {}

  template <typename T>
  bool operator()(const T* u_j, const T* u_j1, T* residual) const {
    for (int i = 0; i < N; ++i) residual[i] = T(sqrt_info_) * (u_j1[i] - u_j[i]);
    return true;
  }

 private:
  double sqrt_info_;  // 1 / (sigma_rw sqrt(dt)), in 1/(bias unit)
};

class BiasRandomWalkFactor {
 public:
  // size: 2 (additive, scale) or 1 (turn loss).
  static ceres::CostFunction* Create(double sigma_rw, double dt_s, int size = 2) {
    if (size == 1) {
      return new ceres::AutoDiffCostFunction<BiasRandomWalkFactorN<1>, 1, 1, 1>(
          new BiasRandomWalkFactorN<1>(sigma_rw, dt_s));
    }
    return new ceres::AutoDiffCostFunction<BiasRandomWalkFactorN<2>, 2, 2, 2>(
        new BiasRandomWalkFactorN<2>(sigma_rw, dt_s));
  }
};

}  // namespace ofsfuse::factors
