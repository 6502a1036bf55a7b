// The drift study of `ofsfuse drift` (research/drift_study.h): the overall progress meter, the
// grid walk against the full grid, warnings and the reasons behind every empty cell, and the
// exact list of what the command writes (issue 18 item 4, issue 13 drift CPU).
#include "research/drift_study.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "../cli_test_util.h"
#include "io/files.h"
#include "sim/simulator.h"

namespace ofsfuse::research {
namespace {
namespace fs = std::filesystem;

TEST(StudyProgress, CountsPlannedReservedAndDoneSolves) {
  StudyProgress p(nullptr);
  EXPECT_TRUE(std::isnan(p.left_s()));  // no solve yet: no estimate
  p.Reserve("planner", 3);              // a later stage counted now
  p.Plan(10);                           // the first stage: not from the planner's reserve
  EXPECT_EQ(p.planned(), 13);
  p.Plan(-4);  // a grid walk that stopped early
  EXPECT_EQ(p.planned(), 9);
  for (int i = 0; i < 6; ++i) p.Done();
  p.Plan(2, "planner");  // the reserved stage starts: 2 of its 3 reserved solves, none added
  EXPECT_EQ(p.planned(), 9);
  p.Plan(2, "planner");  // 1 left in the reserve, 1 new
  EXPECT_EQ(p.planned(), 10);
  EXPECT_NE(p.Status().find("[6/10 solves, 60 %"), std::string::npos) << p.Status();
  EXPECT_NE(p.Status().find("left]"), std::string::npos) << p.Status();
  EXPECT_GE(p.left_s(), 0.0);
  p.Plan(-100);  // never below the solves done
  EXPECT_EQ(p.planned(), 6);
  p.Done(2);  // unplanned solves still count
  EXPECT_EQ(p.planned(), 8);
  EXPECT_EQ(p.Status().find("left"), std::string::npos) << p.Status();  // nothing left
  EXPECT_EQ(FormatDuration(42.2), "42 s");
  EXPECT_EQ(FormatDuration(185.0), "3 min 05 s");
  EXPECT_EQ(FormatDuration(3720.0), "1 h 02 min");
}

// Lost-count drift at strength 3 (as tests/research/cross_validation_test.cc): short enough to
// solve every grid point.
sim::SimRun ShortRun(double duration_s, std::uint64_t seed) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = seed;
  c.duration_s = duration_s;
  c.ofs_rate_hz = 25.0;
  c.camera_rate_hz = 1.0;
  c.drift = sim::Drift::kLostCount;
  c.drift_strength = 3.0;
  return sim::Simulate(c);
}

// The walk from x1 towards the lower NLL ends at the full grid's minimum (the NLL over these
// grids has one minimum), so the fitted options and the held-out residuals are the same bit for
// bit, with fewer solves; and x1 of the random-walk grid reuses the count grid's best.
TEST(DriftStudy, GridWalkFindsTheFullGridsChoiceWithFewerSolves) {
  const sim::SimRun run = ShortRun(40.0, 2);
  CrossValidationOptions cv;
  cv.folds = 4;
  cv.guard_s = 1.5;
  for (BiasModel model : {BiasModel::kScale, BiasModel::kAdditive}) {
    StudyProgress full_meter(nullptr), walk_meter(nullptr);
    cv.grid_walk = false;
    cv.meter = &full_meter;
    const ProcessNoiseFit full = FitProcessNoise(run.rig, run.ofs, run.camera, cv, model,
                                                 cv.count_multipliers, cv.rw_multipliers);
    cv.grid_walk = true;
    cv.meter = &walk_meter;
    const ProcessNoiseFit walk = FitProcessNoise(run.rig, run.ofs, run.camera, cv, model,
                                                 cv.count_multipliers, cv.rw_multipliers);
    std::printf("%s: full grid %d solves (count x, NLL):", ToString(model).c_str(),
                full_meter.done());
    for (const auto& [m, nll] : full.count_nll) std::printf(" %g %.3f", m, nll);
    std::printf("; walk %d solves\n", walk_meter.done());
    EXPECT_EQ(walk.options.count_sigma, full.options.count_sigma) << ToString(model);
    EXPECT_EQ(walk.options.bias_rw_sigma_scale, full.options.bias_rw_sigma_scale);
    EXPECT_EQ(walk.options.bias_rw_sigma_additive, full.options.bias_rw_sigma_additive);
    ASSERT_EQ(walk.residuals.size(), full.residuals.size());
    for (size_t j = 0; j < walk.residuals.size(); ++j) {
      EXPECT_EQ(walk.residuals[j].nll, full.residuals[j].nll) << j;
    }
    // Full: 1 chi2 solve + 4 folds x (5 count + 6 rw points, + end extensions); the walk skips
    // at least the far end of one grid and re-uses x1 of the second.
    EXPECT_LT(walk_meter.done(), full_meter.done() - 2 * cv.folds) << ToString(model);
  }
}

// A run with few fixes: the study warns, says why each planner interval did not run and why
// each empty cell is empty, prints the selection rule, and counts its solves.
TEST(DriftStudy, FewFixesWarnAndEveryEmptyCellHasAReason) {
  const sim::SimRun run = ShortRun(12.0, 1);
  DriftStudyOptions o;
  o.cv.folds = 3;
  o.cv.guard_s = 0.0;
  o.cv.models = {BiasModel::kNone, BiasModel::kScale};
  o.cv.count_multipliers = {1.0};
  o.cv.rw_multipliers = {1.0};
  StudyProgress meter(nullptr);
  const DriftStudy s = RunDriftStudy(run.rig, run.ofs, run.camera, o, &meter);
  ASSERT_GE(s.fixes, 10);
  ASSERT_LT(s.fixes, 20);
  ASSERT_FALSE(s.warnings.empty());
  EXPECT_NE(s.warnings[0].find("only " + std::to_string(s.fixes) + " camera fixes"),
            std::string::npos)
      << s.warnings[0];
  EXPECT_EQ(s.solves, meter.done());
  EXPECT_EQ(meter.planned(), meter.done());  // every planned solve ran, none unplanned
  // Default intervals 1..20 x 1 s on ~12 fixes: 8, 12, 20 s keep fewer than 3.
  ASSERT_FALSE(s.planner_skipped.empty());
  for (const PlannerSkip& k : s.planner_skipped) {
    EXPECT_LT(k.fixes_kept, 3);
    EXPECT_NE(k.reason.find("keeps " + std::to_string(k.fixes_kept) + " of"), std::string::npos);
  }
  EXPECT_EQ(s.planner.size() + s.planner_skipped.size(), 7u);
  // Every row without a number says why.
  for (const PlannerRun& r : s.planner) {
    EXPECT_EQ(std::isfinite(r.point.measured_rms_pos_m), PlannerNote(r.point).empty());
  }
  int empty_cells = 0;
  for (const eval::ClassDrift& c : s.drift) {
    const bool empty = !std::isfinite(c.loss_per_m.value) || !std::isfinite(c.loss_per_rad.value) ||
                       !std::isfinite(c.rate_x.value);
    EXPECT_EQ(empty, !DriftNote(c, s.rates).empty()) << c.sensor << " " << eval::ToString(c.label);
    empty_cells += empty;
  }
  EXPECT_GT(empty_cells, 0);  // 12 s have classes with too little of them
  const std::string tables = DriftTables(s);
  EXPECT_EQ(tables.find("nan"), std::string::npos) << tables;
  EXPECT_NE(tables.find("one-standard-error rule"), std::string::npos) << tables;
  EXPECT_NE(tables.find("-> " + ToString(s.best().model)), std::string::npos) << tables;
  EXPECT_NE(tables.find("not run: keeps"), std::string::npos) << tables;
  eval::PlannerPoint all_kept;
  all_kept.fixes_dropped = 0;
  all_kept.measured_rms_pos_m = std::nan("");
  EXPECT_EQ(PlannerNote(all_kept), "no fix dropped at this interval: nothing to measure");
  // The CSV note column carries the drift reasons, without a separator inside: every row has
  // the header's field count.
  const std::string csv = DriftByClassCsv(s, run.rig);
  const size_t fields = std::count(csv.begin(), csv.begin() + csv.find('\n'), ',');
  size_t start = 0;
  for (size_t end; (end = csv.find('\n', start)) != std::string::npos; start = end + 1) {
    EXPECT_EQ(static_cast<size_t>(std::count(csv.begin() + start, csv.begin() + end, ',')), fields);
  }
  EXPECT_NE(csv.find("travel"), std::string::npos) << csv;
  const nlohmann::json summary = DriftSummaryJson(s);
  EXPECT_EQ(summary["planner"]["skipped_intervals"].size(), s.planner_skipped.size());
  EXPECT_EQ(summary["warnings"].size(), s.warnings.size());
}

TEST(DriftStudy, FiguresWrittenSinceListsOnlyNewFiles) {
  const fs::path dir = testutil::ScratchDir("drift_figures");
  std::ofstream(dir / "planner.png") << "old";
  std::ofstream(dir / "bias.png") << "old";
  const auto old_time = fs::file_time_type::clock::now() - std::chrono::hours(1);
  fs::last_write_time(dir / "planner.png", old_time);
  fs::last_write_time(dir / "bias.png", old_time);
  const auto since = fs::file_time_type::clock::now() - std::chrono::seconds(1);
  std::ofstream(dir / "drift_by_class.png") << "new";
  std::ofstream(dir / "planner.png") << "new";
  EXPECT_EQ(FiguresWrittenSince(dir.string(), since),
            (std::vector<std::string>{"drift_by_class.png", "planner.png"}));
  fs::remove_all(dir);
}

// The command: a run whose selected model has no bias states lists exactly what it wrote, no
// bias.png, and removes a stale bias.png of an earlier study in the same folder.
TEST(DriftCli, ListsExactlyWhatItWrote) {
  const fs::path dir = testutil::ScratchDir("drift_cli");
  const sim::SimRun run = ShortRun(12.0, 1);
  io::WriteRigYaml((dir / "rig.yaml").string(), run.rig);
  io::WriteOfsCsv((dir / "ofs.csv").string(), run.ofs);
  io::WriteCameraCsv((dir / "camera.csv").string(), run.camera);
  fs::create_directories(dir / "out");
  std::ofstream(dir / "out/bias.png") << "stale";
  const testutil::CliResult r = testutil::RunOfsfuse(
      {"drift", "--rig", (dir / "rig.yaml").string(), "--ofs", (dir / "ofs.csv").string(),
       "--camera", (dir / "camera.csv").string(), "--out", (dir / "out").string(), "--folds", "3",
       "--guard", "0", "--models", "none", "--count-multipliers", "1", "--intervals", "1,2"},
      300);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.err.find("wrote models.csv, bias.csv, trajectory.csv, trajectory.tum, segments.csv, "
                       "drift_by_class.csv, planner.csv, drift.json in"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("warning: drift: only"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("solves,"), std::string::npos) << r.err;  // the progress status
  EXPECT_NE(r.out.find("one-standard-error rule"), std::string::npos) << r.out;
  if (r.err.find("plot_drift.py' failed") == std::string::npos &&
      r.err.find("not found: no figures") == std::string::npos) {
    EXPECT_NE(r.err.find("drift: wrote figures drift_by_class.png, planner.png in"),
              std::string::npos)
        << r.err;
    EXPECT_FALSE(fs::exists(dir / "out/bias.png"));
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::research
