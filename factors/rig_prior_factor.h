// Independent Gaussian prior on one sensor's rig state [px, py, beta, k] (self-calibration's
// rough rig.yaml; a held parameter gets a sigma far below its effect).
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

//   r = (rig - mean) ./ sigma,  the mount angle difference wrapped.
class RigPriorFactor {
 public:
  RigPriorFactor(const Eigen::Vector4d& mean, const Eigen::Vector4d& sigma)
      : mean_(mean), inv_sigma_(sigma.cwiseInverse()) {}

  template <typename T>
  bool operator()(const T* rig, T* residual) const {
    for (int j = 0; j < 4; ++j) {
      T e = rig[j] - T(mean_(j));
      if (j == 2) e = WrapAngle(e);
      residual[j] = T(inv_sigma_(j)) * e;
    }
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector4d& mean, const Eigen::Vector4d& sigma) {
    return new ceres::AutoDiffCostFunction<RigPriorFactor, 4, 4>(new RigPriorFactor(mean, sigma));
  }

 private:
  Eigen::Vector4d mean_, inv_sigma_;
};

}  // namespace ofsfuse::factors
