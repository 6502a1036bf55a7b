// ofsfuse kf --rig R --ofs O --camera C --out T [--tum F] [--integration incremental|cumulative]
//            [--quiet]
// The seed thesis' KF + bias reset baseline (baseline/thesis_kf.h).
#include <fmt/core.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>

#include "apps/commands.h"
#include "baseline/thesis_kf.h"
#include "core/error.h"
#include "io/files.h"
#include "io/output_set.h"
#include "pipeline/model_settings.h"
#include "pipeline/options_json.h"

namespace ofsfuse {
namespace {

struct KfArgs {
  std::string rig, ofs, camera, out, tum;
  std::string integration = "incremental";
  bool quiet = false;
  baseline::ThesisKfTuning tuning;
};

void RunKf(const KfArgs& args) {
  baseline::ThesisKfOptions options;
  options.tuning = args.tuning;
  options.integration = baseline::ParseOfsIntegration(args.integration);
  io::OutputSet outputs("kf");
  outputs.AddEstimatorPaths(args.rig, args.ofs, args.camera, args.out, args.tum);
  outputs.CheckPaths();
  const Rig rig = io::ReadRigYaml(args.rig);
  const OfsLog ofs = io::ReadOfsCsv(args.ofs, static_cast<int>(rig.sensors.size()));
  const std::vector<CameraFix> fixes = io::ReadCameraCsv(args.camera);
  const baseline::ThesisKfResult result = baseline::RunThesisKfDetailed(rig, ofs, fixes, options);
  outputs.Stage(args.out, io::TrajectoryCsvText(args.out, result.trajectory));
  if (!args.tum.empty()) outputs.Stage(args.tum, io::TumText(result.trajectory));

  double max_bias_xy = 0.0, max_bias_yaw = 0.0;
  for (const baseline::BiasReset& r : result.resets) {
    max_bias_xy = std::max(max_bias_xy, r.bias.head<2>().norm());
    max_bias_yaw = std::max(max_bias_yaw, std::abs(r.bias.z()));
  }
  const nlohmann::json config = {{"command", "kf"},
                                 {"estimator", "thesis_kf"},
                                 {"rig", args.rig},
                                 {"ofs", args.ofs},
                                 {"camera", args.camera},
                                 {"options", pipeline::KfOptionsJson(options)},
                                 {"model", pipeline::kThesisKfModel}};
  const nlohmann::json summary = {{"epochs_out", result.trajectory.points.size()},
                                  {"epochs_in", ofs.epochs.size()},
                                  {"fixes", fixes.size()},
                                  {"resets", result.resets.size()},
                                  {"fixes_ignored", result.fixes_ignored},
                                  {"readings_implausible", result.readings_implausible},
                                  {"t_first", result.trajectory.points.front().t},
                                  {"max_reset_bias_xy_m", max_bias_xy},
                                  {"max_reset_bias_yaw_rad", max_bias_yaw}};
  outputs.Stage(io::SidecarPath(args.out), io::SidecarJsonText(config, summary));
  outputs.Commit();
  if (result.readings_implausible > 0) {
    std::fprintf(stderr,
                 "kf: warning: %d OFS readings left out as implausible (beyond the sensor's "
                 "range or across a time gap, docs/reliability.md)\n",
                 result.readings_implausible);
  }
  if (args.quiet) return;
  const size_t n_out = result.trajectory.points.size();
  fmt::print(stderr,
             "kf: {} epoch{} in, {} out from t = {:.3f} s; {} fix{}: {} reset{}, {} outside the "
             "log ignored; largest reset {:.1f} mm / {:.2f} deg; wrote {}{}\n",
             ofs.epochs.size(), ofs.epochs.size() == 1 ? "" : "s", n_out,
             result.trajectory.points.front().t, fixes.size(), fixes.size() == 1 ? "" : "es",
             result.resets.size(), result.resets.size() == 1 ? "" : "s", result.fixes_ignored,
             1e3 * max_bias_xy, max_bias_yaw * 180.0 / kPi, args.out,
             args.tum.empty() ? "" : " and " + args.tum);
}

void SetupKf(CLI::App& app) {
  auto args = std::make_shared<KfArgs>();
  CLI::App* cmd = app.add_subcommand(
      "kf", "Thesis baseline: OFS poses + constant-velocity KF + bias reset at each camera fix");
  cmd->add_option("--rig", args->rig, "rig.yaml")->required();
  cmd->add_option("--ofs", args->ofs, "ofs.csv")->required();
  cmd->add_option("--camera", args->camera, "camera.csv")->required();
  cmd->add_option("--out", args->out, "output trajectory CSV (+ sidecar .json)")->required();
  cmd->add_option("--tum", args->tum, "also write the TUM format here");
  cmd->add_flag("--quiet", args->quiet, "no summary on stderr (warnings are still printed)");
  cmd->add_option("--integration", args->integration,
                  "OFS pose integration: incremental (p += R(yaw) rho) or cumulative (literal "
                  "eq. 5.16)")
      ->check(CLI::IsMember({"incremental", "cumulative"}))
      ->capture_default_str();
  cmd->add_option("--q-pos", args->tuning.q_pos_m2_per_s3,
                  "position white-acceleration spectral density, m^2/s^3")
      ->check(CLI::Range(1e-12, 1e6))
      ->capture_default_str();
  cmd->add_option("--q-yaw", args->tuning.q_yaw_rad2_per_s3,
                  "yaw white-acceleration spectral density, rad^2/s^3")
      ->check(CLI::Range(1e-12, 1e6))
      ->capture_default_str();
  cmd->add_option("--r-scale", args->tuning.r_scale,
                  "multiplier on the rig-derived OFS pose measurement sigma")
      ->check(CLI::Range(1e-6, 1e6))
      ->capture_default_str();
  cmd->callback([args]() { RunKf(*args); });
}

const bool registered = RegisterCommand(&SetupKf);

}  // namespace
}  // namespace ofsfuse
