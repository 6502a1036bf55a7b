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
  // Random-walk density of the scale error, 1/sqrt(s). Default 0.01 (1 % per sqrt(s)).
  double bias_rw_sigma_scale = 0.01;
  // Zero-mean prior sigma on each sensor's first additive bias node, counts/s. Default 100
  // (weak: 100 counts/s is 5 cm/s at 0.5 mm/count).
  double bias_prior_sigma_additive = 100.0;
  // Zero-mean prior sigma on the first scale node, dimensionless. Default 0.2.
  double bias_prior_sigma_scale = 0.2;

  // --- OFS factors ---
  // Count noise sigma per axis per reading, counts; <= 0 takes the rig's noise.count_sigma.
  double count_sigma = 0.0;
  // Readings with 0 <= squal < squal_min are handled by squal_action. 0 disables the check.
  // Default 0: the simulator and the seed's logs carry no trustworthy SQUAL scale yet.
  int squal_min = 0;
  // kDrop: no factor for a low-SQUAL reading (the motion is then lost for that sensor);
  // kDownweight: its count sigma is multiplied by squal_sigma_factor. Default downweight.
  SqualAction squal_action = SqualAction::kDownweight;
  double squal_sigma_factor = 10.0;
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

  // --- motion smoothness (constant-twist) factor ---
  // Random-walk density of the body velocity, m/s/sqrt(s) (translation) and rad/s/sqrt(s)
  // (yaw). Smaller smooths more (and biases fast manoeuvres); larger leaves directions the OFS
  // do not see less constrained. Defaults 1.0 and 2.0: at 100 Hz that allows 0.1 m/s and
  // 0.2 rad/s per epoch, much weaker than three sensors' count noise (~0.03 m/s per epoch).
  // <= 0 disables the factor (then fewer than two reporting sensors is rank deficient).
  double motion_sigma_xy = 1.0;
  double motion_sigma_yaw = 2.0;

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
