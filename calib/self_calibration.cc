#include "calib/self_calibration.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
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

  // One smoothing with the rig estimated, from the dead-reckoning start and *rig (updated).
  // held[i]: parameters of sensor i kept at the guess. gate: the smoother's camera gate (off
  // for the handedness trials, whose costs are compared).
  SolveOutput Solve(RigState* rig, const std::vector<std::vector<int>>& held, bool gate,
                    bool information, int max_iterations = -1) const {
    const int n_sensors = static_cast<int>(guess_.sensors.size());
    graph::BatchSmootherOptions so = o_.smoother;
    so.covariance = false;
    so.progress = nullptr;
    if (max_iterations > 0) so.max_iterations = max_iterations;
    if (!gate) so.camera_gate_sigma = 0.0;
    Rig model = guess_;
    for (int i = 0; i < n_sensors; ++i) model.sensors[i].handedness = rig->handedness[i];
    const graph::GraphBuilder builder(model, so, "calibrate-ofs");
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
      for (int j : held[i]) {
        sd(j) = kHeldSigma * NaturalUnits(g)(j);
        bg.g.value(bg.rig[i])[j] = ToRigBlock(g)(j);
      }
      bg.g.AddFactor(FactorKind::kRigPrior,
                     std::unique_ptr<ceres::CostFunction>(
                         factors::RigPriorFactor::Create(ToRigBlock(g), sd)),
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
      rig->block[i] = Eigen::Map<const Eigen::Vector4d>(bg.g.value(bg.rig[i]));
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

}  // namespace

SelfCalibrationResult SelfCalibrate(const Rig& guess, const OfsLog& log,
                                    const std::vector<CameraFix>& fixes,
                                    const SelfCalibrationOptions& options) {
  ValidateInputs(guess, log);
  graph::ValidateOptions(options.smoother);
  const int n_sensors = static_cast<int>(guess.sensors.size());
  SelfCalibrationResult result;
  result.rig = guess;
  result.scale_held_by_gauge = HasScale(options.smoother.bias_model);
  const Problem problem(guess, log, fixes, options);

  RigState start;
  for (const OfsSensor& s : guess.sensors) {
    start.block.push_back(ToRigBlock(s));
    start.handedness.push_back(s.handedness);
  }
  // The gauge: the rig scale held when the bias states carry it.
  std::vector<std::vector<int>> held(n_sensors);
  if (result.scale_held_by_gauge) {
    for (auto& h : held) h.push_back(3);
  }
  RigState best = start;
  SolveOutput best_out = problem.Solve(&best, held, false, false);
  result.cost_mirrored.assign(n_sensors, 0.0);
  if (options.test_handedness) {
    for (int i = 0; i < n_sensors; ++i) {
      // Mirrored sensor i from the guess's geometry, the other sensors as fitted so far.
      RigState trial = best;
      trial.handedness[i] = -best.handedness[i];
      trial.block[i] = ToRigBlock(guess.sensors[i]);
      // A few iterations tell a mirrored sensor apart (its cost stays orders of magnitude up).
      const SolveOutput out = problem.Solve(&trial, held, false, false, 10);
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
  }
  // The final solve (with the camera gate) and identifiability at its solution, over the
  // parameters the gauge leaves free; weak parameters go back to the guess and are held.
  best_out = problem.Solve(&best, held, true, true);
  std::vector<std::string> names;
  std::vector<int> free;
  Eigen::VectorXd units_all(kRigBlockSize * n_sensors);
  for (int i = 0; i < n_sensors; ++i) {
    const OfsSensor& g = guess.sensors[i];
    units_all.segment<4>(4 * i) = NaturalUnits(g);
    const char* suffix[] = {".px", ".py", ".mount_angle", ".scale"};
    for (int j = 0; j < kRigBlockSize; ++j) {
      if (std::find(held[i].begin(), held[i].end(), j) != held[i].end()) continue;
      free.push_back(4 * i + j);
      names.push_back(g.name + suffix[j]);
    }
  }
  Eigen::VectorXd units(free.size());
  for (size_t a = 0; a < free.size(); ++a) units(a) = units_all(free[a]);
  result.identifiability =
      CheckIdentifiability(Sub(best_out.info_data, free), names, units, options.max_sd);
  for (int a : result.identifiability.weak_params) {
    const int j = free[a];
    held[j / kRigBlockSize].push_back(j % kRigBlockSize);
  }
  for (const std::string& w : result.identifiability.warnings) result.warnings.push_back(w);
  if (!result.identifiability.weak_params.empty()) {
    best_out = problem.Solve(&best, held, true, true);
  }
  if (!best_out.usable) {
    result.warnings.push_back("self-calibration: the solver returned no usable solution: " +
                              best_out.message);
  }

  // Posterior of the free parameters given the held ones: (data + prior information)^-1 over
  // the free rows and columns.
  std::vector<int> post;
  Eigen::VectorXd prior_info(kRigBlockSize * n_sensors);
  for (int i = 0; i < n_sensors; ++i) {
    const OfsSensor& g = guess.sensors[i];
    const Eigen::Vector4d sd(options.prior_sigma_position_m, options.prior_sigma_position_m,
                             options.prior_sigma_mount_rad,
                             options.prior_sigma_scale_rel * g.scale_m_per_count);
    prior_info.segment<4>(4 * i) = sd.cwiseInverse().cwiseAbs2();
    for (int j = 0; j < kRigBlockSize; ++j) {
      if (std::find(held[i].begin(), held[i].end(), j) == held[i].end()) post.push_back(4 * i + j);
    }
  }
  const Eigen::MatrixXd info_post =
      Sub(Eigen::MatrixXd(best_out.info_data + Eigen::MatrixXd(prior_info.asDiagonal())), post);
  const Eigen::MatrixXd cov_free = info_post.inverse();
  Eigen::MatrixXd cov_all = Eigen::MatrixXd::Zero(4 * n_sensors, 4 * n_sensors);
  for (size_t a = 0; a < post.size(); ++a) {
    for (size_t b = 0; b < post.size(); ++b) cov_all(post[a], post[b]) = cov_free(a, b);
  }

  result.final_cost = best_out.cost;
  result.chi2_per_dof = best_out.dof > 0 ? best_out.chi2 / best_out.dof : kNaN;
  result.fixes_used = best_out.fixes_used;
  for (int i = 0; i < n_sensors; ++i) {
    OfsSensor& s = result.rig.sensors[i];
    FromRigBlock(best.block[i].data(), &s);
    s.handedness = best.handedness[i];
    const Eigen::Matrix4d c = cov_all.block<4, 4>(4 * i, 4 * i);
    Eigen::Vector4d sd = c.diagonal().cwiseMax(0.0).cwiseSqrt();
    for (int j : held[i]) sd(j) = kNaN;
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
