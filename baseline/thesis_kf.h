// The seed thesis' estimator (§5.4.1, 5.4.4, 5.4.5; DESIGN.md "Baselines"), kept as published:
// the yardstick every other estimator is compared against.
//
// 1. Body increment per OFS epoch k (eqs. 5.3-5.5, 5.10): DeltaS_k = A^+ Delta z_k, A the 2N x 3
//    matrix of core ThesisA (scale included, eq. 5.10), DeltaS = (rho_x, rho_y, theta) in B.
//    A sensor without a reading that epoch (empty field): DeltaS = A_r^+ Delta z_r with only the
//    rows r of the sensors that reported (minimum-norm solution when one sensor leaves A_r rank
//    2). No sensor reporting: DeltaS = 0 (that motion is lost, as on the real chip). The first
//    epoch's counts are ignored (unknown interval, DESIGN.md "Files").
// 2. OFS pose in G, anchored at the last camera fix (eqs. 5.16-5.17):
//    incremental (default): p += R(yaw) rho, yaw += theta each epoch (eq. 5.16 read for small
//      steps: each increment is taken into G with the current yaw);
//    cumulative (literal): B S = sum of DeltaS since the anchor, G S = T_GB(anchor) * B S, i.e.
//      p = p_a + R(yaw_a) sum rho, yaw = yaw_a + sum theta (wrong once the body has turned).
// 3. Linear constant-velocity KF (eqs. 5.18-5.19): X = [x y yaw vx vy vyaw] in G,
//    F = [I dt I; 0 I] with the epoch's dt, white-acceleration Q (ThesisKfTuning), measurement
//    z = OFS pose, H = [I 0], the yaw innovation wrapped, the yaw state kept in (-pi, pi].
// 4. Bias reset at EVERY camera fix (eqs. 5.20-5.21): bias = S_OFS(t_c) - S_CAM(t_c) (recorded),
//    the OFS track is re-anchored at the camera pose, the KF is re-initialised at the camera pose
//    (pose covariance = the fix's covariance, cross terms zero, velocity and its covariance kept
//    after prediction to t_c). A fix strictly inside epoch k's interval (t_{k-1}, t_k): S_OFS(t_c)
//    is the OFS pose after the fraction s = (t_c - t_{k-1}) / dt of epoch k's increment (constant
//    rate within the epoch), and the re-anchored track continues with the remaining (1 - s) of
//    it; the KF is predicted to t_c, reset, predicted to t_k and updated with the OFS pose at t_k.
//    When the fix falls on an epoch (t_c == t_k) the update at t_k is skipped: the measurement
//    would be the camera pose itself, not an independent reading. Several fixes in one epoch are
//    handled in time order the same way. Fixes before the first or after the last epoch are
//    ignored (counted in the result).
// 5. No G anchor exists before the first fix (the thesis needs T_GB(0) from the camera): the
//    output starts at the first OFS epoch at or after the first fix.
//
// Output: one point per OFS epoch from the first fix on, pose = the KF state, covariance = the
// KF's pose block of P, vel_B = (R(-yaw) (vx, vy), vyaw). That covariance is, faithfully,
// overconfident: the KF treats the OFS pose (a random walk of drift) as a white measurement, so P
// collapses to the per-epoch count-noise level between fixes (simulated phase1 mean NEES ~300,
// phase2 ~5000). Compare estimators on errors, not on this P.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::baseline {

enum class OfsIntegration {
  kIncremental,  // p += R(yaw) rho, yaw += theta (default)
  kCumulative,   // literal eq. 5.16: counts summed in the anchor's body frame
};
OfsIntegration ParseOfsIntegration(const std::string& s);  // "incremental" | "cumulative"
std::string ToString(OfsIntegration integration);

// Every tuning number of the thesis KF, in one place.
//
// Process noise (white-acceleration model, continuous spectral densities q): per axis the
// discrete Q over dt is q [dt^3/3 dt^2/2; dt^2/2 dt] for (position, velocity). The thesis tuned Q
// to minimise the error against the slide ground truth; these defaults were checked the same way
// on the simulator (phase1 and phase2, seeds 1..5, q_pos and q_yaw each swept over 1e-4..10):
// the RMSE moved by under 0.3% (phase1 2.790-2.792 mm, 0.374 deg; phase2 8.90-8.92 mm,
// 1.211-1.217 deg), because with R at the count-noise level the KF follows the OFS track and the
// error is the camera noise inherited at each reset plus the lost-count drift since, which no
// filter of the OFS pose can see. So the defaults are physical: larger q follows the OFS track
// more tightly (less lag in accelerations, more noise passed), smaller q smooths and lags.
//
// Measurement noise R of the OFS pose: the thesis took it from the sensor error covariance. The
// default derives it from the rig: the count noise of one epoch mapped through A^+,
// R_B = count_sigma^2 A^+ A^+T (the part of the OFS pose error that differs from one epoch to
// the next, i.e. what a filter can average out; the accumulated drift it cannot, the reset
// removes that), rotated into G with the current yaw, times r_scale^2, plus a floor. The full
// rig's A^+ is used also in epochs where a sensor is missing.
struct ThesisKfTuning {
  // Position white-acceleration spectral density, m^2/s^3 (x and y alike). Default 1e-2:
  // an acceleration of ~0.1 m/s^2 rms over 1 s, the slides' and a hand push's level.
  double q_pos_m2_per_s3 = 1e-2;
  // Yaw white-acceleration spectral density, rad^2/s^3. Default 1e-1 (~0.3 rad/s^2 over 1 s).
  double q_yaw_rad2_per_s3 = 1e-1;
  // Multiplier on the rig-derived measurement sigma (1 = the count noise as is). Dimensionless.
  double r_scale = 1.0;
  // Floors added to the measurement variance: sigma_xy m and sigma_yaw rad (default 0.1 mm,
  // 0.01 deg: keeps R positive definite with noiseless rigs).
  double r_floor_xy_m = 1e-4;
  double r_floor_yaw_rad = 1.7e-4;
  // Velocity prior at the first fix (nothing is known then): sigma of vx, vy (m/s) and vyaw
  // (rad/s). Default 0.1 m/s and 0.3 rad/s, above the testbed's speeds; the first few epochs'
  // OFS poses pin the velocity down quickly.
  double init_vel_sigma_mps = 0.1;
  double init_yaw_rate_sigma_radps = 0.3;
};

struct ThesisKfOptions {
  ThesisKfTuning tuning;
  OfsIntegration integration = OfsIntegration::kIncremental;
};

// One bias reset (eqs. 5.20-5.21).
struct BiasReset {
  double t = 0.0;
  SE2d T_GB_ofs;                                   // OFS pose at t_c before the reset
  SE2d T_GB_cam;                                   // the fix
  Eigen::Vector3d bias = Eigen::Vector3d::Zero();  // (x, y, WrapAngle(yaw)) of S_OFS - S_CAM, G
};

struct ThesisKfResult {
  Trajectory trajectory;  // KF output (with covariance and velocity)
  Trajectory ofs_track;   // the OFS pose (the KF's measurement) at the same epochs
  std::vector<BiasReset> resets;
  int fixes_ignored = 0;  // before the first or after the last OFS epoch
  // Readings left out as implausible (out of range or across a time gap, core/reading_use.h).
  int readings_implausible = 0;
};

ThesisKfResult RunThesisKfDetailed(const Rig& rig, const OfsLog& ofs,
                                   const std::vector<CameraFix>& fixes,
                                   const ThesisKfOptions& options = {});
// The KF trajectory only. Throws InputError when the OFS log and rig disagree on the number of
// sensors, when no fix falls inside the OFS log, or when fixes are not in time order.
Trajectory RunThesisKf(const Rig& rig, const OfsLog& ofs, const std::vector<CameraFix>& fixes,
                       const ThesisKfOptions& options = {});

// Body increment (rho_x, rho_y, theta) of one epoch's readings per step 1 above.
Eigen::Vector3d ThesisBodyIncrement(const Rig& rig, const OfsEpoch& epoch);

}  // namespace ofsfuse::baseline
