// The text and files of a drift study (research/drift_study.h): CSV tables, the stdout tables,
// drift.json, and the list of figures written.
#include <algorithm>
#include <cmath>
#include <sstream>

#include <fmt/core.h>

#include "eval/drift_models.h"
#include "io/files.h"
#include "research/drift_study.h"

namespace ofsfuse::research {
namespace {

// "%.6g", empty for NaN (CSV readers take an empty field as missing).
std::string Num(double v) { return std::isfinite(v) ? fmt::format("{:.6g}", v) : ""; }

// A free-text CSV field: no separator inside.
std::string Text(std::string s) {
  std::replace(s.begin(), s.end(), ',', ';');
  return s;
}

std::string Ci(const eval::RatioCi& r) { return Num(r.value) + ',' + Num(r.lo) + ',' + Num(r.hi); }

nlohmann::json JsonNum(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

// A number in a console table: "-" when NaN (the reason is printed with the table).
std::string Cell(double v, int width, int precision, char fmt_char = 'f') {
  if (!std::isfinite(v)) return fmt::format("{:>{}}", "-", width);
  return fmt_char == 'g' ? fmt::format("{:>{}.{}g}", v, width, precision)
                         : fmt::format("{:>{}.{}f}", v, width, precision);
}

}  // namespace

std::string ModelsCsv(const DriftStudy& study) {
  std::ostringstream s;
  s << "model,rank,selected,nll_minus_best,nll_minus_best_se,n_heldout,rmse_pos_m,rmse_yaw_deg,"
       "mean_nll,mean_nees,count_sigma,"
       "rw_sigma_additive,rw_sigma_scale,empirical_sd_additive,empirical_sd_scale,"
       "full_ofs_chi2_per_dof,time_s\n";
  for (const auto& e : study.models) {
    double chi2 = NAN;
    for (const auto& f : e.full.factors) {
      if (f.type == "ofs") chi2 = f.chi2_per_dof;
    }
    s << ToString(e.model) << ',' << e.rank << ',' << (e.selected ? 1 : 0) << ','
      << Num(e.nll_minus_best) << ',' << Num(e.nll_minus_best_se) << ',' << e.score.n << ','
      << Num(e.score.rmse_pos_m) << ',' << Num(e.score.rmse_yaw_deg) << ','
      << Num(e.score.mean_nll) << ',' << Num(e.score.mean_nees) << ',' << Num(e.count_sigma) << ','
      << Num(e.rw_sigma_additive) << ',' << Num(e.rw_sigma_scale) << ','
      << Num(e.empirical.additive_sd_per_sqrt_s) << ',' << Num(e.empirical.scale_sd_per_sqrt_s)
      << ',' << Num(chi2) << ',' << Num(e.time_s) << '\n';
  }
  return s.str();
}

std::string DriftByClassCsv(const DriftStudy& study, const Rig& rig) {
  std::ostringstream s;
  s << "sensor,name,class,readings,duration_s,travel_m,turn_rad,"
       "loss_per_m,loss_per_m_lo,loss_per_m_hi,loss_fraction,loss_fraction_lo,loss_fraction_hi,"
       "loss_per_rad,loss_per_rad_lo,loss_per_rad_hi,rate_x,rate_x_lo,rate_x_hi,"
       "rate_y,rate_y_lo,rate_y_hi,bias_rate_unit,bias_rate_x,bias_rate_x_lo,bias_rate_x_hi,"
       "bias_rate_y,bias_rate_y_lo,bias_rate_y_hi,note\n";
  for (const auto& c : study.drift) {
    s << c.sensor << ',' << rig.sensors[c.sensor].name << ',' << eval::ToString(c.label) << ','
      << c.readings << ',' << Num(c.duration_s) << ',' << Num(c.travel_m) << ','
      << Num(c.turn_rad) << ',' << Ci(c.loss_per_m) << ',' << Ci(c.loss_fraction) << ','
      << Ci(c.loss_per_rad) << ',' << Ci(c.rate_x) << ',' << Ci(c.rate_y) << ','
      << c.bias_rate_unit << ',' << Ci(c.bias_rate_x) << ',' << Ci(c.bias_rate_y) << ','
      << Text(DriftNote(c, study.rates)) << '\n';
  }
  return s.str();
}

std::string SegmentsCsv(const DriftStudy& study) {
  std::ostringstream s;
  s << "t_start,t_end,class\n";
  for (const auto& g : study.segments) {
    s << Num(g.t_start) << ',' << Num(g.t_end) << ',' << eval::ToString(g.label) << '\n';
  }
  return s.str();
}

std::string PlannerCsv(const DriftStudy& study) {
  std::ostringstream s;
  s << "interval_s,rate_hz,fixes_kept,fixes_dropped,predicted_rms_pos_m,"
       "predicted_rms_yaw_deg,predicted_at_dropped_rms_pos_m,measured_rms_pos_m,note\n";
  for (const auto& r : study.planner) {
    const eval::PlannerPoint& p = r.point;
    s << Num(p.interval_s) << ',' << Num(1.0 / p.interval_s) << ',' << p.fixes_kept << ','
      << p.fixes_dropped << ',' << Num(p.predicted_rms_pos_m) << ','
      << Num(p.predicted_rms_yaw_deg) << ',' << Num(p.predicted_at_dropped_rms_pos_m) << ','
      << Num(p.measured_rms_pos_m) << ',' << Text(PlannerNote(p)) << '\n';
  }
  return s.str();
}

std::string DriftTables(const DriftStudy& study) {
  std::string out;
  auto line = [&out](const std::string& s) { out += s + '\n'; };
  const CrossValidationOptions& cv = study.cv;
  line(fmt::format("held-out fixes: {} fixes, {} folds ({}), guard {:.3g} s; process noise "
                   "fitted per model",
                   study.fixes, cv.folds, eval::ToString(cv.scheme), cv.guard_s));
  line(fmt::format("{:<15} {:>4} {:>6} {:>9} {:>9} {:>8} {:>16} {:>8} {:>8} {:>12} {:>12}",
                   "model", "rank", "fixes", "RMSE mm", "yaw deg", "NLL", "NLL-best +- SE",
                   "NEES", "count sd", "rw (fit)", "rw (emp)"));
  for (const auto& e : study.models) {
    const bool scale = HasScale(e.model);
    const double cfg = scale ? e.rw_sigma_scale : e.rw_sigma_additive;
    const double emp =
        scale ? e.empirical.scale_sd_per_sqrt_s : e.empirical.additive_sd_per_sqrt_s;
    line(fmt::format("{:<15} {:>4} {:>6} {} {} {} {} +- {} {} {} {} {}{}", ToString(e.model),
                     e.rank, e.score.n, Cell(e.score.rmse_pos_m * 1e3, 9, 3),
                     Cell(e.score.rmse_yaw_deg, 9, 4), Cell(e.score.mean_nll, 8, 3),
                     Cell(e.nll_minus_best, 8, 3), Cell(e.nll_minus_best_se, 5, 3),
                     Cell(e.score.mean_nees, 8, 2), Cell(e.count_sigma, 8, 3, 'g'),
                     Cell(cfg, 12, 4, 'g'), Cell(emp, 12, 4, 'g'),
                     e.selected ? "  <- selected" : ""));
  }
  if (std::any_of(study.models.begin(), study.models.end(),
                  [](const ModelEvaluation& e) { return e.model == BiasModel::kNone; })) {
    line("  (rw: '-' for none, which has no bias state)");
  }
  line(SelectionRuleText(study));

  line("");
  line(fmt::format("drift by maneuver (model {}): sensor class: loss counts/m [95% CI], "
                   "counts/rad [95% CI]",
                   ToString(study.best().model)));
  for (const auto& c : study.drift) {
    if (c.readings == 0) continue;
    const std::string note = DriftNote(c, study.rates);
    line(fmt::format("  {} {:<16} {:6.1f} s  {} [{}, {}]  {} [{}, {}]{}", c.sensor,
                     eval::ToString(c.label), c.duration_s, Cell(c.loss_per_m.value, 8, 3, 'g'),
                     Cell(c.loss_per_m.lo, 8, 3, 'g'), Cell(c.loss_per_m.hi, 8, 3, 'g'),
                     Cell(c.loss_per_rad.value, 8, 3, 'g'), Cell(c.loss_per_rad.lo, 8, 3, 'g'),
                     Cell(c.loss_per_rad.hi, 8, 3, 'g'), note.empty() ? "" : "  (" + note + ")"));
  }

  line("");
  line(fmt::format("camera-rate planner (target {:.2f} mm RMS position{}):", study.target_m * 1e3,
                   study.target_is_camera ? ", the camera's own" : ""));
  line(fmt::format("  {:>10} {:>10} {:>14} {:>18} {:>18}", "interval s", "rate Hz",
                   "predicted mm", "predicted@dropped", "measured@dropped"));
  for (const auto& r : study.planner) {
    const eval::PlannerPoint& p = r.point;
    const std::string note = PlannerNote(p);
    line(fmt::format("  {:>10.3g} {:>10.3g} {} {} {}{}", p.interval_s, 1.0 / p.interval_s,
                     Cell(p.predicted_rms_pos_m * 1e3, 14, 3),
                     Cell(p.predicted_at_dropped_rms_pos_m * 1e3, 18, 3),
                     Cell(p.measured_rms_pos_m * 1e3, 18, 3), note.empty() ? "" : "  (" + note + ")"));
  }
  for (const PlannerSkip& s : study.planner_skipped) {
    line(fmt::format("  {:>10.3g} s not run: {}", s.interval_s, s.reason));
  }
  if (study.planner.empty()) {
    line("  no interval run");
  } else if (std::isnan(study.answer.min_rate_hz)) {
    line("  even the shortest interval exceeds the target");
  } else {
    line(fmt::format("  lowest camera rate: {:.3g} Hz (one fix every {:.3g} s){}",
                     study.answer.min_rate_hz, study.answer.max_interval_s,
                     study.answer.bounded ? "" : " or lower (never crosses the target)"));
  }
  if (study.measured_points > 0) {
    line("  from the measured errors at dropped fixes: " +
         (std::isnan(study.measured_answer.min_rate_hz)
              ? std::string("even the shortest decimation exceeds the target")
              : fmt::format("{:.3g} Hz{}", study.measured_answer.min_rate_hz,
                            study.measured_answer.bounded ? "" : " or lower")));
  }
  for (const std::string& w : study.warnings) {
    if (w.rfind("planner:", 0) == 0) line("  warning: " + w.substr(9));
  }
  return out;
}

nlohmann::json DriftConfigJson(const DriftStudy& study, nlohmann::json inputs) {
  const CrossValidationOptions& cv = study.cv;
  const eval::SegmentationOptions& seg = study.segmentation;
  inputs["command"] = "drift";
  inputs["folds"] = cv.folds;
  inputs["guard_s"] = cv.guard_s;
  inputs["scheme"] = eval::ToString(cv.scheme);
  inputs["noise_multipliers"] = cv.rw_multipliers;
  inputs["count_multipliers"] = cv.count_multipliers;
  inputs["grid_walk"] = cv.grid_walk;
  inputs["max_iterations"] = cv.max_iterations;
  inputs["fold_function_tolerance"] = cv.fold_function_tolerance;
  inputs["segmentation"] = {{"still_speed_m_s", seg.still_speed_m_s},
                            {"still_yaw_rate_rad_s", seg.still_yaw_rate_rad_s},
                            {"smoothing_window_s", seg.smoothing_window_s},
                            {"min_run_s", seg.min_run_s},
                            {"rotation_radius_m", seg.rotation_radius_m},
                            {"purity", seg.purity}};
  return inputs;
}

nlohmann::json DriftSummaryJson(const DriftStudy& study) {
  nlohmann::json models = nlohmann::json::array();
  for (const auto& e : study.models) {
    models.push_back({{"model", ToString(e.model)},
                      {"rank", e.rank},
                      {"selected", e.selected},
                      {"mean_nll", e.score.mean_nll},
                      {"mean_nees", e.score.mean_nees},
                      {"count_sigma", e.count_sigma},
                      {"rw_sigma_additive", JsonNum(e.rw_sigma_additive)},
                      {"rw_sigma_scale", JsonNum(e.rw_sigma_scale)},
                      {"nll_by_count_multiplier", e.count_nll},
                      {"nll_by_rw_multiplier", e.rw_nll},
                      {"rmse_pos_m", e.score.rmse_pos_m}});
  }
  nlohmann::json skipped = nlohmann::json::array();
  for (const PlannerSkip& s : study.planner_skipped) {
    skipped.push_back({{"interval_s", s.interval_s}, {"fixes_kept", s.fixes_kept},
                       {"reason", s.reason}});
  }
  const ModelEvaluation& best = study.best();
  const eval::PlannerAnswer& a = study.answer;
  return {{"best_model", ToString(best.model)},
          {"selection_rule", SelectionRuleText(study)},
          {"fixes", study.fixes},
          {"solves", study.solves},
          {"wall_s", study.wall_s},
          {"models", models},
          {"warnings", study.warnings},
          {"planner",
           {{"target_rms_pos_m", study.target_m},
            {"max_interval_s", std::isfinite(a.max_interval_s) ? a.max_interval_s : -1.0},
            {"min_rate_hz", std::isfinite(a.min_rate_hz) ? a.min_rate_hz : -1.0},
            {"bounded", a.bounded},
            {"measured_min_rate_hz", study.measured_points > 0 &&
                                             std::isfinite(study.measured_answer.min_rate_hz)
                                         ? study.measured_answer.min_rate_hz
                                         : -1.0},
            {"skipped_intervals", skipped},
            {"model", ToString(best.model)},
            {"count_sigma", study.planner_smoother.count_sigma},
            {"rw_sigma_additive", study.planner_smoother.bias_rw_sigma_additive},
            {"rw_sigma_scale", study.planner_smoother.bias_rw_sigma_scale}}}};
}

std::vector<std::string> DriftOutputNames() {
  return {"models.csv",     "bias.csv",           "trajectory.csv", "trajectory.tum",
          "segments.csv",   "drift_by_class.csv", "planner.csv",    "drift.json"};
}

std::vector<std::pair<std::string, std::string>> DriftOutputFiles(const DriftStudy& study,
                                                                  const Rig& rig,
                                                                  const std::string& dir,
                                                                  const nlohmann::json& inputs) {
  const ModelEvaluation& best = study.best();
  return {{"models.csv", ModelsCsv(study)},
          {"bias.csv", io::BiasCsvText(dir + "bias.csv", best.full.bias)},
          {"trajectory.csv", io::TrajectoryCsvText(dir + "trajectory.csv", best.full.trajectory)},
          {"trajectory.tum", io::TumText(best.full.trajectory)},  // for evo, as every estimator's
          {"segments.csv", SegmentsCsv(study)},
          {"drift_by_class.csv", DriftByClassCsv(study, rig)},
          {"planner.csv", PlannerCsv(study)},
          {"drift.json",
           io::SidecarJsonText(DriftConfigJson(study, inputs), DriftSummaryJson(study))}};
}

std::vector<std::string> DriftFigureNames() {
  return {"bias.png", "drift_by_class.png", "planner.png"};
}

std::vector<std::string> FiguresWrittenSince(const std::string& dir,
                                             std::filesystem::file_time_type since) {
  std::vector<std::string> written;
  for (const std::string& name : DriftFigureNames()) {
    std::error_code ec;
    const std::filesystem::path p = std::filesystem::path(dir) / name;
    const auto t = std::filesystem::last_write_time(p, ec);
    if (!ec && t >= since) written.push_back(name);
  }
  return written;
}

}  // namespace ofsfuse::research
