// Zero-mean prior on the camera time offset td.
#pragma once

#include <ceres/autodiff_cost_function.h>

namespace ofsfuse::factors {

// r = td / sigma (DESIGN.md "Batch smoother"): the offset is bounded (the detector's latency and
// exposure, tens of ms), and the prior keeps it defined when the motion cannot tell it apart
// (a robot at rest at every fix).
class TimeOffsetPriorFactor {
 public:
  explicit TimeOffsetPriorFactor(double sigma_s) : sqrt_info_(1.0 / sigma_s) {}

  template <typename T>
  bool operator()(const T* td, T* residual) const {
    residual[0] = T(sqrt_info_) * td[0];
    return true;
  }

  static ceres::CostFunction* Create(double sigma_s) {
    return new ceres::AutoDiffCostFunction<TimeOffsetPriorFactor, 1, 1>(
        new TimeOffsetPriorFactor(sigma_s));
  }

 private:
  double sqrt_info_;
};

}  // namespace ofsfuse::factors
