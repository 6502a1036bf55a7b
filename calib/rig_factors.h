// The slide calibration's cost functor: the count model of DESIGN.md ("Frames and the OFS
// model", core PredictCounts) with the rig parameters of one sensor as an estimated block
//   rig = [px, py, beta, k]   (position in B, m; mount angle, rad; scale, m per count)
// The handedness h is discrete: fixed per functor, and both values are fitted by the callers.
// Self-calibration's functors: factors/rig_ofs_count_factor.h, factors/rig_prior_factor.h.
#pragma once

#include <ceres/autodiff_cost_function.h>
#include <Eigen/Core>

#include "core/rig.h"
#include "core/se2.h"

namespace ofsfuse::calib {

constexpr int kRigBlockSize = 4;  // [px, py, beta, k]

// Slide step with a known relative motion (seed eqs. 5.9-5.11): xi = Log(T_start^-1 T_end),
//   r = w (z - c(xi; p, beta, k, h)),  c = (1/k) H R(-beta) (rho + theta J p)
// z the sensor's counts summed over the step; w = 1/sigma (counts^-1).
class SlideCountFactor {
 public:
  SlideCountFactor(const Eigen::Vector3d& xi, const Eigen::Vector2d& counts, int handedness,
                   double weight)
      : xi_(xi), counts_(counts), h_(handedness), w_(weight) {}

  template <typename T>
  bool operator()(const T* rig, T* residual) const {
    const Vec2<T> p(rig[0], rig[1]);
    const Vec2<T> c = PredictCounts<T>(xi_.cast<T>(), p, rig[2], rig[3], T(double(h_)));
    residual[0] = T(w_) * (T(counts_.x()) - c.x());
    residual[1] = T(w_) * (T(counts_.y()) - c.y());
    return true;
  }

  static ceres::CostFunction* Create(const Eigen::Vector3d& xi, const Eigen::Vector2d& counts,
                                     int handedness, double weight) {
    return new ceres::AutoDiffCostFunction<SlideCountFactor, 2, kRigBlockSize>(
        new SlideCountFactor(xi, counts, handedness, weight));
  }

 private:
  Eigen::Vector3d xi_;
  Eigen::Vector2d counts_;
  int h_;
  double w_;
};

inline Eigen::Vector4d ToRigBlock(const OfsSensor& s) {
  return Eigen::Vector4d(s.p_B.x(), s.p_B.y(), s.mount_angle_rad, s.scale_m_per_count);
}
inline void FromRigBlock(const double* b, OfsSensor* s) {
  s->p_B = Eigen::Vector2d(b[0], b[1]);
  s->mount_angle_rad = WrapAngle(b[2]);
  s->scale_m_per_count = b[3];
}

}  // namespace ofsfuse::calib
