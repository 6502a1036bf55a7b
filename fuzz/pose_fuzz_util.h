// Comparison of parsed poses for the camera.csv / trajectory CSV targets.
#pragma once

#include "core/types.h"
#include "fuzz/fuzz_util.h"

namespace ofsfuse::fuzz {

inline bool SamePose(const SE2d& a, const SE2d& b) {
  return Same(a.x(), b.x()) && Same(a.y(), b.y()) && Same(a.yaw(), b.yaw());
}

inline bool SameCov(const Cov3& a, const Cov3& b) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) {
      if (!Same(a(r, c), b(r, c))) return false;
    }
  }
  return true;
}

inline bool SamePoint(const TrajectoryPoint& a, const TrajectoryPoint& b) {
  return Same(a.t, b.t) && SamePose(a.T_GB, b.T_GB) && SameCov(a.cov, b.cov) &&
         Same(a.vel_B.x(), b.vel_B.x()) && Same(a.vel_B.y(), b.vel_B.y()) &&
         Same(a.vel_B.z(), b.vel_B.z());
}

}  // namespace ofsfuse::fuzz
