#include "research/cross_validation.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <fmt/core.h>

#include "core/error.h"

namespace ofsfuse::research {

using graph::BatchSmoother;
using graph::BatchSmootherOptions;
using graph::BatchSmootherResult;
using graph::FactorStats;
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// How the research solves run: the overall meter (counts each solve) and the LM iterations cap.
struct SolveContext {
  StudyProgress* meter = nullptr;
  int max_iterations = 0;  // 0: the smoother's own
  double function_tolerance = 0.0;  // 0: the smoother's own
};

// Each fold starts from the smoother's own dead-reckoning guess, never from a solution that saw
// the held-out fixes: with robust losses and the camera gate the fold's solve can stop in
// another minimum, and a start fitted to the held-out fixes would leak them into the score
// (tried: it changed the additive model's fitted count sigma 40x on a 120 s run).
BatchSmootherResult SolveWith(const BatchSmootherOptions& base, const Rig& rig, const OfsLog& log,
                              const std::vector<CameraFix>& fixes, const SolveContext& ctx) {
  BatchSmootherOptions o = base;
  o.covariance = true;
  o.progress = nullptr;
  if (ctx.max_iterations > 0) o.max_iterations = std::min(o.max_iterations, ctx.max_iterations);
  if (ctx.function_tolerance > 0.0) o.function_tolerance = ctx.function_tolerance;
  BatchSmootherResult r = BatchSmoother(o).Solve(rig, log, fixes);
  if (ctx.meter != nullptr) ctx.meter->Done();
  if (!r.solver.usable) {
    throw std::runtime_error("drift: smoother (" + ToString(o.bias_model) +
                             ") returned no usable solution: " + r.solver.termination);
  }
  if (!r.covariance_ok) {
    throw std::runtime_error("drift: smoother (" + ToString(o.bias_model) +
                             ") could not compute the marginal covariance");
  }
  return r;
}

// Full-data solves (the chi2 count sigma, the full fit) and the k-fold solves (looser tolerance).
SolveContext ContextOf(const CrossValidationOptions& cv) {
  return {cv.meter, cv.max_iterations, 0.0};
}
SolveContext FoldContextOf(const CrossValidationOptions& cv) {
  return {cv.meter, cv.max_iterations, cv.fold_function_tolerance};
}

std::string Status(const StudyProgress* meter) {
  return meter != nullptr ? " " + meter->Status() : std::string();
}

}  // namespace

std::vector<int> TrainingFixes(const std::vector<CameraFix>& fixes, const std::vector<int>& fold,
                               int f, double guard_s) {
  std::vector<double> held_t;
  for (size_t j = 0; j < fixes.size(); ++j) {
    if (fold[j] == f) held_t.push_back(fixes[j].t);
  }
  std::sort(held_t.begin(), held_t.end());
  std::vector<int> train;
  for (size_t j = 0; j < fixes.size(); ++j) {
    if (fold[j] == f) continue;
    if (guard_s > 0.0 && !held_t.empty()) {
      const auto it = std::lower_bound(held_t.begin(), held_t.end(), fixes[j].t);
      double d = std::numeric_limits<double>::infinity();
      if (it != held_t.end()) d = std::min(d, *it - fixes[j].t);
      if (it != held_t.begin()) d = std::min(d, fixes[j].t - *(it - 1));
      if (d <= guard_s) continue;
    }
    train.push_back(static_cast<int>(j));
  }
  return train;
}

namespace {

// k-fold held-out residuals of one option set (covariance on), in time order.
std::vector<eval::HeldOutResidual> HeldOut(const BatchSmootherOptions& o, const Rig& rig,
                                           const OfsLog& log, const std::vector<CameraFix>& fixes,
                                           const std::vector<int>& fold, int k, double guard_s,
                                           std::ostream* progress, const std::string& label,
                                           const SolveContext& ctx = {}) {
  std::vector<eval::HeldOutResidual> res(fixes.size());
  for (int f = 0; f < k; ++f) {
    const double t0 = Now();
    std::vector<CameraFix> train;
    for (int j : TrainingFixes(fixes, fold, f, guard_s)) train.push_back(fixes[j]);
    if (train.size() < 2) {
      throw InputError("drift: fold " + std::to_string(f + 1) + " of " + std::to_string(k) +
                       " keeps " + std::to_string(train.size()) +
                       " training fixes with a guard of " + std::to_string(guard_s) +
                       " s; use more folds or a shorter --guard");
    }
    const BatchSmootherResult r = SolveWith(o, rig, log, train, ctx);
    std::vector<eval::HeldOutResidual> held;
    for (size_t j = 0; j < fixes.size(); ++j) {
      if (fold[j] != f) continue;
      res[j] = eval::PredictFix(r.trajectory, fixes[j], CameraFixCovariance(rig, fixes[j]));
      held.push_back(res[j]);
    }
    if (progress != nullptr) {
      const eval::HeldOutScore s = eval::ScoreHeldOut(held);
      *progress << "drift: " << label << " fold " << f + 1 << "/" << k << ": " << s.n
                << " held out, RMSE " << s.rmse_pos_m * 1e3 << " mm, NLL " << s.mean_nll
                << ", NEES " << s.mean_nees << " (" << Now() - t0 << " s)" << Status(ctx.meter)
                << "\n";
    }
  }
  return res;
}

}  // namespace

std::vector<eval::HeldOutResidual> KFoldHeldOut(const BatchSmootherOptions& options,
                                                const Rig& rig, const OfsLog& log,
                                                const std::vector<CameraFix>& fixes, int folds,
                                                eval::FoldScheme scheme, double guard_s,
                                                std::ostream* progress) {
  const std::vector<int> fold = eval::AssignFolds(static_cast<int>(fixes.size()), folds, scheme);
  return HeldOut(options, rig, log, fixes, fold, folds, guard_s, progress, "k-fold");
}

std::vector<CameraFix> FixesInSpan(const OfsLog& log, const std::vector<CameraFix>& fixes) {
  std::vector<CameraFix> in;
  if (log.epochs.empty()) return in;
  const double t0 = log.epochs.front().t, t1 = log.epochs.back().t;
  for (const CameraFix& f : fixes) {
    if (f.t >= t0 && f.t <= t1) in.push_back(f);
  }
  return in;
}

std::vector<ModelEvaluation> CrossValidateModels(const Rig& rig, const OfsLog& log,
                                                 const std::vector<CameraFix>& all_fixes,
                                                 const CrossValidationOptions& options) {
  const std::vector<CameraFix> fixes = FixesInSpan(log, all_fixes);
  const std::vector<int> fold =
      eval::AssignFolds(static_cast<int>(fixes.size()), options.folds, options.scheme);
  const SolveContext ctx = ContextOf(options);
  if (options.meter != nullptr) {
    // Every grid point planned; a walk that stops early takes its unused points back.
    for (BiasModel m : options.models) {
      int n = options.full_fit ? 1 : 0;
      if (options.fit_noise) {
        const int rw_grids = (HasScale(m) ? 1 : 0) + (HasAdditive(m) ? 1 : 0);
        const int points = static_cast<int>(options.count_multipliers.size()) +
                           rw_grids * static_cast<int>(options.rw_multipliers.size());
        n += 1 + options.folds * std::max(points, 1);
      } else {
        n += options.folds;
      }
      options.meter->Plan(n);
    }
  }
  std::vector<ModelEvaluation> out;
  for (BiasModel m : options.models) {
    const double t0 = Now();
    ModelEvaluation ev;
    ev.model = m;
    BatchSmootherOptions o = options.smoother;
    o.bias_model = m;
    if (options.fit_noise) {
      ProcessNoiseFit fit = FitProcessNoise(rig, log, fixes, options, m, options.count_multipliers,
                                            options.rw_multipliers);
      o = fit.options;
      ev.residuals = std::move(fit.residuals);
      ev.count_nll = std::move(fit.count_nll);
      ev.rw_nll = std::move(fit.rw_nll);
    } else {
      ev.residuals = HeldOut(o, rig, log, fixes, fold, options.folds, options.guard_s,
                             options.progress, ToString(m), FoldContextOf(options));
    }
    ev.score = eval::ScoreHeldOut(ev.residuals);
    ev.options = o;
    if (options.full_fit) ev.full = SolveWith(o, rig, log, fixes, ctx);
    ev.count_sigma = o.count_sigma > 0.0 ? o.count_sigma : rig.count_sigma;
    ev.rw_sigma_additive = HasAdditive(m) ? o.bias_rw_sigma_additive : kNaN;
    ev.rw_sigma_scale = HasScale(m) ? o.bias_rw_sigma_scale : kNaN;
    ev.empirical = eval::EmpiricalBiasIncrements(ev.full.bias);
    ev.time_s = Now() - t0;
    if (options.progress != nullptr) {
      *options.progress << "drift: " << ToString(m) << ": held-out RMSE "
                        << ev.score.rmse_pos_m * 1e3 << " mm, NLL " << ev.score.mean_nll
                        << ", NEES " << ev.score.mean_nees << ", count sigma " << ev.count_sigma
                        << " (" << ev.time_s << " s)" << Status(options.meter) << "\n";
    }
    out.push_back(std::move(ev));
  }
  std::vector<double> nll;
  for (const ModelEvaluation& ev : out) nll.push_back(ev.score.mean_nll);
  const std::vector<int> rank = eval::RankByNll(nll);
  for (size_t i = 0; i < out.size(); ++i) out[i].rank = rank[i];
  // One-standard-error rule (see ModelEvaluation::selected).
  size_t best = 0;
  for (size_t i = 0; i < out.size(); ++i) {
    if (out[i].rank == 1) best = i;
  }
  auto complexity = [](BiasModel m) {
    return (HasAdditive(m) ? 1 : 0) + (HasScale(m) ? 1 : 0) + (HasTurnLoss(m) ? 1 : 0);
  };
  int chosen = -1;
  for (size_t i = 0; i < out.size(); ++i) {
    ModelEvaluation& e = out[i];
    const size_t n = std::min(e.residuals.size(), out[best].residuals.size());
    double sum = 0, sum2 = 0;
    for (size_t j = 0; j < n; ++j) {
      const double d = e.residuals[j].nll - out[best].residuals[j].nll;
      sum += d;
      sum2 += d * d;
    }
    e.nll_minus_best = n > 0 ? sum / n : kNaN;
    e.nll_minus_best_se =
        n > 1 ? std::sqrt(std::max(0.0, (sum2 - sum * sum / n) / (n - 1)) / n) : kNaN;
    if (!(e.nll_minus_best <= e.nll_minus_best_se) && i != best) continue;
    if (chosen < 0 || complexity(e.model) < complexity(out[chosen].model) ||
        (complexity(e.model) == complexity(out[chosen].model) &&
         e.score.mean_nll < out[chosen].score.mean_nll)) {
      chosen = static_cast<int>(i);
    }
  }
  if (chosen >= 0) out[chosen].selected = true;
  return out;
}

ProcessNoiseFit FitProcessNoise(const Rig& rig, const OfsLog& log,
                                const std::vector<CameraFix>& all_fixes,
                                const CrossValidationOptions& cv, BiasModel model,
                                const std::vector<double>& count_multipliers,
                                const std::vector<double>& rw_multipliers) {
  const std::vector<CameraFix> fixes = FixesInSpan(log, all_fixes);
  const std::vector<int> fold =
      eval::AssignFolds(static_cast<int>(fixes.size()), cv.folds, cv.scheme);
  ProcessNoiseFit fit;
  BatchSmootherOptions base = cv.smoother;
  base.bias_model = model;
  {
    const BatchSmootherResult full = SolveWith(base, rig, log, fixes, ContextOf(cv));
    const double sigma0 = base.count_sigma > 0.0 ? base.count_sigma : rig.count_sigma;
    base.count_sigma = sigma0;
    for (const FactorStats& f : full.factors) {
      if (f.type == "ofs" && f.count > 0 && f.chi2_per_dof > 0.0) {
        base.count_sigma = sigma0 * std::sqrt(f.chi2_per_dof);
      }
    }
    fit.count_sigma_chi2 = base.count_sigma;
    if (cv.progress != nullptr) {
      *cv.progress << "drift: count sigma from the OFS chi2: " << sigma0 << " -> "
                   << base.count_sigma << " counts\n";
    }
  }
  // One grid: apply(o, m) scales the knob; the best multiplier's options become the base. While
  // the best is at an end of the grid (and the grid has two points or more), the grid is extended
  // by its end ratio, at most twice per end: a process noise far from the smoother's defaults is
  // found rather than clipped. With cv.grid_walk the grid is walked from the point nearest x1
  // towards the lower NLL (CrossValidationOptions::grid_walk). x1 of a later grid is the earlier
  // grid's best as it is: its score is reused, not solved again (the same options, bit for bit).
  const SolveContext ctx = FoldContextOf(cv);
  bool base_scored = false;
  std::vector<eval::HeldOutResidual> base_res;
  auto grid = [&](std::vector<double> mults, const char* what, auto apply,
                  std::vector<std::pair<double, double>>* nll) {
    if (mults.empty()) return;
    std::sort(mults.begin(), mults.end());
    mults.erase(std::unique(mults.begin(), mults.end()), mults.end());
    const int planned_points = static_cast<int>(mults.size());
    int used_points = 0;  // grid points solved or reused (each planned as cv.folds solves)
    BatchSmootherOptions best = base;
    double best_nll = std::numeric_limits<double>::infinity(), best_m = mults.front();
    std::vector<eval::HeldOutResidual> best_res;
    auto try_one = [&](double m, bool extension) {
      BatchSmootherOptions o = base;
      apply(o, m);
      std::vector<eval::HeldOutResidual> res;
      if (!extension) ++used_points;
      if (m == 1.0 && base_scored) {
        res = base_res;
        if (cv.meter != nullptr && !extension) cv.meter->Plan(-cv.folds);  // planned, not needed
      } else {
        if (cv.meter != nullptr && extension) cv.meter->Plan(cv.folds);
        res = HeldOut(o, rig, log, fixes, fold, cv.folds, cv.guard_s, nullptr, what, ctx);
      }
      const eval::HeldOutScore s = eval::ScoreHeldOut(res);
      if (cv.progress != nullptr) {
        *cv.progress << "drift: " << ToString(model) << " " << what << " x" << m << ": NLL "
                     << s.mean_nll << ", NEES " << s.mean_nees << Status(cv.meter) << "\n";
      }
      nll->emplace_back(m, s.mean_nll);
      if (s.mean_nll < best_nll) {
        best_nll = s.mean_nll;
        best = o;
        best_m = m;
        best_res = std::move(res);
      }
    };
    // The grid with its end extensions (up to two points beyond each end, by the end ratio),
    // which are tried only while the best point is the end next to them.
    std::vector<double> ext = mults;
    size_t first = 0;  // index of mults.front() in ext
    if (mults.size() >= 2 && mults.front() > 0.0) {
      const double up = mults.back() / mults[mults.size() - 2];
      const double down = mults[1] / mults.front();
      if (up > 1.0) {
        for (int e = 1; e <= 2; ++e) ext.push_back(ext.back() * up);
      }
      if (down > 1.0) {
        for (int e = 1; e <= 2; ++e) ext.insert(ext.begin(), ext.front() / down);
        first = 2;
      }
    }
    const size_t last = first + mults.size() - 1;
    auto is_ext = [&](size_t i) { return i < first || i > last; };
    if (!cv.grid_walk) {
      for (double m : mults) try_one(m, false);
      for (size_t i = last + 1; i < ext.size() && best_m == ext[i - 1]; ++i) try_one(ext[i], true);
      for (size_t i = first; i-- > 0 && best_m == ext[i + 1];) try_one(ext[i], true);
    } else {
      size_t i0 = first;
      for (size_t i = first; i <= last; ++i) {
        if (std::abs(std::log(ext[i])) < std::abs(std::log(ext[i0]))) i0 = i;
      }
      // Upwards first: a larger noise is the softer problem (a few LM iterations), while a
      // noise far too small puts thousands of factors past the robust knee and is the slowest
      // solve of the study. Downwards only when the point above is not better.
      try_one(ext[i0], is_ext(i0));
      for (size_t i = i0 + 1; i < ext.size(); ++i) {
        try_one(ext[i], is_ext(i));
        if (best_m != ext[i]) break;
      }
      if (best_m == ext[i0]) {
        for (size_t i = i0; i-- > 0;) {
          try_one(ext[i], is_ext(i));
          if (best_m != ext[i]) break;
        }
      }
    }
    // Grid points planned but not needed (the walk stopped early).
    if (cv.meter != nullptr && used_points < planned_points) {
      cv.meter->Plan(-(planned_points - used_points) * cv.folds);
    }
    base = best;
    base_scored = true;
    base_res = best_res;
    fit.residuals = std::move(best_res);
  };
  grid(
      count_multipliers, "count sigma",
      [](BatchSmootherOptions& o, double m) { o.count_sigma *= m; }, &fit.count_nll);
  // The random walk of each bias state in turn (scale first, then additive for additive+scale).
  if (HasScale(model)) {
    grid(
        rw_multipliers, "random walk (scale)",
        [](BatchSmootherOptions& o, double m) {
          o.bias_rw_sigma_scale *= m;  // both terms of the walk (time and distance) together
          o.bias_rw_sigma_scale_per_m *= m;
        },
        &fit.rw_nll);
  }
  if (HasAdditive(model)) {
    grid(
        rw_multipliers, "random walk (additive)",
        [](BatchSmootherOptions& o, double m) { o.bias_rw_sigma_additive *= m; }, &fit.rw_nll);
  }
  fit.options = base;
  if (fit.residuals.empty()) {  // both grids empty: the chi2 sigma as it is
    fit.residuals =
        HeldOut(base, rig, log, fixes, fold, cv.folds, cv.guard_s, nullptr, "noise",
                FoldContextOf(cv));
  }
  return fit;
}

std::vector<double> PlannerIntervals(const std::vector<CameraFix>& fixes,
                                     const std::vector<double>& requested,
                                     std::vector<PlannerSkip>* skipped) {
  std::vector<double> candidates = requested;
  if (candidates.empty() && fixes.size() >= 2) {
    std::vector<double> dts;
    for (size_t j = 1; j < fixes.size(); ++j) dts.push_back(fixes[j].t - fixes[j - 1].t);
    std::nth_element(dts.begin(), dts.begin() + dts.size() / 2, dts.end());
    const double median = dts[dts.size() / 2];
    for (double m : {1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0}) candidates.push_back(m * median);
  }
  std::vector<double> intervals;
  for (double interval : candidates) {
    const int kept = static_cast<int>(eval::DecimateFixes(fixes, interval).size());
    if (kept >= 3) {
      intervals.push_back(interval);
    } else if (skipped != nullptr) {
      skipped->push_back({interval, kept,
                          "keeps " + std::to_string(kept) + " of " +
                              std::to_string(fixes.size()) +
                              " fixes (the planner needs 3: a span between kept fixes and a "
                              "dropped fix inside it)"});
    }
  }
  return intervals;
}

std::vector<PlannerRun> PlanCameraRate(const Rig& rig, const OfsLog& log,
                                       const std::vector<CameraFix>& all_fixes,
                                       const PlannerOptions& options) {
  const std::vector<CameraFix> fixes = FixesInSpan(log, all_fixes);
  const std::vector<double> intervals = PlannerIntervals(fixes, options.intervals_s, nullptr);
  if (options.meter != nullptr) options.meter->Plan(static_cast<int>(intervals.size()), "planner");
  const SolveContext ctx{options.meter, 0, 0.0};
  std::vector<PlannerRun> out;
  for (double interval : intervals) {
    const double t0 = Now();
    PlannerRun run;
    run.kept = eval::DecimateFixes(fixes, interval);
    std::vector<CameraFix> kept;
    std::vector<bool> is_kept(fixes.size(), false);
    for (int j : run.kept) {
      kept.push_back(fixes[j]);
      is_kept[j] = true;
    }
    const BatchSmootherResult r = SolveWith(options.smoother, rig, log, kept, ctx);
    eval::PlannerPoint& p = run.point;
    p.interval_s = interval;
    p.fixes_kept = static_cast<int>(kept.size());
    // Predicted: marginal sd over the epochs between the first and last kept fix (outside, the
    // error is an extrapolation the interval does not describe).
    const double ta = kept.front().t, tb = kept.back().t;
    double tr_xy = 0, var_yaw = 0;
    int n = 0;
    for (const TrajectoryPoint& q : r.trajectory.points) {
      if (q.t < ta || q.t > tb) continue;
      tr_xy += q.cov(0, 0) + q.cov(1, 1);
      var_yaw += q.cov(2, 2);
      ++n;
    }
    p.predicted_rms_pos_m = n > 0 ? std::sqrt(tr_xy / n) : kNaN;
    p.predicted_rms_yaw_deg = n > 0 ? std::sqrt(var_yaw / n) * 180.0 / kPi : kNaN;
    std::vector<eval::HeldOutResidual> dropped;
    for (size_t j = 0; j < fixes.size(); ++j) {
      if (is_kept[j] || fixes[j].t < ta || fixes[j].t > tb) continue;
      dropped.push_back(
          eval::PredictFix(r.trajectory, fixes[j], CameraFixCovariance(rig, fixes[j])));
    }
    p.fixes_dropped = static_cast<int>(dropped.size());
    const eval::HeldOutScore s = eval::ScoreHeldOut(dropped);
    p.measured_rms_pos_m = s.excess_rms_pos_m;
    p.predicted_at_dropped_rms_pos_m = s.predicted_rms_pos_m;
    if (options.keep_trajectories) run.trajectory = r.trajectory;
    if (options.progress != nullptr) {
      *options.progress << "drift: planner interval " << interval << " s: " << p.fixes_kept
                        << " fixes, predicted " << p.predicted_rms_pos_m * 1e3
                        << " mm, measured at " << p.fixes_dropped << " dropped fixes "
                        << (std::isfinite(p.measured_rms_pos_m)
                                ? fmt::format("{:.4g} mm", p.measured_rms_pos_m * 1e3)
                                : std::string("- (nothing to measure)"))
                        << " (" << Now() - t0 << " s)"
                        << Status(options.meter) << "\n";
    }
    out.push_back(std::move(run));
  }
  return out;
}

}  // namespace ofsfuse::research
