// ofsfuse evaluate --truth T --est E [--est E2 ...] [--name N ...] [--json] [--format auto|csv|tum]
// Metrics of eval/metrics.h, one row per estimate; --json prints a JSON array instead. Files are
// trajectory CSV or TUM (io/files.h ReadTrajectory: by the .tum extension, or --format).
#include <fmt/core.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "apps/commands.h"
#include "core/error.h"
#include "eval/metrics.h"
#include "io/files.h"
#include "pipeline/options_json.h"

namespace ofsfuse {
namespace {

struct EvaluateArgs {
  std::string truth;
  std::vector<std::string> est;
  std::vector<std::string> names;
  bool json = false;
  bool quiet = false;
  std::string format = "auto";
  eval::EvalOptions options;
};

std::string Cell(double v, double scale, int width, int precision) {
  if (!std::isfinite(v)) return fmt::format("{:>{}}", "-", width);
  return fmt::format("{:>{}.{}f}", v * scale, width, precision);
}

// stdout is evaluate's only output: a write that failed (a full disk, a closed pipe) is exit 1,
// never a lost table with exit 0.
void FlushStdout() {
  if (std::fflush(stdout) != 0 || std::ferror(stdout)) {
    throw std::runtime_error("evaluate: cannot write to stdout (" +
                             std::string(std::strerror(errno)) + ")");
  }
}

void RunEvaluate(const EvaluateArgs& args) {
  if (!args.names.empty() && args.names.size() != args.est.size())
    throw InputError(fmt::format("evaluate: {} --name for {} --est (give one per estimate or none)",
                                 args.names.size(), args.est.size()));
  const Trajectory truth = io::ReadTrajectory(args.truth, args.format);
  nlohmann::json out = nlohmann::json::array();
  std::vector<std::string> rows, notes;
  for (size_t i = 0; i < args.est.size(); ++i) {
    const std::string name =
        args.names.empty() ? std::filesystem::path(args.est[i]).stem().string() : args.names[i];
    const Trajectory est = io::ReadTrajectory(args.est[i], args.format);
    const eval::Metrics m = eval::Evaluate(truth, est, args.options);
    if (!est.has_cov) {
      notes.push_back(fmt::format(
          "evaluate: nees of {} is \"-\": {} has no covariance columns ({})", name, args.est[i],
          io::TrajectoryFormatOf(args.est[i], args.format) == io::TrajectoryFormat::kTum
              ? "TUM carries none"
              : "ofsfuse smooth writes them with --covariance; kf, ekf and run always"));
    }
    nlohmann::json row = {{"name", name}, {"file", args.est[i]}};
    row.update(pipeline::MetricsJson(m));
    out.push_back(row);
    rows.push_back(fmt::format(
        "{:<16} {:>6.1f} {} {} {} {} {} {} {} {} {} {}", name, 100.0 * m.coverage,
        Cell(m.rmse_x_m, 1e3, 8, 3), Cell(m.rmse_y_m, 1e3, 8, 3), Cell(m.rmse_pos_m, 1e3, 8, 3),
        Cell(m.rmse_yaw_deg, 1, 8, 3), Cell(m.max_pos_m, 1e3, 8, 3), Cell(m.max_yaw_deg, 1, 8, 3),
        Cell(m.mean_nees, 1, 8, 2), Cell(m.rpe_trans_per_m, 1e2, 8, 3),
        Cell(m.rpe_rot_per_m, 180.0 / kPi, 8, 3), Cell(m.rpe_rot_per_rad, 1e2, 8, 3)));
  }
  if (args.json) {
    std::printf("%s\n", out.dump(2).c_str());
    FlushStdout();
    return;
  }
  std::printf(
      "%s\n",
      fmt::format("{:<16} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
                  "name", "cov%", "rmse_x", "rmse_y", "rmse_p", "rmse_yw", "max_p", "max_yw",
                  "nees", "rpe_t", "rpe_rm", "rpe_rr")
          .c_str());
  std::printf(
      "%s\n",
      fmt::format("{:<16} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}", "",
                  "%", "mm", "mm", "mm", "deg", "mm", "deg", "exp. 3", "%", "deg/m", "%")
          .c_str());
  for (const std::string& r : rows) std::printf("%s\n", r.c_str());
  FlushStdout();
  if (!args.quiet) {
    for (const std::string& n : notes) std::fprintf(stderr, "%s\n", n.c_str());
  }
}

void SetupEvaluate(CLI::App& app) {
  auto args = std::make_shared<EvaluateArgs>();
  CLI::App* cmd = app.add_subcommand(
      "evaluate",
      "Accuracy of estimated trajectories against truth: RMSE, max error, NEES, RPE, coverage");
  cmd->add_option("--truth", args->truth, "truth trajectory CSV")->required();
  cmd->add_option("--est", args->est, "estimated trajectory CSV (repeatable)")->required();
  cmd->add_option("--name", args->names, "row name per --est (default: file stem)");
  cmd->add_flag("--json", args->json, "print a JSON array instead of the table");
  cmd->add_flag("--quiet", args->quiet, "no notes on stderr (why a NEES is \"-\")");
  cmd->add_option("--format", args->format,
                  "format of --truth and --est: auto (TUM for a .tum file, CSV otherwise), csv, "
                  "tum (t x y z qx qy qz qw, as evo reads and writes; no covariance, so no NEES)")
      ->check(CLI::IsMember({"auto", "csv", "tum"}))
      ->capture_default_str();
  cmd->add_option("--rpe-segment-m", args->options.rpe_segment_m,
                  "truth path length of a translation RPE segment, m")
      ->capture_default_str()
      ->check(CLI::Range(1e-6, 1e6));
  cmd->add_option("--rpe-segment-rad", args->options.rpe_segment_rad,
                  "truth turned angle of a rotation RPE segment, rad")
      ->capture_default_str()
      ->check(CLI::Range(1e-6, 1e6));
  cmd->footer(
      "Columns: rmse_p = sqrt(mean |e_xy|^2); rpe_t = relative translation error per metre "
      "travelled (%); rpe_rm = relative yaw error per metre (deg/m); rpe_rr = relative yaw error "
      "per radian turned (%). See eval/metrics.h for the exact definitions.");
  cmd->callback([args]() { RunEvaluate(*args); });
}

const bool registered = RegisterCommand(&SetupEvaluate);

}  // namespace
}  // namespace ofsfuse
