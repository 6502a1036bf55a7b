// The drift study of `ofsfuse drift` (issue 7; issue 13 item 5: the command is a thin layer over
// this): bias models by k-fold held-out fixes with the one-standard-error selection, drift by
// maneuver on the selected model's fit, and the camera-rate planner; then its tables (stdout),
// files (CSV, sidecar JSON) and warnings. Values in, values and text out; the CLI does the I/O.
#pragma once

#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/rig.h"
#include "core/types.h"
#include "eval/drift_maneuver.h"
#include "eval/drift_planner.h"
#include "research/cross_validation.h"
#include "research/progress.h"

namespace ofsfuse::research {

struct DriftStudyOptions {
  // Models, folds, grids, base smoother. cv.guard_s < 0: 1.5 x the median fix spacing.
  CrossValidationOptions cv;
  std::vector<double> intervals_s;  // planner intervals (empty: the default multiples)
  double target_error_m = 0.0;      // planner target RMS position; 0: the camera's own RMS
  // Fewer fixes than this (or fewer than 4 per fold) in the OFS span: a warning that the ranking
  // and the planner rest on too few held-out fixes. The hard minimum is max(3, folds).
  int recommended_fixes = 20;
};

struct DriftStudy {
  int fixes = 0;                 // in the OFS span
  double median_spacing_s = 0.0; // of those fixes
  CrossValidationOptions cv;     // as run (guard resolved)
  std::vector<ModelEvaluation> models;
  int selected = 0;  // index into models of the one-SE choice (rank 1 when none is marked)
  eval::SegmentationOptions segmentation;
  eval::DriftRateOptions rates;
  std::vector<eval::MotionSegment> segments;
  std::vector<eval::ClassDrift> drift;
  graph::BatchSmootherOptions planner_smoother;  // the selected model's fitted options
  std::vector<PlannerRun> planner;
  std::vector<PlannerSkip> planner_skipped;
  double target_m = 0.0;
  bool target_is_camera = true;  // target from the camera's RMS (not --target-error)
  eval::PlannerAnswer answer;
  // The same answer read off the measured errors at the dropped fixes (measured_points > 0).
  eval::PlannerAnswer measured_answer;
  int measured_points = 0;
  std::vector<std::string> warnings;  // also printed to stderr by the CLI
  int solves = 0;                     // smoother solves run
  double wall_s = 0.0;

  const ModelEvaluation& best() const { return models[selected]; }
};

// Throws InputError for too few fixes (fewer than max(3, folds) in the OFS span) or a guard that
// leaves a fold without training fixes; std::runtime_error for an unusable solve. progress may be
// null; when set it counts every solve and the progress lines (cv.progress) carry its status.
DriftStudy RunDriftStudy(const Rig& rig, const OfsLog& log, const std::vector<CameraFix>& fixes,
                         const DriftStudyOptions& options, StudyProgress* progress);

// The one-standard-error rule in one sentence, and the choice it made on this study.
std::string SelectionRuleText(const DriftStudy& study);
// Why a drift_by_class row has no loss per metre / per radian (empty when it has both).
std::string DriftNote(const eval::ClassDrift& c, const eval::DriftRateOptions& o);
// Why a planner row has no measured error (empty when it has one).
std::string PlannerNote(const eval::PlannerPoint& p);

// The files, as text (docs/drift.md, docs/file_formats.md).
std::string ModelsCsv(const DriftStudy& study);
std::string DriftByClassCsv(const DriftStudy& study, const Rig& rig);
std::string SegmentsCsv(const DriftStudy& study);
std::string PlannerCsv(const DriftStudy& study);
// The stdout tables: models (with the selection rule), drift by maneuver, planner.
std::string DriftTables(const DriftStudy& study);
// drift.json: config (the study's settings merged into `inputs`, e.g. the CLI's paths) and
// summary.
nlohmann::json DriftConfigJson(const DriftStudy& study, nlohmann::json inputs);
nlohmann::json DriftSummaryJson(const DriftStudy& study);

// The files `ofsfuse drift --out DIR` writes, in the order written (sidecar drift.json last).
std::vector<std::string> DriftOutputNames();
// name -> text of every file of DriftOutputNames(); dir is the output folder with its '/'
// (the bias and trajectory writers name the path in their errors).
std::vector<std::pair<std::string, std::string>> DriftOutputFiles(const DriftStudy& study,
                                                                  const Rig& rig,
                                                                  const std::string& dir,
                                                                  const nlohmann::json& inputs);

// The figures scripts/plot_drift.py writes into a folder (bias.png only for a model with bias
// states), and those of them present in dir and modified at or after `since` (the clock of
// std::filesystem::file_time_type): the exact list of what a plotting run wrote.
std::vector<std::string> DriftFigureNames();
std::vector<std::string> FiguresWrittenSince(const std::string& dir,
                                             std::filesystem::file_time_type since);

}  // namespace ofsfuse::research
