// ofsfuse drift --rig R --ofs O --camera C --out DIR [--folds K] [--target-error M]
//               [--scheme interleaved|contiguous] [--models a,b,..] [--config Y]
//               [--intervals s1,s2,..] [--noise-multipliers m1,m2,..] [--guard S] [--quiet] [--no-plots]
// Drift-model research (issue 7): which bias model fits (k-fold held-out fixes), how the drift
// depends on the maneuver, and the camera rate the run needs. Writes DIR/models.csv,
// drift_by_class.csv, planner.csv, bias.csv (best model), segments.csv, drift.json, and the figures
// of /usr/bin/python3 scripts/plot_drift.py DIR (unless --no-plots).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "core/error.h"
#include "eval/drift_maneuver.h"
#include "eval/drift_models.h"
#include "eval/drift_planner.h"
#include "research/cross_validation.h"
#include "graph/smoother_config.h"
#include "io/files.h"
#include "io/output_set.h"
#include "pipeline/run.h"

namespace ofsfuse {
namespace {

struct DriftArgs {
  std::string rig, ofs, camera, out, config, scheme = "interleaved";
  std::vector<std::string> models;
  std::vector<double> intervals;
  std::vector<double> noise_multipliers = research::CrossValidationOptions().rw_multipliers;
  std::vector<double> count_multipliers = research::CrossValidationOptions().count_multipliers;
  int folds = 5;
  double guard = -1.0;  // < 0: 1.5 x the median fix spacing
  double target_error = 0.0;
  bool quiet = false;
  bool no_plots = false;
};

// "%.6g", empty for NaN (CSV readers take an empty field as missing).
std::string Num(double v) { return std::isfinite(v) ? fmt::format("{:.6g}", v) : ""; }

std::string ModelsCsv(const std::vector<research::ModelEvaluation>& ev) {
  std::ostringstream s;
  s << "model,rank,selected,nll_minus_best,nll_minus_best_se,n_heldout,rmse_pos_m,rmse_yaw_deg,"
       "mean_nll,mean_nees,count_sigma,"
       "rw_sigma_additive,rw_sigma_scale,empirical_sd_additive,empirical_sd_scale,"
       "full_ofs_chi2_per_dof,time_s\n";
  for (const auto& e : ev) {
    double chi2 = NAN;
    for (const auto& f : e.full.factors) {
      if (f.type == "ofs") chi2 = f.chi2_per_dof;
    }
    s << ToString(e.model) << ',' << e.rank << ',' << (e.selected ? 1 : 0) << ','
      << Num(e.nll_minus_best) << ',' << Num(e.nll_minus_best_se) << ',' << e.score.n << ','
      << Num(e.score.rmse_pos_m) << ',' << Num(e.score.rmse_yaw_deg) << ',' << Num(e.score.mean_nll) << ','
      << Num(e.score.mean_nees) << ',' << Num(e.count_sigma) << ','
      << Num(e.rw_sigma_additive) << ',' << Num(e.rw_sigma_scale) << ',' << Num(e.empirical.additive_sd_per_sqrt_s) << ','
      << Num(e.empirical.scale_sd_per_sqrt_s) << ',' << Num(chi2) << ',' << Num(e.time_s) << '\n';
  }
  return s.str();
}

std::string Ci(const eval::RatioCi& r) {
  return Num(r.value) + ',' + Num(r.lo) + ',' + Num(r.hi);
}

std::string DriftCsv(const Rig& rig, const std::vector<eval::ClassDrift>& d) {
  std::ostringstream s;
  s << "sensor,name,class,readings,duration_s,travel_m,turn_rad,"
       "loss_per_m,loss_per_m_lo,loss_per_m_hi,loss_fraction,loss_fraction_lo,loss_fraction_hi,"
       "loss_per_rad,loss_per_rad_lo,loss_per_rad_hi,rate_x,rate_x_lo,rate_x_hi,"
       "rate_y,rate_y_lo,rate_y_hi,bias_rate_unit,bias_rate_x,bias_rate_x_lo,bias_rate_x_hi,"
       "bias_rate_y,bias_rate_y_lo,bias_rate_y_hi\n";
  for (const auto& c : d) {
    s << c.sensor << ',' << rig.sensors[c.sensor].name << ',' << eval::ToString(c.label) << ','
      << c.readings << ',' << Num(c.duration_s) << ',' << Num(c.travel_m) << ','
      << Num(c.turn_rad) << ',' << Ci(c.loss_per_m) << ',' << Ci(c.loss_fraction) << ','
      << Ci(c.loss_per_rad) << ',' << Ci(c.rate_x) << ',' << Ci(c.rate_y) << ','
      << c.bias_rate_unit << ',' << Ci(c.bias_rate_x) << ',' << Ci(c.bias_rate_y) << '\n';
  }
  return s.str();
}

void RunDrift(const DriftArgs& args) {
  research::CrossValidationOptions cv;
  if (!args.config.empty()) {
    graph::ApplySmootherYaml(io::ReadFile(args.config), args.config, &cv.smoother);
  }
  cv.folds = args.folds;
  cv.scheme = eval::ParseFoldScheme(args.scheme);
  cv.count_multipliers = args.count_multipliers;
  cv.rw_multipliers = args.noise_multipliers;
  if (!args.models.empty()) {
    cv.models.clear();
    for (const std::string& m : args.models) cv.models.push_back(ParseBiasModel(m));
  }
  if (!args.quiet) cv.progress = &std::cerr;
  if (args.target_error < 0.0) throw InputError("--target-error: must be >= 0");
  const graph::BatchSmoother check(cv.smoother);  // validates the options before any I/O
  (void)check;

  const std::string dir = args.out + "/";
  // Every output in DIR is staged and renamed together at the end (io/output_set.h).
  io::OutputSet outputs("drift");
  outputs.AddInput("--rig", args.rig);
  outputs.AddInput("--ofs", args.ofs);
  outputs.AddInput("--camera", args.camera);
  outputs.AddInput("--config", args.config);
  for (const char* name : {"models.csv", "bias.csv", "trajectory.csv", "segments.csv",
                           "drift_by_class.csv", "planner.csv", "drift.json"}) {
    outputs.AddOutput("--out (" + std::string(name) + ")", dir + name);
  }
  outputs.CheckPaths();

  const Rig rig = io::ReadRigYaml(args.rig);
  const OfsLog ofs = io::ReadOfsCsv(args.ofs, static_cast<int>(rig.sensors.size()));
  const std::vector<CameraFix> fixes = research::FixesInSpan(ofs, io::ReadCameraCsv(args.camera));
  if (static_cast<int>(fixes.size()) < std::max(3, args.folds)) {
    throw InputError(args.camera + ": " + std::to_string(fixes.size()) +
                     " fixes inside the OFS log; drift needs at least max(3, --folds)");
  }
  {
    // Guard: by default 1.5 median fix spacings, so that a held-out fix's nearest training fixes
    // are two periods away (the drift over one period alone is often below the camera noise).
    std::vector<double> dts;
    for (size_t j = 1; j < fixes.size(); ++j) dts.push_back(fixes[j].t - fixes[j - 1].t);
    std::nth_element(dts.begin(), dts.begin() + dts.size() / 2, dts.end());
    cv.guard_s = args.guard >= 0.0 ? args.guard : 1.5 * dts[dts.size() / 2];
  }
  std::filesystem::create_directories(args.out);

  // 1. Models by held-out fixes.
  const std::vector<research::ModelEvaluation> ev = research::CrossValidateModels(rig, ofs, fixes, cv);
  outputs.Stage(dir + "models.csv", ModelsCsv(ev));
  // The model every later part uses: the one-standard-error choice (research::ModelEvaluation).
  const research::ModelEvaluation* best = &ev.front();
  for (const auto& e : ev) {
    if (e.rank == 1) best = &e;
  }
  for (const auto& e : ev) {
    if (e.selected) best = &e;
  }
  outputs.Stage(dir + "bias.csv", io::BiasCsvText(dir + "bias.csv", best->full.bias));
  outputs.Stage(dir + "trajectory.csv",
                io::TrajectoryCsvText(dir + "trajectory.csv", best->full.trajectory));

  // 2. Drift by maneuver, on the best model's fit.
  eval::SegmentationOptions seg_options;
  {
    double r = 0;
    for (const OfsSensor& sensor : rig.sensors) r += sensor.p_B.norm() / rig.sensors.size();
    if (r > 0.0) seg_options.rotation_radius_m = r;
  }
  const std::vector<eval::MotionClass> labels =
      eval::ClassifyMotion(best->full.trajectory, seg_options);
  const std::vector<eval::MotionSegment> segments = eval::Segments(best->full.trajectory, labels);
  {
    std::ostringstream s;
    s << "t_start,t_end,class\n";
    for (const auto& g : segments) {
      s << Num(g.t_start) << ',' << Num(g.t_end) << ',' << eval::ToString(g.label) << '\n';
    }
    outputs.Stage(dir + "segments.csv", s.str());
  }
  // Loss per metre by the interval regression between consecutive fixes (eval/drift_maneuver.h).
  eval::DriftRateOptions rate_options;
  for (const CameraFix& f : fixes) rate_options.interval_edges_s.push_back(f.t);
  const std::vector<eval::ClassDrift> drift =
      eval::DriftByClass(rig, ofs, best->full.trajectory, labels, best->full.bias, rate_options);
  outputs.Stage(dir + "drift_by_class.csv", DriftCsv(rig, drift));

  // 3. Planner: the best model with its process noise fitted by held-out likelihood.
  research::PlannerOptions po;
  po.smoother = best->options;
  po.intervals_s = args.intervals;
  po.progress = cv.progress;
  const std::vector<research::PlannerRun> runs = research::PlanCameraRate(rig, ofs, fixes, po);
  std::vector<Eigen::Matrix3d> fix_covs;
  for (const CameraFix& f : fixes) fix_covs.push_back(CameraFixCovariance(rig, f));
  const double target = args.target_error > 0.0 ? args.target_error
                                                : eval::CameraRmsPosition(fix_covs);
  std::vector<eval::PlannerPoint> points;
  {
    std::ostringstream s;
    s << "interval_s,rate_hz,fixes_kept,fixes_dropped,predicted_rms_pos_m,"
         "predicted_rms_yaw_deg,predicted_at_dropped_rms_pos_m,measured_rms_pos_m\n";
    for (const auto& r : runs) {
      const eval::PlannerPoint& p = r.point;
      points.push_back(p);
      s << Num(p.interval_s) << ',' << Num(1.0 / p.interval_s) << ',' << p.fixes_kept << ','
        << p.fixes_dropped << ',' << Num(p.predicted_rms_pos_m) << ','
        << Num(p.predicted_rms_yaw_deg) << ',' << Num(p.predicted_at_dropped_rms_pos_m) << ','
        << Num(p.measured_rms_pos_m) << '\n';
    }
    outputs.Stage(dir + "planner.csv", s.str());
  }
  const eval::PlannerAnswer answer = eval::LowestRate(points, target);
  // The same read off the errors measured at the dropped fixes (where there are any): the check
  // of the model's answer on this run.
  std::vector<eval::PlannerPoint> measured_points;
  for (eval::PlannerPoint p : points) {
    if (!std::isfinite(p.measured_rms_pos_m)) continue;
    p.predicted_rms_pos_m = p.measured_rms_pos_m;
    measured_points.push_back(p);
  }
  const eval::PlannerAnswer measured_answer = eval::LowestRate(measured_points, target);

  // Table on stdout.
  std::printf("held-out fixes: %d folds (%s), guard %.3g s; process noise fitted per model\n",
              cv.folds, eval::ToString(cv.scheme).c_str(), cv.guard_s);
  std::printf("%-15s %4s %6s %9s %9s %8s %16s %8s %8s %12s %12s\n", "model", "rank", "fixes",
              "RMSE mm", "yaw deg", "NLL", "NLL-best +- SE", "NEES", "count sd", "rw (fit)",
              "rw (emp)");
  for (const auto& e : ev) {
    const bool scale = HasScale(e.model);
    const double cfg = scale ? e.rw_sigma_scale : e.rw_sigma_additive;
    const double emp =
        scale ? e.empirical.scale_sd_per_sqrt_s : e.empirical.additive_sd_per_sqrt_s;
    std::printf("%-15s %4d %6d %9.3f %9.4f %8.3f %8.3f +- %5.3f %8.2f %8.3g %12.4g %12.4g%s\n",
                ToString(e.model).c_str(), e.rank, e.score.n, e.score.rmse_pos_m * 1e3,
                e.score.rmse_yaw_deg, e.score.mean_nll, e.nll_minus_best, e.nll_minus_best_se,
                e.score.mean_nees, e.count_sigma, cfg, emp, e.selected ? "  <- selected" : "");
  }
  std::printf("\ndrift by maneuver (model %s): sensor class: loss counts/m [95%% CI], "
              "counts/rad [95%% CI]\n",
              ToString(best->model).c_str());
  for (const auto& c : drift) {
    if (c.readings == 0) continue;
    std::printf("  %d %-16s %6.1f s  %8.3g [%8.3g, %8.3g]  %8.3g [%8.3g, %8.3g]\n", c.sensor,
                eval::ToString(c.label).c_str(), c.duration_s, c.loss_per_m.value,
                c.loss_per_m.lo, c.loss_per_m.hi, c.loss_per_rad.value, c.loss_per_rad.lo,
                c.loss_per_rad.hi);
  }
  std::printf("\ncamera-rate planner (target %.2f mm RMS position):\n", target * 1e3);
  std::printf("  %10s %10s %14s %18s %18s\n", "interval s", "rate Hz", "predicted mm",
              "predicted@dropped", "measured@dropped");
  for (const auto& p : points) {
    std::printf("  %10.3g %10.3g %14.3f %18.3f %18.3f\n", p.interval_s, 1.0 / p.interval_s,
                p.predicted_rms_pos_m * 1e3, p.predicted_at_dropped_rms_pos_m * 1e3,
                p.measured_rms_pos_m * 1e3);
  }
  if (std::isnan(answer.min_rate_hz)) {
    std::printf("  even the shortest interval exceeds the target\n");
  } else {
    std::printf("  lowest camera rate: %.3g Hz (one fix every %.3g s)%s\n", answer.min_rate_hz,
                answer.max_interval_s, answer.bounded ? "" : " or lower (never crosses the target)");
  }
  if (!measured_points.empty()) {
    std::printf("  from the measured errors at dropped fixes: %s\n",
                std::isnan(measured_answer.min_rate_hz)
                    ? "even the shortest decimation exceeds the target"
                    : fmt::format("{:.3g} Hz{}", measured_answer.min_rate_hz,
                                  measured_answer.bounded ? "" : " or lower")
                          .c_str());
  }
  for (const auto& p : points) {
    // Measured well above the model's claim: the drift is not the fitted Gaussian random walk.
    if (p.fixes_dropped >= 5 && p.measured_rms_pos_m > 1.5 * p.predicted_at_dropped_rms_pos_m) {
      std::printf("  warning: at %.3g s the measured error is %.1fx the predicted one: the "
                  "model's rate is optimistic for this run\n",
                  p.interval_s, p.measured_rms_pos_m / p.predicted_at_dropped_rms_pos_m);
    }
  }

  nlohmann::json models = nlohmann::json::array();
  for (const auto& e : ev) {
    models.push_back({{"model", ToString(e.model)},
                      {"rank", e.rank},
                      {"selected", e.selected},
                      {"mean_nll", e.score.mean_nll},
                      {"mean_nees", e.score.mean_nees},
                      {"count_sigma", e.count_sigma},
                      {"rw_sigma_additive", std::isfinite(e.rw_sigma_additive)
                                                ? nlohmann::json(e.rw_sigma_additive)
                                                : nlohmann::json()},
                      {"rw_sigma_scale", std::isfinite(e.rw_sigma_scale)
                                             ? nlohmann::json(e.rw_sigma_scale)
                                             : nlohmann::json()},
                      {"nll_by_count_multiplier", e.count_nll},
                      {"nll_by_rw_multiplier", e.rw_nll},
                      {"rmse_pos_m", e.score.rmse_pos_m}});
  }
  const nlohmann::json config = {{"command", "drift"},
                                 {"rig", args.rig},
                                 {"ofs", args.ofs},
                                 {"camera", args.camera},
                                 {"folds", cv.folds},
                                 {"guard_s", cv.guard_s},
                                 {"scheme", eval::ToString(cv.scheme)},
                                 {"config_file", args.config},
                                 {"noise_multipliers", args.noise_multipliers},
                                 {"count_multipliers", args.count_multipliers},
                                 {"segmentation",
                                  {{"still_speed_m_s", seg_options.still_speed_m_s},
                                   {"still_yaw_rate_rad_s", seg_options.still_yaw_rate_rad_s},
                                   {"smoothing_window_s", seg_options.smoothing_window_s},
                                   {"min_run_s", seg_options.min_run_s},
                                   {"rotation_radius_m", seg_options.rotation_radius_m},
                                   {"purity", seg_options.purity}}}};
  const nlohmann::json summary = {
      {"best_model", ToString(best->model)},
      {"models", models},
      {"planner",
       {{"target_rms_pos_m", target},
        {"max_interval_s", std::isfinite(answer.max_interval_s) ? answer.max_interval_s : -1.0},
        {"min_rate_hz", std::isfinite(answer.min_rate_hz) ? answer.min_rate_hz : -1.0},
        {"bounded", answer.bounded},
        {"measured_min_rate_hz",
         std::isfinite(measured_answer.min_rate_hz) ? measured_answer.min_rate_hz : -1.0},
        {"model", ToString(best->model)},
        {"count_sigma", po.smoother.count_sigma},
        {"rw_sigma_additive", po.smoother.bias_rw_sigma_additive},
        {"rw_sigma_scale", po.smoother.bias_rw_sigma_scale}}}};
  outputs.Stage(io::SidecarPath(dir + "drift"), io::SidecarJsonText(config, summary));
  outputs.Commit();
  if (!args.quiet) {
    std::fprintf(stderr, "drift: wrote %s{models,drift_by_class,planner,bias,segments}.csv\n",
                 dir.c_str());
  }
  // The figures: the analysis is complete without them, so a missing script or matplotlib is a
  // warning, not a failure.
  if (!args.no_plots) {
    const std::string script = pipeline::FindScript("plot_drift.py");
    if (script.empty()) {
      std::fprintf(stderr, "warning: scripts/plot_drift.py not found: no figures\n");
    } else if (pipeline::RunPythonScript("/usr/bin/python3", script, {args.out}) != 0) {
      std::fprintf(stderr, "warning: '/usr/bin/python3 %s %s' failed: no figures\n",
                   script.c_str(), args.out.c_str());
    } else if (!args.quiet) {
      std::fprintf(stderr, "drift: figures bias.png, drift_by_class.png, planner.png in %s\n",
                   args.out.c_str());
    }
  }
}

void SetupDrift(CLI::App& app) {
  auto args = std::make_shared<DriftArgs>();
  CLI::App* cmd = app.add_subcommand(
      "drift", "Drift research: bias models by held-out fixes, drift by maneuver, camera rate");
  cmd->add_option("--rig", args->rig, "rig.yaml")->required();
  cmd->add_option("--ofs", args->ofs, "ofs.csv")->required();
  cmd->add_option("--camera", args->camera, "camera.csv")->required();
  cmd->add_option("--out", args->out, "output directory")->required();
  cmd->add_option("--folds", args->folds, "k of the k-fold over fixes (default 5)")
      ->check(CLI::Range(2, 1000000));
  cmd->add_option("--guard", args->guard,
                  "s: training fixes this close to a held-out fix are dropped too "
                  "(default 1.5 x the median fix spacing; 0: none)")
      ->check(CLI::Range(0.0, 1e6));
  cmd->add_option("--target-error", args->target_error,
                  "planner target RMS position error, m (default: the camera's own RMSE)")
      ->check(CLI::Range(1e-9, 1e3));
  cmd->add_option("--scheme", args->scheme, "fold scheme (default interleaved)")
      ->check(CLI::IsMember({"interleaved", "contiguous"}));
  cmd->add_option("--models", args->models, "bias models to compare (default all five)")
      ->delimiter(',')
      ->check(CLI::IsMember({"none", "additive", "scale", "additive+scale", "lostcount"}));
  cmd->add_option("--config", args->config, "smoother.yaml (BatchSmootherOptions fields)");
  cmd->add_option("--intervals", args->intervals,
                  "planner fix intervals, s (default: 1,2,3,5,8,12,20 x the median spacing)")
      ->delimiter(',')
      ->check(CLI::Range(1e-3, 1e6));
  cmd->add_option("--noise-multipliers", args->noise_multipliers,
                  "random-walk multipliers tried when fitting the process noise")
      ->delimiter(',')
      ->check(CLI::Range(1e-6, 1e6));
  cmd->add_option("--count-multipliers", args->count_multipliers,
                  "count-sigma multipliers tried when fitting the count noise")
      ->delimiter(',')
      ->check(CLI::Range(1e-6, 1e6));
  cmd->add_flag("--quiet", args->quiet, "no progress on stderr");
  cmd->add_flag("--no-plots", args->no_plots,
                "skip the figures (scripts/plot_drift.py with /usr/bin/python3)");
  cmd->callback([args]() { RunDrift(*args); });
}

const bool registered = RegisterCommand(&SetupDrift);

}  // namespace
}  // namespace ofsfuse
