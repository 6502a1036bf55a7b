// Extended Kalman filter with OFS bias states and the camera as a measurement (DESIGN.md
// "Baselines"): the strongest filter we can write, so that the smoothers are compared against a
// fair opponent; with an RTS backward pass (EkfOptions::rts) it is a fair smoother too.
//
// State (plain additive, n = 6 + 2N per bias field):
//   x = [ x_G, y_G, yaw_G | vx_B, vy_B, wz_B | per sensor i: b_i (2, counts/s) | s_i (2) ]
//   The pose is (x, y, yaw) of T_GB with an additive error in G and yaw kept in (-pi, pi] (every
//   yaw difference goes through WrapAngle), so the pose block of P is already the file contract's
//   covariance: no conversion on output. v = (vx, vy, wz) is the constant body twist rate of the
//   current OFS interval (the interval's xi = v dt, DESIGN.md's constant-twist assumption).
//
// Process model for the OFS interval (t_{k-1}, t_k], dt = t_k - t_{k-1}:
//   v_k = v_{k-1} + w_v,   w_v ~ N(0, diag(q_v) dt)         (random-walk twist rate)
//   b_k = b_{k-1} + w_b,   s_k = s_{k-1} + w_s              (random-walk biases, density q_b, q_s)
//   T_GB(t + tau) = T_GB(t) * Exp(v_k tau)  for tau inside the interval, + w_p ~ N(0, q_p tau)
// Count measurement of every sensor that reported (DESIGN.md exact model, core PredictCounts):
//   z_i = (1 + s_i) . PredictCounts(sensor_i, v_k dt) + b_i dt + n_i,  n_i ~ N(0, count_sigma^2 I)
//   The counts depend only on (v, b, s), never on the pose: the update is done on v and the biases
//   first (iterated EKF, exact for the additive model, bilinear for scale), and the pose is then
//   propagated with the corrected twist, so the Exp linearisation uses the best twist. Redundant
//   sensors (2N > 3 equations) observe the bias directly through the count residual; the camera
//   makes the rest of it observable through the pose drift. Sensors without a reading (empty
//   field, squal below EkfOptions::min_squal, a saturated register) are left out of that epoch's
//   update. No sensor reporting: no count update, the pose is propagated with the predicted twist
//   (the last one) and the twist random walk inflates the covariance over the gap (cubically in
//   position), which is the honest uncertainty of a lost interval.
// Camera fix at its true time t_c in (t_{k-1}, t_k]: the pose is propagated by the fraction
//   (t_c - t_{k-1}) / dt of the interval's twist, updated there (z = (x, y, yaw), H = [I3 0],
//   yaw innovation wrapped, Joseph form), and the remainder of the interval is propagated from
//   the updated state. A fix exactly on an epoch is the same code with fraction 1. Gating: the
//   squared Mahalanobis distance of the innovation against a chi2(3) quantile
//   (EkfOptions::gate_chi2);
//   gated fixes are counted and skipped; after EkfOptions::reinit_after_gated consecutive gated
//   fixes the filter is re-initialised at the newest one (a wrong first fix must not lock the
//   filter out forever).
// Initialisation: at the first fix inside the OFS log (pose = fix, pose covariance = the fix's,
//   v = 0 and b = s = 0 with the EkfOptions initial sigmas). Epochs before it are skipped: the
//   output starts at the first OFS epoch at or after the first fix. Fixes before the first epoch
//   or after the last one are ignored (counted).
// RTS: every measurement node stores its posterior (x, P); the backward pass recomputes the
//   transitions (pose propagation Jacobian F at the stored posterior, Q from dt) and runs
//   x_s = x + C (x_s,next [-] x_prior,next), C = P F^T P_prior^-1, through each sub-step, so the
//   smoothed epochs between measurement nodes come out exactly. Memory: one n x n matrix per OFS
//   epoch and per used fix (about 1 kB per epoch for 3 sensors with the additive model).
//
// Output: one TrajectoryPoint per OFS epoch from the first fix on, with the 3x3 pose covariance
// (additive x, y, yaw in G) and the body velocity v of the interval ending at that epoch.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/rig.h"
#include "core/bias_model.h"
#include "core/twist_propagation.h"
#include "core/types.h"

namespace ofsfuse::baseline {

// Every tuning number of the EKF, in one place. Densities q are continuous-time: the discrete
// variance over an interval dt is sigma^2 dt.
// One model (issue 18): the OFS model settings (bias model, saturation, count noise, the bias
// priors, the additive random walk, SQUAL) default to the batch smoother's
// (graph/smoother_options.h); the commands set them from its options registry
// (pipeline/model_settings.h EkfWithSharedModel), which also lists where the models differ (the
// scale random walk: time-only here) for the sidecars and the report.
struct EkfOptions {
  // Which bias fields each sensor carries. Default scale: on the simulator's lost-count drift
  // (phase2, seeds 1-3, 120 s) it gave the lowest RMSE (~7 mm / 1 deg filtered) with no good fix
  // gated and a mean NEES of 2-2.6; additive needs bias_additive_rw ~5 there to not gate good
  // fixes and errs ~12 mm. On purely additive drift the additive model is best (~3 mm).
  BiasModel bias_model = BiasModel::kScale;

  // Random-walk density of the body twist rate, m/s^2/sqrt(Hz) for (vx, vy) and rad/s^2/sqrt(Hz)
  // for wz. Large: the twist is whatever the counts of the epoch say (the input-driven EKF, no
  // smoothing of count noise in the velocity output, and a dropout inflates the covariance
  // fast). Small: constant-velocity smoothing of the velocity, but a filter that lags (and is
  // overconfident) when the robot accelerates harder than this. The defaults are weak against
  // one epoch of counts (at 100 Hz, 0.5 counts, 0.5 mm/count: the counts give the twist rate to
  // ~0.015 m/s, the prior per epoch is 0.2 m/s), i.e. nearly input-driven.
  double twist_rate_sigma_xy = 2.0;   // m/s^2/sqrt(Hz)
  double twist_rate_sigma_yaw = 5.0;  // rad/s^2/sqrt(Hz)
  // Initial twist-rate uncertainty at the first fix (v = 0 there): wide, the first counts decide.
  double initial_twist_sigma_xy = 0.5;   // m/s
  double initial_twist_sigma_yaw = 2.0;  // rad/s
  // Ceiling of the twist-rate variance: the random walk adds variance only up to these sds (a
  // robot on the table does not exceed them). Without it, a direction the counts do not see
  // (one sensor left: a rotation about it) grows without bound (5 rad/s^2/sqrt(Hz): 16 rad/s
  // after 10 s), the pose propagation's linearisation breaks and the filter diverged (RMSE
  // 0.2-1e6 m on the fault matrix's "drop 2 sensors 10 s"). The mean is still a random walk
  // (F = I), so the RTS pass is unchanged. <= 0: no ceiling.
  double twist_sigma_max_xy = 0.5;   // m/s
  double twist_sigma_max_yaw = 2.0;  // rad/s

  // Additive bias b (counts/s): initial sd around 0 and random-walk density. The initial sd
  // bounds how large a bias the filter accepts quickly (DESIGN.md phase 2: drifts of ~10 cm per
  // 5 s, i.e. ~40 counts/s at 0.5 mm/count); the random walk lets it follow a slowly changing
  // bias (larger: follows faster, noisier estimate, larger pose covariance between fixes).
  // Defaults: the smoother's bias_prior_sigma_additive and bias_rw_sigma_additive (until issue
  // 18: 50 and 0.5).
  double bias_additive_sigma0 = 100.0;  // counts/s
  double bias_additive_rw = 2.0;        // counts/s/sqrt(s)
  // Scale error s (dimensionless, counts = (1 + s) . predicted): initial sd and random walk.
  // Lost counts vary with the motion (speed, turning, bursts): the scale error of a real chip is
  // not constant, and a random walk of 0.02/sqrt(s) (2% in 1 s, 4.5% in 5 s = the phase-2 fix
  // interval) is what the sweep above needed; 0.005 gated good fixes on a lost-count run.
  // The initial sd is the smoother's bias_prior_sigma_scale (until issue 18: 0.1; phase 2 seeds
  // 1-4 at 0.2 and 1 Hz fixes: RMSE within 4 % either way, no fix gated). The walk stays
  // time-only: the smoother's has a distance term the EKF does not model (a stated difference).
  double bias_scale_sigma0 = 0.2;
  double bias_scale_rw = 0.02;  // 1/sqrt(s)

  // Pose process noise on top of the constant-twist propagation (model mismatch: the twist is
  // not exactly constant inside an interval, the table not exactly flat). In G. Small: it only
  // keeps the filter honest on real data; it costs a slightly larger covariance.
  double pose_sigma_xy = 1e-4;   // m/sqrt(s)
  double pose_sigma_yaw = 1e-4;  // rad/sqrt(s)

  // Count noise per axis per reading; <= 0 uses the rig's noise.count_sigma.
  double count_sigma = 0.0;  // counts
  // Readings with squal < min_squal are left out (0: keep all; logs without squal keep all).
  int min_squal = 0;
  // The relative SQUAL rule (core/reading_use.h ReadingRules::squal_relative, the smoother's
  // option of that name): left out below this fraction of the sensor's recent median SQUAL over
  // squal_level_readings readings. 0: off.
  double squal_relative = 0.0;
  int squal_level_readings = 100;
  // Leave out a reading with a count at -128 or +127 (8-bit register saturated). Only right when
  // each row is one register read (DESIGN.md "Files"). Default on, as the smoother's
  // drop_saturated (until issue 18 off: the two estimators then saw different readings).
  bool drop_saturated = true;
  // Iterated-EKF passes of the count update (relinearise the bilinear scale term at the updated
  // twist). The additive and none models are linear in the state: one pass is exact.
  int count_iterations = 3;

  // Count gate: in each interval the reading least consistent with the other sensors' (the
  // largest deleted-residual chi2, 2 dof: its innovation against the update from the other
  // readings of the interval, with the state's prior) is left out while above this, the rest
  // re-solved, and what then fits re-admitted. It is the filter's form of the smoother's robust
  // count loss (ofs_loss huber): a filter cannot undo a reading, so it must not take one in.
  // Why (docs/model_study.md "The EKF's gate"): a lost-count burst (low SQUAL, half the counts
  // on one sensor for 0.6 s; phase 1 seed 7 at t = 18.2 s) was taken into that sensor's scale
  // (-0.5, sd 0.02); when the counts came back the cheapest explanation left was the direction
  // the counts cannot see (every scale -0.6, the twist x 2.3): 200 mm of drift before the next
  // fix, which the camera gate then rejected. 16: P(chi2_2 > 16) = 3.4e-4 (a consistent filter
  // leaves out one reading in 3000). <= 0: no count gate.
  double count_gate_chi2 = 16.0;
  // A sensor whose readings were gated for longer than this is used again without the gate (its
  // scale may really have changed: the state, not the counts, is then what is wrong).
  double count_gate_max_s = 1.0;  // s

  // Camera gate: a fix whose squared Mahalanobis innovation distance (chi2, 3 dof) exceeds this
  // is rejected. 30: P(chi2_3 > 30) = 1.3e-6 for a consistent filter. The 99.9% value (16.27)
  // assumes Gaussian drift; real lost counts come in bursts (heavy tails), and on the simulator's
  // lost-count phase-2 run (seed 4, 600 s) 16.27 gated 8 of 120 good fixes at 0.2 Hz, 30 none,
  // while 30 still gated all 11 of 11 simulated gross outliers (5-20 cm, 5-20 deg; seed 5).
  // Smaller: rejects more good fixes after a hard drift; larger: lets moderate outliers in.
  // Issue 18 raised it to 50 (P(chi2_3 > 50) = 8e-11): 30 gated good fixes in the first seconds
  // after the initialising fix, while the scale states are still converging (NIS 33-35; phase 2
  // clean runs, 36 = seeds 1-12 x fixes at 0.2 / 0.5 / 1 Hz: seed 7 at 0.5 Hz 2 fixes, RMSE
  // 2.12 mm gated vs 2.00 without; seed 12 at 0.2 Hz 1 fix and a restart; fault matrix seed 3
  // "backwards timestamps x20" 1 fix). 50 gated none of them, and on 18 runs with simulated
  // gross outliers (5 % and 20 % at 1 Hz, 5 % at 0.2 Hz, seeds 1-6) 30, 50, 80 and 120 gate
  // the same fixes with the same RMSE: a 5-20 cm outlier's NIS is in the hundreds. What 50 lets
  // in that 30 did not: a fix 5.5-7 sigma off (about 16-21 mm with 3 mm of combined sigma).
  // <= 0: no gating.
  double gate_chi2 = 50.0;
  // After this many consecutive gated fixes the filter is re-initialised at the newest fix as at
  // the first one (pose = fix, biases 0 with their initial sigmas, the twist-rate mean kept).
  // The whole state, not only the pose: a filter that accepted a wrong fix has explained it as
  // a bias and rejects every good fix afterwards. 0: never.
  int reinit_after_gated = 3;

  // Pose sigma added across a time gap (an interval longer than the rig's limits.max_gap_s):
  // where the robot went meanwhile is unknown; 1 m (about a lab table) lets the next fix through
  // the gate and re-anchor the pose. The yaw gets pi.
  double gap_pose_sigma_xy = 1.0;  // m

  // Rauch-Tung-Striebel backward pass (EkfResult::smoothed); costs one n x n matrix per epoch.
  bool rts = false;

  // Spacing of the bias samples in EkfResult (plus the last output epoch).
  double bias_output_dt = 1.0;  // s
};

struct EkfSummary {
  int epochs_in = 0;          // OFS epochs in the log
  int epochs_out = 0;         // epochs in the output (from the first fix on)
  int epochs_skipped = 0;     // epochs before the first fix
  int epochs_no_reading = 0;  // output intervals without any usable reading
  int readings_used = 0;      // sensor readings in count updates
  int readings_gated = 0;     // left out by the count gate (EkfOptions::count_gate_chi2)
  int readings_dropped = 0;   // left out by min_squal / drop_saturated
  int readings_out_of_range = 0;  // left out: beyond max_count / limits.max_speed_m_s
  int readings_across_gap = 0;    // left out: their interval is a time gap
  int fixes_in = 0;           // fixes given
  int fixes_used = 0;         // initialisation + updates
  int fixes_gated = 0;        // rejected by the chi2 gate
  int fixes_outside = 0;      // before the first or after the last epoch
  int reinitialisations = 0;  // after reinit_after_gated consecutive gated fixes
  int time_gaps = 0;          // intervals longer than rig limits.max_gap_s (EkfOptions::gap_pose_sigma_xy)
  double mean_fix_nis = 0.0;  // mean squared Mahalanobis innovation of the used updates (~3)
};

// One camera fix inside the log as the forward filter saw it, in time order (the report's fix
// table). nis: the squared Mahalanobis distance of the innovation before the update, chi2(3)
// for a consistent filter (NaN for the initialising first fix, which has no prediction).
struct EkfFixRecord {
  enum class Use { kInit, kUsed, kGated, kReinit };  // kReinit: gated, then restarted there
  double t = 0.0;
  double nis = 0.0;
  Use use = Use::kUsed;
};

struct EkfResult {
  Trajectory filtered;  // forward pass: one point per epoch from the first fix on (cov, vel)
  Trajectory smoothed;  // RTS pass, same epochs; empty unless options.rts
  // Bias state per sensor every bias_output_dt (and at the last epoch), with sd (only the
  // fields of the bias model; none: empty).
  std::vector<BiasSample> bias_filtered;
  std::vector<BiasSample> bias_smoothed;  // empty unless options.rts
  EkfSummary summary;
  std::vector<EkfFixRecord> fixes;  // every fix inside the log, in time order
  // The best estimate: smoothed when options.rts, filtered otherwise.
  const Trajectory& best() const { return smoothed.points.empty() ? filtered : smoothed; }
};

// Runs the EKF (and the RTS pass when options.rts) over a whole log. Throws InputError when the
// log's sensor count does not match the rig, no fix lies within the log, or an option is out of
// range.
EkfResult RunEkf(const Rig& rig, const OfsLog& ofs, const std::vector<CameraFix>& fixes,
                 const EkfOptions& options = EkfOptions());

// Pose propagation T' = T * Exp(v tau) and its Jacobians: the one rule in
// core/twist_propagation.h, shared with the graph form of this model (graph/process_model_smoother.h).
using ::ofsfuse::PosePropagation;
using ::ofsfuse::PropagatePose;

}  // namespace ofsfuse::baseline
