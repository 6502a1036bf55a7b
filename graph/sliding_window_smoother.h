// Online fixed-lag smoother (DESIGN.md "Online smoother"): the batch smoother's graph restricted
// to the last `window_s` seconds, on the same store (graph/factor_graph.h), built by the same
// builder (graph/graph_builder.h) and solved by the same solver (graph/solver/) as the batch.
// One pose node per OFS epoch; states that leave the window are marginalized
// (graph/solver/marginalization.h) into a linear prior with first-estimate Jacobians, by state
// id (so a run repeats bit for bit); bias nodes are carried across the boundary
// by that prior. Between solves each new epoch is published by propagating the newest solved
// pose with the current bias estimate. With a window longer than the log nothing is
// marginalized and Finish() solves exactly the batch smoother's problem.
//
// Use (one thread; the caller owns I/O and timing):
//   SlidingWindowSmoother s(rig, options);
//   for each OFS epoch:  publish(s.AddEpoch(e));  if (s.SolveDue()) s.Solve();
//   for each camera fix: s.AddFix(f);             // any order, late up to the window
//   for (p : s.TakeFinal()) write_final(p);       // states as they leave the window
//   s.Finish(); TakeFinal() returns the rest.
// Camera time offset (batch.estimate_time_offset): one constant state td with the batch's
// bounded zero-mean prior (time_offset_sigma_s); every fix is a TimeOffsetCameraPoseFactor at
// t + td on the interval it falls in at the current td (re-placed after a solve that moves it
// across an epoch, as the batch does). td never leaves the window: the marginalization carries
// the information of the fixes it drops into the prior on td, and when td's state becomes the
// oldest in the store it is re-created at the newest id (its factors re-made on the new id:
// the store releases storage only from the front).
// Takes values, never files.
#pragma once

#include <Eigen/Core>
#include <deque>
#include <limits>
#include <map>
#include <memory>
#include <vector>

#include "core/rig.h"
#include "core/se2.h"
#include "core/types.h"
#include "graph/epoch_propagator.h"
#include "graph/factor_graph.h"
#include "graph/graph_builder.h"
#include "graph/smoother_options.h"
#include "graph/solver/marginalization.h"

namespace ofsfuse::solver {
class SparseLm;
}  // namespace ofsfuse::solver

namespace ofsfuse::graph {

// How a window is solved (graph/smoother_options.h SolverType): kSparseLm is the default
// (about 4x faster per solve here, bench/README.md "Online latency"), kCeres the reference.
using WindowSolver = SolverType;

struct SlidingWindowOptions {
  // Every field that means the same as in the batch smoother (bias model, count sigma, SQUAL,
  // saturation, losses, motion factor, first-pose prior, num_threads, function_tolerance) is
  // taken from here. max_iterations is the cap of Finish()'s last solve; `covariance` is ignored
  // (see below). progress is ignored.
  BatchSmootherOptions batch;
  // Length of the window, s (data time). Longer: closer to the batch result, slower solves
  // (linear in the window). Default 10 s (1000 poses at 100 Hz, ~12 ms CPU per solve on a fix).
  double window_s = 10.0;
  // Periodic re-solve, Hz of data time, on top of the solve on every accepted camera fix.
  // Default 1 Hz: the bias estimates follow the drift between 0.2 Hz fixes. <= 0: fixes only.
  double solve_rate_hz = 1.0;
  bool solve_on_fix = true;
  // Levenberg-Marquardt iterations per window solve (bounded cost per solve; the window starts
  // from the previous solution, so 1-3 iterations usually converge). Default 5.
  int max_iterations_per_solve = 5;
  // Marginal covariance of every window pose after each solve (graph/solver/sparse_inverse.h,
  // linear in the window, ~2 ms for 10 s at 100 Hz): the published covariance is propagated
  // from it, and final estimates carry it. false: published covariance is propagated from the
  // first pose prior only (grows without bound) and final estimates have none.
  bool covariance = true;
  // Compute that covariance only on solves triggered by a camera fix (and in Finish); periodic
  // solves keep the propagated one. Halves the mean solve cost (the covariance costs about as
  // much as the solve itself); final estimates then carry the covariance of the latest fix
  // solve, which is when it changes most. Default true.
  bool covariance_on_fixes_only = true;
  solver::MarginalizationOptions marginalization;
  WindowSolver solver = WindowSolver::kSparseLm;
};

// Why AddFix did or did not accept a fix.
enum class FixStatus {
  kAccepted,     // a factor in the window (a solve is due when solve_on_fix)
  kPending,      // later than the newest epoch: kept until the OFS stream reaches it
  kRejectedOld,  // before the oldest epoch still in the window (too late)
};

struct SolveReport {
  double marginalize_time_s = 0.0;
  double solve_time_s = 0.0;  // the problem view and the solver (sparse LM or Ceres)
  double covariance_time_s = 0.0;
  int iterations = 0;
  double final_cost = 0.0;      // 0.5 sum rho(|r|^2) at the solution (0 without iterations)
  int window_epochs = 0;        // poses in the solve
  int marginalized_epochs = 0;  // poses that left the window before this solve
  bool usable = true;
};

struct OnlineStats {
  int epochs = 0;
  int solves = 0;
  int fixes_used = 0;
  int fixes_pending = 0;           // currently waiting for OFS epochs
  int fixes_rejected_old = 0;      // older than the window when they arrived
  int fixes_rejected_outside = 0;  // before the first epoch of the stream, or after the last
  // Fixes that aligned the start and were contradicted by the next fix (beyond
  // camera_gate_sigma): their factor removed, the window re-aligned to the next one.
  int fixes_rejected_first = 0;
  int readings_used = 0, readings_empty = 0, readings_squal = 0, readings_saturated = 0;
  int readings_across_gap = 0, readings_out_of_range = 0;  // left out (core/reading_use.h)
  int time_gaps = 0;  // OFS intervals longer than rig limits.max_gap_s
  int marginalized_epochs = 0;
  // Window solves whose solver kept the previous solve's symbolic analysis (the same structure).
  int symbolic_reuses = 0;
  int prior_rows = 0;                 // rank of the current marginalization prior
  int prior_dropped_eigenvalues = 0;  // of the current prior (directions without information)
  // The camera time offset td (batch.estimate_time_offset): the latest solve's estimate and its
  // marginal sd (from the latest solve that computed a covariance; before any, the prior's).
  bool time_offset_estimated = false;
  double time_offset_s = std::numeric_limits<double>::quiet_NaN();
  double time_offset_sd_s = std::numeric_limits<double>::quiet_NaN();
};

class SlidingWindowSmoother {
 public:
  // Throws InputError for invalid options or a rig without sensors.
  SlidingWindowSmoother(const Rig& rig, SlidingWindowOptions options);
  ~SlidingWindowSmoother();
  SlidingWindowSmoother(const SlidingWindowSmoother&) = delete;
  SlidingWindowSmoother& operator=(const SlidingWindowSmoother&) = delete;

  // Adds epoch e (t strictly after the previous epoch, one reading per rig sensor, else
  // InputError; the smoother is then unchanged) and returns the published pose: t, T_GB, the
  // propagated covariance and the body velocity (vx, vy, wz) of the interval just ended.
  TrajectoryPoint AddEpoch(const OfsEpoch& e);
  // Inserts a fix at its true time (interpolated between its epochs). Any order.
  FixStatus AddFix(const CameraFix& fix);

  // A fix was accepted since the last solve (solve_on_fix), or 1/solve_rate_hz of data time
  // passed since it.
  bool SolveDue() const;
  // Marginalizes the epochs older than newest - window_s (keeping at least 3), then solves the
  // window with max_iterations_per_solve iterations.
  SolveReport Solve();
  // End of the stream: rejects pending fixes, solves the window with batch.max_iterations, and
  // makes every remaining epoch final.
  SolveReport Finish();

  // Final (smoothed, lagged) estimates of the epochs that left the window since the last call,
  // in time order: the last solve's pose, its marginal covariance (when options.covariance),
  // the velocity as the batch smoother defines it.
  std::vector<TrajectoryPoint> TakeFinal();

  // The newest published estimate (AddEpoch's return value, or the solved one after a solve).
  TrajectoryPoint Newest() const;
  // The state the next epoch is propagated from (the newest epoch's; after a solve, its solved
  // pose, bias and joint covariance). What an asynchronous front end re-propagates from.
  const PropagationState& Propagation() const { return prop_; }
  const Rig& rig() const { return rig_; }
  // Current window estimates (oldest first), for tests and diagnostics.
  Trajectory Window() const;
  // Bias estimates of the nodes in the window (empty for BiasModel::kNone).
  std::vector<BiasSample> WindowBias() const;
  // The turn loss k (s/rad) per sensor of the newest bias node (BiasModel::kLostCount; empty
  // for the other models).
  std::vector<double> NewestTurnLoss() const;
  const OnlineStats& stats() const { return stats_; }
  const SlidingWindowOptions& options() const { return options_; }

 private:
  struct Epoch {
    double t = 0.0;
    StateId pose = -1;
    Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
    bool has_cov = false;
    Eigen::Vector3d vel_B = Eigen::Vector3d::Zero();  // published: the interval ending here
    int used = 0;  // sensor readings used on the interval ending here
    std::vector<StateId> remainders;  // count_noise quantised: its remainder states
  };
  SE2d PoseOf(const Epoch& e) const { return SE2d::FromArray(graph_.value(e.pose)); }
  const BiasNodeIds& NodeFor(double t);
  int64_t NodeIndex(double t) const;
  bool InsertFix(const CameraFix& fix);  // false: before the window
  void AlignToFirstFix(const CameraFix& fix);
  // The marginalization prior with every pose it holds moved by C (poses x' = C x): exact, the
  // prior is affine in the additive pose chart (graph/sliding_window_smoother_turn_loss.cc).
  void MovePrior(const SE2d& C);
  void CheckProvisionalFix(const CameraFix& fix);
  void MarginalizeFront();
  void MarginalizeOldest();
  std::vector<StateId> EliminationOrder(std::vector<int>* pose_at,
                                        std::vector<int>* newest_bias) const;
  SolveReport SolveWindow(int max_iterations, bool covariance);
  void FinishSolve(const Eigen::MatrixXd* joint);
  Eigen::VectorXd NewestBias() const;
  void EmitFinal(const Epoch& e, const Epoch* next);
  // td: the interval a fix falls in at the current td; re-placing the factors td moved; the
  // state re-created at the newest id (see the class comment).
  FixPlacement OffsetPlacement(double t_fix) const;
  void ReplaceOffsetFixes();
  void RehomeTimeOffset();
  // kLostCount: the turn losses held at zero (a tight prior on each) while the start is not
  // confirmed (no fix yet, or the aligning fix still provisional) and nothing has been
  // marginalized -- the batch's rule for fixes it has not vetted yet (graph/batch_steps.h
  // HoldTurnLossForTheGate); released before the first marginalization
  // (graph/sliding_window_smoother_turn_loss.cc).
  void UpdateTurnLossHold();
  void ReleaseTurnLoss();

  Rig rig_;
  SlidingWindowOptions options_;
  GraphBuilder builder_;  // reads rig_ and options_.batch
  EpochPropagator propagator_;
  PropagationState prop_;
  FactorGraph graph_;

  std::deque<Epoch> epochs_;
  std::map<int64_t, BiasNodeIds> nodes_;  // by node index; only slots that epochs read
  std::vector<double> travelled_;  // per sensor, distance over the newest node's interval, m
  RemainderChain chain_;           // count_noise quantised (graph_builder.h)
  FactorId prior_factor_ = -1;        // the marginalization prior, or -1
  FactorId pose_prior_factor_ = -1;   // the first-pose prior while the first pose is in
  std::vector<CameraFix> pending_fixes_;
  int fixes_seen_ = 0;  // tags of the camera factors
  std::vector<TrajectoryPoint> final_;
  Eigen::Vector3d last_final_interval_vel_ = Eigen::Vector3d::Zero();
  bool have_final_vel_ = false;
  double t_first_ = 0.0;
  double last_solve_t_ = 0.0;
  bool fix_since_solve_ = false;
  bool aligned_ = false;  // the first fix has aligned the dead-reckoned start
  // The fix that aligned the start is provisional until the next fix agrees with it (a wrong
  // first fix must not poison the run): its factor, -1 once confirmed.
  FactorId provisional_fix_factor_ = -1;
  FactorId last_fix_factor_ = -1;  // the factor InsertFix added last
  // The time offset td (-1: not estimated), its prior factor, and the live camera factors
  // through it with their fixes (re-placed when td moves; dropped once marginalized).
  StateId td_ = -1;
  FactorId td_prior_ = -1;
  struct OffsetFix {
    FactorId factor;
    CameraFix fix;
    int tag;
  };
  std::vector<OffsetFix> offset_fixes_;
  std::vector<FactorId> k_holds_;  // the hold factors (UpdateTurnLossHold)
  std::vector<StateId> k_held_;    // their states
  // The window's problem and its solver, kept across solves (graph/solver/sparse_lm.h Reset).
  solver::Problem window_problem_;
  std::unique_ptr<solver::SparseLm> window_lm_;
  bool finished_ = false;
  OnlineStats stats_;
};

// A whole log through the window as `ofsfuse online --rate max --deterministic` replays a file
// (pipeline/online_session.cc): each fix given once the OFS stream reaches its time, a due
// solve after every epoch, then Finish(). final: every epoch's final (lagged) estimate;
// published: AddEpoch's pose of every epoch from the first one the window had a fix for (what
// `online` writes). For tests and the held-out study (bench/model_study.cc --window).
struct WindowReplay {
  Trajectory final_estimates, published;
  OnlineStats stats;
};
WindowReplay ReplaySlidingWindow(const Rig& rig, const OfsLog& log,
                                 const std::vector<CameraFix>& fixes,
                                 const SlidingWindowOptions& options);

}  // namespace ofsfuse::graph
