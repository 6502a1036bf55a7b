#include "graph/batch_steps.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

#include "factors/bias_prior_factor.h"
#include "graph/solver/ceres_adapter.h"
#include "graph/solver/sparse_lm.h"

namespace ofsfuse::graph::batch {

namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

// Step 1, build: poses at the initial guess, bias nodes, every factor of the model.
void Build(const GraphBuilder& builder, const OfsLog& log, const std::vector<CameraFix>& fixes,
           const std::vector<SE2d>& guess, BatchGraph* bg, BatchSmootherResult* result) {
  const BatchSmootherOptions& o = builder.options();
  const int n_epochs = static_cast<int>(log.epochs.size());
  FactorGraph& g = bg->g;
  bg->bias_dt_s = o.bias_dt_s;
  bg->t.resize(n_epochs);
  for (int k = 0; k < n_epochs; ++k) bg->t[k] = log.epochs[k].t;
  const std::vector<double>& t = bg->t;
  const double t_first = t.front(), t_last = t.back();
  bg->pose.reserve(n_epochs);
  for (int k = 0; k < n_epochs; ++k) {
    double x[3];
    guess[k].ToArray(x);
    bg->pose.push_back(g.AddState(StateKind::kPose, x, t[k]));
  }
  // The relative SQUAL rule's level of each sensor at each epoch (core/reading_use.h).
  const size_t n_sq = log.epochs.empty() ? 0 : log.epochs.front().readings.size();
  const std::vector<int> squal_levels = SqualLevels(log.epochs, n_sq, builder.rules());
  auto level_at = [&](int k) -> const int* {
    return squal_levels.empty() ? nullptr : squal_levels.data() + k * n_sq;
  };
  if (o.bias_model != BiasModel::kNone) {
    // One node per slot that an epoch reads (slot 0 always): none across a time gap, where
    // the random walk between the nodes either side spans the gap.
    for (int k = 0; k < n_epochs; ++k) {
      const int64_t j = BiasNodeIndex(t[k], t_first, o.bias_dt_s);
      if (bg->node_index.empty() || bg->node_index.back() < j) bg->node_index.push_back(j);
    }
    const int n_nodes = static_cast<int>(bg->node_index.size());
    const int n_sensors = static_cast<int>(log.epochs.front().readings.size());
    // Distance per node per sensor (the scale random walk per distance).
    std::vector<std::vector<double>> travelled(n_nodes, std::vector<double>(n_sensors, 0.0));
    if (o.bias_rw_sigma_scale_per_m > 0.0) {
      for (int k = 1; k < n_epochs; ++k) {
        std::vector<double>& d = travelled[bg->node_of(t[k])];
        for (int i = 0; i < n_sensors; ++i) {
          d[i] += builder.ReadingDistance(log.epochs[k].readings[i], i, t[k] - t[k - 1],
                                          SqualLevelAt(squal_levels, k, i, n_sq));
        }
      }
    }
    for (int p = 0; p < n_nodes; ++p) {
      const int64_t j = bg->node_index[p];
      const BiasNodeIds* prev = p > 0 ? &bg->nodes[p - 1] : nullptr;
      const bool adjacent = p > 0 && j == bg->node_index[p - 1] + 1;
      const double rw_dt = p > 0 && !adjacent ? (j - bg->node_index[p - 1]) * o.bias_dt_s : 0.0;
      bg->nodes.push_back(builder.AddBiasNode(&g, BiasNodeTime(j, t_first, o.bias_dt_s), prev,
                                              rw_dt, p > 0 ? &travelled[p - 1] : nullptr));
    }
  }
  (void)t_last;

  // OFS count factors: epoch k's reading covers (t_k-1, t_k]; epoch 0's is ignored.
  ReadingTally tally;
  std::vector<int> used(n_epochs, 0);  // readings used on the interval ending at epoch k
  // count_noise quantised: the remainder states of each epoch (in the order after its pose).
  RemainderChain chain;
  std::vector<std::vector<StateId>> remainders(builder.quantised() ? n_epochs : 0);
  for (int k = 1; k < n_epochs; ++k) {
    const BiasNodeIds* node = bg->nodes.empty() ? nullptr : &bg->nodes[bg->node_of(t[k])];
    const int before = tally.used;
    if (bg->rig.empty()) {
      builder.AddEpochReadings(&g, log.epochs[k], t[k] - t[k - 1], bg->pose[k - 1], bg->pose[k],
                               node, &tally, &chain, level_at(k));
    } else {
      builder.AddRigReadings(&g, log.epochs[k], t[k] - t[k - 1], bg->pose[k - 1], bg->pose[k],
                             node, bg->rig, &tally, level_at(k));
    }
    for (const RemainderChain::Created& c : chain.created) {
      remainders[c.at_start ? k - 1 : k].push_back(c.id);
    }
    chain.created.clear();
    used[k] = tally.used - before;
  }
  result->readings_used = tally.used;
  result->readings_empty = tally.empty;
  result->readings_squal = tally.squal;
  result->readings_saturated = tally.saturated;
  result->readings_across_gap = tally.across_gap;
  result->readings_out_of_range = tally.out_of_range;
  // Time gaps: the interval's readings are left out (above); the motion factor across it is
  // weak by its own dt, so the fixes after the gap decide where the robot went.
  {
    int gaps = 0;
    double longest = 0.0;
    for (int k = 1; k < n_epochs; ++k) {
      if (t[k] - t[k - 1] > builder.rig().limits.max_gap_s) {
        ++gaps;
        longest = std::max(longest, t[k] - t[k - 1]);
      }
    }
    result->time_gaps = gaps;
    if (gaps > 0) {
      std::ostringstream w;
      w.precision(6);
      w << gaps << " time gap(s) in the OFS log longer than max_gap_s="
        << builder.rig().limits.max_gap_s << " s (longest " << longest
        << " s): their readings left out, the pose across a gap comes from the camera fixes";
      result->warnings.push_back(w.str());
    }
  }
  if (tally.out_of_range > 0) {
    result->warnings.push_back(std::to_string(tally.out_of_range) +
                               " OFS readings beyond the sensor's range (rig max_count, "
                               "limits.max_speed_m_s) left out");
  }

  // Camera factors.
  int warned = 0;
  constexpr int kMaxWarnings = 10;
  for (size_t f = 0; f < fixes.size(); ++f) {
    const CameraFix& fix = fixes[f];
    if (!(fix.t >= t_first && fix.t <= t_last)) {
      ++result->fixes_rejected;
      if (warned++ < kMaxWarnings) {
        std::ostringstream w;
        w.precision(17);
        w << "camera fix " << f << " at t=" << fix.t << " is outside the OFS log [" << t_first
          << ", " << t_last << "]: rejected";
        result->warnings.push_back(w.str());
      }
      continue;
    }
    const std::string name = "camera fix " + std::to_string(f);
    if (o.estimate_time_offset && n_epochs >= 2) {
      if (bg->td < 0) bg->td = builder.AddTimeOffset(&g);
      const FixPlacement w = PlaceFixInInterval(
          n_epochs, [&t](int i) { return t[i]; }, fix.t + bg->time_offset());
      bg->camera.push_back(builder.AddFixWithOffset(&g, fix, t[w.k], t[w.k + 1], bg->pose[w.k],
                                                    bg->pose[w.k + 1], bg->td,
                                                    static_cast<int>(f), name));
    } else {
      const FixPlacement where = PlaceFix(
          n_epochs, [&t](int i) { return t[i]; }, fix.t);
      const StateId b = where.interpolated ? bg->pose[where.k + 1] : -1;
      bg->camera.push_back(
          builder.AddFix(&g, fix, where, bg->pose[where.k], b, static_cast<int>(f), name));
    }
    ++result->fixes_used;
  }
  // Time order (the camera gate compares each fix with its neighbours in time).
  std::stable_sort(bg->camera.begin(), bg->camera.end(), [&](FactorId a, FactorId b) {
    return fixes[g.factor(a).tag].t < fixes[g.factor(b).tag].t;
  });
  if (result->fixes_rejected > kMaxWarnings) {
    result->warnings.push_back(std::to_string(result->fixes_rejected - kMaxWarnings) +
                               " more camera fixes outside the OFS log rejected");
  }

  for (int k = 1; k < n_epochs; ++k) {
    if (builder.IsGap(t[k] - t[k - 1])) builder.AddGap(&g, bg->pose[k - 1], bg->pose[k]);
  }
  for (int k = 0; k + 2 < n_epochs; ++k) {
    builder.AddMotion(&g, bg->pose[k], bg->pose[k + 1], bg->pose[k + 2], t[k + 1] - t[k],
                      t[k + 2] - t[k + 1], used[k + 1], used[k + 2]);
  }
  builder.AddPosePrior(&g, bg->pose[0],
                       FirstPosePrior(o, Eigen::Map<const Eigen::Vector3d>(g.value(bg->pose[0]))));

  // Elimination order.
  bg->order.reserve(g.num_live_states());
  int next_node = 0;  // first bias node not yet placed
  const int n_nodes = static_cast<int>(bg->nodes.size());
  for (int k = 0; k < n_epochs; ++k) {
    bg->order.push_back(bg->pose[k]);
    if (!remainders.empty()) {
      bg->order.insert(bg->order.end(), remainders[k].begin(), remainders[k].end());
    }
    const int last_node_used = k + 1 < n_epochs ? bg->node_of(t[k + 1]) - 1 : n_nodes - 1;
    for (; next_node <= last_node_used && next_node < n_nodes; ++next_node) {
      for (const auto* v :
           {&bg->nodes[next_node].b, &bg->nodes[next_node].s, &bg->nodes[next_node].k}) {
        bg->order.insert(bg->order.end(), v->begin(), v->end());
      }
    }
  }
  // A rig state touches every reading of its sensor: after the band, as the offset.
  bg->order.insert(bg->order.end(), bg->rig.begin(), bg->rig.end());
  // The offset touches every fix: last, so it adds one row to L and no fill in the band.
  if (bg->td >= 0) bg->order.push_back(bg->td);
}

bool ReplaceOffsetFixes(BatchGraph* bg, const GraphBuilder& builder,
                        const std::vector<CameraFix>& fixes) {
  if (bg->td < 0) return false;
  FactorGraph& g = bg->g;
  const std::vector<double>& t = bg->t;
  const int n_epochs = static_cast<int>(t.size());
  const double td = bg->time_offset();
  bool moved = false;
  for (FactorId& id : bg->camera) {
    const int f = g.factor(id).tag;
    const FixPlacement w = PlaceFixInInterval(
        n_epochs, [&t](int i) { return t[i]; }, fixes[f].t + td);
    if (g.factor(id).states[0] == bg->pose[w.k]) continue;
    const bool alive = g.alive(id);
    const FactorId moved_to =
        builder.AddFixWithOffset(&g, fixes[f], t[w.k], t[w.k + 1], bg->pose[w.k],
                                 bg->pose[w.k + 1], bg->td, f, "camera fix " + std::to_string(f));
    if (alive) g.RemoveFactor(id);
    if (!alive) g.RemoveFactor(moved_to);
    id = moved_to;
    moved = true;
  }
  return moved;
}

void SolveWithTimeOffset(BatchGraph* bg, const GraphBuilder& builder,
                         const std::vector<CameraFix>& fixes, bool first, SolverStats* stats) {
  SolveStore(bg, builder.options(), first, stats);
  for (int round = 0; round < 5 && stats->usable && ReplaceOffsetFixes(bg, builder, fixes);
       ++round) {
    SolveStore(bg, builder.options(), false, stats);
  }
}

// Step 2, solve: the live factors of the store by the chosen solver, from the current values.
void SolveStore(BatchGraph* bg, const BatchSmootherOptions& o, bool first, SolverStats* stats) {
  const auto t_start = std::chrono::steady_clock::now();
  bg->last_lm.reset();
  bg->last_problem =
      std::make_unique<solver::Problem>(bg->g.ToProblem(bg->order, bg->g.LiveFactors()));
  const solver::Problem& problem = *bg->last_problem;
  solver::SparseLmSummary s;
  if (o.solver == SolverType::kSparseLm) {
    solver::SparseLmOptions lm;
    lm.max_iterations = o.max_iterations;
    lm.function_tolerance = o.function_tolerance;
    lm.progress = o.progress;
    lm.progress_prefix = "smooth";
    bg->last_lm = std::make_unique<solver::SparseLm>(problem);
    s = bg->last_lm->Solve(lm);
    if (bg->td >= 0) bg->td_variance = bg->last_lm->LastScalarVariance();
    if (!o.covariance || o.covariance_use_ceres) bg->last_lm.reset();
  } else {
    solver::CeresOptions co;
    co.max_iterations = o.max_iterations;
    co.function_tolerance = o.function_tolerance;
    co.num_threads = o.num_threads;
    co.progress = o.progress;
    co.progress_prefix = "smooth";
    s = solver::SolveWithCeres(problem, co);
    if (bg->td >= 0) bg->td_variance = solver::SparseLm(problem).LastScalarVariance();
  }
  AddSolverSummary(s, first, stats);
  stats->solve_time_s += Seconds(t_start);
  if (bg->last_lm == nullptr) bg->last_problem.reset();
}

void AddSolverSummary(const solver::SparseLmSummary& s, bool first, SolverStats* stats) {
  stats->iterations += s.iterations;
  if (first) stats->initial_cost = s.initial_cost;
  stats->final_cost = s.final_cost;
  stats->usable = s.usable;
  stats->termination = s.message;
  stats->rank_deficient = s.rank_deficient;
}

// Whitened |r|^2 of one factor at the current values (robust loss not applied).
double Chi2(const FactorGraph& g, FactorId id) {
  const FactorGraph::Factor& f = g.factor(id);
  std::array<const double*, 8> params{};
  for (size_t i = 0; i < f.states.size(); ++i) params[i] = g.value(f.states[i]);
  std::array<double, 8> r{};
  if (!f.cost->Evaluate(params.data(), r.data(), nullptr))
    return std::numeric_limits<double>::infinity();
  double chi2 = 0.0;
  for (int d = 0; d < f.cost->num_residuals(); ++d) chi2 += r[d] * r[d];
  return chi2;
}

// Step 3, camera gate (BatchSmootherOptions::camera_gate_sigma). A robust loss only bounds an
// outlier's pull; a gross outlier at 20-80 sigma still bends the trajectory around it, and the
// good fixes next to it then look bad too. So per round: a fix beyond the gate is left out only
// when it is the worst of its neighbourhood (no neighbouring fix in use, before or after it,
// is worse); then the problem is solved again, and every fix left out earlier that now fits
// (within the gate) is taken back. Up to 8 rounds; never more than half of the fixes out.
std::vector<FactorId> HoldTurnLossForTheGate(BatchGraph* bg, const BatchSmootherOptions& o) {
  constexpr double kHoldSigma = 1e-6;  // s/rad: k stays at 0 to far below its effect
  std::vector<FactorId> holds;
  if (bg->nodes.empty() || bg->nodes[0].k.empty() || !(o.camera_gate_sigma > 0.0)) return holds;
  bool beyond = false;
  for (FactorId id : bg->camera) {
    beyond = beyond || (bg->g.alive(id) &&
                        Chi2(bg->g, id) > o.camera_gate_sigma * o.camera_gate_sigma);
  }
  if (!beyond) return holds;
  for (const BiasNodeIds& node : bg->nodes) {
    for (size_t i = 0; i < node.k.size(); ++i) {
      bg->g.value(node.k[i])[0] = 0.0;
      holds.push_back(bg->g.AddFactor(
          FactorKind::kBiasPrior,
          std::unique_ptr<ceres::CostFunction>(factors::BiasPriorFactor::Create(kHoldSigma, 1)),
          nullptr, {node.k[i]}, static_cast<int>(i)));
    }
  }
  return holds;
}

void ReleaseTurnLoss(BatchGraph* bg, const std::vector<FactorId>& holds) {
  for (FactorId id : holds) bg->g.RemoveFactor(id);
}

void GateCameraFixes(BatchGraph* bg, const BatchSmootherOptions& o, BatchSmootherResult* result) {
  if (!(o.camera_gate_sigma > 0.0)) return;
  const double gate2 = o.camera_gate_sigma * o.camera_gate_sigma;
  FactorGraph& g = bg->g;
  const std::vector<FactorId>& cam = bg->camera;  // in time order
  for (int round = 0; round < 8 && result->solver.usable; ++round) {
    std::vector<double> chi2(cam.size());
    for (size_t c = 0; c < cam.size(); ++c) chi2[c] = Chi2(g, cam[c]);
    std::vector<size_t> out, back;
    size_t n_out = 0;
    for (size_t c = 0; c < cam.size(); ++c) {
      if (!g.alive(cam[c])) {
        ++n_out;
        if (chi2[c] <= gate2) back.push_back(c);
        continue;
      }
      if (chi2[c] <= gate2) continue;
      bool worst = true;
      for (size_t d = c; d-- > 0 && worst;) {  // previous fix in use
        if (!g.alive(cam[d])) continue;
        worst = chi2[d] <= chi2[c];
        break;
      }
      for (size_t d = c + 1; d < cam.size() && worst; ++d) {  // next fix in use
        if (!g.alive(cam[d])) continue;
        worst = chi2[d] < chi2[c];
        break;
      }
      if (worst) out.push_back(c);
    }
    if (2 * (n_out - back.size() + out.size()) > cam.size()) {
      result->warnings.push_back("camera gate: " + std::to_string(out.size()) +
                                 " more fixes beyond the gate (camera_gate_sigma) would leave "
                                 "fewer than half of the fixes: not gated");
      out.clear();
    }
    if (out.empty() && back.empty()) break;
    for (size_t c : out) g.RemoveFactor(cam[c]);
    for (size_t c : back) g.RestoreFactor(cam[c]);
    SolveStore(bg, o, false, &result->solver);
  }
  for (FactorId id : cam) {
    if (!g.alive(id)) result->camera_gated_fixes.push_back(g.factor(id).tag);
  }
  std::sort(result->camera_gated_fixes.begin(), result->camera_gated_fixes.end());
  result->camera_gated = static_cast<int>(result->camera_gated_fixes.size());
  result->fixes_used -= result->camera_gated;
  if (result->camera_gated > 0) {
    std::ostringstream w;
    w << result->camera_gated << " camera fixes beyond " << o.camera_gate_sigma
      << " sigma after the solve left out (outliers):";
    for (size_t k = 0; k < result->camera_gated_fixes.size() && k < 20; ++k)
      w << " " << result->camera_gated_fixes[k];
    if (result->camera_gated > 20) w << " ...";
    result->warnings.push_back(w.str());
  }
}

// Step 6, marginal covariance of every state in the elimination order (see
// BatchSmootherOptions::covariance); empty when it failed.
std::vector<Eigen::MatrixXd> Covariance(BatchGraph* bg, const BatchSmootherOptions& o,
                                        BatchSmootherResult* result) {
  const auto t_start = std::chrono::steady_clock::now();
  std::vector<Eigen::MatrixXd> cov;
  if (bg->last_lm != nullptr) {
    // The solve's own H, at the solution (the gate's last re-solve if it gated).
    result->covariance_ok = bg->last_lm->Marginals(&cov, /*relinearize=*/false);
  } else {
    const solver::Problem problem = bg->g.ToProblem(bg->order, bg->g.LiveFactors());
    result->covariance_ok = o.covariance_use_ceres
                                ? solver::CeresCovariance(problem, o.num_threads, &cov)
                                : solver::SparseLm(problem).Marginals(&cov);
  }
  bg->last_lm.reset();
  bg->last_problem.reset();
  if (!result->covariance_ok) {
    cov.clear();
    result->warnings.push_back(
        "covariance: the Hessian is singular or the computation failed; no covariance");
  }
  result->solver.covariance_time_s = Seconds(t_start);
  return cov;
}

// Step 7, extract: poses, velocities, covariances and bias nodes into the result.
void Extract(const BatchGraph& bg, const BatchSmootherOptions& o,
             const std::vector<Eigen::MatrixXd>& cov, BatchSmootherResult* result) {
  const FactorGraph& g = bg.g;
  const int n_epochs = static_cast<int>(bg.t.size());
  // Covariance of each state by id (cov follows bg.order; the batch's ids are 0..n-1: its
  // store never releases).
  std::vector<const Eigen::MatrixXd*> cov_of(cov.empty() ? 0 : g.next_state_id(), nullptr);
  for (size_t i = 0; i < cov.size(); ++i) cov_of[bg.order[i]] = &cov[i];
  Trajectory& traj = result->trajectory;
  traj.has_vel = true;
  traj.has_cov = result->covariance_ok;
  traj.points.resize(n_epochs);
  std::vector<Eigen::Vector3d> interval_vel(std::max(0, n_epochs - 1));
  for (int k = 0; k + 1 < n_epochs; ++k) {
    interval_vel[k] =
        IntervalVelocity(SE2d::FromArray(g.value(bg.pose[k])),
                         SE2d::FromArray(g.value(bg.pose[k + 1])), bg.t[k + 1] - bg.t[k]);
  }
  for (int k = 0; k < n_epochs; ++k) {
    TrajectoryPoint& p = traj.points[k];
    p.t = bg.t[k];
    p.T_GB = SE2d::FromArray(g.value(bg.pose[k]));
    if (result->covariance_ok) p.cov = *cov_of[bg.pose[k]];
    p.vel_B = EpochVelocity(k > 0 ? &interval_vel[k - 1] : nullptr,
                            k + 1 < n_epochs ? &interval_vel[k] : nullptr);
  }
  const int n_sensors =
      bg.nodes.empty() ? 0 : static_cast<int>(std::max(bg.nodes[0].b.size(), bg.nodes[0].s.size()));
  if (!bg.nodes.empty() && !bg.nodes[0].k.empty()) {
    result->turn_loss.assign(n_sensors, 0.0);
    for (const BiasNodeIds& node : bg.nodes) {
      for (int i = 0; i < n_sensors; ++i) result->turn_loss[i] += g.value(node.k[i])[0];
    }
    for (double& k : result->turn_loss) k /= static_cast<double>(bg.nodes.size());
  }
  for (size_t j = 0; j < bg.nodes.size(); ++j) {
    const BiasNodeIds& node = bg.nodes[j];
    for (int i = 0; i < n_sensors; ++i) {
      BiasSample bs =
          BiasSampleOf(g, node, i, BiasNodeTime(bg.node_index[j], bg.t.front(), o.bias_dt_s));
      bs.has_sd = result->covariance_ok;
      if (bs.has_sd && bs.has_additive) {
        bs.sd.head<2>() = cov_of[node.b[i]]->diagonal().cwiseMax(0.0).cwiseSqrt();
      }
      if (bs.has_sd && bs.has_scale) {
        bs.sd.tail<2>() = cov_of[node.s[i]]->diagonal().cwiseMax(0.0).cwiseSqrt();
      }
      result->bias.push_back(bs);
    }
  }
}

}  // namespace ofsfuse::graph::batch
