// Random walk between consecutive bias nodes of one sensor.
#pragma once

#include <cmath>

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

namespace ofsfuse::factors {

// Residual between bias nodes u_j, u_j+1 (2-vectors, one sensor, dt_s apart) of a random walk
// u(t + dt) = u(t) + w, w ~ N(0, sigma_rw^2 dt I) (DESIGN.md "Bias models"):
//   r = (u_j+1 - u_j) / (sigma_rw sqrt(dt))
// Units of sigma_rw (its process noise density): additive bias b (counts/s) -> counts/s/sqrt(s);
// scale error s (dimensionless) -> 1/sqrt(s). The same functor serves both models.
class BiasRandomWalkFactor {
 public:
  BiasRandomWalkFactor(double sigma_rw, double dt_s)
      : sqrt_info_(1.0 / (sigma_rw * std::sqrt(dt_s))) {}

  template <typename T>
  bool operator()(const T* u_j, const T* u_j1, T* residual) const {
    residual[0] = T(sqrt_info_) * (u_j1[0] - u_j[0]);
    residual[1] = T(sqrt_info_) * (u_j1[1] - u_j[1]);
    return true;
  }

  static ceres::CostFunction* Create(double sigma_rw, double dt_s) {
    return new ceres::AutoDiffCostFunction<BiasRandomWalkFactor, 2, 2, 2>(
        new BiasRandomWalkFactor(sigma_rw, dt_s));
  }

 private:
  double sqrt_info_;  // 1 / (sigma_rw sqrt(dt)), in 1/(bias unit)
};

}  // namespace ofsfuse::factors
