// The study itself (research/drift_study.h); its text and files are research/drift_report.cc.
#include "research/drift_study.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <fmt/core.h>

#include "core/error.h"
#include "eval/drift_models.h"

namespace ofsfuse::research {
namespace {

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double MedianSpacing(const std::vector<CameraFix>& fixes) {
  std::vector<double> dts;
  for (size_t j = 1; j < fixes.size(); ++j) dts.push_back(fixes[j].t - fixes[j - 1].t);
  if (dts.empty()) return 0.0;
  std::nth_element(dts.begin(), dts.begin() + dts.size() / 2, dts.end());
  return dts[dts.size() / 2];
}

}  // namespace

DriftStudy RunDriftStudy(const Rig& rig, const OfsLog& log, const std::vector<CameraFix>& all_fixes,
                         const DriftStudyOptions& options, StudyProgress* progress) {
  const double t_start = Now();
  const int solves_before = progress != nullptr ? progress->done() : 0;
  StudyProgress own(nullptr);  // counts the solves when the caller gives no meter
  StudyProgress* meter = progress != nullptr ? progress : &own;
  DriftStudy study;
  const std::vector<CameraFix> fixes = FixesInSpan(log, all_fixes);
  study.fixes = static_cast<int>(fixes.size());
  study.cv = options.cv;
  study.cv.meter = meter;
  const int k = study.cv.folds;
  if (study.fixes < std::max(3, k)) {
    throw InputError("drift: " + std::to_string(study.fixes) +
                     " camera fixes inside the OFS log; drift needs at least max(3, --folds) = " +
                     std::to_string(std::max(3, k)));
  }
  study.median_spacing_s = MedianSpacing(fixes);
  // Guard: by default 1.5 median fix spacings, so that a held-out fix's nearest training fixes
  // are two periods away (the drift over one period alone is often below the camera noise).
  if (study.cv.guard_s < 0.0) study.cv.guard_s = 1.5 * study.median_spacing_s;
  if (study.fixes < options.recommended_fixes || study.fixes < 4 * k) {
    study.warnings.push_back(fmt::format(
        "only {} camera fixes in the OFS span ({} folds: {:.1f} held out per fold): the NLL "
        "differences and their SE rest on {} values and the planner on few dropped fixes; read "
        "the ranking and the camera rate as indicative (>= {} fixes and >= 4 per fold "
        "recommended: a longer run or a higher camera rate)",
        study.fixes, k, static_cast<double>(study.fixes) / k, study.fixes,
        std::max(options.recommended_fixes, 4 * k)));
  }
  if (study.cv.progress != nullptr) {  // now, not only at the end of a long unattended run
    for (const std::string& w : study.warnings) *study.cv.progress << "drift: warning: " << w << "\n";
  }
  std::vector<PlannerSkip> skipped;
  const std::vector<double> intervals = PlannerIntervals(fixes, options.intervals_s, &skipped);
  study.planner_skipped = skipped;
  meter->Reserve("planner", static_cast<int>(intervals.size()));

  // 1. Models by held-out fixes, the one-SE choice (research::ModelEvaluation::selected).
  study.models = CrossValidateModels(rig, log, fixes, study.cv);
  for (size_t i = 0; i < study.models.size(); ++i) {
    if (study.models[i].rank == 1) study.selected = static_cast<int>(i);
  }
  for (size_t i = 0; i < study.models.size(); ++i) {
    if (study.models[i].selected) study.selected = static_cast<int>(i);
  }
  const ModelEvaluation& best = study.best();

  // 2. Drift by maneuver, on the selected model's fit.
  {
    double r = 0;
    for (const OfsSensor& sensor : rig.sensors) r += sensor.p_B.norm() / rig.sensors.size();
    if (r > 0.0) study.segmentation.rotation_radius_m = r;
  }
  const std::vector<eval::MotionClass> labels =
      eval::ClassifyMotion(best.full.trajectory, study.segmentation);
  study.segments = eval::Segments(best.full.trajectory, labels);
  // Loss per metre by the interval regression between consecutive fixes (eval/drift_maneuver.h).
  for (const CameraFix& f : fixes) study.rates.interval_edges_s.push_back(f.t);
  study.drift = eval::DriftByClass(rig, log, best.full.trajectory, labels, best.full.bias,
                                   study.rates);

  // 3. Planner: the selected model with its process noise fitted by held-out likelihood.
  PlannerOptions po;
  po.smoother = best.options;
  po.intervals_s = intervals;
  po.progress = study.cv.progress;
  po.meter = meter;
  study.planner_smoother = po.smoother;
  if (study.cv.progress != nullptr) {
    for (const PlannerSkip& s : skipped) {
      *study.cv.progress << "drift: planner interval " << fmt::format("{:.3g}", s.interval_s)
                         << " s skipped: " << s.reason << "\n";
    }
  }
  study.planner = PlanCameraRate(rig, log, fixes, po);
  std::vector<Eigen::Matrix3d> fix_covs;
  for (const CameraFix& f : fixes) fix_covs.push_back(CameraFixCovariance(rig, f));
  study.target_is_camera = !(options.target_error_m > 0.0);
  study.target_m = study.target_is_camera ? eval::CameraRmsPosition(fix_covs) : options.target_error_m;
  std::vector<eval::PlannerPoint> points, measured;
  for (const PlannerRun& r : study.planner) {
    points.push_back(r.point);
    if (!std::isfinite(r.point.measured_rms_pos_m)) continue;
    eval::PlannerPoint p = r.point;
    p.predicted_rms_pos_m = p.measured_rms_pos_m;
    measured.push_back(p);
  }
  study.answer = eval::LowestRate(points, study.target_m);
  study.measured_points = static_cast<int>(measured.size());
  // The same read off the errors measured at the dropped fixes: the check of the model's answer.
  if (!measured.empty()) study.measured_answer = eval::LowestRate(measured, study.target_m);
  if (study.planner.empty()) {
    study.warnings.push_back("the camera-rate planner ran no interval: every interval keeps "
                             "fewer than 3 fixes; planner.csv has no rows");
  }
  for (const eval::PlannerPoint& p : points) {
    // Measured well above the model's claim: the drift is not the fitted Gaussian random walk.
    if (p.fixes_dropped >= 5 && p.measured_rms_pos_m > 1.5 * p.predicted_at_dropped_rms_pos_m) {
      study.warnings.push_back(fmt::format(
          "planner: at {:.3g} s the measured error is {:.1f}x the predicted one: the model's "
          "rate is optimistic for this run",
          p.interval_s, p.measured_rms_pos_m / p.predicted_at_dropped_rms_pos_m));
    }
  }
  study.solves = meter->done() - solves_before;
  study.wall_s = Now() - t_start;
  return study;
}

std::string SelectionRuleText(const DriftStudy& study) {
  const ModelEvaluation& b = study.best();
  std::string s =
      "selection (one-standard-error rule): the simplest model (none < additive = scale < "
      "additive+scale) whose mean held-out NLL is within one SE of the best's (NLL-best <= SE; "
      "SE of the paired per-fix difference, sd/sqrt(n)); ties in complexity go to the lower NLL";
  if (b.rank == 1) {
    s += fmt::format("\n  -> {}: rank 1, no simpler model within one SE", ToString(b.model));
  } else {
    s += fmt::format("\n  -> {}: rank {}, NLL-best {:.3f} <= SE {:.3f} nats/fix, simpler than "
                     "the rank-1 model",
                     ToString(b.model), b.rank, b.nll_minus_best, b.nll_minus_best_se);
  }
  return s;
}

std::string DriftNote(const eval::ClassDrift& c, const eval::DriftRateOptions& o) {
  if (c.readings == 0) return "no readings in this class";
  std::vector<std::string> notes;
  if (!std::isfinite(c.loss_per_m.value)) {
    if (c.travel_m < o.min_travel_m) {
      notes.push_back(fmt::format("loss per m: travel {:.1f} mm < {:.0f} mm", c.travel_m * 1e3,
                                  o.min_travel_m * 1e3));
    } else if (o.interval_edges_s.size() < 2) {
      notes.push_back("loss per m: fewer than 2 fixes");
    } else {
      notes.push_back(fmt::format(
          "loss per m: {} fix intervals with travel: too few for the classes fitted (needs 2 "
          "more than the classes) or classes not separable over them",
          c.loss_per_m.clusters));
    }
  }
  if (!std::isfinite(c.loss_per_rad.value) && std::isfinite(c.loss_per_m.value)) {
    notes.push_back(fmt::format("loss per rad: turn {:.3f} rad < {:.2f} rad", c.turn_rad,
                                o.min_turn_rad));
  }
  if (!std::isfinite(c.rate_x.value)) {
    notes.push_back(c.duration_s < o.min_duration_s
                        ? fmt::format("rates: {:.2f} s < {:.1f} s in the class", c.duration_s,
                                      o.min_duration_s)
                        : std::string("rates: fewer than 2 separate stretches in the class"));
  }
  std::string s;
  for (const std::string& n : notes) s += (s.empty() ? "" : "; ") + n;
  return s;
}

std::string PlannerNote(const eval::PlannerPoint& p) {
  if (std::isfinite(p.measured_rms_pos_m)) return "";
  if (p.fixes_dropped == 0) return "no fix dropped at this interval: nothing to measure";
  return "measured error not finite";
}

}  // namespace ofsfuse::research
