// ofsfuse run DIR [--out DIR/out] [--force] [--config smoother.yaml] [--bias-model M]
//                 [--folds K] [--no-covariance] [--no-report] [--python P] [--report-script S]
//                 [--skip-bad-lines] [--quiet]
// The whole pipeline on a lab run folder (pipeline/run.h; the folder: docs/run_folder.md).
// Progress per stage on stderr, the comparison table on stdout.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>

#include "apps/commands.h"
#include "core/error.h"
#include "io/output_set.h"
#include "pipeline/multi_robot.h"
#include "pipeline/run.h"

namespace ofsfuse {
namespace {

struct RunArgs {
  std::string dir, pose = "planar";
  pipeline::RunOptions options;
  bool no_report = false, no_covariance = false, quiet = false;
};

// The command line as typed (for the report's provenance): /proc/self/cmdline, each argument
// quoted for a POSIX shell when it needs it.
std::string CommandLine() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::string out, arg;
  auto flush = [&] {
    const bool plain = !arg.empty() && arg.find_first_not_of(
                                           "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                           "0123456789_-+=/.,:@%") == std::string::npos;
    if (!out.empty()) out += ' ';
    if (plain) {
      out += arg;
    } else {
      out += '\'';
      for (char c : arg) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
      out += '\'';
    }
    arg.clear();
  };
  for (char c : all) {
    if (c == '\0') {
      flush();
    } else {
      arg += c;
    }
  }
  if (!arg.empty()) flush();
  return out;
}

// A multi-robot folder (rig_<robot>.yaml): detection when it has frames and no camera.csv, the
// joint smoother, each robot alone (smoother, thesis KF, EKF+RTS), the metrics, the figures and
// report.html (pipeline/multi_robot.h).
void RunMultiRobotFolder(RunArgs& a) {
  const pipeline::MultiRobotFolder folder = pipeline::ScanMultiRobotFolder(a.dir);
  const std::string out_dir = a.options.out_dir.empty() ? a.dir + "/out" : a.options.out_dir;
  if (a.pose != "planar") throw InputError("run: several robots need --pose planar");
  graph::BatchSmootherOptions o;
  if (!a.options.smoother_config.empty()) {
    throw InputError("run: --config is not supported for a multi-robot folder yet");
  }
  if (!a.options.bias_model.empty()) o.bias_model = ParseBiasModel(a.options.bias_model);
  o.covariance = !a.no_covariance;
  const pipeline::MultiRobotRun run = pipeline::WriteMultiRobotRun(
      folder, out_dir, o, a.options.detect, a.quiet ? nullptr : &std::cerr, &std::cout);
  if (!a.no_report) {
    const std::string report = pipeline::WriteMultiRobotReport(run, out_dir, a.options.python);
    if (!a.quiet) {
      std::fprintf(stderr, "run: report %s (figures in %s/figures)\n", report.c_str(),
                   out_dir.c_str());
    }
  }
  for (const std::string& w : run.joint.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
}

void RunRun(RunArgs& a) {
  if (pipeline::IsMultiRobotFolder(a.dir)) {
    RunMultiRobotFolder(a);
    return;
  }
  a.options.command_line = CommandLine();
  a.options.report = !a.no_report;
  a.options.covariance = !a.no_covariance;
  a.options.log = a.quiet ? nullptr : &std::cerr;
  if (a.pose != "planar" && a.pose != "6dof") {
    throw InputError("--pose: expected planar or 6dof, got '" + a.pose + "'");
  }
  a.options.detect.planar = a.pose == "planar";
  const pipeline::RunResult r = pipeline::RunPipeline(a.dir, a.options);
  std::fputs(r.metrics_table.c_str(), stdout);
  if (!r.warnings.empty()) {
    std::fprintf(stderr, "%zu warning%s:\n", r.warnings.size(), r.warnings.size() == 1 ? "" : "s");
    const size_t shown = std::min<size_t>(r.warnings.size(), 20);
    for (size_t i = 0; i < shown; ++i) std::fprintf(stderr, "  %s\n", r.warnings[i].c_str());
    if (shown < r.warnings.size()) {
      std::fprintf(stderr, "  ... and %zu more (see the report)\n", r.warnings.size() - shown);
    }
  }
  int ran = 0;
  for (const pipeline::StageStatus& s : r.stages) ran += s.ran ? 1 : 0;
  std::fprintf(stderr, "run: %d of %zu stages ran; outputs in %s%s%s\n", ran, r.stages.size(),
               r.out_dir.c_str(), r.report_html.empty() ? "" : ", report ",
               r.report_html.c_str());
}

void SetupRun(CLI::App& app) {
  auto args = std::make_shared<RunArgs>();
  pipeline::RunOptions& o = args->options;
  CLI::App* cmd = app.add_subcommand(
      "run", "Whole pipeline on a run folder: detect, smooth, thesis KF, EKF, evaluate, drift, "
             "report.html");
  cmd->add_option("dir", args->dir, "run folder (docs/run_folder.md)")->required();
  cmd->add_option("--out", o.out_dir, "output folder (default DIR/out)");
  cmd->add_flag("--force", o.force, "rerun every stage, even when its inputs did not change");
  cmd->add_option("--config", o.smoother_config,
                  "smoother.yaml (default DIR/smoother.yaml when present)");
  cmd->add_option("--bias-model", o.bias_model,
                  "OFS bias model of the smoother and the EKF (default scale)")
      ->check(CLI::IsMember({"none", "additive", "scale", "additive+scale", "lostcount"}));
  cmd->add_option("--folds", o.cv_folds,
                  "without truth.csv: K-fold cross-validation on the camera fixes (0: "
                  "leave-one-out up to --loo-max-fixes fixes, 10-fold above)")
      ->check(CLI::Range(0, 0) | CLI::Range(2, 1000))
      ->capture_default_str();
  cmd->add_option("--loo-max-fixes", o.loo_max_fixes,
                  "largest number of fixes evaluated leave-one-out by default")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str();
  cmd->add_option("--dropout-min", o.dropout_min_s,
                  "shortest gap of a sensor's readings reported as a dropout, s")
      ->check(CLI::Range(1e-3, 3600.0))
      ->capture_default_str();
  cmd->add_flag("--no-covariance", args->no_covariance,
                "skip the smoother's marginal covariance (no 3-sigma bands for it)");
  cmd->add_option("--pose", args->pose, "detect: planar (default) | 6dof")->capture_default_str();
  cmd->add_option("--corner-sigma", o.detect.pnp.corner_sigma_px,
                  "detect: corner noise, px per axis (sets the fix covariance)")
      ->check(CLI::Range(1e-3, 100.0))
      ->capture_default_str();
  cmd->add_option("--quad-decimate", o.detect.tag.quad_decimate, "detect: quad decimation")
      ->check(CLI::Range(1.0, 16.0))
      ->capture_default_str();
  cmd->add_flag("--fixed-ground", o.detect.fixed_ground,
                "detect: T_GC once, from the first frame with ground tags");
  cmd->add_flag("--no-report", args->no_report, "do not run scripts/report.py");
  cmd->add_option("--python", o.python, "Python with matplotlib for the report")
      ->capture_default_str();
  cmd->add_option("--report-script", o.report_script,
                  "scripts/report.py (default: found next to the build or $OFSFUSE_REPORT_SCRIPT)");
  cmd->add_flag("--skip-bad-lines", o.skip_bad_lines,
                "report (file:line) and skip malformed ofs.csv rows instead of stopping with "
                "exit code 2; they are listed among the run's warnings");
  cmd->add_flag("--quiet", args->quiet, "no progress on stderr");
  cmd->callback([args]() { RunRun(*args); });
}

const bool registered = RegisterCommand(&SetupRun);

}  // namespace
}  // namespace ofsfuse
