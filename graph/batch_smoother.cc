#include "graph/batch_smoother.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <sstream>
#include <limits>
#include <stdexcept>

#include <Eigen/Dense>

#include "core/error.h"
#include "graph/factor_graph.h"
#include "graph/graph_builder.h"
#include "solver/ceres_adapter.h"
#include "solver/sparse_lm.h"

namespace ofsfuse::graph {

namespace {

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

void ValidateInputs(const Rig& rig, const OfsLog& log) {
  if (rig.sensors.empty()) throw InputError("rig has no sensors");
  if (log.epochs.empty()) throw InputError("OFS log has no epochs");
  const size_t n = rig.sensors.size();
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    if (log.epochs[k].readings.size() != n) {
      throw InputError("OFS epoch " + std::to_string(k) + " has " +
                       std::to_string(log.epochs[k].readings.size()) + " sensors, the rig " +
                       std::to_string(n));
    }
    if (!std::isfinite(log.epochs[k].t))
      throw InputError("OFS epoch " + std::to_string(k) + ": t is not finite");
  }
}

// The epochs of log whose t is after every earlier kept epoch's (duplicated rows and rows whose
// t goes backwards are left out). Returns the number left out; *first_bad its index in log.
int KeepIncreasing(const OfsLog& log, OfsLog* out, int* first_bad) {
  out->num_sensors = log.num_sensors;
  out->has_squal = log.has_squal;
  out->epochs.clear();
  out->epochs.reserve(log.epochs.size());
  int dropped = 0;
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    if (!out->epochs.empty() && !(log.epochs[k].t > out->epochs.back().t)) {
      if (dropped++ == 0) *first_bad = static_cast<int>(k);
      continue;
    }
    out->epochs.push_back(log.epochs[k]);
  }
  return dropped;
}

// The whole log in one store, with the ids the later steps need.
struct BatchGraph {
  FactorGraph g{false};  // no adjacency: the batch never marginalizes
  std::vector<double> t;               // epoch times
  std::vector<StateId> pose;           // per epoch
  std::vector<BiasNodeIds> nodes;      // per bias node (empty for BiasModel::kNone)
  std::vector<FactorId> camera;        // camera factors (tag: the fix's index), in fix order
  std::vector<StateId> order;          // elimination order: poses in time, each bias node
                                       // right after the last epoch that reads it
  double bias_dt_s = 0.0;
  int node_of(double tk) const {
    return std::min(BiasNodeIndex(tk, t.front(), bias_dt_s), static_cast<int>(nodes.size()) - 1);
  }
};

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
  if (o.bias_model != BiasModel::kNone) {
    const int n_nodes = BiasNodeIndex(t_last, t_first, o.bias_dt_s) + 1;
    for (int j = 0; j < n_nodes; ++j) {
      bg->nodes.push_back(builder.AddBiasNode(&g, BiasNodeTime(j, t_first, o.bias_dt_s),
                                              j > 0 ? &bg->nodes[j - 1] : nullptr));
    }
  }

  // OFS count factors: epoch k's reading covers (t_k-1, t_k]; epoch 0's is ignored.
  ReadingTally tally;
  for (int k = 1; k < n_epochs; ++k) {
    const BiasNodeIds* node = bg->nodes.empty() ? nullptr : &bg->nodes[bg->node_of(t[k])];
    builder.AddReadings(&g, log.epochs[k], t[k] - t[k - 1], bg->pose[k - 1], bg->pose[k], node,
                        &tally);
  }
  result->readings_used = tally.used;
  result->readings_empty = tally.empty;
  result->readings_squal = tally.squal;
  result->readings_saturated = tally.saturated;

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
    const FixPlacement where = PlaceFix(n_epochs, [&t](int i) { return t[i]; }, fix.t);
    const StateId b = where.interpolated ? bg->pose[where.k + 1] : -1;
    bg->camera.push_back(builder.AddFix(&g, fix, where, bg->pose[where.k], b, static_cast<int>(f),
                                        "camera fix " + std::to_string(f)));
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

  for (int k = 0; k + 2 < n_epochs; ++k) {
    builder.AddMotion(&g, bg->pose[k], bg->pose[k + 1], bg->pose[k + 2], t[k + 1] - t[k],
                      t[k + 2] - t[k + 1]);
  }
  builder.AddPosePrior(&g, bg->pose[0],
                       FirstPosePrior(o, Eigen::Map<const Eigen::Vector3d>(g.value(bg->pose[0]))));

  // Elimination order.
  bg->order.reserve(g.num_live_states());
  int next_node = 0;  // first bias node not yet placed
  const int n_nodes = static_cast<int>(bg->nodes.size());
  for (int k = 0; k < n_epochs; ++k) {
    bg->order.push_back(bg->pose[k]);
    const int last_node_used = k + 1 < n_epochs ? bg->node_of(t[k + 1]) - 1 : n_nodes - 1;
    for (; next_node <= last_node_used && next_node < n_nodes; ++next_node) {
      for (const auto* v : {&bg->nodes[next_node].b, &bg->nodes[next_node].s}) {
        bg->order.insert(bg->order.end(), v->begin(), v->end());
      }
    }
  }
}

// Step 2, solve: the live factors of the store by the chosen solver, from the current values.
void SolveStore(BatchGraph* bg, const BatchSmootherOptions& o, bool first, SolverStats* stats) {
  const auto t_start = std::chrono::steady_clock::now();
  solver::Problem problem = bg->g.ToProblem(bg->order, bg->g.LiveFactors());
  solver::SparseLmSummary s;
  if (o.solver == SolverType::kSparseLm) {
    solver::SparseLmOptions lm;
    lm.max_iterations = o.max_iterations;
    lm.function_tolerance = o.function_tolerance;
    lm.progress = o.progress;
    lm.progress_prefix = "smooth";
    s = solver::SparseLm(problem).Solve(lm);
  } else {
    solver::CeresOptions co;
    co.max_iterations = o.max_iterations;
    co.function_tolerance = o.function_tolerance;
    co.num_threads = o.num_threads;
    co.progress = o.progress;
    co.progress_prefix = "smooth";
    s = solver::SolveWithCeres(problem, co);
  }
  stats->iterations += s.iterations;
  stats->solve_time_s += Seconds(t_start);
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
  if (!f.cost->Evaluate(params.data(), r.data(), nullptr)) return std::numeric_limits<double>::infinity();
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

// Step 4, residual statistics per factor type (robust loss not applied; gated camera factors
// included).
void FactorStatistics(const BatchGraph& bg, const Rig& rig, const BatchSmootherOptions& o,
                      BatchSmootherResult* result) {
  const FactorGraph& g = bg.g;
  const int n_sensors = static_cast<int>(rig.sensors.size());
  std::vector<FactorStats> per_sensor(n_sensors);
  for (int i = 0; i < n_sensors; ++i) {
    per_sensor[i].type = "ofs/" + (rig.sensors[i].name.empty() ? std::to_string(i)
                                                                 : rig.sensors[i].name);
    per_sensor[i].dof = 2;
  }
  const std::array<FactorKind, 5> others{FactorKind::kCamera, FactorKind::kMotion,
                                         FactorKind::kPosePrior, FactorKind::kBiasRandomWalk,
                                         FactorKind::kBiasPrior};
  std::array<FactorStats, 5> other;
  const std::array<int, 5> dof{3, 3, 3, 2, 2};
  for (size_t k = 0; k < others.size(); ++k) {
    other[k].type = ToString(others[k]);
    other[k].dof = dof[k];
  }
  auto add = [](FactorStats* st, double chi2, double outlier_scale) {
    ++st->count;
    st->chi2 += chi2;
    if (outlier_scale > 0.0 && chi2 > outlier_scale * outlier_scale) ++st->outliers;
  };
  for (FactorId id = 0; id < g.next_factor_id(); ++id) {
    const FactorGraph::Factor& f = g.factor(id);
    const bool gated = f.kind == FactorKind::kCamera && !f.alive;
    if (!f.alive && !gated) continue;
    const double chi2 = Chi2(g, id);
    if (f.kind == FactorKind::kOfs) {
      add(&per_sensor[f.tag], chi2, o.ofs_loss_scale);
      continue;
    }
    for (size_t k = 0; k < others.size(); ++k) {
      if (f.kind == others[k]) add(&other[k], chi2, k == 0 ? o.camera_loss_scale : -1.0);
    }
  }
  FactorStats ofs_all;
  ofs_all.type = "ofs";
  ofs_all.dof = 2;
  for (FactorStats& st : per_sensor) {
    st.chi2_per_dof = st.count > 0 ? st.chi2 / (st.count * st.dof) : 0.0;
    ofs_all.count += st.count;
    ofs_all.chi2 += st.chi2;
    ofs_all.outliers += st.outliers;
  }
  ofs_all.chi2_per_dof = ofs_all.count > 0 ? ofs_all.chi2 / (2.0 * ofs_all.count) : 0.0;
  result->factors.push_back(ofs_all);
  for (const FactorStats& st : per_sensor) result->factors.push_back(st);
  for (FactorStats& st : other) {
    if (st.count == 0) continue;
    st.chi2_per_dof = st.chi2 / (st.count * st.dof);
    result->factors.push_back(st);
  }
  result->ofs_outliers = ofs_all.outliers;
  result->camera_outliers = other[0].outliers;
}

// Step 5, diagnostics: the camera residuals' chi2 (all fixes a little off), the camera clock
// lag, the longest interval without a fix, epochs without any reading.
void Diagnostics(const BatchGraph& bg, const Rig& rig, const OfsLog& log,
                 const std::vector<CameraFix>& fixes, const GraphBuilder& builder,
                 BatchSmootherResult* result) {
  const BatchSmootherOptions& o = builder.options();
  const FactorGraph& g = bg.g;
  const std::vector<double>& t = bg.t;
  const int n_epochs = static_cast<int>(t.size());
  const double t_first = t.front(), t_last = t.back();
  // Fixes that disagree with the OFS motion more than their covariance allows, all of them a
  // little (not a few gross outliers): a camera clock offset, wrong camera sigmas or a wrong
  // rig. chi2/dof of the inliers; at 1 Hz on the simulator's runs it is 0.3-0.6.
  std::vector<int> used;  // indices of the fixes in use
  {
    double chi2 = 0.0;
    for (FactorId id : bg.camera) {
      if (!g.alive(id)) continue;
      chi2 += Chi2(g, id);
      used.push_back(g.factor(id).tag);
    }
    const int n = static_cast<int>(used.size());
    result->camera_chi2_per_dof = n > 0 ? chi2 / (3.0 * n) : 0.0;
    if (n >= 10 && result->camera_chi2_per_dof > o.camera_chi2_warn) {
      std::ostringstream w;
      w.precision(3);
      w << "camera residuals chi2/dof " << result->camera_chi2_per_dof << " over " << n
        << " fixes (> " << o.camera_chi2_warn
        << "): the fixes disagree with the OFS motion; check the camera clock offset "
           "(frames.csv t), the camera sigmas and the rig";
      result->warnings.push_back(w.str());
    }
  }
  // Camera clock offset: a fix stamped delta late shows the pose of t - delta, so its residual
  // e = z - p(t) ~ -v_G(t) delta. Weighted least squares of e on -v over the fixes used, with
  // the fixes' information: delta and its sd. After the solve the trajectory has partly
  // followed the fixes, so |delta| is an underestimate; the sd tells whether it is significant.
  double num = 0.0, den = 0.0;
  std::vector<double> used_t;
  for (int f : used) {
    const CameraFix& fix = fixes[f];
    used_t.push_back(fix.t);
    if (n_epochs < 2) continue;
    FixPlacement w = PlaceFix(n_epochs, [&t](int i) { return t[i]; }, fix.t);
    const int k = std::min(w.k, n_epochs - 2);
    const double dt = t[k + 1] - t[k];
    const double sk = std::clamp((fix.t - t[k]) / dt, 0.0, 1.0);
    const SE2d a = SE2d::FromArray(g.value(bg.pose[k])), c = SE2d::FromArray(g.value(bg.pose[k + 1]));
    const SE2d p = Interpolate(a, c, sk);
    const Eigen::Vector3d v((c.x() - a.x()) / dt, (c.y() - a.y()) / dt,
                            WrapAngle(c.yaw() - a.yaw()) / dt);
    const Eigen::Vector3d e(fix.T_GB.x() - p.x(), fix.T_GB.y() - p.y(),
                            WrapAngle(fix.T_GB.yaw() - p.yaw()));
    const Eigen::Matrix3d W = CameraFixCovariance(rig, fix).inverse();
    num += -v.dot(W * e);
    den += v.dot(W * v);
  }
  if (den > 0.0 && used.size() >= 10) {
    result->camera_time_offset_s = num / den;
    result->camera_time_offset_sd_s = 1.0 / std::sqrt(den);
    const double z = std::abs(result->camera_time_offset_s) / result->camera_time_offset_sd_s;
    if (z > o.camera_offset_warn_sigma) {
      std::ostringstream w;
      w.precision(3);
      w << "camera fixes lag the OFS motion by " << 1e3 * result->camera_time_offset_s
        << " ms (sd " << 1e3 * result->camera_time_offset_sd_s << " ms, " << z
        << " sigma; an underestimate): check the camera clock offset (frames.csv t)";
      result->warnings.push_back(w.str());
    }
  }
  std::sort(used_t.begin(), used_t.end());
  double max_gap = 0.0, gap_from = t_first, prev = t_first;
  for (double tf : used_t) {
    if (tf - prev > max_gap) {
      max_gap = tf - prev;
      gap_from = prev;
    }
    prev = tf;
  }
  if (t_last - prev > max_gap) {
    max_gap = t_last - prev;
    gap_from = prev;
  }
  result->max_fix_gap_s = max_gap;
  if (used_t.size() >= 2) {
    std::vector<double> gaps;
    for (size_t j = 1; j < used_t.size(); ++j) gaps.push_back(used_t[j] - used_t[j - 1]);
    std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
    const double median = gaps[gaps.size() / 2];
    if (max_gap > 5.0 * median && max_gap > 2.0) {
      std::ostringstream w;
      w.precision(4);
      w << "no camera fix for " << max_gap << " s (t " << gap_from << " to "
        << gap_from + max_gap << "; median interval " << median
        << " s): the pose there is dead reckoning with the estimated biases";
      result->warnings.push_back(w.str());
    }
  }
  // OFS gaps: epochs where no sensor reading entered the graph (the motion model and the fixes
  // carry the pose there).
  double gap_s = 0.0;
  for (int k = 1; k < n_epochs; ++k) {
    bool has = false;
    for (const OfsReading& r : log.epochs[k].readings) has = has || IsUsed(ClassifyReading(r, builder.rules()));
    if (has) continue;
    ++result->epochs_no_reading;
    gap_s += t[k] - t[k - 1];
  }
  if (result->epochs_no_reading > 0) {
    std::ostringstream w;
    w.precision(3);
    w << result->epochs_no_reading << " OFS epochs (" << gap_s
      << " s) without any usable reading: the pose there comes from the motion model and "
         "the camera fixes only";
    result->warnings.push_back(w.str());
  }
}

// Step 6, marginal covariance of every state in the elimination order (see
// BatchSmootherOptions::covariance); empty when it failed.
std::vector<Eigen::MatrixXd> Covariance(BatchGraph* bg, const BatchSmootherOptions& o,
                                        BatchSmootherResult* result) {
  const auto t_start = std::chrono::steady_clock::now();
  solver::Problem problem = bg->g.ToProblem(bg->order, bg->g.LiveFactors());
  std::vector<Eigen::MatrixXd> cov;
  result->covariance_ok = o.covariance_use_ceres
                              ? solver::CeresCovariance(problem, o.num_threads, &cov)
                              : solver::SparseLm(problem).Marginals(&cov);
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
  // Covariance of each state by id (cov follows bg.order).
  std::map<StateId, const Eigen::MatrixXd*> cov_of;
  for (size_t i = 0; i < cov.size(); ++i) cov_of[bg.order[i]] = &cov[i];
  Trajectory& traj = result->trajectory;
  traj.has_vel = true;
  traj.has_cov = result->covariance_ok;
  traj.points.resize(n_epochs);
  std::vector<Eigen::Vector3d> interval_vel(std::max(0, n_epochs - 1));
  for (int k = 0; k + 1 < n_epochs; ++k) {
    interval_vel[k] = IntervalVelocity(SE2d::FromArray(g.value(bg.pose[k])),
                                       SE2d::FromArray(g.value(bg.pose[k + 1])),
                                       bg.t[k + 1] - bg.t[k]);
  }
  for (int k = 0; k < n_epochs; ++k) {
    TrajectoryPoint& p = traj.points[k];
    p.t = bg.t[k];
    p.T_GB = SE2d::FromArray(g.value(bg.pose[k]));
    if (result->covariance_ok) p.cov = *cov_of.at(bg.pose[k]);
    // Constant body twist per interval: the body velocity at an epoch is the mean of the two
    // intervals it joins (one at the ends).
    if (n_epochs > 1) {
      if (k == 0) {
        p.vel_B = interval_vel.front();
      } else if (k == n_epochs - 1) {
        p.vel_B = interval_vel.back();
      } else {
        p.vel_B = 0.5 * (interval_vel[k - 1] + interval_vel[k]);
      }
    }
  }
  const int n_sensors =
      bg.nodes.empty() ? 0 : static_cast<int>(std::max(bg.nodes[0].b.size(), bg.nodes[0].s.size()));
  for (size_t j = 0; j < bg.nodes.size(); ++j) {
    const BiasNodeIds& node = bg.nodes[j];
    for (int i = 0; i < n_sensors; ++i) {
      BiasSample bs;
      bs.t = BiasNodeTime(static_cast<int>(j), bg.t.front(), o.bias_dt_s);
      bs.sensor = i;
      bs.has_sd = result->covariance_ok;
      if (!node.b.empty()) {
        bs.has_additive = true;
        bs.b = Eigen::Map<const Eigen::Vector2d>(g.value(node.b[i]));
        if (bs.has_sd) bs.sd.head<2>() = cov_of.at(node.b[i])->diagonal().cwiseMax(0.0).cwiseSqrt();
      }
      if (!node.s.empty()) {
        bs.has_scale = true;
        bs.s = Eigen::Map<const Eigen::Vector2d>(g.value(node.s[i]));
        if (bs.has_sd) bs.sd.tail<2>() = cov_of.at(node.s[i])->diagonal().cwiseMax(0.0).cwiseSqrt();
      }
      result->bias.push_back(bs);
    }
  }
}

}  // namespace

std::vector<SE2d> DeadReckoningGuess(const Rig& rig, const OfsLog& log,
                                     const std::vector<CameraFix>& fixes,
                                     const std::optional<Eigen::Vector3d>& initial_pose_GB) {
  const int n_epochs = static_cast<int>(log.epochs.size());
  const int n_sensors = static_cast<int>(rig.sensors.size());
  std::vector<SE2d> dr(n_epochs);
  if (n_epochs == 0) return dr;
  const Eigen::MatrixXd A = ThesisA(rig);
  std::map<unsigned long long, Eigen::MatrixXd> pinv_by_mask;
  Eigen::Vector3d vel = Eigen::Vector3d::Zero();
  for (int k = 1; k < n_epochs; ++k) {
    const OfsEpoch& e = log.epochs[k];
    const double dt = e.t - log.epochs[k - 1].t;
    unsigned long long mask = 0;
    int n_valid = 0;
    for (int i = 0; i < n_sensors; ++i) {
      if (e.readings[i].valid) {
        mask |= 1ull << i;
        ++n_valid;
      }
    }
    Eigen::Vector3d xi = vel * dt;
    if (n_valid >= 2) {
      auto it = pinv_by_mask.find(mask);
      if (it == pinv_by_mask.end()) {
        Eigen::MatrixXd A_v(2 * n_valid, 3);
        for (int i = 0, r = 0; i < n_sensors; ++i) {
          if (mask & (1ull << i)) A_v.middleRows<2>(2 * r++) = A.middleRows<2>(2 * i);
        }
        it = pinv_by_mask.emplace(mask, A_v.completeOrthogonalDecomposition().pseudoInverse())
                 .first;
      }
      Eigen::VectorXd z(2 * n_valid);
      for (int i = 0, r = 0; i < n_sensors; ++i) {
        if (mask & (1ull << i)) z.segment<2>(2 * r++) << e.readings[i].dx, e.readings[i].dy;
      }
      xi = it->second * z;
      vel = xi / dt;
    }
    dr[k] = dr[k - 1] * SE2d::Exp(xi);
  }

  // Anchors: (time, pose). The dead-reckoned pose at an anchor time is interpolated along the
  // constant twist of its interval.
  std::vector<std::pair<double, SE2d>> anchors;
  const double t0 = log.epochs.front().t, t1 = log.epochs.back().t;
  if (initial_pose_GB) {
    anchors.emplace_back(t0, SE2d((*initial_pose_GB)(0), (*initial_pose_GB)(1),
                                  (*initial_pose_GB)(2)));
  }
  for (const CameraFix& f : fixes) {
    if (f.t >= t0 && f.t <= t1) anchors.emplace_back(f.t, f.T_GB);
  }
  std::stable_sort(anchors.begin(), anchors.end(),
                   [](const auto& a, const auto& b) { return a.first < b.first; });
  if (anchors.empty()) return dr;

  std::vector<double> t(n_epochs);
  for (int k = 0; k < n_epochs; ++k) t[k] = log.epochs[k].t;
  // Global corrections C_a with C_a * T_dr(t_a) = T_anchor.
  std::vector<SE2d> corr;
  corr.reserve(anchors.size());
  for (const auto& [ta, T_a] : anchors) {
    const FixPlacement w = PlaceFix(n_epochs, [&t](int i) { return t[i]; }, ta);
    const SE2d T_dr_a = w.interpolated ? Interpolate(dr[w.k], dr[w.k + 1], w.s) : dr[w.k];
    corr.push_back(T_a * T_dr_a.Inverse());
  }
  std::vector<SE2d> out(n_epochs);
  size_t a = 0;
  for (int k = 0; k < n_epochs; ++k) {
    while (a + 1 < anchors.size() && anchors[a + 1].first <= t[k]) ++a;
    SE2d C = corr[a];
    if (t[k] > anchors[a].first && a + 1 < anchors.size()) {
      const double alpha = (t[k] - anchors[a].first) / (anchors[a + 1].first - anchors[a].first);
      C = Interpolate(corr[a], corr[a + 1], alpha);
    }
    out[k] = C * dr[k];
  }
  return out;
}

BatchSmoother::BatchSmoother(BatchSmootherOptions options) : options_(std::move(options)) {
  ValidateOptions(options_);
}

BatchSmootherResult BatchSmoother::Solve(const Rig& rig, const OfsLog& log,
                                         const std::vector<CameraFix>& fixes) const {
  ValidateInputs(rig, log);
  bool increasing = true;
  for (size_t k = 1; k < log.epochs.size() && increasing; ++k)
    increasing = log.epochs[k].t > log.epochs[k - 1].t;
  if (increasing) return SolveOrdered(rig, log, fixes);
  // Duplicated rows (a retransmission) and rows whose t goes backwards cannot be placed in the
  // graph: they are left out, counted and reported; the counts of a row left out are lost.
  OfsLog kept;
  int first_bad = 0;
  const int dropped = KeepIncreasing(log, &kept, &first_bad);
  BatchSmootherResult r = SolveOrdered(rig, kept, fixes);
  r.epochs_out_of_order = dropped;
  std::ostringstream w;
  w.precision(17);
  w << dropped << " OFS epochs whose t is not after the previous one (duplicated or backwards) "
    << "left out, the first at row " << first_bad << " (t=" << log.epochs[first_bad].t << ")";
  r.warnings.insert(r.warnings.begin(), w.str());
  return r;
}

BatchSmootherResult BatchSmoother::SolveOrdered(const Rig& rig, const OfsLog& log,
                                                const std::vector<CameraFix>& fixes) const {
  const BatchSmootherOptions& o = options_;
  const auto t_build_start = std::chrono::steady_clock::now();
  BatchSmootherResult result;
  result.epochs = static_cast<int>(log.epochs.size());
  const GraphBuilder builder(rig, o, "smoother");

  // The initial guess integrates the readings the graph uses: saturated readings (when dropped)
  // and dropped low-SQUAL readings are left out of it too. A 2 s burst of saturated readings
  // of one sensor integrated into the guess turned it by 180 deg, and the solve from there
  // ended in a wrong minimum (docs/reliability.md, fault "saturation 2 s").
  bool any_excluded = false;
  for (const OfsEpoch& e : log.epochs) {
    for (const OfsReading& r : e.readings) {
      any_excluded = any_excluded || (r.valid && !IsUsed(ClassifyReading(r, builder.rules())));
    }
  }
  std::vector<SE2d> guess;
  if (any_excluded) {
    OfsLog used = log;
    for (OfsEpoch& e : used.epochs) {
      for (OfsReading& r : e.readings) r.valid = IsUsed(ClassifyReading(r, builder.rules()));
    }
    guess = DeadReckoningGuess(rig, used, fixes, o.initial_pose_GB);
  } else {
    guess = DeadReckoningGuess(rig, log, fixes, o.initial_pose_GB);
  }

  BatchGraph bg;
  Build(builder, log, fixes, guess, &bg, &result);
  result.solver.build_time_s = Seconds(t_build_start);
  SolveStore(&bg, o, true, &result.solver);
  GateCameraFixes(&bg, o, &result);
  if (result.solver.rank_deficient) {
    result.warnings.push_back("solver: " + result.solver.termination);
  }
  FactorStatistics(bg, rig, o, &result);
  Diagnostics(bg, rig, log, fixes, builder, &result);
  std::vector<Eigen::MatrixXd> cov;
  if (o.covariance) cov = Covariance(&bg, o, &result);
  Extract(bg, o, cov, &result);
  return result;
}

std::string FormatSummary(const BatchSmootherResult& r) {
  std::ostringstream s;
  s.precision(4);
  s << "smooth: " << r.epochs << " epochs; " << r.readings_used << " OFS readings used ("
    << r.readings_empty << " empty, " << r.readings_squal << " low SQUAL, "
    << r.readings_saturated << " saturated); " << r.fixes_used << " camera fixes used, "
    << r.fixes_rejected << " rejected (outside the log), " << r.camera_gated
    << " gated (outliers), longest interval without a fix " << r.max_fix_gap_s
    << " s, camera clock lag estimate " << 1e3 * r.camera_time_offset_s << " +- "
    << 1e3 * r.camera_time_offset_sd_s << " ms; " << r.epochs_no_reading
    << " epochs without a reading, "
    << r.epochs_out_of_order << " out of order (left out).\n";
  s << "  factors:";
  for (const FactorStats& f : r.factors) {
    if (f.type.rfind("ofs/", 0) == 0) continue;
    s << " " << f.type << " " << f.count << " (chi2/dof " << f.chi2_per_dof;
    if (f.type == "ofs" || f.type == "camera") s << ", " << f.outliers << " outliers";
    s << ")";
  }
  s << "\n  solver: " << r.solver.iterations << " iterations, " << r.solver.solve_time_s
    << " s, cost " << r.solver.initial_cost << " -> " << r.solver.final_cost << " ("
    << r.solver.termination << ")";
  if (r.covariance_ok) s << "; covariance " << r.solver.covariance_time_s << " s";
  s << "\n  outliers down-weighted by the robust loss: " << r.camera_outliers << " camera, "
    << r.ofs_outliers << " OFS.\n";
  return s.str();
}

}  // namespace ofsfuse::graph
