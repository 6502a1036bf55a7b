// The batch smoother's steps, in the order graph/batch_smoother.cc runs them (build, solve,
// gate, statistics, diagnostics, covariance, extract), each a function a test can call.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/rig.h"
#include "core/types.h"
#include "graph/batch_smoother.h"
#include "graph/factor_graph.h"
#include "graph/graph_builder.h"
#include "graph/solver/problem.h"
#include "graph/solver/sparse_lm.h"

namespace ofsfuse::graph::batch {

// The whole log in one store, with the ids the later steps need.
struct BatchGraph {
  FactorGraph g{false};            // no adjacency: the batch never marginalizes
  std::vector<double> t;           // epoch times
  std::vector<StateId> pose;       // per epoch
  std::vector<BiasNodeIds> nodes;  // per bias node (empty for BiasModel::kNone)
  std::vector<int64_t> node_index; // BiasNodeIndex of each node, increasing (slots read by epochs)
  // Camera factors (tag: the fix's index), in time order (sorted by Build).
  std::vector<FactorId> camera;
  // Self-calibration (calib/self_calibration.h): per sensor its rig state (StateKind::kRig),
  // added by the caller before Build; Build's count factors then read it, and the order ends
  // with them (before td). Empty for the smoother.
  std::vector<StateId> rig;
  // Elimination order: poses in time, each bias node right after the last epoch that reads it.
  std::vector<StateId> order;
  double bias_dt_s = 0.0;
  // The camera time offset (BatchSmootherOptions::estimate_time_offset), last in the order; -1
  // when not estimated. Its camera factors are all on intervals (TimeOffsetCameraPoseFactor).
  StateId td = -1;
  double time_offset() const { return td >= 0 ? g.value(td)[0] : 0.0; }
  double td_variance = 0.0;  // its marginal variance after the last solve, s^2
  // The last sparse-LM solve, kept when the covariance step follows (its H is at the solution,
  // so the covariance needs no new pattern, analysis or linearisation); null otherwise.
  std::unique_ptr<solver::Problem> last_problem;
  std::unique_ptr<solver::SparseLm> last_lm;
  // Position in `nodes` of the node an epoch at tk reads: the last one at or before its slot.
  int node_of(double tk) const {
    const int64_t j = BiasNodeIndex(tk, t.front(), bias_dt_s);
    const auto it = std::upper_bound(node_index.begin(), node_index.end(), j);
    return std::max(0, static_cast<int>(it - node_index.begin()) - 1);
  }
};

// Step 1, build: poses at the initial guess, bias nodes, every factor of the model.
void Build(const GraphBuilder& builder, const OfsLog& log, const std::vector<CameraFix>& fixes,
           const std::vector<SE2d>& guess, BatchGraph* bg, BatchSmootherResult* result);

// A solver run's summary into the smoother's stats: iterations added, the initial cost when
// first (the run's), the rest replaced. The batch, time-offset and multi-robot solves use it.
void AddSolverSummary(const solver::SparseLmSummary& s, bool first, SolverStats* stats);

// Step 2, solve: the live factors of the store by the chosen solver, from the current values.
// first: this solve's initial cost is the run's.
void SolveStore(BatchGraph* bg, const BatchSmootherOptions& o, bool first, SolverStats* stats);

// With the time offset: every fix whose t + td now falls in another epoch interval than its
// factor's gets a new factor there (gated stays gated); true when one moved. The caller solves
// again (SolveWithTimeOffset).
bool ReplaceOffsetFixes(BatchGraph* bg, const GraphBuilder& builder,
                        const std::vector<CameraFix>& fixes);
// SolveStore, then while fixes move to other intervals (up to 5 times): re-place, solve again.
void SolveWithTimeOffset(BatchGraph* bg, const GraphBuilder& builder,
                         const std::vector<CameraFix>& fixes, bool first, SolverStats* stats);

// Whitened |r|^2 of one factor at the current values (robust loss not applied).
double Chi2(const FactorGraph& g, FactorId id);

// Step 3, camera gate (BatchSmootherOptions::camera_gate_sigma). A robust loss only bounds an
// outlier's pull; a gross outlier at 20-80 sigma still bends the trajectory around it, and the
// good fixes next to it then look bad too. So per round: a fix beyond the gate is left out only
// when it is the worst of its neighbourhood (no neighbouring fix in use, before or after it,
// is worse); then the problem is solved again, and every fix left out earlier that now fits
// (within the gate) is taken back. Up to 8 rounds; never more than half of the fixes out.
void GateCameraFixes(BatchGraph* bg, const BatchSmootherOptions& o, BatchSmootherResult* result);

// bias_model lostcount with a fix beyond the camera gate after the first solve: the turn-loss
// states are set back to zero and held there (a tight prior on each) through a new solve and
// the gate, then released for one more solve. Left free, a gross outlier fix pulled every k to
// ~1.2 s/rad (the odometry switched off under rotation, so the track could follow the
// outliers), a minimum the solve never left once the gate had removed them (60 s, 1 Hz, 20 %
// outliers: 23 mm RMSE against 1.8 with scale; held: 1.53 mm). Without such a fix nothing is
// held (held there, the released solve found a worse minimum than the free one: the k-fold
// choice of lostcount on lost-count runs fell from 3/3 seeds to 1/3). Returns the hold factors
// (none: nothing to hold).
std::vector<FactorId> HoldTurnLossForTheGate(BatchGraph* bg, const BatchSmootherOptions& o);
void ReleaseTurnLoss(BatchGraph* bg, const std::vector<FactorId>& holds);

// Step 4, residual statistics per factor type (robust loss not applied; gated camera factors
// included).
void FactorStatistics(const BatchGraph& bg, const Rig& rig, const BatchSmootherOptions& o,
                      BatchSmootherResult* result);

// Step 5, diagnostics: the camera residuals' chi2 (all fixes a little off), the camera clock
// lag, the longest interval without a fix, epochs without any reading.
void Diagnostics(const BatchGraph& bg, const Rig& rig, const OfsLog& log,
                 const std::vector<CameraFix>& fixes, const GraphBuilder& builder,
                 BatchSmootherResult* result);

// Step 6, marginal covariance of every state in the elimination order (see
// BatchSmootherOptions::covariance); empty when it failed.
std::vector<Eigen::MatrixXd> Covariance(BatchGraph* bg, const BatchSmootherOptions& o,
                                        BatchSmootherResult* result);

// Step 7, extract: poses, velocities, covariances and bias nodes into the result.
void Extract(const BatchGraph& bg, const BatchSmootherOptions& o,
             const std::vector<Eigen::MatrixXd>& cov, BatchSmootherResult* result);

}  // namespace ofsfuse::graph::batch
