#include "graph/sliding_window_smoother.h"

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>

#include "core/error.h"
#include "core/stop.h"
#include "graph/solver/ceres_adapter.h"
#include "graph/solver/sparse_lm.h"

namespace ofsfuse::graph {

namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

SlidingWindowSmoother::SlidingWindowSmoother(const Rig& rig, SlidingWindowOptions options)
    : rig_(rig),
      options_(std::move(options)),
      builder_(rig_, options_.batch, "online smoother"),
      propagator_(rig_, options_.batch) {
  if (rig_.sensors.empty()) throw InputError("rig has no sensors");
  travelled_.assign(rig_.sensors.size(), 0.0);
  ValidateOptions(options_.batch, "online smoother");
  if (!(options_.window_s > 0.0) || !std::isfinite(options_.window_s)) {
    throw InputError("online smoother option window_s must be positive, got " +
                     std::to_string(options_.window_s));
  }
  if (options_.max_iterations_per_solve < 0) {
    throw InputError("online smoother option max_iterations_per_solve must be >= 0");
  }
  aligned_ = options_.batch.initial_pose_GB.has_value();
  if (options_.batch.estimate_time_offset) {
    td_ = builder_.AddTimeOffset(&graph_);
    td_prior_ = graph_.state(td_).factors.front();
    stats_.time_offset_estimated = true;
    stats_.time_offset_s = 0.0;
    stats_.time_offset_sd_s = options_.batch.time_offset_sigma_s;
  }
}

SlidingWindowSmoother::~SlidingWindowSmoother() = default;

int64_t SlidingWindowSmoother::NodeIndex(double t) const {
  return BiasNodeIndex(t, t_first_, options_.batch.bias_dt_s);
}

// The node of a reading ending at t, created when new: the first with the zero-mean priors,
// each next one tied to its predecessor by the random walks -- over the whole span when slots
// were skipped (a time gap: no chain of empty nodes, so memory and the marginalization stay
// bounded by the data, not by the gap's length).
const BiasNodeIds& SlidingWindowSmoother::NodeFor(double t) {
  const int64_t j = NodeIndex(t);
  const double dt = options_.batch.bias_dt_s;
  if (nodes_.empty()) {
    return nodes_[j] = builder_.AddBiasNode(&graph_, BiasNodeTime(j, t_first_, dt), nullptr);
  }
  const int64_t last = nodes_.rbegin()->first;
  if (last < j) {
    const BiasNodeIds prev = nodes_.rbegin()->second;
    const double rw_dt = j == last + 1 ? 0.0 : (j - last) * dt;
    nodes_[j] =
        builder_.AddBiasNode(&graph_, BiasNodeTime(j, t_first_, dt), &prev, rw_dt, &travelled_);
    std::fill(travelled_.begin(), travelled_.end(), 0.0);
  }
  return nodes_.rbegin()->second;
}

TrajectoryPoint SlidingWindowSmoother::AddEpoch(const OfsEpoch& e) {
  const BatchSmootherOptions& o = options_.batch;
  const int n_sensors = static_cast<int>(rig_.sensors.size());
  if (finished_) throw std::logic_error("SlidingWindowSmoother::AddEpoch after Finish");
  if (static_cast<int>(e.readings.size()) != n_sensors) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) + " has " +
                     std::to_string(e.readings.size()) + " sensors, the rig " +
                     std::to_string(n_sensors));
  }
  if (!std::isfinite(e.t) || (!epochs_.empty() && !(e.t > epochs_.back().t))) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) +
                     " is not after the previous epoch (time jump backwards)");
  }
  ++stats_.epochs;
  if (epochs_.empty()) {
    t_first_ = last_solve_t_ = e.t;
    const PosePrior prior = FirstPosePrior(o, Eigen::Vector3d::Zero());
    Epoch& first = epochs_.emplace_back();
    first.t = e.t;
    double x[3];
    SE2d(prior.mean(0), prior.mean(1), prior.mean(2)).ToArray(x);
    first.pose = graph_.AddState(StateKind::kPose, x, e.t);
    first.cov = prior.sigma.cwiseAbs2().asDiagonal();
    first.has_cov = true;
    prop_ = propagator_.Initial(e.t, prior.mean, prior.sigma, &e);
    pose_prior_factor_ = builder_.AddPosePrior(&graph_, first.pose, prior);
    if (o.bias_model != BiasModel::kNone) NodeFor(e.t);
    // The first row's counts cover an unknown interval: ignored, as in the batch smoother.
  } else {
    const double dt = e.t - epochs_.back().t;
    const BiasNodeIds* node = o.bias_model != BiasModel::kNone ? &NodeFor(e.t) : nullptr;
    // The relative SQUAL rule's levels before e (the propagator's, which Propagate advances).
    std::vector<int> squal_level;
    if (UsesSqualLevel(builder_.rules())) {
      for (int i = 0; i < n_sensors; ++i) squal_level.push_back(prop_.squal.Level(i));
    }
    const int* level = squal_level.empty() ? nullptr : squal_level.data();
    const TrajectoryPoint published = propagator_.Propagate(e, &prop_);
    Epoch cur;
    cur.t = e.t;
    double x[3];
    published.T_GB.ToArray(x);
    cur.pose = graph_.AddState(StateKind::kPose, x, e.t);
    cur.cov = published.cov;
    cur.has_cov = true;
    cur.vel_B = published.vel_B;
    ReadingTally tally;
    // One epoch factor for the used readings (count_noise quantised: one per reading), as the
    // batch builds: the same sums in the same order, a third of the terms.
    builder_.AddEpochReadings(&graph_, e, dt, epochs_.back().pose, cur.pose, node, &tally, &chain_,
                              level);
    for (const RemainderChain::Created& c : chain_.created) {
      (c.at_start ? epochs_.back().remainders : cur.remainders).push_back(c.id);
    }
    chain_.created.clear();
    for (int i = 0; i < n_sensors; ++i) {
      travelled_[i] += builder_.ReadingDistance(e.readings[i], i, dt, level ? level[i] : -1);
    }
    cur.used = tally.used;
    stats_.readings_used += tally.used;
    stats_.readings_empty += tally.empty;
    stats_.readings_squal += tally.squal;
    stats_.readings_saturated += tally.saturated;
    stats_.readings_across_gap += tally.across_gap;
    stats_.readings_out_of_range += tally.out_of_range;
    if (dt > rig_.limits.max_gap_s) ++stats_.time_gaps;
    if (builder_.IsGap(dt)) builder_.AddGap(&graph_, epochs_.back().pose, cur.pose);
    if (epochs_.size() >= 2) {
      const Epoch& a = epochs_[epochs_.size() - 2];
      const Epoch& b = epochs_.back();
      builder_.AddMotion(&graph_, a.pose, b.pose, cur.pose, b.t - a.t, cur.t - b.t, b.used,
                         cur.used);
    }
    epochs_.push_back(cur);
  }
  // Fixes that were waiting for the OFS stream to reach them.
  if (!pending_fixes_.empty()) {
    std::vector<CameraFix> waiting;
    waiting.swap(pending_fixes_);
    stats_.fixes_pending = 0;
    for (const CameraFix& f : waiting) AddFix(f);
  }
  return Newest();
}

bool SlidingWindowSmoother::InsertFix(const CameraFix& fix) {
  const int n = static_cast<int>(epochs_.size());
  if (fix.t < epochs_.front().t - kSnapTolS) return false;
  if (td_ >= 0) {
    const FixPlacement w = OffsetPlacement(fix.t);
    const int tag = fixes_seen_++;
    last_fix_factor_ = builder_.AddFixWithOffset(
        &graph_, fix, epochs_[w.k].t, epochs_[w.k + 1].t, epochs_[w.k].pose,
        epochs_[w.k + 1].pose, td_, tag, "camera fix at t=" + std::to_string(fix.t));
    offset_fixes_.push_back({last_fix_factor_, fix, tag});
    return true;
  }
  const FixPlacement where = PlaceFix(
      n, [this](int i) { return epochs_[i].t; }, fix.t);
  last_fix_factor_ = builder_.AddFix(&graph_, fix, where, epochs_[where.k].pose,
                                     where.interpolated ? epochs_[where.k + 1].pose : -1,
                                     fixes_seen_++, "camera fix at t=" + std::to_string(fix.t));
  return true;
}

// Before the first fix the poses are dead reckoning from the first-pose prior's mean; the first
// fix moves the whole window rigidly onto it (C T_est(t_fix) = T_fix) and re-centres the weak
// first-pose prior on the moved first pose, as the batch smoother's initial guess does. When
// the window has already left the start (the first fix later than window_s), the
// marginalization prior moves with it (MovePrior): left alone, it held the window at the
// unaligned start and the solves could not rotate it onto the fix (phase 1 seed 8 without its
// first fix: 329 mm, 153 deg RMSE).
void SlidingWindowSmoother::AlignToFirstFix(const CameraFix& fix) {
  aligned_ = true;
  const int n = static_cast<int>(epochs_.size());
  const FixPlacement where = PlaceFix(
      n, [this](int i) { return epochs_[i].t; }, fix.t);
  const SE2d T_est = where.interpolated ? Interpolate(PoseOf(epochs_[where.k]),
                                                      PoseOf(epochs_[where.k + 1]), where.s)
                                        : PoseOf(epochs_[where.k]);
  const SE2d C = fix.T_GB * T_est.Inverse();
  for (Epoch& e : epochs_) (C * PoseOf(e)).ToArray(graph_.value(e.pose));
  if (prior_factor_ >= 0) MovePrior(C);
  prop_.T_GB = PoseOf(epochs_.back());
  if (pose_prior_factor_ >= 0) {
    const StateId first = graph_.factor(pose_prior_factor_).states[0];
    graph_.RemoveFactor(pose_prior_factor_);
    pose_prior_factor_ = builder_.AddPosePrior(
        &graph_, first,
        FirstPosePrior(options_.batch, Eigen::Map<const Eigen::Vector3d>(graph_.value(first))));
  }
}

// The fix after the one that aligned the start: if the window (aligned to that one) and this
// fix disagree beyond camera_gate_sigma (whitened by the epoch's covariance plus the fix's),
// the aligning fix was wrong or this one is: the aligning one's factor is removed and the
// window re-aligned to this fix, which becomes the provisional one (the next fix checks it in
// turn). So a wrong first fix costs one fix interval, not the run (docs/reliability.md). Only
// while the window still holds its start (nothing marginalized: the prior would keep the
// wrong alignment); then the solves and the robust loss decide, as before.
void SlidingWindowSmoother::CheckProvisionalFix(const CameraFix& fix) {
  const FactorId provisional = provisional_fix_factor_;
  provisional_fix_factor_ = -1;
  const double gate = options_.batch.camera_gate_sigma;
  if (!(gate > 0.0) || prior_factor_ >= 0) return;
  const int n = static_cast<int>(epochs_.size());
  const FixPlacement where = PlaceFix(
      n, [this](int i) { return epochs_[i].t; }, fix.t);
  const Epoch& e = epochs_[where.k];
  const SE2d T_est = where.interpolated
                         ? Interpolate(PoseOf(e), PoseOf(epochs_[where.k + 1]), where.s)
                         : PoseOf(e);
  const Eigen::Vector3d r(fix.T_GB.x() - T_est.x(), fix.T_GB.y() - T_est.y(),
                          WrapAngle(fix.T_GB.yaw() - T_est.yaw()));
  const Eigen::Matrix3d S = e.cov + CameraFixCovariance(rig_, fix);
  const Eigen::LDLT<Eigen::Matrix3d> ldlt(S);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return;
  const double d2 = r.dot(ldlt.solve(r));
  if (!(d2 > gate * gate)) return;  // confirmed
  graph_.RemoveFactor(provisional);
  offset_fixes_.erase(
      std::remove_if(offset_fixes_.begin(), offset_fixes_.end(),
                     [provisional](const OffsetFix& of) { return of.factor == provisional; }),
      offset_fixes_.end());
  --stats_.fixes_used;
  ++stats_.fixes_rejected_first;
  aligned_ = false;
  AlignToFirstFix(fix);
  provisional_fix_factor_ = last_fix_factor_;
}

FixStatus SlidingWindowSmoother::AddFix(const CameraFix& fix) {
  if (finished_ || !std::isfinite(fix.t)) {
    ++stats_.fixes_rejected_outside;
    return FixStatus::kRejectedOld;
  }
  // With td a fix needs an interval (two epochs) to be placed in.
  if (epochs_.empty() || fix.t > epochs_.back().t + kSnapTolS ||
      (td_ >= 0 && epochs_.size() < 2)) {
    pending_fixes_.push_back(fix);
    stats_.fixes_pending = static_cast<int>(pending_fixes_.size());
    return FixStatus::kPending;
  }
  if (!InsertFix(fix)) {
    if (fix.t < t_first_ - kSnapTolS) {
      ++stats_.fixes_rejected_outside;
    } else {
      ++stats_.fixes_rejected_old;
    }
    return FixStatus::kRejectedOld;
  }
  ++stats_.fixes_used;
  if (!aligned_) {
    AlignToFirstFix(fix);
    provisional_fix_factor_ = prior_factor_ < 0 ? last_fix_factor_ : -1;
  } else if (provisional_fix_factor_ >= 0) {
    CheckProvisionalFix(fix);
  }
  fix_since_solve_ = true;
  return FixStatus::kAccepted;
}

bool SlidingWindowSmoother::SolveDue() const {
  if (finished_ || epochs_.size() < 2) return false;
  if (options_.solve_on_fix && fix_since_solve_) return true;
  return options_.solve_rate_hz > 0.0 &&
         epochs_.back().t - last_solve_t_ >= 1.0 / options_.solve_rate_hz - 1e-9;
}

void SlidingWindowSmoother::EmitFinal(const Epoch& e, const Epoch* next) {
  TrajectoryPoint p;
  p.t = e.t;
  p.T_GB = PoseOf(e);
  if (e.has_cov && options_.covariance) p.cov = e.cov;
  // Velocity as the batch smoother defines it: the mean of the two intervals an epoch joins.
  const Eigen::Vector3d* before = have_final_vel_ ? &last_final_interval_vel_ : nullptr;
  if (next != nullptr) {
    const Eigen::Vector3d cur = IntervalVelocity(PoseOf(e), PoseOf(*next), next->t - e.t);
    p.vel_B = EpochVelocity(before, &cur);
    last_final_interval_vel_ = cur;
    have_final_vel_ = true;
  } else {
    p.vel_B = EpochVelocity(before, nullptr);
  }
  final_.push_back(p);
}

void SlidingWindowSmoother::MarginalizeFront() {
  // Bounded by the data (one Schur complement of ~20 states per epoch, bias nodes only where
  // epochs read them); a stop request (core/stop.h) ends it at once, the window keeps the rest.
  while (epochs_.size() > 3 && epochs_.front().t < epochs_.back().t - options_.window_s &&
         !StopRequested()) {
    MarginalizeOldest();
    ++stats_.marginalized_epochs;
  }
  if (td_ >= 0 && !epochs_.empty() && td_ < epochs_.front().pose) RehomeTimeOffset();
}

// One epoch at a time (sequential elimination keeps each Schur complement ~20 states): the
// oldest pose, and every bias node older than the node of the new oldest epoch's reading.
// Every set below is ordered by id, so the sums repeat bit for bit.
void SlidingWindowSmoother::MarginalizeOldest() {
  ReleaseTurnLoss();  // a hold must not enter the prior
  const Epoch e0 = epochs_.front();
  const int64_t keep_node = NodeIndex(epochs_[1].t);
  std::vector<StateId> marg{e0.pose};
  marg.insert(marg.end(), e0.remainders.begin(), e0.remainders.end());
  std::vector<int64_t> marg_nodes;
  for (const auto& [j, node] : nodes_) {
    if (j >= keep_node) break;
    marg_nodes.push_back(j);
    marg.insert(marg.end(), node.b.begin(), node.b.end());
    marg.insert(marg.end(), node.s.begin(), node.s.end());
    marg.insert(marg.end(), node.k.begin(), node.k.end());
  }
  std::sort(marg.begin(), marg.end());
  std::vector<FactorId> involved;
  for (StateId s : marg) {
    const auto& f = graph_.state(s).factors;
    involved.insert(involved.end(), f.begin(), f.end());
  }
  std::sort(involved.begin(), involved.end());
  involved.erase(std::unique(involved.begin(), involved.end()), involved.end());
  std::vector<StateId> table;
  for (FactorId f : involved) {
    const StateList& st = graph_.factor(f).states;
    table.insert(table.end(), st.begin(), st.end());
  }
  std::sort(table.begin(), table.end());
  table.erase(std::unique(table.begin(), table.end()), table.end());

  const solver::Problem problem = graph_.ToProblem(table, involved);
  std::vector<bool> flags(table.size());
  for (size_t b = 0; b < table.size(); ++b) {
    flags[b] = std::binary_search(marg.begin(), marg.end(), table[b]);
  }
  // The states an earlier prior fixed keep its linearisation point (first-estimate Jacobians).
  std::vector<std::optional<Eigen::VectorXd>> x_bar(table.size());
  if (prior_factor_ >= 0 && std::binary_search(involved.begin(), involved.end(), prior_factor_)) {
    const FactorGraph::Factor& f = graph_.factor(prior_factor_);
    const solver::LinearPrior& old =
        static_cast<const solver::LinearPriorCostFunction*>(f.cost.get())->prior();
    for (size_t i = 0; i < f.states.size(); ++i) {
      const auto it = std::lower_bound(table.begin(), table.end(), f.states[i]);
      x_bar[it - table.begin()] = old.x_bar[i];
    }
  }
  EmitFinal(e0, &epochs_[1]);
  solver::LinearPrior prior = solver::Marginalize(problem, flags, x_bar, options_.marginalization);
  for (FactorId f : involved) graph_.RemoveFactor(f);
  // Their ids may be released from the store at once: td's list forgets them now.
  offset_fixes_.erase(std::remove_if(offset_fixes_.begin(), offset_fixes_.end(),
                                     [&involved](const OffsetFix& of) {
                                       return std::binary_search(involved.begin(), involved.end(),
                                                                 of.factor);
                                     }),
                      offset_fixes_.end());
  if (std::binary_search(involved.begin(), involved.end(), pose_prior_factor_)) {
    pose_prior_factor_ = -1;
  }
  prior_factor_ = -1;
  stats_.prior_rows = static_cast<int>(prior.r0.size());
  stats_.prior_dropped_eigenvalues = prior.dropped_eigenvalues;
  if (!prior.empty()) {
    // The prior's block indices refer to `problem`; its states are these.
    std::vector<StateId> states;
    for (int b : prior.blocks) states.push_back(table[b]);
    prior_factor_ =
        graph_.AddFactor(FactorKind::kMarginalPrior,
                         std::make_unique<solver::LinearPriorCostFunction>(std::move(prior)),
                         nullptr, std::move(states));
  }
  for (StateId s : marg) graph_.RemoveState(s);
  for (int64_t j : marg_nodes) nodes_.erase(j);
  epochs_.pop_front();
}

// Poses in time, each bias node right after the last pose whose reading uses it (a banded
// factor, no ordering to compute). pose_at: each epoch's position in the order; newest_bias:
// the positions of the newest node's states the propagator carries, per sensor b_i, s_i, k_i
// (graph/epoch_propagator.h PropagationState).
std::vector<StateId> SlidingWindowSmoother::EliminationOrder(std::vector<int>* pose_at,
                                                             std::vector<int>* newest_bias) const {
  std::vector<StateId> order;
  order.reserve(graph_.num_live_states());
  auto node_it = nodes_.begin();
  auto push_node = [&](const BiasNodeIds& node) {
    const int first = static_cast<int>(order.size());
    if (&node == &nodes_.rbegin()->second) {
      newest_bias->clear();
      const int nb = static_cast<int>(node.b.size()), ns = static_cast<int>(node.s.size());
      const int nk = static_cast<int>(node.k.size());
      for (size_t i = 0; i < rig_.sensors.size(); ++i) {
        if (nb > 0) newest_bias->push_back(first + static_cast<int>(i));
        if (ns > 0) newest_bias->push_back(first + nb + static_cast<int>(i));
        if (nk > 0) newest_bias->push_back(first + nb + ns + static_cast<int>(i));
      }
    }
    order.insert(order.end(), node.b.begin(), node.b.end());
    order.insert(order.end(), node.s.begin(), node.s.end());
    order.insert(order.end(), node.k.begin(), node.k.end());
  };
  for (size_t k = 0; k < epochs_.size(); ++k) {
    pose_at->push_back(static_cast<int>(order.size()));
    order.push_back(epochs_[k].pose);
    order.insert(order.end(), epochs_[k].remainders.begin(), epochs_[k].remainders.end());
    const int64_t next =
        k + 1 < epochs_.size() ? NodeIndex(epochs_[k + 1].t) : std::numeric_limits<int64_t>::max();
    while (node_it != nodes_.end() && node_it->first < next) push_node((node_it++)->second);
  }
  while (node_it != nodes_.end()) push_node((node_it++)->second);
  // td touches every fix: last, one row of L and no fill in the band.
  if (td_ >= 0) order.push_back(td_);
  return order;
}

SolveReport SlidingWindowSmoother::SolveWindow(int max_iterations, bool covariance) {
  UpdateTurnLossHold();
  const BatchSmootherOptions& o = options_.batch;
  SolveReport report;
  const auto t_start = std::chrono::steady_clock::now();
  std::vector<int> pose_at, newest_bias;
  const std::vector<StateId> order = EliminationOrder(&pose_at, &newest_bias);
  // One problem and one solver for the smoother's life: the solver keeps its buffers and, when
  // the window has the shape it had at the last solve (the same epochs per bias node at the same
  // phase, the same prior), its symbolic analysis (SparseLm::Reset).
  window_problem_ = graph_.ToProblem(order, graph_.LiveFactors());
  const solver::Problem& problem = window_problem_;
  if (window_lm_ == nullptr) {
    window_lm_ = std::make_unique<solver::SparseLm>(problem, /*keep_for_reuse=*/true);
  } else if (window_lm_->Reset(problem)) {
    ++stats_.symbolic_reuses;
  }
  solver::SparseLm& lm = *window_lm_;
  if (max_iterations > 0) {
    solver::SparseLmSummary s;
    if (options_.solver == SolverType::kSparseLm) {
      solver::SparseLmOptions lo;
      lo.max_iterations = max_iterations;
      lo.function_tolerance = o.function_tolerance;
      lo.check_rank = false;
      s = lm.Solve(lo);
    } else {
      solver::CeresOptions co;
      co.max_iterations = max_iterations;
      co.function_tolerance = o.function_tolerance;
      co.num_threads = o.num_threads;
      s = solver::SolveWithCeres(problem, co);
    }
    report.iterations = s.iterations;
    report.final_cost = s.final_cost;
    report.usable = s.usable;
  }
  report.window_epochs = static_cast<int>(epochs_.size());
  report.solve_time_s = Seconds(t_start);
  Eigen::MatrixXd joint;
  if (covariance) {
    // One covariance rule for both solvers: the sparse inverse of H with the robust weight.
    const auto t_cov = std::chrono::steady_clock::now();
    std::vector<Eigen::MatrixXd> cov;
    // H of the sparse LM's last iteration is at the solution; after Ceres, linearise anew.
    const bool relinearize = options_.solver != SolverType::kSparseLm || max_iterations <= 0;
    if (lm.Marginals(&cov, relinearize)) {
      for (size_t i = 0; i < epochs_.size(); ++i) {
        const Eigen::MatrixXd& c = cov[pose_at[i]];
        epochs_[i].cov = 0.5 * (c + c.transpose());
        epochs_[i].has_cov = true;
      }
      if (!newest_bias.empty()) {
        std::vector<int> ids{pose_at.back()};
        ids.insert(ids.end(), newest_bias.begin(), newest_bias.end());
        joint = lm.Joint(ids);
      }
      if (td_ >= 0) stats_.time_offset_sd_s = std::sqrt(std::max(0.0, cov.back()(0, 0)));
    }
    report.covariance_time_s = Seconds(t_cov);
  }
  FinishSolve(joint.size() > 0 ? &joint : nullptr);
  if (td_ >= 0) {
    stats_.time_offset_s = graph_.value(td_)[0];
    ReplaceOffsetFixes();
  }
  return report;
}

// After a solve: velocity of the newest interval, and the propagation restarts from the solved
// newest pose and bias; joint = covariance of (newest pose, newest bias node) when this solve
// computed one (else the propagated covariances go on).
void SlidingWindowSmoother::FinishSolve(const Eigen::MatrixXd* joint) {
  if (epochs_.size() >= 2) {
    const Epoch& a = epochs_[epochs_.size() - 2];
    Epoch& b = epochs_.back();
    b.vel_B = IntervalVelocity(PoseOf(a), PoseOf(b), b.t - a.t);
  }
  if (!epochs_.empty()) {
    const Epoch& e = epochs_.back();
    prop_.t = e.t;
    prop_.T_GB = PoseOf(e);
    prop_.vel_B = e.vel_B;
    prop_.cov = e.cov;
    prop_.bias = NewestBias();
    prop_.cov_pose_remainder.resize(0, 0);  // the solved pose: its remainders' share not carried
    const int nb = propagator_.bias_size();
    if (joint != nullptr && joint->rows() == 3 + nb) {
      prop_.cov = joint->topLeftCorner<3, 3>();
      prop_.cov_pose_bias = joint->topRightCorner(3, nb);
      prop_.cov_bias = joint->bottomRightCorner(nb, nb);
    }
  }
  ++stats_.solves;
}

SolveReport SlidingWindowSmoother::Solve() {
  const auto t_start = std::chrono::steady_clock::now();
  const int before = stats_.marginalized_epochs;
  MarginalizeFront();
  const double t_marg = Seconds(t_start);
  SolveReport r =
      SolveWindow(options_.max_iterations_per_solve,
                  options_.covariance && (fix_since_solve_ || !options_.covariance_on_fixes_only));
  r.marginalize_time_s = t_marg;
  r.marginalized_epochs = stats_.marginalized_epochs - before;
  fix_since_solve_ = false;
  if (!epochs_.empty()) last_solve_t_ = epochs_.back().t;
  return r;
}

SolveReport SlidingWindowSmoother::Finish() {
  SolveReport r;
  if (finished_) return r;
  stats_.fixes_rejected_outside += static_cast<int>(pending_fixes_.size());
  pending_fixes_.clear();
  stats_.fixes_pending = 0;
  finished_ = true;
  if (epochs_.empty()) return r;
  r = SolveWindow(options_.batch.max_iterations, options_.covariance);
  for (size_t i = 0; i < epochs_.size(); ++i) {
    EmitFinal(epochs_[i], i + 1 < epochs_.size() ? &epochs_[i + 1] : nullptr);
  }
  return r;
}

std::vector<TrajectoryPoint> SlidingWindowSmoother::TakeFinal() {
  std::vector<TrajectoryPoint> out;
  out.swap(final_);
  return out;
}

}  // namespace ofsfuse::graph
