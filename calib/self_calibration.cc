#include "calib/self_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>

#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include <fmt/printf.h>
#include "calib/rig_factors.h"
#include "core/error.h"
#include "factors/rig_prior_factor.h"
#include "graph/batch_smoother.h"
#include "graph/batch_steps.h"
#include "graph/graph_builder.h"

namespace ofsfuse::calib {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// A held parameter's prior sigma, natural units: far below any effect on the others.
constexpr double kHeldSigma = 1e-6;

using graph::FactorGraph;
using graph::FactorId;
using graph::FactorKind;
using graph::StateId;

// The rig part of one solve: handedness and [px, py, beta, k] per sensor.
struct RigState {
  std::vector<int> handedness;
  std::vector<Eigen::Vector4d> block;
};

struct SolveOutput {
  double cost = 0.0;
  bool usable = false;
  int fixes_used = 0;
  double chi2 = 0.0;
  int dof = 0;
  Eigen::MatrixXd info_data;  // rig block of the data information, other states marginalised
  std::vector<SE2d> poses;
  std::vector<BiasSample> bias;
  std::string message;
};

// The rig block of the information J^T J of the live factors but the rig priors (each term
// weighted by sqrt(rho'), the solvers' RobustCost), every other state of `order` marginalised:
// H_rr - H_ro H_oo^-1 H_or. The rig states must be in `order`.
Eigen::MatrixXd RigInformation(const FactorGraph& g, const std::vector<StateId>& order,
                               const std::vector<StateId>& rig) {
  std::vector<int> col(g.next_state_id(), -1);
  std::vector<bool> is_rig(g.next_state_id(), false);
  for (StateId id : rig) is_rig[id] = true;
  int n_other = 0;
  for (StateId id : order) {
    if (is_rig[id]) continue;
    col[id] = n_other;
    n_other += graph::StateSize(g.state(id).kind);
  }
  int n = n_other;
  for (StateId id : rig) {
    col[id] = n;
    n += graph::StateSize(g.state(id).kind);
  }
  std::vector<Eigen::Triplet<double>> trip;
  int rows = 0;
  std::vector<const double*> params;
  std::vector<std::vector<double>> jac;
  std::vector<double*> jac_ptr;
  std::vector<double> r;
  for (FactorId id : g.LiveFactors()) {
    const FactorGraph::Factor& f = g.factor(id);
    if (f.kind == FactorKind::kRigPrior) continue;
    if (f.kind == FactorKind::kOfsEpoch) {
      throw std::logic_error("RigInformation: grouped OFS factors (the loss per reading)");
    }
    const int m = f.cost->num_residuals();
    const auto& sizes = f.cost->parameter_block_sizes();
    params.resize(f.states.size());
    jac.resize(f.states.size());
    jac_ptr.resize(f.states.size());
    for (size_t b = 0; b < f.states.size(); ++b) {
      params[b] = g.value(f.states[b]);
      jac[b].assign(static_cast<size_t>(m) * sizes[b], 0.0);
      jac_ptr[b] = jac[b].data();
    }
    r.assign(m, 0.0);
    if (!f.cost->Evaluate(params.data(), r.data(), jac_ptr.data())) continue;
    double sq = 0.0;
    for (double v : r) sq += v * v;
    double w = 1.0;
    solver::RobustCost(f.loss, sq, &w);
    for (size_t b = 0; b < f.states.size(); ++b) {
      const int c0 = col[f.states[b]];
      for (int i = 0; i < m; ++i) {
        for (int j = 0; j < sizes[b]; ++j) {
          const double v = w * jac[b][static_cast<size_t>(i) * sizes[b] + j];
          if (v != 0.0) trip.emplace_back(rows + i, c0 + j, v);
        }
      }
    }
    rows += m;
  }
  Eigen::SparseMatrix<double> J(rows, n);
  J.setFromTriplets(trip.begin(), trip.end());
  const Eigen::SparseMatrix<double> Jo = J.leftCols(n_other);
  const Eigen::MatrixXd Jr = Eigen::MatrixXd(J.rightCols(n - n_other));
  const Eigen::SparseMatrix<double> Hoo = Eigen::SparseMatrix<double>(Jo.transpose() * Jo);
  const Eigen::MatrixXd Hor = Jo.transpose() * Jr;
  const Eigen::MatrixXd Hrr = Jr.transpose() * Jr;
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Hoo);
  if (ldlt.info() != Eigen::Success) return Hrr;  // the others are not determined either
  return Hrr - Hor.transpose() * ldlt.solve(Hor);
}

class Problem {
 public:
  Problem(const Rig& guess, const OfsLog& log, const std::vector<CameraFix>& fixes,
          const SelfCalibrationOptions& o)
      : guess_(guess), log_(log), fixes_(fixes), o_(o) {
    start_ = graph::DeadReckoningGuess(guess, log, fixes, o.smoother.initial_pose_GB);
  }

  // One smoothing with the rig estimated, from the dead-reckoning start and *rig (updated),
  // with the bias states of `model`. held[i]: parameters of sensor i kept at their values in
  // *rig. gate: the smoother's camera gate (off for the handedness trials, whose costs are
  // compared).
  SolveOutput Solve(RigState* rig, const std::vector<std::vector<int>>& held, BiasModel model,
                    bool gate, bool information, int max_iterations = -1) const {
    const int n_sensors = static_cast<int>(guess_.sensors.size());
    graph::BatchSmootherOptions so = o_.smoother;
    so.bias_model = model;
    so.covariance = false;
    so.progress = nullptr;
    if (max_iterations > 0) so.max_iterations = max_iterations;
    if (!gate) so.camera_gate_sigma = 0.0;
    Rig with_handedness = guess_;
    for (int i = 0; i < n_sensors; ++i) {
      with_handedness.sensors[i].handedness = rig->handedness[i];
    }
    const graph::GraphBuilder builder(with_handedness, so, "calibrate-ofs");
    graph::batch::BatchGraph bg;
    for (int i = 0; i < n_sensors; ++i) {
      bg.rig.push_back(bg.g.AddState(graph::StateKind::kRig, rig->block[i].data(), 0.0, i));
    }
    graph::BatchSmootherResult res;
    graph::batch::Build(builder, log_, fixes_, start_, &bg, &res);
    if (res.fixes_used == 0) throw InputError("calibrate-ofs: no camera fix lies within the log");
    for (int i = 0; i < n_sensors; ++i) {
      const OfsSensor& g = guess_.sensors[i];
      Eigen::Vector4d sd(o_.prior_sigma_position_m, o_.prior_sigma_position_m,
                         o_.prior_sigma_mount_rad, o_.prior_sigma_scale_rel * g.scale_m_per_count);
      Eigen::Vector4d mean = ToRigBlock(g);
      for (int j : held[i]) {
        sd(j) = kHeldSigma * NaturalUnits(g)(j);
        mean(j) = rig->block[i](j);
      }
      bg.g.AddFactor(FactorKind::kRigPrior,
                     std::unique_ptr<ceres::CostFunction>(
                         factors::RigPriorFactor::Create(mean, sd)),
                     nullptr, {bg.rig[i]}, i);
    }
    // The smoother's solve steps (graph/batch_smoother.cc SolveOrdered): solve, the turn loss
    // held through the gate, the gate, released.
    namespace batch = graph::batch;
    batch::SolveWithTimeOffset(&bg, builder, fixes_, true, &res.solver);
    const std::vector<FactorId> holds = batch::HoldTurnLossForTheGate(&bg, so);
    if (!holds.empty()) batch::SolveWithTimeOffset(&bg, builder, fixes_, false, &res.solver);
    batch::GateCameraFixes(&bg, so, &res);
    if (!holds.empty()) {
      batch::ReleaseTurnLoss(&bg, holds);
      batch::SolveWithTimeOffset(&bg, builder, fixes_, false, &res.solver);
    }

    SolveOutput out;
    out.cost = res.solver.final_cost;
    out.usable = res.solver.usable;
    out.message = res.solver.termination;
    out.fixes_used = res.fixes_used;
    for (int i = 0; i < n_sensors; ++i) {
      // A held parameter moved by its tight prior's sigma at most: back to its exact value.
      const Eigen::Vector4d held_values = rig->block[i];
      rig->block[i] = Eigen::Map<const Eigen::Vector4d>(bg.g.value(bg.rig[i]));
      for (int j : held[i]) rig->block[i](j) = held_values(j);
      rig->block[i](2) = WrapAngle(rig->block[i](2));
    }
    for (StateId id : bg.pose) out.poses.push_back(SE2d::FromArray(bg.g.value(id)));
    for (size_t j = 0; j < bg.nodes.size(); ++j) {
      for (int i = 0; i < n_sensors; ++i) {
        out.bias.push_back(graph::BiasSampleOf(
            bg.g, bg.nodes[j], i,
            graph::BiasNodeTime(bg.node_index[j], bg.t.front(), so.bias_dt_s)));
      }
    }
    // Whitened residuals (no loss) of every factor but the rig priors, for chi2 / dof.
    int n_res = 0, n_free = 0;
    for (FactorId id : bg.g.LiveFactors()) {
      if (bg.g.factor(id).kind == FactorKind::kRigPrior) continue;
      out.chi2 += graph::batch::Chi2(bg.g, id);
      n_res += bg.g.factor(id).cost->num_residuals();
    }
    for (StateId id : bg.order) n_free += graph::StateSize(bg.g.state(id).kind);
    for (const auto& h : held) n_free -= static_cast<int>(h.size());
    out.dof = n_res - n_free;
    if (information) out.info_data = RigInformation(bg.g, bg.order, bg.rig);
    return out;
  }

  const std::vector<SE2d>& start() const { return start_; }

 private:
  const Rig& guess_;
  const OfsLog& log_;
  const std::vector<CameraFix>& fixes_;
  const SelfCalibrationOptions& o_;
  std::vector<SE2d> start_;  // the dead-reckoning start of every solve
};

// The rows and columns of `m` listed in idx.
Eigen::MatrixXd Sub(const Eigen::MatrixXd& m, const std::vector<int>& idx) {
  const int n = static_cast<int>(idx.size());
  Eigen::MatrixXd s(n, n);
  for (int a = 0; a < n; ++a) {
    for (int b = 0; b < n; ++b) s(a, b) = m(idx[a], idx[b]);
  }
  return s;
}

// Whether a solve that was asked for the rig's information has it: a solve that failed (a guess
// so far off that the problem is not positive definite, e.g. a scale of 0.1 m per count) returns
// before computing it, and reading the empty matrix crashed (SIGSEGV, issue 17).
bool HasRigInformation(const SolveOutput& out, size_t n_sensors) {
  const Eigen::Index n = kRigBlockSize * static_cast<Eigen::Index>(n_sensors);
  return out.usable && out.info_data.rows() == n && out.info_data.cols() == n &&
         out.info_data.allFinite();
}

void ValidateInputs(const Rig& guess, const OfsLog& log) {
  const size_t n_sensors = guess.sensors.size();
  if (static_cast<size_t>(log.num_sensors) != n_sensors) {
    throw InputError("calibrate-ofs: the OFS log has " + std::to_string(log.num_sensors) +
                     " sensors, the rig guess " + std::to_string(n_sensors));
  }
  if (log.epochs.size() < 2) throw InputError("calibrate-ofs: the OFS log has fewer than 2 epochs");
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    if (log.epochs[k].readings.size() != n_sensors || !std::isfinite(log.epochs[k].t) ||
        (k > 0 && !(log.epochs[k].t > log.epochs[k - 1].t))) {
      throw InputError("calibrate-ofs: OFS epoch " + std::to_string(k) +
                       ": wrong sensor count, a non-finite t or a t not after the previous one");
    }
  }
}


bool Has(const std::vector<int>& v, int j) { return std::find(v.begin(), v.end(), j) != v.end(); }

// Identifiability of the parameters not held (info: the rig block of the data information,
// 4 per sensor). The weak ones (indices 4 i + j) are appended to *weak.
Identifiability Identify(const Eigen::MatrixXd& info, const std::vector<std::vector<int>>& held,
                         const Rig& guess, double max_sd, std::vector<int>* weak) {
  std::vector<std::string> names;
  std::vector<int> free;
  std::vector<double> units;
  const char* suffix[] = {".px", ".py", ".mount_angle", ".scale"};
  for (size_t i = 0; i < guess.sensors.size(); ++i) {
    const Eigen::Vector4d u = NaturalUnits(guess.sensors[i]);
    for (int j = 0; j < kRigBlockSize; ++j) {
      if (Has(held[i], j)) continue;
      free.push_back(kRigBlockSize * static_cast<int>(i) + j);
      names.push_back(guess.sensors[i].name + suffix[j]);
      units.push_back(u(j));
    }
  }
  Identifiability id = CheckIdentifiability(
      Sub(info, free), names, Eigen::Map<const Eigen::VectorXd>(units.data(), units.size()),
      max_sd);
  for (int& a : id.weak_params) {
    a = free[a];
    weak->push_back(a);
  }
  return id;
}

// Posterior covariance of the rig given the held parameters: (data + prior information)^-1
// over the free rows and columns, zero for the held ones.
Eigen::MatrixXd Posterior(const Eigen::MatrixXd& info_data, const std::vector<std::vector<int>>& held,
                          const Rig& guess, const SelfCalibrationOptions& o) {
  const int n = kRigBlockSize * static_cast<int>(guess.sensors.size());
  Eigen::MatrixXd info = info_data;
  std::vector<int> post;
  for (size_t i = 0; i < guess.sensors.size(); ++i) {
    const Eigen::Vector4d sd(o.prior_sigma_position_m, o.prior_sigma_position_m,
                             o.prior_sigma_mount_rad,
                             o.prior_sigma_scale_rel * guess.sensors[i].scale_m_per_count);
    for (int j = 0; j < kRigBlockSize; ++j) {
      const int a = kRigBlockSize * static_cast<int>(i) + j;
      info(a, a) += 1.0 / (sd(j) * sd(j));
      if (!Has(held[i], j)) post.push_back(a);
    }
  }
  const Eigen::MatrixXd cov_free = Sub(info, post).inverse();
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(n, n);
  for (size_t a = 0; a < post.size(); ++a) {
    for (size_t b = 0; b < post.size(); ++b) cov(post[a], post[b]) = cov_free(a, b);
  }
  return cov;
}

// The weak parameters back to the guess and held.
void HoldWeak(const std::vector<int>& weak, const Rig& guess, RigState* rig,
              std::vector<std::vector<int>>* held) {
  for (int a : weak) {
    const int i = a / kRigBlockSize, j = a % kRigBlockSize;
    rig->block[i](j) = ToRigBlock(guess.sensors[i])(j);
    if (!Has((*held)[i], j)) (*held)[i].push_back(j);
  }
}

}  // namespace

SelfCalibrationResult SelfCalibrate(const Rig& guess, const OfsLog& log,
                                    const std::vector<CameraFix>& fixes,
                                    const SelfCalibrationOptions& options) {
  ValidateInputs(guess, log);
  graph::ValidateOptions(options.smoother, "calibrate-ofs");
  const int n_sensors = static_cast<int>(guess.sensors.size());
  const BiasModel model = options.smoother.bias_model;
  SelfCalibrationResult result;
  result.rig = guess;
  result.scale_held_by_gauge = HasScale(model);
  const Problem problem(guess, log, fixes, options);

  RigState best;
  for (const OfsSensor& s : guess.sensors) {
    best.block.push_back(ToRigBlock(s));
    best.handedness.push_back(s.handedness);
  }
  // Stage 1, no bias states: the handedness (bias states would take up part of a mirrored
  // axis: a wrong handedness cost only 3 % more with scale states on the 40 s phase-2 runs of
  // tests/calib, orders of magnitude without), the effective scale, identifiability.
  std::vector<std::vector<int>> held(n_sensors);
  SolveOutput best_out = problem.Solve(&best, held, BiasModel::kNone, false, false);
  result.cost_mirrored.assign(n_sensors, 0.0);
  for (int i = 0; i < n_sensors && options.test_handedness; ++i) {
    // Mirrored sensor i from the guess's geometry, the other sensors as fitted so far.
    RigState trial = best;
    trial.handedness[i] = -best.handedness[i];
    trial.block[i] = ToRigBlock(guess.sensors[i]);
    // A few iterations tell a mirrored sensor apart (its cost stays orders of magnitude up).
    const SolveOutput out = problem.Solve(&trial, held, BiasModel::kNone, false, false, 10);
    result.cost_mirrored[i] = out.cost;
    if (out.usable && out.cost * options.handedness_cost_ratio < best_out.cost) {
      result.warnings.push_back(fmt::sprintf(
          "%s: handedness corrected to %s (cost %.6g against %.6g)",
          guess.sensors[i].name.c_str(), trial.handedness[i] > 0 ? "right" : "left", out.cost,
          best_out.cost));
      result.cost_mirrored[i] = best_out.cost;
      best = trial;
      best_out = out;
    }
  }
  best_out = problem.Solve(&best, held, BiasModel::kNone, true, true);
  // No usable solve: the guess is returned unusable (the CLI exits 1, nothing written).
  const auto unusable = [&](const SolveOutput& out) {
    result.warnings.push_back("self-calibration: the solver returned no usable solution" +
                              (out.message.empty() ? std::string() : ": " + out.message));
    result.usable = false;
    return result;
  };
  if (!HasRigInformation(best_out, guess.sensors.size())) return unusable(best_out);
  std::vector<int> weak;
  const Identifiability id1 = Identify(best_out.info_data, held, guess, options.max_sd, &weak);
  HoldWeak(weak, guess, &best, &held);
  const Eigen::MatrixXd cov1 = Posterior(best_out.info_data, held, guess, options);
  // The gauge: the rig scale held at stage 1's effective scale when the bias states carry it.
  if (result.scale_held_by_gauge) {
    for (auto& h : held) {
      if (!Has(h, 3)) h.push_back(3);
    }
  }
  // Stage 2, the bias model's states with the rig; weak parameters held and solved again.
  if (model != BiasModel::kNone || !weak.empty()) {
    best_out = problem.Solve(&best, held, model, true, true);
    if (!HasRigInformation(best_out, guess.sensors.size())) return unusable(best_out);
  }
  const size_t n_weak1 = weak.size();
  result.identifiability = Identify(best_out.info_data, held, guess, options.max_sd, &weak);
  if (weak.size() > n_weak1) {
    HoldWeak(weak, guess, &best, &held);
    best_out = problem.Solve(&best, held, model, true, true);
    if (!HasRigInformation(best_out, guess.sensors.size())) return unusable(best_out);
  }
  if (std::set<int>(weak.begin(), weak.end()).size() == kRigBlockSize * guess.sensors.size()) {
    // Every parameter kept at the guess: nothing was calibrated; writing the guess as a result
    // with exit 0 is what issue 17 item 7 calls a failed self-calibration.
    for (const std::string& w : result.identifiability.warnings) result.warnings.push_back(w);
    result.warnings.push_back("self-calibration: no rig parameter is identifiable from this log");
    result.usable = false;
    return result;
  }
  result.identifiability.weak_params = weak;
  result.identifiability.warnings.insert(result.identifiability.warnings.begin(),
                                         id1.warnings.begin(), id1.warnings.end());
  for (const std::string& w : result.identifiability.warnings) result.warnings.push_back(w);
  if (!best_out.usable) {
    result.warnings.push_back("self-calibration: the solver returned no usable solution: " +
                              best_out.message);
  }
  Eigen::MatrixXd cov = Posterior(best_out.info_data, held, guess, options);

  result.final_cost = best_out.cost;
  result.chi2_per_dof = best_out.dof > 0 ? best_out.chi2 / best_out.dof : kNaN;
  result.fixes_used = best_out.fixes_used;
  for (int i = 0; i < n_sensors; ++i) {
    OfsSensor& s = result.rig.sensors[i];
    FromRigBlock(best.block[i].data(), &s);
    s.handedness = best.handedness[i];
    Eigen::Matrix4d c = cov.block<4, 4>(4 * i, 4 * i);
    const bool scale_weak = Has(weak, 4 * i + 3);
    if (result.scale_held_by_gauge && !scale_weak) c(3, 3) = cov1(4 * i + 3, 4 * i + 3);
    Eigen::Vector4d sd = c.diagonal().cwiseMax(0.0).cwiseSqrt();
    for (int j = 0; j < kRigBlockSize; ++j) {
      if (Has(weak, 4 * i + j)) sd(j) = kNaN;
    }
    result.cov.push_back(c);
    result.sd.push_back(sd);
  }
  result.usable = best_out.usable && std::isfinite(best_out.cost);
  for (const OfsSensor& s : result.rig.sensors) {
    result.usable = result.usable && s.p_B.allFinite() && std::isfinite(s.mount_angle_rad) &&
                    std::isfinite(s.scale_m_per_count) && s.scale_m_per_count > 0.0;
  }
  result.trajectory.points.reserve(log.epochs.size());
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    TrajectoryPoint p;
    p.t = log.epochs[k].t;
    p.T_GB = best_out.poses[k];
    result.trajectory.points.push_back(p);
  }
  result.bias = std::move(best_out.bias);
  return result;
}

}  // namespace ofsfuse::calib
