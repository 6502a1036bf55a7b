// A rig sensor for the factor and solver tests: position p_B = (px, py) m, mount angle beta rad,
// handedness h (+1 / -1), scale 5e-4 m per count.
#pragma once

#include "core/rig.h"

namespace ofsfuse::testutil {

inline OfsSensor Sensor(double px, double py, double beta, int h) {
  OfsSensor s;
  s.p_B = Eigen::Vector2d(px, py);
  s.mount_angle_rad = beta;
  s.scale_m_per_count = 5e-4;
  s.handedness = h;
  return s;
}

}  // namespace ofsfuse::testutil
