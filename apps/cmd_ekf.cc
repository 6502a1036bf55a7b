// ofsfuse ekf --rig R --ofs O --camera C --out T [--tum F] [--bias-out B]
//             [--bias-model none|additive|scale|additive+scale] [--rts | --map] [tuning flags]
// The EKF baseline with bias states and the camera as a measurement (baseline/ekf.h); --map
// solves the same model as a factor graph instead (graph/process_model_smoother.h).
#include <fmt/core.h>

#include <chrono>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "apps/commands.h"
#include "baseline/ekf.h"
#include "core/error.h"
#include "io/files.h"
#include "io/output_set.h"
#include "graph/process_model_smoother.h"
#include "graph/smoother_options.h"
#include "pipeline/model_settings.h"
#include "pipeline/options_json.h"

namespace ofsfuse {
namespace {

struct EkfArgs {
  std::string rig, ofs, camera, out, tum, bias_out;
  std::string bias_model = "scale";
  bool quiet = false;
  bool map = false;  // --map: the EKF's model as a factor graph, MAP by sparse LM
  baseline::EkfOptions options;
};

// --map: the process-model smoother on the EKF's options (no gate, no twist ceiling: the
// graph's differences from the filter, graph/process_model_smoother.h).
void RunMapCommand(EkfArgs& args) {
  const auto t_start = std::chrono::steady_clock::now();
  args.options.bias_model = ParseBiasModel(args.bias_model);
  io::OutputSet outputs("ekf --map");
  outputs.AddEstimatorPaths(args.rig, args.ofs, args.camera, args.out, args.tum);
  outputs.AddOutput("--bias-out", args.bias_out);
  outputs.CheckPaths();
  const Rig rig = io::ReadRigYaml(args.rig);
  const OfsLog ofs = io::ReadOfsCsv(args.ofs, static_cast<int>(rig.sensors.size()));
  const std::vector<CameraFix> fixes = io::ReadCameraCsv(args.camera);
  const graph::ProcessModelResult r = graph::RunProcessModelSmoother(rig, ofs, fixes, args.options);
  outputs.Stage(args.out, io::TrajectoryCsvText(args.out, r.smoothed));
  if (!args.tum.empty()) outputs.Stage(args.tum, io::TumText(r.smoothed));
  if (!args.bias_out.empty()) outputs.Stage(args.bias_out, io::BiasCsvText(args.bias_out, r.bias));
  const graph::ProcessModelSummary& s = r.summary;
  const double total_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  const nlohmann::json config = {{"command", "ekf --map"},
                                 {"estimator", "ekf_model_map"},
                                 {"rig", args.rig},
                                 {"ofs", args.ofs},
                                 {"camera", args.camera},
                                 {"options", pipeline::EkfOptionsJson(args.options)}};
  const nlohmann::json summary = {{"epochs_out", s.epochs_out},
                                  {"states", s.states},
                                  {"factors", s.factors},
                                  {"readings_used", s.readings_used},
                                  {"fixes_used", s.fixes_used},
                                  {"iterations", s.iterations},
                                  {"final_cost", s.final_cost},
                                  {"converged", s.converged},
                                  {"covariance_ok", s.covariance_ok},
                                  {"total_time_s", total_s}};
  outputs.Stage(io::SidecarPath(args.out), io::SidecarJsonText(config, summary));
  outputs.Commit();
  if (!s.converged) fmt::print(stderr, "ekf --map: warning: the solve did not converge\n");
  if (args.quiet) return;
  fmt::print(stderr,
             "ekf --map: the EKF's model as a factor graph: {} epochs, {} states, {} factors; "
             "{} readings, {} fixes; {} LM iterations{}; {:.3f} s; wrote {}\n",
             s.epochs_out, s.states, s.factors, s.readings_used, s.fixes_used, s.iterations,
             s.covariance_ok ? "" : " (no covariance)", total_s, args.out);
}

void RunEkfCommand(EkfArgs& args) {
  const auto t_start = std::chrono::steady_clock::now();
  args.options.bias_model = ParseBiasModel(args.bias_model);
  io::OutputSet outputs("ekf");
  outputs.AddEstimatorPaths(args.rig, args.ofs, args.camera, args.out, args.tum);
  outputs.AddOutput("--bias-out", args.bias_out);
  outputs.CheckPaths();
  const Rig rig = io::ReadRigYaml(args.rig);
  const OfsLog ofs = io::ReadOfsCsv(args.ofs, static_cast<int>(rig.sensors.size()));
  const std::vector<CameraFix> fixes = io::ReadCameraCsv(args.camera);
  const auto t_read = std::chrono::steady_clock::now();
  const baseline::EkfResult result = baseline::RunEkf(rig, ofs, fixes, args.options);
  const auto t_run = std::chrono::steady_clock::now();

  const Trajectory& traj = result.best();
  outputs.Stage(args.out, io::TrajectoryCsvText(args.out, traj));
  if (!args.tum.empty()) outputs.Stage(args.tum, io::TumText(traj));
  const std::vector<BiasSample>& bias =
      args.options.rts ? result.bias_smoothed : result.bias_filtered;
  if (!args.bias_out.empty()) outputs.Stage(args.bias_out, io::BiasCsvText(args.bias_out, bias));

  const baseline::EkfSummary& s = result.summary;
  const double run_s = std::chrono::duration<double>(t_run - t_read).count();
  const double total_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  // The model against the smoother's defaults (the shared model, pipeline/model_settings.h).
  const std::vector<pipeline::ModelSetting> model = pipeline::CompareModels(
      graph::BatchSmootherOptions(), args.options, baseline::ThesisKfOptions());
  const nlohmann::json config = {
      {"command", "ekf"},
      {"estimator", args.options.rts ? "ekf+rts" : "ekf"},
      {"rig", args.rig},
      {"ofs", args.ofs},
      {"camera", args.camera},
      {"options", pipeline::EkfOptionsJson(args.options)},
      {"model", pipeline::ModelSettingsJson(model)},
      {"model_differences", pipeline::ModelDifferences(model)}};
  const nlohmann::json summary = {{"epochs_in", s.epochs_in},
                                  {"epochs_out", s.epochs_out},
                                  {"epochs_skipped_before_first_fix", s.epochs_skipped},
                                  {"epochs_no_reading", s.epochs_no_reading},
                                  {"readings_used", s.readings_used},
                                  {"readings_dropped", s.readings_dropped},
                                  {"readings_out_of_range", s.readings_out_of_range},
                                  {"readings_across_gap", s.readings_across_gap},
                                  {"time_gaps", s.time_gaps},
                                  {"fixes_in", s.fixes_in},
                                  {"fixes_used", s.fixes_used},
                                  {"fixes_gated", s.fixes_gated},
                                  {"fixes_outside", s.fixes_outside},
                                  {"reinitialisations", s.reinitialisations},
                                  {"mean_fix_nis", s.mean_fix_nis},
                                  {"t_first", traj.points.front().t},
                                  {"t_last", traj.points.back().t},
                                  {"filter_time_s", run_s},
                                  {"total_time_s", total_s}};
  outputs.Stage(io::SidecarPath(args.out), io::SidecarJsonText(config, summary));
  outputs.Commit();
  if (s.readings_out_of_range > 0) {
    fmt::print(stderr,
               "ekf: warning: {} OFS readings beyond the sensor's range (rig max_count, "
               "limits.max_speed_m_s) left out\n",
               s.readings_out_of_range);
  }
  if (s.fixes_in >= 10 && s.fixes_gated * 10 > s.fixes_in) {
    // More than 10 % of the fixes rejected: the filter disagrees with the camera (diverged,
    // or the camera is wrong): the result must not pass silently (issue 17: 100 fixes gated
    // on a 1-hour log, 16.8 m error, no warning).
    fmt::print(stderr,
               "ekf: warning: {} of {} camera fixes gated: the filter and the camera disagree "
               "(divergence or bad fixes); check the result against the fixes\n",
               s.fixes_gated, s.fixes_in);
  }
  if (s.time_gaps > 0) {
    fmt::print(stderr,
               "ekf: warning: {} time gap{} longer than max_gap_s: readings left out, pose "
               "re-anchored by the next fix\n",
               s.time_gaps, s.time_gaps == 1 ? "" : "s");
  }

  if (args.quiet) return;
  fmt::print(stderr,
             "ekf{}: {} epochs in, {} out ({} before the first fix skipped, {} without a "
             "reading); fixes: {} in, {} used, {} gated (innovation NIS > {:g}), {} outside the "
             "log, {} re-initialisation{}; mean fix NIS {:.2f} (expected 3); filter {:.3f} s, "
             "total {:.3f} s; wrote {}{}\n",
             args.options.rts ? "+rts" : "", s.epochs_in, s.epochs_out, s.epochs_skipped,
             s.epochs_no_reading, s.fixes_in, s.fixes_used, s.fixes_gated, args.options.gate_chi2,
             s.fixes_outside, s.reinitialisations, s.reinitialisations == 1 ? "" : "s",
             s.mean_fix_nis, run_s, total_s, args.out, args.tum.empty() ? "" : " and " + args.tum);
}

void SetupEkf(CLI::App& app) {
  auto args = std::make_shared<EkfArgs>();
  // The OFS model settings are the smoother's defaults (one model, pipeline/model_settings.h).
  args->options = pipeline::EkfWithSharedModel(graph::BatchSmootherOptions());
  baseline::EkfOptions& o = args->options;
  CLI::App* cmd =
      app.add_subcommand("ekf",
                         "EKF baseline: OFS counts with bias states, camera fixes as measurements, "
                         "optional RTS smoother");
  cmd->add_option("--rig", args->rig, "rig.yaml")->required();
  cmd->add_option("--ofs", args->ofs, "ofs.csv")->required();
  cmd->add_option("--camera", args->camera, "camera.csv")->required();
  cmd->add_option("--out", args->out, "output trajectory CSV (+ sidecar .json)")->required();
  cmd->add_option("--tum", args->tum, "also write the TUM format here");
  cmd->add_option("--bias-out", args->bias_out, "bias.csv of the bias states");
  cmd->add_option("--bias-model", args->bias_model, "none | additive | scale | additive+scale")
      ->capture_default_str();
  cmd->add_flag("--quiet", args->quiet, "no summary on stderr (warnings are still printed)");
  auto* rts = cmd->add_flag("--rts", o.rts,
                            "add the Rauch-Tung-Striebel backward pass (smoothed output)");
  cmd->add_flag("--map", args->map,
                "solve the EKF's model as a factor graph by sparse LM (its MAP smoother; no gate, "
                "no twist ceiling, no time gaps)")
      ->excludes(rts);
  cmd->add_option("--gate-chi2", o.gate_chi2,
                  "camera gate on the squared Mahalanobis innovation (<= 0: off)")
      ->capture_default_str();
  cmd->add_option("--reinit-after-gated", o.reinit_after_gated,
                  "re-initialise after this many consecutive gated fixes (0: never)")
      ->capture_default_str();
  cmd->add_option("--count-sigma", o.count_sigma,
                  "count noise per axis per reading, counts (<= 0: the rig's)")
      ->capture_default_str();
  cmd->add_option("--min-squal", o.min_squal, "drop readings with squal below this")
      ->check(CLI::Range(0, 256))
      ->capture_default_str();
  cmd->add_flag("--drop-saturated", o.drop_saturated,
                "drop readings at -128 or +127 (one register read per row; the default, as the "
                "smoother's drop_saturated)");
  cmd->add_flag_callback(
      "--keep-saturated", [&o] { o.drop_saturated = false; },
      "use readings at -128 or +127 (rows that sum several register reads)");
  cmd->add_option("--twist-rate-sigma-xy", o.twist_rate_sigma_xy,
                  "random walk of (vx, vy), m/s^2/sqrt(Hz)")
      ->capture_default_str();
  cmd->add_option("--twist-rate-sigma-yaw", o.twist_rate_sigma_yaw,
                  "random walk of wz, rad/s^2/sqrt(Hz)")
      ->capture_default_str();
  cmd->add_option("--bias-additive-sigma0", o.bias_additive_sigma0,
                  "initial sd of the additive bias, counts/s")
      ->capture_default_str();
  cmd->add_option("--bias-additive-rw", o.bias_additive_rw,
                  "random walk of the additive bias, counts/s/sqrt(s)")
      ->capture_default_str();
  cmd->add_option("--bias-scale-sigma0", o.bias_scale_sigma0, "initial sd of the scale error")
      ->capture_default_str();
  cmd->add_option("--bias-scale-rw", o.bias_scale_rw, "random walk of the scale error, 1/sqrt(s)")
      ->capture_default_str();
  cmd->add_option("--bias-output-dt", o.bias_output_dt, "spacing of the bias.csv rows, s")
      ->capture_default_str();
  cmd->callback([args]() {
    if (args->map) {
      RunMapCommand(*args);
    } else {
      RunEkfCommand(*args);
    }
  });
}

const bool registered = RegisterCommand(&SetupEkf);

}  // namespace
}  // namespace ofsfuse
