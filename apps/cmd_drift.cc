// ofsfuse drift --rig R --ofs O --camera C --out DIR [--folds K] [--target-error M]
//               [--scheme interleaved|contiguous] [--models a,b,..] [--config Y]
//               [--intervals s1,s2,..] [--noise-multipliers m1,m2,..] [--guard S] [--quiet] [--no-plots]
//               [--full-grid] [--max-iterations N] [--fold-tolerance T]
// Drift-model research (issue 7): which bias model fits (k-fold held-out fixes), how the drift
// depends on the maneuver, and the camera rate the run needs. The study, its tables and files
// are research/drift_study.h; this file parses flags, reads the inputs and writes DIR/models.csv,
// bias.csv (selected model), trajectory.csv, segments.csv, drift_by_class.csv, planner.csv,
// drift.json, and the figures of /usr/bin/python3 scripts/plot_drift.py DIR (unless --no-plots).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "core/error.h"
#include "eval/drift_models.h"
#include "research/drift_study.h"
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
  int max_iterations = 0;  // 0: the smoother's own cap
  double fold_tolerance = research::CrossValidationOptions().fold_function_tolerance;
  bool full_grid = false;
  bool quiet = false;
  bool no_plots = false;
};

void RunDrift(const DriftArgs& args) {
  research::DriftStudyOptions study_options;
  research::CrossValidationOptions& cv = study_options.cv;
  if (!args.config.empty()) {
    graph::ApplySmootherYaml(io::ReadFile(args.config), args.config, &cv.smoother);
  }
  cv.folds = args.folds;
  cv.scheme = eval::ParseFoldScheme(args.scheme);
  cv.count_multipliers = args.count_multipliers;
  cv.rw_multipliers = args.noise_multipliers;
  cv.guard_s = args.guard;
  cv.grid_walk = !args.full_grid;
  cv.max_iterations = args.max_iterations;
  cv.fold_function_tolerance = args.fold_tolerance;
  if (!args.models.empty()) {
    cv.models.clear();
    for (const std::string& m : args.models) cv.models.push_back(ParseBiasModel(m));
  }
  if (!args.quiet) cv.progress = &std::cerr;
  study_options.intervals_s = args.intervals;
  study_options.target_error_m = args.target_error;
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
  for (const std::string& name : research::DriftOutputNames()) {
    outputs.AddOutput("--out (" + name + ")", dir + name);
  }
  io::CheckOutputDirectory("drift", "--out", args.out);
  outputs.CheckPaths();

  const Rig rig = io::ReadRigYaml(args.rig);
  const OfsLog ofs = io::ReadOfsCsv(args.ofs, static_cast<int>(rig.sensors.size()));
  const std::vector<CameraFix> fixes = research::FixesInSpan(ofs, io::ReadCameraCsv(args.camera));
  if (static_cast<int>(fixes.size()) < std::max(3, args.folds)) {
    throw InputError(args.camera + ": " + std::to_string(fixes.size()) +
                     " fixes inside the OFS log; drift needs at least max(3, --folds)");
  }
  std::filesystem::create_directories(args.out);

  research::StudyProgress progress(args.quiet ? nullptr : &std::cerr);
  const research::DriftStudy study =
      research::RunDriftStudy(rig, ofs, fixes, study_options, &progress);
  const nlohmann::json inputs = {
      {"rig", args.rig}, {"ofs", args.ofs}, {"camera", args.camera}, {"config_file", args.config}};
  std::vector<std::string> written;
  for (const auto& [name, text] : research::DriftOutputFiles(study, rig, dir, inputs)) {
    outputs.Stage(dir + name, text);
    written.push_back(name);
  }
  outputs.Commit();

  std::fputs(research::DriftTables(study).c_str(), stdout);
  std::fflush(stdout);
  for (const std::string& w : study.warnings) std::fprintf(stderr, "warning: drift: %s\n", w.c_str());
  if (!args.quiet) {
    std::string list;
    for (const std::string& name : written) list += (list.empty() ? "" : ", ") + name;
    std::fprintf(stderr, "drift: %d solves in %s; wrote %s in %s%s\n", study.solves,
                 research::FormatDuration(study.wall_s).c_str(), list.c_str(), args.out.c_str(),
                 study.best().full.bias.empty()
                     ? " (bias.csv: header only, the selected model has no bias states)"
                     : "");
  }
  // The figures: the analysis is complete without them, so a missing script or matplotlib is a
  // warning, not a failure. Listed are the figures the script actually wrote.
  if (!args.no_plots) {
    const auto since = std::filesystem::file_time_type::clock::now() - std::chrono::seconds(1);
    const std::string script = pipeline::FindScript("plot_drift.py");
    if (script.empty()) {
      std::fprintf(stderr, "warning: scripts/plot_drift.py not found: no figures\n");
    } else if (pipeline::RunPythonScript("/usr/bin/python3", script, {args.out}) != 0) {
      std::fprintf(stderr, "warning: '/usr/bin/python3 %s %s' failed: no figures\n",
                   script.c_str(), args.out.c_str());
    } else if (!args.quiet) {
      std::string list;
      for (const std::string& f : research::FiguresWrittenSince(args.out, since)) {
        list += (list.empty() ? "" : ", ") + f;
      }
      std::fprintf(stderr, "drift: wrote figures %s in %s\n", list.empty() ? "(none)" : list.c_str(),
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
  cmd->add_flag("--full-grid", args->full_grid,
                "solve every noise-grid point (default: walk each grid from x1 towards the lower "
                "held-out NLL and stop at the first worse point)");
  cmd->add_option("--max-iterations", args->max_iterations,
                  "LM iterations cap of the study's cross-validation solves (default: the "
                  "smoother's max_iterations)")
      ->check(CLI::Range(1, 100000));
  cmd->add_option("--fold-tolerance", args->fold_tolerance,
                  "LM function tolerance of the k-fold solves (default 1e-4; 0: the smoother's "
                  "function_tolerance); full fits and the planner keep the smoother's")
      ->check(CLI::Range(0.0, 0.1));
  cmd->add_flag("--quiet", args->quiet, "no progress on stderr");
  cmd->add_flag("--no-plots", args->no_plots,
                "skip the figures (scripts/plot_drift.py with /usr/bin/python3)");
  cmd->callback([args]() { RunDrift(*args); });
}

const bool registered = RegisterCommand(&SetupDrift);

}  // namespace
}  // namespace ofsfuse
