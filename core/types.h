// Plain values shared by every stage: OFS readings, camera fixes, trajectories, bias samples.
// No files here (io/ reads and writes them) and no solver bookkeeping.
#pragma once

#include <vector>

#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse {

// One sensor's reading for one OFS epoch: counts accumulated since the previous epoch, in S_i.
struct OfsReading {
  bool valid = false;  // false: the sensor gave no reading for this interval (empty field)
  double dx = 0.0, dy = 0.0;  // counts (integers in files)
  int squal = -1;  // surface quality 0..255, -1 when the log has no squal column
};

// A delta at the ADNS-3080's 8-bit register limits (-128 or +127 on either axis): the motion
// was at least that, not that (DESIGN.md "Files").
inline bool IsSaturated(const OfsReading& r) {
  return r.dx <= -128.0 || r.dx >= 127.0 || r.dy <= -128.0 || r.dy >= 127.0;
}

// All sensors latched together at time t (end of the accumulation interval).
struct OfsEpoch {
  double t = 0.0;
  std::vector<OfsReading> readings;  // one per sensor of the rig, in rig order
};

struct OfsLog {
  std::vector<OfsEpoch> epochs;  // strictly increasing t; the first epoch's counts are ignored
  int num_sensors = 0;
  bool has_squal = false;
};

// Covariance of additive (x, y, yaw) errors in G, as in every file.
using Cov3 = Eigen::Matrix3d;

// An absolute camera fix T_GB at time t (mid-exposure, OFS clock).
struct CameraFix {
  double t = 0.0;
  SE2d T_GB;
  bool has_cov = false;  // false: the rig's camera sigmas apply
  Cov3 cov = Cov3::Zero();
};

struct TrajectoryPoint {
  double t = 0.0;
  SE2d T_GB;
  Cov3 cov = Cov3::Zero();                        // valid when Trajectory::has_cov
  Eigen::Vector3d vel_B = Eigen::Vector3d::Zero();  // (vx, vy, wz) in B; when has_vel
};

struct Trajectory {
  std::vector<TrajectoryPoint> points;  // strictly increasing t
  bool has_cov = false;
  bool has_vel = false;
};

// Bias estimate of one sensor at one bias node (bias.csv row). Fields of a bias model not in
// use are absent (has_additive / has_scale false).
struct BiasSample {
  double t = 0.0;
  int sensor = 0;
  bool has_additive = false, has_scale = false, has_sd = false;
  Eigen::Vector2d b = Eigen::Vector2d::Zero();  // additive bias, counts/s
  Eigen::Vector2d s = Eigen::Vector2d::Zero();  // scale error, dimensionless
  Eigen::Vector4d sd = Eigen::Vector4d::Zero();  // sd of (bx, by, sx, sy); entries of unused fields 0
};

}  // namespace ofsfuse
