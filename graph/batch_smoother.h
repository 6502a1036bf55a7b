// Batch smoother (DESIGN.md "Estimators / Batch smoother"): the whole log in one solve, on the
// store of graph/factor_graph.h built by graph/graph_builder.h, solved by graph/solver/sparse_lm.h
// (or Ceres, BatchSmootherOptions::solver), as named steps: build, solve, gate, statistics,
// diagnostics, covariance, extract (graph/batch_smoother.cc).
// One pose node per OFS epoch, per-sensor bias nodes every bias_dt_s (zero-order hold), one OFS
// count factor per sensor per reading, camera factors (interpolated between epochs), a weak
// constant-twist motion factor, priors on the first pose and the first bias nodes.
// Takes values, never files (apps/cmd_smooth.cc does the I/O).
#pragma once

#include <array>
#include <memory>
#include <limits>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "core/rig.h"
#include "core/types.h"
#include "graph/smoother_options.h"

namespace ofsfuse::graph {

// Residual statistics of one factor type after the solve (robust loss not applied).
struct FactorStats {
  std::string type;   // "ofs", "ofs/<sensor name>", "camera", "motion", "bias_rw", ...
  int count = 0;      // residual blocks
  int dof = 0;        // residual dimension per block
  double chi2 = 0.0;  // sum of |r|^2 over the blocks (whitened)
  double chi2_per_dof = 0.0;
  int outliers = 0;  // blocks with |r| above the type's robust-loss scale
};

struct SolverStats {
  int iterations = 0;              // over the first solve and the camera gate's re-solves
  double solve_time_s = 0.0;       // solver wall time (problem view, LM iterations)
  double build_time_s = 0.0;       // initial guess + graph construction, before the solve
  double covariance_time_s = 0.0;  // 0 when covariance is off
  double initial_cost = 0.0, final_cost = 0.0;  // 0.5 sum rho(|r|^2)
  bool usable = false;                          // the solver returned a finite cost
  bool rank_deficient = false;  // sparse-lm: H singular at the solution (a direction without
                                // information; named in the warnings)
  std::string termination;      // the solver's message
};

struct BatchSmootherResult {
  Trajectory trajectory;         // every epoch; velocity always, cov when options.covariance
  std::vector<BiasSample> bias;  // per bias node per sensor (empty for BiasModel::kNone)
  std::vector<FactorStats> factors;
  SolverStats solver;
  int epochs = 0;
  int fixes_used = 0;
  int fixes_rejected = 0;               // outside [t_first, t_last]
  int camera_outliers = 0;              // camera factors flagged by the robust-loss threshold
                                        // (gated ones included)
  int camera_gated = 0;                 // fixes left out by camera_gate_sigma (not in fixes_used)
  std::vector<int> camera_gated_fixes;  // their indices in the fixes given, increasing
  double camera_chi2_per_dof = 0.0;     // of the fixes used, after the solve
  // Lag of the fixes' stamps behind the pose they show, from the residuals (>= 10 fixes):
  // weighted least squares of e = z - p(t) on -v_G(t). An underestimate (the solve has partly
  // followed the fixes); its sd says whether a lag is there. 0 with fewer fixes.
  double camera_time_offset_s = 0.0, camera_time_offset_sd_s = 0.0;
  // The estimated camera clock offset td (options.estimate_time_offset): a fix stamped t shows
  // the pose at t + td (a detector that stamps late has td < 0; the lag above is then what is
  // left after td). sd from the Hessian at the solution. NaN when not estimated.
  bool time_offset_estimated = false;
  double time_offset_s = std::numeric_limits<double>::quiet_NaN();
  double time_offset_sd_s = std::numeric_limits<double>::quiet_NaN();
  // bias_model lostcount: each sensor's turn loss k (motion lost per rad/s of yaw rate, s/rad),
  // the mean over its bias nodes (bias.csv has no column for it). Empty otherwise.
  std::vector<double> turn_loss;
  double max_fix_gap_s = 0.0;   // longest interval without a used fix (log ends included)
  int epochs_no_reading = 0;    // epochs (after the first) with no usable OFS reading
  int epochs_out_of_order = 0;  // input epochs left out: t not after the previous one
  int ofs_outliers = 0;
  int readings_used = 0;
  int readings_empty = 0;             // no reading (empty field): no factor
  int readings_squal = 0;             // low SQUAL: dropped or down-weighted per squal_action
  int readings_saturated = 0;         // dropped as saturated
  int readings_across_gap = 0;        // dropped: interval longer than rig limits.max_gap_s
  int readings_out_of_range = 0;      // dropped: beyond max_count / limits.max_speed_m_s
  int time_gaps = 0;                  // OFS intervals longer than limits.max_gap_s
  bool covariance_ok = false;         // covariance requested and computed
  std::vector<std::string> warnings;  // for the CLI to print (rejected fixes, covariance failure)
};

class BatchSmoother {
 public:
  explicit BatchSmoother(BatchSmootherOptions options);

  // Builds the problem, solves it, and extracts the result. Throws InputError for inputs that
  // cannot be smoothed (no epochs, sensor count differing from the rig, a non-finite t).
  // Epochs whose t is not after the previous kept one (duplicated rows, rows out of order) are
  // left out, counted (epochs_out_of_order) and reported in the warnings.
  BatchSmootherResult Solve(const Rig& rig, const OfsLog& log,
                            const std::vector<CameraFix>& fixes) const;

  const BatchSmootherOptions& options() const { return options_; }

 private:
  BatchSmootherResult SolveOrdered(const Rig& rig, const OfsLog& log,
                                   const std::vector<CameraFix>& fixes) const;
  BatchSmootherOptions options_;
};

// The dead-reckoning initial guess the smoother starts from: per epoch the least-squares twist
// of the reporting sensors (A^+ z, core ThesisAPseudoInverse on the reporting rows; the previous
// velocity when fewer than two report), integrated, then bent onto the anchors (the first pose
// or initial pose and every fix in range) by a global correction Exp(a Log(C)) growing linearly
// between consecutive anchors. Exposed for tests and the CLI's diagnostics.
std::vector<SE2d> DeadReckoningGuess(const Rig& rig, const OfsLog& log,
                                     const std::vector<CameraFix>& fixes,
                                     const std::optional<Eigen::Vector3d>& initial_pose_GB);

// The CLI's closing paragraph: epochs, factors per type, iterations, time, outliers, fixes.
std::string FormatSummary(const BatchSmootherResult& result);

}  // namespace ofsfuse::graph
