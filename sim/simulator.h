// Testbed simulator (DESIGN.md "sim/"): a body trajectory, OFS counts integrated from the exact
// sensor motion (not from the estimators' count model), lost counts, SQUAL, dropouts, and camera
// fixes with the thesis' noise (tab. 5.4).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/rig.h"
#include "core/se2.h"
#include "core/types.h"

namespace ofsfuse::sim {

class BodyMotion;  // sim/motion.h

enum class Scenario {
  kPhase1,  // thesis slide tests (tabs. 5.2/5.3): steps, OFS 10 Hz, a camera fix at each step end
  kPhase2,  // air-bearing run: manual-like roto-translation, OFS 100 Hz, camera 0.2 Hz
};
enum class Drift { kLostCount, kAdditive, kScale, kNone };

Scenario ParseScenario(const std::string& s);  // "phase1" | "phase2"; InputError otherwise
Drift ParseDrift(const std::string& s);        // "lostcount" | "additive" | "scale" | "none"

struct Dropout {
  int sensor = 0;
  double t_start = 0.0, t_end = 0.0;  // s; readings in [t_start, t_end) are empty
};

// Lost-count model (Drift::kLostCount). Every reading of sensor i loses a fraction f of the true
// increment of each axis before it enters the sub-count accumulator (lost motion is lost):
//   f_axis = min(f_max, f_mean * m_i(t) * u_axis * (1 + a_axis sign(increment)))   (>= 0: counts
//   are never gained)
//   f_mean = base + per_speed * v_i + per_yaw_rate * |wz| + per_speed_yaw_rate * v_i * |wz|
// v_i the sensor's speed over the table (m/s), wz the body yaw rate (rad/s); m_i(t) = exp(z_i),
// z_i an Ornstein-Uhlenbeck process (a sensor's slowly changing susceptibility: surface, height,
// LED); u_axis = (u_common + u_own)/2 with u ~ Gamma(2, 1/2) (mean 1), per reading; a_axis a
// fixed per-sensor per-axis direction asymmetry (the LED lights the surface from one side, so
// features moving one way are tracked worse): it is what makes back-and-forth motion drift
// instead of cancelling, so that yaw error grows with the yaw travelled. On top,
// "bursts": a sensor enters a bad-tracking state with hazard burst_rate_per_m per metre it
// travels (plus burst_rate_per_rad per radian of body rotation) and loses burst_loss of each
// reading for an exponential time of mean burst_duration_s. The defaults are tuned so that dead
// reckoning of a phase2 run drifts like the thesis reports (a few cm and 5-20 deg in 120 s,
// sec. 5.5.3) and a phase1 slide step by a few mm (tab. 5.2).
struct LostCountParams {
  double base = 0.01;                   // loss fraction of any motion, however slow
  double per_speed = 0.03;              // per m/s of sensor speed
  double per_yaw_rate = 0.1;            // per rad/s of body yaw rate
  double per_speed_yaw_rate = 1.0;      // per (m/s * rad/s): combined roto-translation loses more
  double f_max = 0.9;                   // cap of one reading's loss fraction
  double susceptibility_sd = 0.5;       // sd of z_i (log of m_i)
  double susceptibility_tau_s = 20.0;   // correlation time of z_i
  double direction_asymmetry_sd = 0.3;  // sd of a_axis (clamped to [-0.9, 0.9])
  double burst_rate_per_m = 0.5;        // bursts per metre travelled by the sensor
  double burst_rate_per_rad = 0.3;      // bursts per radian of body rotation
  double burst_loss = 0.5;              // loss fraction during a burst
  double burst_duration_s = 0.15;       // mean burst length
};

// kScale: counts of each axis scaled by (1 + s), s per sensor per axis, s(0) ~ N(0, initial_sd),
// random walk of random_walk_per_sqrt_s. kAdditive: b (counts/s) added to the accumulator,
// b(0) ~ N(0, initial_sd), random walk of random_walk_per_sqrt_s; present when still.
struct ScaleDriftParams {
  double initial_sd = 0.01;
  double random_walk_per_sqrt_s = 0.0005;
};
struct AdditiveDriftParams {
  double initial_sd = 0.5;               // counts/s (0.25 mm/s at 0.5 mm/count)
  double random_walk_per_sqrt_s = 0.05;  // counts/s per sqrt(s)
};

struct SimConfig {
  Scenario scenario = Scenario::kPhase2;
  std::uint64_t seed = 1;
  double duration_s = 0.0;      // <= 0: the scenario's default (phase2: 120 s)
  double ofs_rate_hz = 0.0;     // <= 0: default (phase1 10 Hz, phase2 100 Hz)
  double camera_rate_hz = 0.0;  // <= 0: default (phase2 0.2 Hz; phase1 fixes at step ends)
  Drift drift = Drift::kLostCount;
  double camera_outlier_fraction = 0.0;  // fraction of fixes replaced by gross outliers
  // Camera clock offset td, s: the fix stamped t shows the pose at t + td (a detector that
  // stamps late: td < 0). Fixes whose t + td leaves the run are not drawn. The estimators'
  // BatchSmootherOptions::estimate_time_offset has the same sign. |td| <= 1 s.
  double camera_time_offset_s = 0.0;
  std::vector<Dropout> dropouts;
  // Added fields (defaults keep the agreed behaviour).
  int left_handed_sensor = -1;  // index of a sensor mounted mirrored (handedness -1); -1: none
  LostCountParams lost;
  ScaleDriftParams scale;
  AdditiveDriftParams additive;
  // SQUAL uninformative: it stays at the sensor's base level (plus its noise) whatever the
  // tracking, so the bursts of lost counts show in no SQUAL (a chip or an outside log whose SQUAL
  // does not track bad readings: the robustness check of the SQUAL rules, docs/model_study.md).
  // Default false: SQUAL falls with the loss fraction (-200 per unit, ~5 in a burst).
  bool squal_uninformative = false;
  // OFS integration sub-steps per epoch (Simpson's rule on the exact sensor velocity).
  int substeps = 20;
  // Drift strength: multiplies the chosen drift mechanism. kAdditive: the initial bias sd and
  // its random walk; kScale: the initial scale-error sd and its random walk; kLostCount: the
  // mean loss fraction f_mean and the burst hazard (f_max and burst_loss, caps, are kept).
  // Default 1: the parameters above, tuned to the thesis' dead-reckoning drift. Drift research
  // needs a drift that is identifiable from the fixes: the position drift over one fix interval
  // well above the camera noise (tab. 5.4: 2.5 mm in x). At 1 Hz fixes on a phase2 run (speeds
  // ~0.07 m/s) strength 10 gives ~5 mm (additive, 5 counts/s) and ~7 mm (scale, 5 %) per 2 s,
  // 2-3x the camera sigma; at strength 1 the drift over a 1 s gap is 0.1-0.7 mm, far below it,
  // and every bias model predicts a held-out fix equally well (tests/graph/
  // cross_validation_test.cc, docs/drift.md). >= 0; 0 is no drift of the chosen kind.
  double drift_strength = 1.0;
  // Several robots (sim/formation.h): the body motion and the true rig to simulate instead of
  // the scenario's (null / nullopt: the scenario's, the default). Phase2 only; duration_s <= 0
  // takes the motion's Duration().
  std::shared_ptr<const BodyMotion> motion;
  std::optional<Rig> rig;
};

// One rigid step of phase1 (the rows of calibrate-ofs' motions.csv): delta = T_start^-1 T_end in
// B at the start; rotation steps turn about B's origin.
struct SlideMotion {
  double t_start = 0.0, t_end = 0.0;
  SE2d delta;
};

struct SimRun {
  Rig rig;  // the true rig (written as rig.yaml)
  OfsLog ofs;
  std::vector<CameraFix> camera;  // with covariance (diagonal, the configured sigmas)
  Trajectory truth;               // at every OFS epoch, with body velocity
  // Added fields: diagnostics and ground truth that the files do not carry.
  std::vector<SE2d> camera_truth;    // true T_GB at each fix time (continuous trajectory)
  std::vector<bool> camera_outlier;  // whether fix j is a gross outlier
  std::vector<SlideMotion> motions;  // phase1 steps (empty in phase2)
  // Drift truth per epoch per sensor ([epoch][sensor], counts in S_i; row 0 zero): the exact
  // sensor increment over the reading's interval (before any drift, quantisation or dropout)
  // and the increment after the drift (what entered the sub-count accumulator). Their
  // difference is the realised lost (or, additive, gained) motion the drift tools estimate.
  std::vector<std::vector<Eigen::Vector2d>> exact_counts, drifted_counts;
};

// The true rig of every scenario: three sensors at r = 259, 261, 257 mm (seed tab. 5.1) about
// 120 deg apart, mount angles 0, pi/2, -2.5 rad, scales 0.500, 0.515, 0.490 mm/count, all
// right-handed unless left_handed_sensor names one; count_sigma 0.5; camera sigmas of tab. 5.4
// (x 2.5 mm, y 1.0 mm, yaw 0.35 deg).
Rig TrueRig(int left_handed_sensor = -1);

SimRun Simulate(const SimConfig& config);

// Dead reckoning from counts (diagnostics): starting at T0 at the first epoch, each epoch's
// least-squares twist xi = A^+ z over the valid sensors (ThesisAPseudoInverse of the rig reduced
// to them) is composed exactly, T_k = T_k-1 Exp(xi). The first epoch's counts are ignored.
Trajectory DeadReckon(const Rig& rig, const OfsLog& ofs, const SE2d& T0);

// Position (m) and |yaw| (rad) error of est against truth at the epoch of truth nearest to t.
struct PoseError {
  double position_m = 0.0, yaw_rad = 0.0;
};
PoseError ErrorAt(const Trajectory& truth, const Trajectory& est, double t);

}  // namespace ofsfuse::sim
