// `ofsfuse run DIR`: the whole pipeline on a lab run folder (pipeline/run_folder.h), one stage
// after the other, each reading files and writing files in OUT (default DIR/out):
//
//   detect    frames or video -> camera.csv, detect_rejected.csv   (only without DIR/camera.csv)
//   smooth    graph::BatchSmoother (marginal covariance on) -> smooth.csv, smooth.tum,
//             smooth_bias.csv, smooth_fixes.csv (per-fix whitened residual, NIS, outlier and
//             gated flags)
//   kf        the thesis KF + reset -> kf.csv, kf.tum, kf_ofs.csv (its OFS pose track),
//             kf_resets.csv (t,bias_x,bias_y,bias_yaw)
//   ekf       EKF with bias states + RTS, the smoother's OFS model settings
//             (pipeline/model_settings.h) -> ekf.csv, ekf.tum, ekf_bias.csv, ekf_fixes.csv
//             (per fix: innovation NIS, init/used/gated/reinit)
//   evaluate  against DIR/truth.csv (eval::Evaluate, as `ofsfuse evaluate`) or, without truth,
//             against the camera fixes held out (pipeline/cross_validation.h; fixes the
//             smoother flags as outliers are held out but kept out of the metrics) ->
//             metrics.json, metrics.csv, cv_errors.csv (no truth only)
//   bias_stats  bias statistics per sensor, KF reset statistics, OFS log health ->
//             bias_stats.csv, bias_stats.json (with the run's warnings: dropouts, saturated
//             readings). Not the drift research of `ofsfuse drift` (docs/drift.md).
//   report    scripts/report.py -> report.html (self-contained), figures/*.png, from
//             report_data.json (paths, metrics, gated fixes, chi2 bounds, provenance)
// Each output trajectory has the usual sidecar .json. Progress goes to options.log per stage.
// A stage is skipped when its key (pipeline/stage_cache.h) is unchanged; force reruns all.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "pipeline/detect.h"

namespace ofsfuse::pipeline {

struct RunOptions {
  std::string out_dir;          // empty: DIR/out
  bool force = false;           // rerun every stage
  std::string smoother_config;  // smoother.yaml; empty: DIR/smoother.yaml when present
  std::string bias_model;       // empty: the smoother's and EKF's defaults (both scale)
  std::string command_line;     // the command as typed, for the report's provenance
  // Malformed ofs.csv data rows are reported (file:line, in the run's warnings) and skipped
  // instead of stopping with exit code 2 (`run --skip-bad-lines`, as `online`'s).
  bool skip_bad_lines = false;
  bool covariance = true;       // smoother marginal covariance (the report's 3-sigma bands)
  DetectOptions detect;
  // Without truth: folds of the camera cross-validation. 0 (default): leave-one-out up to
  // loo_max_fixes fixes, 10-fold above (each fold costs one smoother solve).
  int cv_folds = 0;
  int loo_max_fixes = 60;
  double dropout_min_s = 0.2;   // shortest reading gap reported as a dropout
  bool report = true;           // run scripts/report.py
  std::string python = "/usr/bin/python3";
  std::string report_script;    // empty: FindReportScript()
  std::ostream* log = nullptr;  // progress (the CLI: stderr)
};

struct StageStatus {
  std::string name;
  bool ran = false;  // false: skipped, inputs unchanged
  double seconds = 0.0;
};

struct RunResult {
  std::string out_dir;
  std::vector<StageStatus> stages;
  std::vector<std::string> warnings;  // the run's warnings, as in the report
  std::string report_html;            // empty when options.report is false
  std::string metrics_table;          // the comparison table as text
};

// Throws InputError for a missing or malformed input (naming the file), std::runtime_error when
// a stage fails otherwise (no usable smoother solution, report.py failing).
RunResult RunPipeline(const std::string& dir, const RunOptions& options);

// scripts/NAME: $ENV_VAR (when given and set), then (when compiled with OFSFUSE_SOURCE_DIR) the
// source tree's, then ../scripts and ../../scripts from the executable's folder, then
// ./scripts. Empty when none exists.
std::string FindScript(const std::string& name, const char* env_var = nullptr);
// FindScript("report.py", "OFSFUSE_REPORT_SCRIPT").
std::string FindReportScript();
// Runs `python script args...` (each argument shell-quoted), its stdout sent to stderr; returns
// std::system's status (0 on success).
int RunPythonScript(const std::string& python, const std::string& script,
                    const std::vector<std::string>& args);

}  // namespace ofsfuse::pipeline
