// Options of the smoothers (batch and window share the model part), and the two helpers every
// estimator calls on them: validation and the robust loss of a factor type.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "core/bias_model.h"
#include "core/reading_use.h"
#include "core/se2.h"

namespace ceres {
class LossFunction;
}  // namespace ceres

namespace ofsfuse::graph {

// How a problem is solved. Both minimise the same cost on the same store (graph/factor_graph.h)
// and are tested against each other; kSparseLm is the default (graph/solver/sparse_lm.h: faster at
// equal cost, bench/README.md), kCeres the reference (graph/solver/ceres_adapter.h).
enum class SolverType { kSparseLm, kCeres };
SolverType ParseSolverType(const std::string& s);  // "sparse-lm" | "ceres"; InputError else
std::string ToString(SolverType t);

enum class LossType { kNone, kHuber, kCauchy };
LossType ParseLossType(const std::string& s);  // "none" | "huber" | "cauchy"; InputError else
std::string ToString(LossType t);

enum class SqualAction { kDrop, kDownweight };
SqualAction ParseSqualAction(const std::string& s);  // "drop" | "downweight"
std::string ToString(SqualAction a);

// The count-noise model of the OFS factors (BatchSmootherOptions::count_noise).
enum class CountNoise { kWhite, kQuantised };
CountNoise ParseCountNoise(const std::string& s);  // "white" | "quantised"; InputError else
std::string ToString(CountNoise c);

struct BatchSmootherOptions {
  // --- bias model (DESIGN.md "Bias models") ---
  // Which bias states each sensor gets. Cost: 2 (additive or scale) or 4 parameters per sensor
  // per bias node. Default scale: lost counts grow with the motion and vanish at rest, which a
  // scale error models and an additive one does not; on the simulator's phase2 lost-count runs
  // (tests/graph/batch_smoother_sim_test.cc, 60 s, seeds 1-2, when written) scale gives
  // 2.8-3.5 mm RMSE against 4.0-4.4 (additive), 3.8-4.4 (additive+scale), 4.7-5.6 (none).
  BiasModel bias_model = BiasModel::kScale;
  // Time between bias nodes, s. A reading uses the node at or before its epoch (zero-order
  // hold). Smaller follows faster drift but is less constrained per node; <= 0 means one
  // constant node per sensor for the whole log. Cost: nodes = duration / bias_dt_s per sensor.
  double bias_dt_s = 1.0;
  // Random-walk density of the additive bias, counts/s/sqrt(s). Larger lets b change faster
  // between nodes (less smoothing of the bias, more of the drift absorbed). Default 2.
  double bias_rw_sigma_additive = 2.0;
  // Random walk of the scale error: the variance between two nodes is
  // bias_rw_sigma_scale^2 dt + bias_rw_sigma_scale_per_m^2 d, d the distance the sensor's used
  // counts say it moved over the earlier node's interval (graph_builder.h
  // ScaleRandomWalkVariance). Lost counts happen in motion: a chip's scale error changes with
  // the distance travelled, not with the time at rest. Defaults 0.003 / sqrt(s) and
  // 0.05 / sqrt(m), chosen by k-fold held-out NLL over phase 1 (slides with stops) and phase 2
  // (continuous motion), 8 seeds each (docs/model_study.md): a time-only walk wanted 0.01 on
  // phase 1 and 0.02 on phase 2; the distance form beats both on every seed of both.
  double bias_rw_sigma_scale = 0.003;
  double bias_rw_sigma_scale_per_m = 0.05;
  // Zero-mean prior sigma on each sensor's first additive bias node, counts/s. Default 100
  // (weak: 100 counts/s is 5 cm/s at 0.5 mm/count).
  double bias_prior_sigma_additive = 100.0;
  // Zero-mean prior sigma on the first scale node, dimensionless. Default 0.2.
  double bias_prior_sigma_scale = 0.2;
  // kLostCount's turn loss k (motion lost per rad/s of yaw rate, s/rad): zero-mean prior sigma
  // on the first node and random walk per sqrt(s) (docs/model_study.md). Prior 0.2 (was 0.5):
  // the window's held-out NLL prefers it on both suites, the batch's is flat (docs/model_study.md
  // "The lost-count model in the window").
  double bias_prior_sigma_turn_loss = 0.2;
  double bias_rw_sigma_turn_loss = 0.02;

  // --- OFS factors ---
  // Count noise sigma per axis per reading, counts; <= 0 takes the rig's noise.count_sigma.
  double count_sigma = 0.0;
  // The count-noise model. kWhite: each reading's error independent, count_sigma (DESIGN.md
  // "Noise:"). kQuantised: the chip's quantiser with its carried remainder
  // (factors/ofs_quantised_count_factor.h): a reading's error is u_before - u_after, u the
  // chip's sub-count remainder (a state per sensor per epoch, prior N(0, 1/12)), plus a white
  // part of count_sigma_white; the error summed over a stretch is then bounded by one count
  // instead of growing with its length. A dropped reading ends the chain (the next reading's
  // remainder before is a new state). Cost: 2 states per used reading (the batch's problem ~3x
  // the size). Default white (docs/model_study.md "Count noise: the quantiser").
  CountNoise count_noise = CountNoise::kWhite;
  // kQuantised: the white part's sigma per axis per reading, counts.
  double count_sigma_white = 0.15;
  // Readings with 0 <= squal < squal_min are handled by squal_action. 0 disables the check.
  // Default 0: the simulator and the seed's logs carry no trustworthy SQUAL scale yet.
  int squal_min = 0;
  // kDrop: no factor for a low-SQUAL reading (the motion is then lost for that sensor);
  // kDownweight: its count sigma is multiplied by squal_sigma_factor. Default downweight.
  SqualAction squal_action = SqualAction::kDownweight;
  double squal_sigma_factor = 10.0;
  // The relative SQUAL rule (core/reading_use.h): a reading whose squal is below squal_relative
  // times its sensor's recent level (the median of its previous squal_level_readings SQUAL
  // values, causal, so the batch, the window and the EKF decide alike) is low quality too,
  // handled by squal_action. 0 disables it. It needs no SQUAL scale: a flat or absent SQUAL
  // drops nothing, and a lasting change of level is followed within half the span. Cost: none
  // measurable (O(1) per reading). Default 0 (docs/model_study.md "Relative SQUAL").
  double squal_relative = 0.0;
  int squal_level_readings = 100;
  // Readings equal to the 8-bit register limits (-128 or +127 on either axis) are saturated
  // (DESIGN.md "Files"): true drops them. Default true; at 100 Hz a real reading that large is
  // 6 cm in 10 ms, beyond the testbed's speed, so nothing valid is lost.
  bool drop_saturated = true;
  // Robust loss of each OFS factor, applied to the whitened squared norm s = |r|^2: Huber is
  // quadratic for s <= scale^2, Cauchy is scale^2 log(1 + s/scale^2). scale is in sigmas.
  // Costs nothing measurable. Default huber, 3 sigma (chi2(2) 99 % quantile is 3.03^2).
  LossType ofs_loss = LossType::kHuber;
  double ofs_loss_scale = 3.0;

  // --- camera factors ---
  // Robust loss of each camera factor (as above; chi2(3) 99 % quantile is 3.37^2). A fix whose
  // whitened |r| exceeds the scale after the solve is reported as an outlier.
  LossType camera_loss = LossType::kHuber;
  double camera_loss_scale = 3.0;
  // Camera gate, in sigmas of the whitened residual norm: after the solve, a fix with |r| above
  // it is left out when no neighbouring fix in use is worse, the problem is solved again, and
  // fixes left out earlier that now fit are taken back (up to 8 rounds; never more than half of
  // the fixes out; graph/batch_steps.h GateCameraFixes); they are counted (camera_gated) and
  // named in the warnings. A robust loss alone
  // bounds an outlier's pull but does not remove it: with Huber at 3 sigma, 5 % gross outliers
  // (5-20 cm) raised the RMSE of a phase2 run by ~130 % (docs/reliability.md). Default 5:
  // P(chi2(3) > 25) = 1.6e-5 for a good fix before the solve, and after it residuals are
  // smaller. Costs a second solve (a few iterations from the solution) only when it gates.
  // <= 0 disables.
  double camera_gate_sigma = 5.0;
  // A warning is added when the camera residuals' chi2/dof of the inliers exceeds this (with
  // >= 10 fixes): all fixes disagree with the OFS motion a little (a camera clock offset, wrong
  // sigmas). Default 3.
  double camera_chi2_warn = 3.0;
  // A warning is added when the camera clock lag estimated from the residuals
  // (BatchSmootherResult::camera_time_offset_s) exceeds this many of its sds. Default 4.
  double camera_offset_warn_sigma = 4.0;

  // --- camera clock offset ---
  // Estimate td, the offset of the camera's clock: a fix stamped t was taken at t + td on the
  // OFS clock (the detector stamps on its own clock; exposure to stamp is tens of ms). One
  // state for the run with a zero-mean prior of time_offset_sigma_s; every fix's factor
  // interpolates the track at t + td (factors/time_offset_camera_pose_factor.h). Observable
  // only while the robot moves at the fixes (a warning says when it is not). Default off.
  bool estimate_time_offset = false;
  double time_offset_sigma_s = 0.05;

  // --- motion smoothness (constant-twist) factor ---
  // Random-walk density of the body velocity, m/s/sqrt(s) (translation) and rad/s/sqrt(s)
  // (yaw). Smaller smooths more (and biases fast manoeuvres); larger leaves directions the OFS
  // do not see less constrained. Defaults 10 and 20: at 100 Hz 1 m/s and 2 rad/s per epoch,
  // far weaker than three sensors' counts (~0.03 m/s per epoch), so the factor only keeps the
  // rank when fewer than two sensors report. Why not stronger: the scale errors and the twist
  // share a direction the counts cannot see (all scales +e, all twists / (1 + e) predict the
  // same counts), and a prior that prefers small velocity changes pulls the scale nodes along
  // it. By k-fold held-out NLL (docs/model_study.md, 8 seeds each of phase 1 and 2) 10 / 20
  // beats 1 / 2 on every phase-2 seed and equals it on phase 1 (the online smoother had
  // found the same for its published pose). <= 0 disables the factor (then fewer than two
  // reporting sensors is rank deficient).
  double motion_sigma_xy = 10.0;
  double motion_sigma_yaw = 20.0;
  // The same factor where the counts cannot carry the twist: over two intervals of which one
  // has fewer than two used sensor readings (one sensor gives 2 equations for a 3-DoF twist;
  // none gives nothing), these sigmas instead. There the prior is the only information on the
  // unseen direction, and 10 / 20 let the pose wander (fault "drop 2 sensors 10 s", 60 s
  // phase 2, 1 Hz fixes, seed 1: 21.6 mm RMSE with 10 / 20 throughout). Defaults 0.3 and 0.6:
  // on the fault matrix's dropouts (2 and 3 sensors for 10 s, seeds 1-3) 1.5-1.9 mm against
  // 2.0-3.8 mm with 1 / 2 and 2.0-4.2 mm for EKF+RTS (chosen against the simulator's truth
  // over these six runs: the held-out fixes are too few inside a 10 s dropout to score it).
  double motion_sigma_sparse_xy = 0.3;
  double motion_sigma_sparse_yaw = 0.6;

  // --- time gaps (an OFS interval longer than the rig's limits.max_gap_s) ---
  // Sigmas of the weak relative-pose factor across a gap (its readings are left out, no
  // constant-twist factor spans it): where the robot went meanwhile is unknown, the fixes
  // after the gap decide. Defaults 1 m (about a lab table) and pi.
  double gap_sigma_xy = 1.0;
  double gap_sigma_yaw = kPi;

  // --- first pose ---
  // Prior on the first epoch's pose. Without initial_pose_GB its mean is the initial guess
  // (dead reckoning aligned to the first fix) and its sigmas are weak (defaults 1 m, pi rad),
  // so the fixes decide. With initial_pose_GB (--initial-pose, for a run whose first fix comes
  // late) the mean is that pose with sigmas initial_pose_sigma_xy / _yaw (defaults 5 mm,
  // 0.01 rad: a pose put down by hand on the table).
  std::optional<Eigen::Vector3d> initial_pose_GB;
  double prior_sigma_xy = 1.0;
  double prior_sigma_yaw = kPi;
  double initial_pose_sigma_xy = 0.005;
  double initial_pose_sigma_yaw = 0.01;

  // --- solver ---
  // Which solver (SolverType above). Default sparse-lm: time-ordered banded LDL^T with one
  // symbolic analysis per solve, single-threaded; ceres: SPARSE_NORMAL_CHOLESKY with
  // SuiteSparse and AMD, num_threads.
  SolverType solver = SolverType::kSparseLm;
  // Levenberg-Marquardt iterations cap. Each costs one sparse factorisation of the
  // 3 * epochs + bias-states normal equations. Default 50; the dead-reckoning start usually
  // converges in < 10.
  int max_iterations = 50;
  // Function tolerance (relative cost decrease to stop, Ceres' meaning). Default 1e-6: on the
  // phase2 runs 1e-8 costs 1-2 more iterations (~25 % of the solve) for a cost change in the
  // 7th digit and the same RMSE to 0.01 mm (bench/README.md "Batch smoother").
  double function_tolerance = 1e-6;
  // Threads of the Ceres solver and of ceres::Covariance (the sparse-lm path is single
  // threaded, so its results do not depend on it). Default 2.
  int num_threads = 2;
  // Marginal covariance of every pose (and bias node sd), from the Hessian with the robust
  // weight of the solve (graph/solver/problem.h, one rule everywhere). Off by default; timed apart
  // from the solve. Method: the sparse inverse subset (graph/solver/sparse_inverse.h), linear in
  // the log length, whichever solver ran; covariance_use_ceres = true uses ceres::Covariance
  // (SPARSE_QR) instead, quadratic in the log length, for cross-checking on short logs.
  bool covariance = false;
  bool covariance_use_ceres = false;
  // Progress line per iteration ("smooth: iter N cost C ...") written here when non-null (the
  // CLI: stderr).
  std::ostream* progress = nullptr;
};

// Throws InputError naming the first invalid option; `who` starts the message ("smoother",
// "online smoother").
void ValidateOptions(const BatchSmootherOptions& o, const std::string& who = "smoother");

// The Ceres loss of `type` with its knee at `scale` sigmas of the whitened residual (Huber and
// Cauchy act on s = |r|^2, knee at s = scale^2); nullptr for LossType::kNone.
std::unique_ptr<ceres::LossFunction> MakeLoss(LossType type, double scale);

// The options registry: one entry per field of BatchSmootherOptions (progress excepted) with its
// name, unit, one-line doc and how to read and write it. The YAML config (smoother_config.cc),
// the JSON sidecars (pipeline/options_json.cc), ValidateOptions, `--set KEY=VALUE` and
// `--list-options` of the CLI all walk this list, so a field is declared here once.
struct OptionField {
  enum class Type { kDouble, kInt, kBool, kChoice, kPose };
  enum class Check { kNone, kPositive, kNonNegative, kFinite };
  std::string name;
  std::string unit;  // "" when dimensionless or not a number
  std::string doc;
  Type type = Type::kDouble;
  Check check = Check::kNone;
  // Range of a number (kDouble, kInt) on top of `check`, inclusive; ValidateOptions names both
  // ends (issue 17: a value out of range is an error, not a silent default or a hang).
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  double BatchSmootherOptions::*d = nullptr;  // kDouble
  int BatchSmootherOptions::*i = nullptr;     // kInt
  bool BatchSmootherOptions::*b = nullptr;    // kBool
  std::vector<std::string> choices;           // kChoice: the accepted values
  // kChoice and kPose (initial_pose_GB: "x,y,yaw" or "" when unset): the value as text and
  // back; the setter throws InputError for a value it does not accept.
  std::function<std::string(const BatchSmootherOptions&)> get_text;
  std::function<void(BatchSmootherOptions*, const std::string&)> set_text;
};
const std::vector<OptionField>& SmootherOptionFields();
// The field called `name`, or null.
const OptionField* FindSmootherOption(const std::string& name);
// The value of a field as text (numbers with 17 significant digits).
std::string OptionText(const OptionField& f, const BatchSmootherOptions& o);
// Sets a field from text ("KEY=VALUE" of the CLI); InputError naming `where` and the key for an
// unknown key or a value that does not parse. Range checks are ValidateOptions'.
void SetOptionFromText(const std::string& key, const std::string& value, const std::string& where,
                       BatchSmootherOptions* o);

// The reading rules (core/reading_use.h) these options define.
ReadingRules ReadingRulesOf(const BatchSmootherOptions& o);

}  // namespace ofsfuse::graph
