#include "graph/batch_smoother.h"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "core/error.h"
#include "graph/batch_steps.h"
#include "graph/graph_builder.h"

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
    if (dt > rig.limits.max_gap_s) {  // a time gap: no motion known, none extrapolated
      xi.setZero();
      vel.setZero();
    }
    if (n_valid >= 2) {
      auto it = pinv_by_mask.find(mask);
      if (it == pinv_by_mask.end()) {
        Eigen::MatrixXd A_v(2 * n_valid, 3);
        for (int i = 0, r = 0; i < n_sensors; ++i) {
          if (mask & (1ull << i)) A_v.middleRows<2>(2 * r++) = A.middleRows<2>(2 * i);
        }
        it =
            pinv_by_mask.emplace(mask, A_v.completeOrthogonalDecomposition().pseudoInverse()).first;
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
    anchors.emplace_back(t0,
                         SE2d((*initial_pose_GB)(0), (*initial_pose_GB)(1), (*initial_pose_GB)(2)));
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
    const FixPlacement w = PlaceFix(
        n_epochs, [&t](int i) { return t[i]; }, ta);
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

namespace {

// The time offset's estimate and sd into the result, with a warning when the fixes cannot tell
// it apart from zero motion (posterior sd above half the prior's: the robot was at rest at
// the fixes, or too few of them).
void TimeOffsetResult(const batch::BatchGraph& bg, const BatchSmootherOptions& o,
                      BatchSmootherResult* result) {
  result->time_offset_estimated = true;
  result->time_offset_s = bg.time_offset();
  result->time_offset_sd_s = std::sqrt(bg.td_variance);
  if (!(result->time_offset_sd_s <= 0.5 * o.time_offset_sigma_s)) {
    std::ostringstream w;
    w.precision(3);
    w << "camera time offset barely observable: " << 1e3 * result->time_offset_s << " +- "
      << 1e3 * result->time_offset_sd_s << " ms against its prior sigma "
      << 1e3 * o.time_offset_sigma_s
      << " ms (the robot moves too little at the fixes); the estimate stays near the prior";
    result->warnings.push_back(w.str());
  }
}

}  // namespace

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

namespace {

// The first and the last fix have one neighbour each, so the camera gate (which leaves out a
// fix only when no neighbouring fix in use is worse) cannot tell a wrong end fix from a good
// neighbour: a first fix 1 m off made the solve gate 10 good fixes and keep it (fault matrix
// "bad first fix 1 m"). Checked before the solve against the OFS dead reckoning instead: an end
// fix whose relative pose to its neighbour disagrees with the dead-reckoned motion by more
// than 0.25 m + 10 % of the path (or 20 deg + 10 % of the turn), while that neighbour agrees
// with its own next one, is left out. Far beyond the drift of any interval between fixes and
// beyond the gross outliers the gate handles (5-20 cm); clean logs are unaffected.
std::vector<CameraFix> DropContradictedEndFixes(const Rig& rig, const OfsLog& log,
                                                const std::vector<CameraFix>& fixes,
                                                BatchSmootherResult* result) {
  const int n = static_cast<int>(log.epochs.size());
  std::vector<int> in;  // fixes inside the log, in time order
  for (size_t f = 0; f < fixes.size(); ++f) {
    if (fixes[f].t >= log.epochs.front().t && fixes[f].t <= log.epochs.back().t) {
      in.push_back(static_cast<int>(f));
    }
  }
  if (in.size() < 3 || n < 2) return fixes;
  std::stable_sort(in.begin(), in.end(),
                   [&](int a, int b) { return fixes[a].t < fixes[b].t; });
  const std::vector<SE2d> dr = DeadReckoningGuess(rig, log, {}, std::nullopt);
  std::vector<double> path(n, 0.0), turn(n, 0.0);
  for (int k = 1; k < n; ++k) {
    const SE2d step = dr[k - 1].Between(dr[k]);
    path[k] = path[k - 1] + step.translation().norm();
    turn[k] = turn[k - 1] + std::abs(step.yaw());
  }
  auto time_at = [&](int i) { return log.epochs[i].t; };
  struct At {
    SE2d T;
    double path, turn;
  };
  auto at = [&](double t) {
    const FixPlacement w = PlaceFix(n, time_at, t);
    if (!w.interpolated) return At{dr[w.k], path[w.k], turn[w.k]};
    return At{Interpolate(dr[w.k], dr[w.k + 1], w.s), path[w.k] + w.s * (path[w.k + 1] - path[w.k]),
              turn[w.k] + w.s * (turn[w.k + 1] - turn[w.k])};
  };
  auto agree = [&](int a, int b) {
    const At da = at(fixes[a].t), db = at(fixes[b].t);
    const SE2d rel_fix = fixes[a].T_GB.Between(fixes[b].T_GB);
    const SE2d rel_dr = da.T.Between(db.T);
    const double e_xy = (rel_fix.translation() - rel_dr.translation()).norm();
    const double e_yaw = std::abs(WrapAngle(rel_fix.yaw() - rel_dr.yaw()));
    return e_xy <= 0.25 + 0.1 * (db.path - da.path) &&
           e_yaw <= 20.0 * kPi / 180.0 + 0.1 * (db.turn - da.turn);
  };
  std::vector<bool> drop(fixes.size(), false);
  const int m = static_cast<int>(in.size());
  if (!agree(in[0], in[1]) && agree(in[1], in[2])) drop[in[0]] = true;
  if (!agree(in[m - 2], in[m - 1]) && agree(in[m - 3], in[m - 2])) drop[in[m - 1]] = true;
  std::vector<CameraFix> kept;
  for (size_t f = 0; f < fixes.size(); ++f) {
    if (!drop[f]) {
      kept.push_back(fixes[f]);
      continue;
    }
    ++result->fixes_rejected;
    std::ostringstream w;
    w.precision(17);
    w << "camera fix " << f << " at t=" << fixes[f].t << " (an end of the run) contradicts the "
      << "OFS motion to its neighbour, which agrees with the next one: left out";
    result->warnings.push_back(w.str());
  }
  return kept;
}

}  // namespace

BatchSmootherResult BatchSmoother::SolveOrdered(const Rig& rig, const OfsLog& log,
                                                const std::vector<CameraFix>& fixes_in) const {
  const BatchSmootherOptions& o = options_;
  const auto t_build_start = std::chrono::steady_clock::now();
  BatchSmootherResult result;
  result.epochs = static_cast<int>(log.epochs.size());
  const GraphBuilder builder(rig, o, "smoother");

  // The initial guess integrates the readings the graph uses: saturated readings (when dropped)
  // and dropped low-SQUAL readings are left out of it too. A 2 s burst of saturated readings
  // of one sensor integrated into the guess turned it by 180 deg, and the solve from there
  // ended in a wrong minimum (docs/reliability.md, fault "saturation 2 s").
  // Readings across a time gap and out of range are left out of it the same way.
  const size_t n_sq = log.epochs.empty() ? 0 : log.epochs.front().readings.size();
  const std::vector<int> squal_levels = SqualLevels(log.epochs, n_sq, builder.rules());
  auto use_of = [&](size_t k, size_t i) {
    const double dt = k > 0 ? log.epochs[k].t - log.epochs[k - 1].t : 0.0;
    return ClassifyReading(log.epochs[k].readings[i], builder.rules(), rig.sensors[i],
                           rig.limits, dt, SqualLevelAt(squal_levels, k, i, n_sq));
  };
  bool any_excluded = false;
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    for (size_t i = 0; i < log.epochs[k].readings.size(); ++i) {
      any_excluded =
          any_excluded || (log.epochs[k].readings[i].valid && !IsUsed(use_of(k, i)));
    }
  }
  std::vector<SE2d> guess;
  std::vector<CameraFix> fixes;
  if (any_excluded) {
    OfsLog used = log;
    for (size_t k = 0; k < used.epochs.size(); ++k) {
      for (size_t i = 0; i < used.epochs[k].readings.size(); ++i) {
        used.epochs[k].readings[i].valid = IsUsed(use_of(k, i));
      }
    }
    fixes = DropContradictedEndFixes(rig, used, fixes_in, &result);
    guess = DeadReckoningGuess(rig, used, fixes, o.initial_pose_GB);
  } else {
    fixes = DropContradictedEndFixes(rig, log, fixes_in, &result);
    guess = DeadReckoningGuess(rig, log, fixes, o.initial_pose_GB);
  }

  using namespace batch;
  BatchGraph bg;
  Build(builder, log, fixes, guess, &bg, &result);
  result.solver.build_time_s = Seconds(t_build_start);
  SolveWithTimeOffset(&bg, builder, fixes, true, &result.solver);
  const std::vector<FactorId> holds = HoldTurnLossForTheGate(&bg, o);
  if (!holds.empty()) SolveWithTimeOffset(&bg, builder, fixes, false, &result.solver);
  GateCameraFixes(&bg, o, &result);
  if (!holds.empty()) {
    ReleaseTurnLoss(&bg, holds);
    SolveWithTimeOffset(&bg, builder, fixes, false, &result.solver);
  }
  if (ReplaceOffsetFixes(&bg, builder, fixes)) {
    SolveWithTimeOffset(&bg, builder, fixes, false, &result.solver);
  }
  if (bg.td >= 0) TimeOffsetResult(bg, o, &result);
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
    << r.readings_empty << " empty, " << r.readings_squal << " low SQUAL, " << r.readings_saturated
    << " saturated, " << r.readings_out_of_range << " out of range, " << r.readings_across_gap
    << " across " << r.time_gaps << " time gaps); " << r.fixes_used << " camera fixes used, " << r.fixes_rejected
    << " rejected (outside the log or a contradicted end fix), " << r.camera_gated
    << " gated (outliers), longest interval without a fix " << r.max_fix_gap_s
    << " s, camera clock lag estimate " << 1e3 * r.camera_time_offset_s << " +- "
    << 1e3 * r.camera_time_offset_sd_s << " ms";
  if (r.time_offset_estimated) {
    s << ", camera time offset td " << 1e3 * r.time_offset_s << " +- " << 1e3 * r.time_offset_sd_s
      << " ms";
  }
  if (!r.turn_loss.empty()) {
    s << ", turn loss per sensor";
    for (double k : r.turn_loss) s << " " << k;
    s << " s/rad";
  }
  s << "; " << r.epochs_no_reading
    << " epochs without a reading, " << r.epochs_out_of_order << " out of order (left out).\n";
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
