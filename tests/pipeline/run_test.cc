// `ofsfuse run` end to end on a simulated run folder with rendered frames (ofsfuse simulate
// --images, camera.csv removed so that the fixes come from detection): every output, the HTML,
// the comparison table against `ofsfuse evaluate`, and the stage cache across re-runs.
#include "pipeline/run.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "io/files.h"
#include "tests/cli_test_util.h"

namespace ofsfuse::pipeline {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

using testutil::Cli;  // tests/cli_test_util.h
using testutil::Sh;

class RunTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = (fs::temp_directory_path() / ("ofsfuse_run_test_" + std::to_string(getpid()))).string();
    fs::remove_all(dir_);
    // 20 s of phase 2 with a fix every 2 s: 10 rendered frames.
    sim_rc_ = Sh(Cli("simulate --scenario phase2 --seed 3 --duration 20 --camera-rate 0.5 "
                     "--images --ideal-camera --out " + dir_), nullptr, &sim_err_);
    if (sim_rc_ != 0) return;
    fs::remove(fs::path(dir_) / "camera.csv");
    rc_[0] = Sh(Cli("run " + dir_), &out_[0], &err_[0]);
    // What the first run wrote, before the later runs change the smoother's outputs.
    ev_rc_ = Sh(Cli("evaluate --truth " + dir_ + "/truth.csv --est " + Out("smooth.csv") +
                    " --est " + Out("kf.csv") + " --est " + Out("ekf.csv") + " --json"),
                &ev_out_, &ev_err_);
    page_rc_ = Sh("/usr/bin/python3 " OFSFUSE_SOURCE_DIR "/scripts/report.py --check " +
                      Out("report.html"),
                  &page_out_, &page_err_);
    if (fs::exists(Out("metrics.json"))) metrics_ = io::ReadFile(Out("metrics.json"));
    rc_[1] = Sh(Cli("run " + dir_), &out_[1], &err_[1]);
    // A smoother setting changes: smooth and what depends on it rerun, detect/kf/ekf do not
    // (the report, which would rerun too, is left out to keep the test short).
    std::ofstream(fs::path(dir_) / "smoother.yaml") << "bias_dt_s: 2.0\n";
    rc_[2] = Sh(Cli("run --no-report " + dir_), &out_[2], &err_[2]);
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }
  void SetUp() override {
    ASSERT_EQ(sim_rc_, 0) << sim_err_;
    ASSERT_EQ(rc_[0], 0) << err_[0];
  }
  void ProducesEveryOutput();
  void DetectedFixesAgreeWithTheRenderedPoses();
  void ComparisonTableEqualsEvaluate();
  void HtmlParsesAndEmbedsExistingImages();
  void SecondRunSkipsUnchangedStages();
  static std::string Out(const std::string& name) { return (fs::path(dir_) / "out" / name).string(); }

  static std::string dir_, sim_err_;
  static int sim_rc_, ev_rc_, page_rc_;
  static std::string ev_out_, ev_err_, page_out_, page_err_, metrics_;
  static int rc_[3];
  static std::string out_[3], err_[3];
};
std::string RunTest::dir_, RunTest::sim_err_;
int RunTest::sim_rc_ = -1;
int RunTest::ev_rc_ = -1;
int RunTest::page_rc_ = -1;
std::string RunTest::ev_out_, RunTest::ev_err_, RunTest::page_out_, RunTest::page_err_,
    RunTest::metrics_;
int RunTest::rc_[3] = {-1, -1, -1};
std::string RunTest::out_[3], RunTest::err_[3];

void RunTest::ProducesEveryOutput() {
  for (const char* f :
       {"camera.csv", "camera.csv.json", "detect_rejected.csv", "smooth.csv", "smooth.csv.json",
        "smooth.tum", "smooth_bias.csv", "smooth_fixes.csv", "kf.csv", "kf.csv.json", "kf.tum",
        "kf_ofs.csv", "kf_resets.csv", "ekf.csv", "ekf.csv.json", "ekf.tum", "ekf_bias.csv",
        "metrics.json", "metrics.csv", "bias_stats.csv", "bias_stats.json", "report.html",
        "report_data.json", "stages.json", "figures/xy.png", "figures/pose.png",
        "figures/errors.png", "figures/nees.png", "figures/fixes.png", "figures/bias.png",
        "figures/ofs_drift.png", "ekf_fixes.csv"}) {
    EXPECT_TRUE(fs::is_regular_file(Out(f))) << f;
    if (fs::is_regular_file(Out(f))) {
      EXPECT_GT(fs::file_size(Out(f)), 10u) << f;
    }
  }
  // Progress per stage on stderr.
  for (const char* s : {"] detect", "] smooth", "] kf", "] ekf", "] evaluate", "] bias_stats",
                        "] report"}) {
    EXPECT_NE(err_[0].find(s), std::string::npos) << s << "\n" << err_[0];
  }
  // Every trajectory and bias file conforms to DESIGN.md according to the independent reader.
  // (skipped with a message where ../shared is absent beside the repo, e.g. a bare clone)
  const std::string checker = OFSFUSE_SOURCE_DIR "/../shared/tools/check_run.py";
  if (std::filesystem::exists(checker)) {
    std::string out;
    EXPECT_EQ(Sh("/usr/bin/python3 " + checker + " " + Out(""), &out, &out), 0) << out;
  } else {
    std::fprintf(stderr, "note: %s absent, check_run.py part skipped\n", checker.c_str());
  }
  // The TUM file has one line per smoothed epoch.
  const Trajectory smooth = io::ReadTrajectoryCsv(Out("smooth.csv"));
  std::ifstream tum(Out("smooth.tum"));
  int lines = 0;
  for (std::string l; std::getline(tum, l);) lines += l.empty() ? 0 : 1;
  EXPECT_EQ(lines, static_cast<int>(smooth.points.size()));
  EXPECT_TRUE(smooth.has_cov);  // the report's 3-sigma bands
}

void RunTest::DetectedFixesAgreeWithTheRenderedPoses() {
  const std::vector<CameraFix> fixes = io::ReadCameraCsv(Out("camera.csv"));
  const std::string frames = io::ReadFile((fs::path(dir_) / "frames.csv").string());
  const int n_frames = static_cast<int>(std::count(frames.begin(), frames.end(), '\n')) - 1;
  const std::string rej = io::ReadFile(Out("detect_rejected.csv"));
  const int n_rejected = static_cast<int>(std::count(rej.begin(), rej.end(), '\n')) - 1;
  EXPECT_EQ(static_cast<int>(fixes.size()) + n_rejected, n_frames);
  EXPECT_GE(fixes.size(), 8u);
  // frames_truth.csv: the true pose of each rendered frame. Planar PnP on the seed's camera is
  // good to ~1 mm / 0.1 deg (frontend tests); 10 mm / 1 deg catches a wrong frame or time.
  const Trajectory truth = io::ReadTrajectoryCsv((fs::path(dir_) / "frames_truth.csv").string());
  for (const CameraFix& f : fixes) {
    bool found = false;
    for (const TrajectoryPoint& p : truth.points) {
      if (p.t != f.t) continue;
      found = true;
      EXPECT_LT((f.T_GB.translation() - p.T_GB.translation()).norm(), 0.01) << f.t;
      EXPECT_LT(std::abs(WrapAngle(f.T_GB.yaw() - p.T_GB.yaw())), kPi / 180.0) << f.t;
    }
    EXPECT_TRUE(found) << f.t;
  }
}

std::string Cell(const json& v, double scale, int prec) {
  return v.is_number() ? fmt::format("{:.{}f}", v.get<double>() * scale, prec) : "-";
}

void RunTest::ComparisonTableEqualsEvaluate() {
  ASSERT_EQ(ev_rc_, 0) << ev_err_;
  const json ev = json::parse(ev_out_);
  const json metrics = json::parse(metrics_);
  EXPECT_EQ(metrics["reference"], "truth");
  ASSERT_EQ(ev.size(), 3u);
  ASSERT_EQ(metrics["estimators"].size(), 3u);
  // The numbers: bitwise equal (the same function on the same files).
  for (size_t i = 0; i < 3; ++i) {
    const json& m = metrics["estimators"][i]["metrics"];
    EXPECT_EQ(fs::path(ev[i]["file"].get<std::string>()).filename().string(),
              metrics["estimators"][i]["file"].get<std::string>());
    for (const auto& [key, value] : m.items()) {
      EXPECT_EQ(value, ev[i][key]) << metrics["estimators"][i]["name"] << " " << key;
    }
  }
  // The smoother beats the thesis KF on this run and stays within ~2x its measured RMSE: 0.680 mm
  // (thesis KF 6.150 mm, EKF 0.671 mm; the old bound was the seed's phase-2 KF level, 25 mm).
  std::printf("run: smoother RMSE %.3f mm, thesis KF %.3f mm, EKF %.3f mm\n",
              1e3 * ev[0]["rmse_pos_m"].get<double>(), 1e3 * ev[1]["rmse_pos_m"].get<double>(),
              1e3 * ev[2]["rmse_pos_m"].get<double>());
  EXPECT_LT(ev[0]["rmse_pos_m"].get<double>(), ev[1]["rmse_pos_m"].get<double>());
  EXPECT_LT(ev[0]["rmse_pos_m"].get<double>(), 1.4e-3);

  // The HTML table: rows in the same order, cells in `ofsfuse evaluate`'s units and precision.
  ASSERT_EQ(page_rc_, 0) << page_out_ << page_err_;
  const json page = json::parse(page_out_);
  const json* table = nullptr;
  for (const json& t : page["tables"]) {
    if (!t.empty() && !t[0].empty() && t[0][0] == "estimator" && t[0].size() == 13) table = &t;
  }
  ASSERT_NE(table, nullptr) << page_out_;
  ASSERT_EQ(table->size(), 4u);  // header + 3 estimators
  const struct {
    const char* key;
    double scale;
    int prec;
  } cols[] = {{"coverage", 100, 1},       {"rmse_x_m", 1e3, 3},      {"rmse_y_m", 1e3, 3},
              {"rmse_pos_m", 1e3, 3},     {"rmse_yaw_deg", 1, 3},    {"max_pos_m", 1e3, 3},
              {"max_yaw_deg", 1, 3},      {"mean_nees", 1, 2},       {"rpe_trans_per_m", 1e2, 3},
              {"rpe_rot_per_m", 180 / kPi, 3}, {"rpe_rot_per_rad", 1e2, 3}};
  for (size_t i = 0; i < 3; ++i) {
    const json& row = (*table)[i + 1];
    EXPECT_EQ(row[1], fs::path(ev[i]["file"].get<std::string>()).filename().string());
    for (size_t c = 0; c < 11; ++c) {
      EXPECT_EQ(row[c + 2].get<std::string>(),
                Cell(ev[i][cols[c].key], cols[c].scale, cols[c].prec))
          << i << " " << cols[c].key;
    }
  }
  // The text table on stdout has the same rmse_p of the smoother.
  EXPECT_NE(out_[0].find(Cell(ev[0]["rmse_pos_m"], 1e3, 3)), std::string::npos) << out_[0];
}

void RunTest::HtmlParsesAndEmbedsExistingImages() {
  ASSERT_EQ(page_rc_, 0) << page_out_ << page_err_;
  const json page = json::parse(page_out_);
  EXPECT_TRUE(page["errors"].empty()) << page["errors"];
  ASSERT_EQ(page["images"].size(), 7u);
  const std::string prefix = "data:image/png;base64,";
  std::map<std::string, bool> linked;
  for (const json& l : page["links"]) {
    const std::string href = l.get<std::string>();
    EXPECT_TRUE(fs::exists(fs::path(Out("")) / href)) << href;
    linked[href] = true;
  }
  for (const char* f : {"figures/xy.png", "figures/pose.png", "figures/errors.png",
                        "figures/nees.png", "figures/fixes.png", "figures/bias.png",
                        "figures/ofs_drift.png"}) {
    EXPECT_TRUE(linked[f]) << f;
  }
  for (const json& s : page["images"]) {
    const std::string src = s.get<std::string>();
    ASSERT_EQ(src.rfind(prefix, 0), 0u);
    // Base64 of the PNG signature \x89PNG\r\n\x1a\n starts with "iVBORw0KGgo".
    EXPECT_EQ(src.substr(prefix.size(), 11), "iVBORw0KGgo");
    EXPECT_GT(src.size(), 5000u);  // a real figure, not an empty image
  }
  // The embedded image is the linked file, byte for byte.
  const std::string first = page["images"][0].get<std::string>().substr(prefix.size());
  EXPECT_EQ(testutil::Base64Decode(first), io::ReadFile(Out("figures/xy.png")));
  // The warnings section lists the rejected frames, if any, and the html names the run.
  const std::string html = io::ReadFile(Out("report.html"));
  EXPECT_NE(html.find("Warnings ("), std::string::npos);
  EXPECT_NE(html.find(fs::path(dir_).filename().string()), std::string::npos);
}

void RunTest::SecondRunSkipsUnchangedStages() {
  ASSERT_EQ(rc_[1], 0) << err_[1];
  EXPECT_NE(err_[1].find("run: 0 of 7 stages ran"), std::string::npos) << err_[1];
  for (const char* s : {"detect", "smooth", "kf", "ekf", "evaluate", "bias_stats", "report"}) {
    EXPECT_NE(err_[1].find(std::string("] ") + s + ": inputs unchanged, skipped"),
              std::string::npos)
        << s << "\n" << err_[1];
  }
  EXPECT_EQ(out_[1], out_[0]);  // the same table
  ASSERT_EQ(rc_[2], 0) << err_[2];
  for (const char* s : {"detect", "kf", "ekf"}) {
    EXPECT_NE(err_[2].find(std::string("] ") + s + ": inputs unchanged, skipped"),
              std::string::npos)
        << s << "\n" << err_[2];
  }
  for (const char* s : {"smooth", "evaluate", "bias_stats"}) {
    EXPECT_NE(err_[2].find(std::string("] ") + s + " ..."), std::string::npos)
        << s << "\n" << err_[2];
  }
  // bias_dt_s 2: half the bias nodes of the default 1 s.
  const json sidecar = json::parse(io::ReadFile(Out("smooth.csv.json")));
  EXPECT_EQ(sidecar["config"]["options"]["bias_dt_s"], 2.0);
}

// One test (one process under ctest): the simulation and the three runs are the expensive part.
TEST_F(RunTest, RunFolderWithFramesEndToEnd) {
  {
    SCOPED_TRACE("ProducesEveryOutput");
    ProducesEveryOutput();
  }
  {
    SCOPED_TRACE("DetectedFixesAgreeWithTheRenderedPoses");
    DetectedFixesAgreeWithTheRenderedPoses();
  }
  {
    SCOPED_TRACE("ComparisonTableEqualsEvaluate");
    ComparisonTableEqualsEvaluate();
  }
  {
    SCOPED_TRACE("HtmlParsesAndEmbedsExistingImages");
    HtmlParsesAndEmbedsExistingImages();
  }
  {
    SCOPED_TRACE("SecondRunSkipsUnchangedStages");
    SecondRunSkipsUnchangedStages();
  }
}

}  // namespace
}  // namespace ofsfuse::pipeline
