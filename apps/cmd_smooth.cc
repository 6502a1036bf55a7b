// ofsfuse smooth --rig R --ofs O --camera C --out T [--bias-out B] [--tum F] [--config Y]
//                [--bias-model M] [--loss L] [--solver S] [--covariance] [--initial-pose x,y,yaw]
// ofsfuse smooth --folder DIR --out OUT [--config Y] [--set K=V] [--bias-model M] [--loss L]
//                [--solver S] [--covariance]
// The batch smoother (graph/batch_smoother.h). Flags override --set, which overrides --config.
// --folder: a multi-robot folder (rig_<robot>.yaml, pipeline/multi_robot.h): the joint smoother
// and each robot alone, OUT/ as `ofsfuse run` writes it (traj_<robot>.csv, relative.csv, ...).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "core/error.h"
#include "graph/batch_smoother.h"
#include "graph/solver/huge_pages.h"
#include "graph/smoother_config.h"
#include "io/files.h"
#include "io/output_set.h"
#include "pipeline/multi_robot.h"
#include "pipeline/options_json.h"

namespace ofsfuse {
namespace {

struct SmoothArgs {
  std::string rig, ofs, camera, out, bias_out, tum, config;
  std::string folder;  // several robots: the multi-robot folder; --out is then a folder
  std::string bias_model, loss, initial_pose, solver;
  std::vector<std::string> set;  // KEY=VALUE of the options registry
  bool list_options = false;
  bool covariance = false;
  bool estimate_time_offset = false;
  bool quiet = false;
};

Eigen::Vector3d ParseInitialPose(const std::string& s) {
  Eigen::Vector3d p;
  size_t pos = 0;
  for (int i = 0; i < 3; ++i) {
    const size_t comma = s.find(',', pos);
    if ((i < 2) != (comma != std::string::npos)) {
      throw InputError("--initial-pose: expected x,y,yaw (three numbers), got '" + s + "'");
    }
    const std::string field = s.substr(pos, i < 2 ? comma - pos : std::string::npos);
    try {
      size_t used = 0;
      p(i) = std::stod(field, &used);
      if (used != field.size() || !std::isfinite(p(i))) throw std::invalid_argument(field);
    } catch (const std::exception&) {
      throw InputError("--initial-pose: field " + std::to_string(i + 1) + " '" + field +
                       "' is not a finite number");
    }
    pos = comma + 1;
  }
  return p;
}

void RunSmooth(const SmoothArgs& args) {
  if (args.list_options) {
    std::fputs(graph::SmootherOptionsTable().c_str(), stdout);
    return;
  }
  if (!args.folder.empty()) {
    if (!args.rig.empty() || !args.ofs.empty() || !args.camera.empty() || !args.bias_out.empty() ||
        !args.tum.empty() || !args.initial_pose.empty() || args.estimate_time_offset) {
      throw InputError("smooth --folder: --rig, --ofs, --camera, --bias-out, --tum, "
                       "--initial-pose and --estimate-time-offset are one-robot options");
    }
    if (args.out.empty()) throw InputError("smooth --folder: --out OUT_DIR is required");
  } else if (args.rig.empty() || args.ofs.empty() || args.camera.empty() || args.out.empty()) {
    throw InputError("smooth: --rig, --ofs, --camera and --out are required (or --folder DIR "
                     "--out OUT_DIR for several robots)");
  }
  graph::BatchSmootherOptions options;
  nlohmann::json config_source = nullptr;
  if (!args.config.empty()) {
    graph::ApplySmootherYaml(io::ReadFile(args.config), args.config, &options);
    config_source = args.config;
  }
  graph::ApplySmootherSettings(args.set, "--set", &options);
  if (!args.bias_model.empty()) options.bias_model = ParseBiasModel(args.bias_model);
  if (!args.loss.empty()) options.ofs_loss = options.camera_loss = graph::ParseLossType(args.loss);
  if (!args.solver.empty()) options.solver = graph::ParseSolverType(args.solver);
  if (args.covariance) options.covariance = true;
  if (args.estimate_time_offset) options.estimate_time_offset = true;
  if (!args.initial_pose.empty()) options.initial_pose_GB = ParseInitialPose(args.initial_pose);
  if (!args.quiet) options.progress = &std::cerr;
  const graph::BatchSmoother smoother(options);  // validates the options before any I/O
  if (!args.folder.empty()) {
    options.progress = nullptr;
    const pipeline::MultiRobotFolder folder = pipeline::ScanMultiRobotFolder(args.folder);
    if (folder.detects()) {
      throw InputError("smooth --folder: " + args.folder + "/camera.csv: missing (smooth does not "
                       "detect: ofsfuse detect --frames, or ofsfuse run DIR)");
    }
    pipeline::WriteMultiRobotRun(folder, args.out, options,
                                 pipeline::DetectOptions(), args.quiet ? nullptr : &std::cerr,
                                 &std::cout);
    return;
  }

  // No output may be an input or another output (io/output_set.h), checked before any I/O.
  io::OutputSet outputs("smooth");
  outputs.AddEstimatorPaths(args.rig, args.ofs, args.camera, args.out, args.tum);
  outputs.AddInput("--config", args.config);
  outputs.AddOutput("--bias-out", args.bias_out);
  if (!args.bias_out.empty()) {
    outputs.AddOutput("--bias-out (sidecar)", io::SidecarPath(args.bias_out));
  }
  outputs.CheckPaths();

  // Read everything before writing anything.
  const Rig rig = io::ReadRigYaml(args.rig);
  // ~100 bytes of store and solver per byte of ofs.csv (the 1-hour log: 11 MB -> 1.1 GB).
  std::error_code size_error;
  const uintmax_t ofs_bytes = std::filesystem::file_size(args.ofs, size_error);
  solver::ReserveHugePageHeap(
      size_error ? 0 : static_cast<size_t>(std::min<uintmax_t>(100 * ofs_bytes, uintmax_t{8} << 30)));
  const OfsLog ofs = io::ReadOfsCsv(args.ofs, static_cast<int>(rig.sensors.size()));
  const std::vector<CameraFix> fixes = io::ReadCameraCsv(args.camera);

  const graph::BatchSmootherResult result = smoother.Solve(rig, ofs, fixes);
  for (const std::string& w : result.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  if (!result.solver.usable) {
    throw std::runtime_error("smoother: Ceres returned no usable solution: " +
                             result.solver.termination);
  }

  for (const std::string* path : {&args.out, &args.tum, &args.bias_out}) {
    const std::filesystem::path parent = std::filesystem::path(*path).parent_path();
    if (!path->empty() && !parent.empty()) std::filesystem::create_directories(parent);
  }
  // All outputs are staged and renamed together: an interrupted run leaves the old set.
  outputs.Stage(args.out, io::TrajectoryCsvText(args.out, result.trajectory));
  if (!args.tum.empty()) outputs.Stage(args.tum, io::TumText(result.trajectory));
  if (!args.bias_out.empty()) {
    outputs.Stage(args.bias_out, io::BiasCsvText(args.bias_out, result.bias));
  }
  nlohmann::json options_json = pipeline::SmootherOptionsJson(options);
  const nlohmann::json config = {{"command", "smooth"},
                                 {"estimator", "batch_smoother"},
                                 {"rig", args.rig},
                                 {"ofs", args.ofs},
                                 {"camera", args.camera},
                                 {"config_file", config_source},
                                 {"options", options_json}};
  const nlohmann::json summary = pipeline::SmootherSummaryJson(result);
  const std::string sidecar = io::SidecarJsonText(config, summary);
  outputs.Stage(io::SidecarPath(args.out), sidecar);
  if (!args.bias_out.empty()) outputs.Stage(io::SidecarPath(args.bias_out), sidecar);
  outputs.Commit();
  if (args.quiet) return;
  std::fputs(graph::FormatSummary(result).c_str(), stderr);
  if (!options.covariance) {
    std::fprintf(stderr,
                 "smooth: no marginal covariance (off by default, --covariance turns it on): %s "
                 "has no covariance columns, so `ofsfuse evaluate` shows its NEES as \"-\"\n",
                 args.out.c_str());
  }
}

void SetupSmooth(CLI::App& app) {
  auto args = std::make_shared<SmoothArgs>();
  CLI::App* cmd = app.add_subcommand(
      "smooth", "Batch smoother: OFS count factors + camera fixes in one factor-graph solve");
  cmd->add_option("--folder", args->folder,
                  "several robots: a multi-robot folder (rig_<robot>.yaml; docs/multi_robot.md); "
                  "--out is then the output folder");
  cmd->add_option("--rig", args->rig, "rig.yaml");
  cmd->add_option("--ofs", args->ofs, "ofs.csv");
  cmd->add_option("--camera", args->camera, "camera.csv");
  cmd->add_option("--out", args->out, "output trajectory CSV (+ sidecar .json)");
  cmd->add_option("--bias-out", args->bias_out, "write the bias nodes here (bias.csv)");
  cmd->add_option("--tum", args->tum, "also write the trajectory in TUM format here");
  cmd->add_option("--config", args->config,
                  "smoother.yaml: BatchSmootherOptions field names as keys (flags override)");
  cmd->add_option("--set", args->set,
                  "KEY=VALUE: any smoother option (ofsfuse smooth --list-options), after --config");
  cmd->add_flag("--list-options", args->list_options,
                "print every smoother option with its default, unit and meaning, and exit");
  cmd->add_option("--bias-model", args->bias_model, "OFS bias model (default scale)")
      ->check(CLI::IsMember({"none", "additive", "scale", "additive+scale", "lostcount"}));
  cmd->add_option("--loss", args->loss, "robust loss of camera and OFS factors (default huber)")
      ->check(CLI::IsMember({"huber", "cauchy", "none"}));
  cmd->add_option("--solver", args->solver,
                  "sparse-lm (default: the project's sparse LM) or ceres (the Ceres reference)")
      ->check(CLI::IsMember({"sparse-lm", "ceres"}));
  cmd->add_flag("--covariance", args->covariance,
                "marginal pose covariance (and bias sd) in the outputs");
  cmd->add_option("--initial-pose", args->initial_pose,
                  "x,y,yaw (m, m, rad) of the first epoch, for a run whose first fix is late");
  cmd->add_flag("--estimate-time-offset", args->estimate_time_offset,
                "estimate the camera clock offset td (estimate_time_offset; summary and sidecar)");
  cmd->add_flag("--quiet", args->quiet,
                "no progress or summary on stderr (warnings are still printed)");
  cmd->callback([args]() { RunSmooth(*args); });
}

const bool registered = RegisterCommand(&SetupSmooth);

}  // namespace
}  // namespace ofsfuse
