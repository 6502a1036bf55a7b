// The OFS rig: where each optical-flow sensor sits on the body and how its counts relate to
// the body motion (DESIGN.md, "Frames and the OFS model").
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/se2.h"
#include "core/types.h"

namespace ofsfuse {

struct OfsSensor {
  std::string name;
  Eigen::Vector2d p_B = Eigen::Vector2d::Zero();  // sensor position in B, m
  double mount_angle_rad = 0.0;  // x_S rotated from x_B, counter-clockwise about +z_B
  double scale_m_per_count = 5e-4;
  int handedness = +1;  // +1 right-handed (x_S x y_S = +z_B), -1 y axis mirrored
  // Largest |count| per axis one ofs.csv row can carry (rig.yaml sensors[i].max_count). Default
  // 128: the ADNS-3080's delta registers are signed bytes and a row is one register read
  // (DESIGN.md "Files"); a microcontroller that sums several reads per row sets reads * 128.
  // A reading beyond it cannot come from the sensor: it is left out and counted
  // (core/reading_use.h ReadingUse::kOutOfRange, docs/reliability.md).
  double max_count = 128.0;
};

// Physical plausibility limits shared by every estimator (rig.yaml `limits:`, all optional;
// docs/reliability.md "Hostile inputs"). One place: the readers' and the estimators' checks
// all take them from here.
struct PlausibilityLimits {
  // Largest speed of a sensor over the table, m/s: a reading implying more (|count| * scale /
  // dt) is left out as out of range (ReadingUse::kOutOfRange). It bounds the yaw rate too (a
  // sensor at radius r sees r * wz). Default 10: an air-bearing robot on a lab table moves
  // < 1 m/s, and at 100 Hz the 128-count register limit (6.4 m/s at 0.5 mm/count) is reached
  // first, so clean logs are unaffected.
  double max_speed_m_s = 10.0;
  // An OFS interval longer than this is a time gap (logger paused, a link down): its readings
  // are left out (ReadingUse::kAcrossGap, counted, a warning), bias nodes exist only where
  // there are epochs, the EKF inflates its pose covariance and restarts its twist. Default 5 s
  // (the phase-2 camera interval; a 100 Hz log never has an interval near it).
  double max_gap_s = 5.0;
};

struct Rig {
  std::vector<OfsSensor> sensors;
  double count_sigma = 0.5;      // counts, white noise per axis per reading
  double camera_sigma_x = 0.0025;  // m, used when camera.csv has no covariance
  double camera_sigma_y = 0.0025;  // m
  double camera_sigma_yaw = 0.0062;  // rad
  PlausibilityLimits limits;
};

// |x| or |y| of a camera fix beyond this (m) is rejected by the camera reader with exit 2
// (file:line:column): no lab table is a kilometre across, and such a value (1e300) would
// otherwise reach the solver as an unlocated failure.
constexpr double kMaxFixCoordinateM = 1000.0;

// Exact counts of one sensor for a relative body motion with twist xi = Log(T_k^-1 T_k+1)
// under constant body twist (DESIGN.md):
//   counts = (1/k) H R(-beta) (rho + theta J p),  J = [0 -1; 1 0],  H = diag(1, h).
// Bias and noise are not included: estimators add their own bias model.
// Templated on every argument so that calibration can estimate the rig parameters too.
template <typename T>
Vec2<T> PredictCounts(const Vec3<T>& xi, const Vec2<T>& p_B, const T& mount_angle_rad,
                      const T& scale_m_per_count, const T& handedness) {
  const Vec2<T> rho = xi.template head<2>();
  const Vec2<T> Jp(-p_B.y(), p_B.x());
  Vec2<T> c = Rotation2(-mount_angle_rad) * (rho + xi(2) * Jp) / scale_m_per_count;
  c.y() *= handedness;
  return c;
}

template <typename T>
Vec2<T> PredictCounts(const OfsSensor& s, const Vec3<T>& xi) {
  return PredictCounts<T>(xi, s.p_B.cast<T>(), T(s.mount_angle_rad), T(s.scale_m_per_count),
                          T(double(s.handedness)));
}

// The thesis' linear form (eqs. 5.5 and 5.10, with handedness added as a row sign): the
// 2N x 3 matrix A with counts = A [rho; theta]. Row pair i:
//   [ c(sigma)/k  -s(sigma)/k  -r s(tau)/k ]
//   [ s(sigma)/k   c(sigma)/k   r c(tau)/k ] * h
// sigma = -beta, tau = atan2(py, px) - beta, r = |p|.
Eigen::MatrixXd ThesisA(const Rig& rig);

// A^+ = (A^T A)^-1 A^T (eq. 5.4): the least-squares twist from stacked counts.
Eigen::MatrixXd ThesisAPseudoInverse(const Rig& rig);

// Sensor i's entries of the thesis parameterisation, for tables in the seed's layout.
struct ThesisSensorParams {
  double k_m_per_count, sigma_rad, tau_rad, r_m;
};
ThesisSensorParams ToThesisParams(const OfsSensor& s);

// A camera fix's covariance as every estimator uses it: the fix's own (camera.csv with
// covariance columns), else the rig's camera sigmas, diagonal.
Eigen::Matrix3d CameraFixCovariance(const Rig& rig, const CameraFix& fix);

}  // namespace ofsfuse
