// The report's data (pipeline/report_data.h, pipeline/model_settings.h and what `ofsfuse run`
// writes into report_data.json): the chi-square bounds, the provenance (every option of every
// estimator), the model settings the estimators share or state as different, and, on a run with
// gross camera outliers, every gated fix listed with its time and NIS.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "graph/smoother_options.h"
#include "io/files.h"
#include "pipeline/model_settings.h"
#include "pipeline/options_json.h"
#include "pipeline/report_data.h"
#include "sim/simulator.h"
#include "tests/cli_test_util.h"

namespace ofsfuse::pipeline {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// chi2(3) quantiles from tables (Abramowitz & Stegun 26.8): 0.2158, 9.348, 11.345.
TEST(ReportData, ChiSquareBoundsAreTheTabulatedQuantiles) {
  const json c = ChiSquareBoundsJson();
  EXPECT_EQ(c["dof"], 3);
  EXPECT_EQ(c["expected"], 3.0);
  EXPECT_NEAR(c["band_95"][0].get<double>(), 0.2158, 1e-4);
  EXPECT_NEAR(c["band_95"][1].get<double>(), 9.3484, 1e-4);
  EXPECT_NEAR(c["p99"].get<double>(), 11.3449, 1e-4);
}

// EkfOptionsJson must hold every field: a field left out would also leave it out of `run`'s
// stage key (a changed option, a stale result). Each field of baseline/ekf.h EkfOptions, set to
// a value of its own, must change the JSON under its name.
TEST(ReportData, EkfOptionsJsonHasEveryField) {
  using E = baseline::EkfOptions;
  const std::map<std::string, double E::*> doubles = {
      {"twist_rate_sigma_xy", &E::twist_rate_sigma_xy},
      {"twist_rate_sigma_yaw", &E::twist_rate_sigma_yaw},
      {"initial_twist_sigma_xy", &E::initial_twist_sigma_xy},
      {"initial_twist_sigma_yaw", &E::initial_twist_sigma_yaw},
      {"twist_sigma_max_xy", &E::twist_sigma_max_xy},
      {"twist_sigma_max_yaw", &E::twist_sigma_max_yaw},
      {"bias_additive_sigma0", &E::bias_additive_sigma0},
      {"bias_additive_rw", &E::bias_additive_rw},
      {"bias_scale_sigma0", &E::bias_scale_sigma0},
      {"bias_scale_rw", &E::bias_scale_rw},
      {"pose_sigma_xy", &E::pose_sigma_xy},
      {"pose_sigma_yaw", &E::pose_sigma_yaw},
      {"count_sigma", &E::count_sigma},
      {"gate_chi2", &E::gate_chi2},
      {"count_gate_chi2", &E::count_gate_chi2},
      {"count_gate_max_s", &E::count_gate_max_s},
      {"gap_pose_sigma_xy", &E::gap_pose_sigma_xy},
      {"bias_output_dt", &E::bias_output_dt}};
  const std::map<std::string, int E::*> ints = {{"min_squal", &E::min_squal},
                                                {"count_iterations", &E::count_iterations},
                                                {"reinit_after_gated", &E::reinit_after_gated}};
  const std::map<std::string, bool E::*> bools = {{"drop_saturated", &E::drop_saturated},
                                                  {"rts", &E::rts}};
  const json base = EkfOptionsJson(E());
  EXPECT_EQ(base.size(), doubles.size() + ints.size() + bools.size() + 1);  // + bias_model
  for (const auto& [name, m] : doubles) {
    E o;
    o.*m = 12345.5;
    EXPECT_EQ(EkfOptionsJson(o).value(name, 0.0), 12345.5) << name;
  }
  for (const auto& [name, m] : ints) {
    E o;
    o.*m = 4321;
    EXPECT_EQ(EkfOptionsJson(o).value(name, 0), 4321) << name;
  }
  for (const auto& [name, m] : bools) {
    E o;
    o.*m = !(o.*m);
    EXPECT_NE(EkfOptionsJson(o)[name], base[name]) << name;
  }
  E o;
  o.bias_model = BiasModel::kAdditive;
  EXPECT_EQ(EkfOptionsJson(o)["bias_model"], "additive");
}

// The provenance lists every registry option of the smoother (an unset one as null), every EKF
// option and the thesis KF's tuning, and the model settings side by side.
TEST(ReportData, ProvenanceListsEveryOptionOfEveryEstimator) {
  const graph::BatchSmootherOptions s;
  const json p = ProvenanceJson("ofsfuse run x", s, EkfWithSharedModel(s),
                                baseline::ThesisKfOptions());
  EXPECT_EQ(p["command"], "ofsfuse run x");
  EXPECT_FALSE(p["version"].get<std::string>().empty());
  EXPECT_EQ(p["date"].get<std::string>().size(), 20u) << p["date"];  // 2026-12-18T18:42:09Z
  const json& sm = p["estimators"]["smoother"];
  EXPECT_EQ(sm.size(), graph::SmootherOptionFields().size());
  for (const graph::OptionField& f : graph::SmootherOptionFields()) {
    EXPECT_TRUE(sm.contains(f.name)) << f.name;
  }
  EXPECT_TRUE(sm["initial_pose"].is_null());
  EXPECT_EQ(p["estimators"]["ekf_rts"], EkfOptionsJson(EkfWithSharedModel(s)));
  EXPECT_EQ(p["estimators"]["thesis_kf"].size(), 8u);  // integration + 7 tuning numbers
}

// One model: with the defaults the EKF shares every OFS model setting with the smoother except
// the scale random walk (time-only in the EKF), and says so; a smoother.yaml that changes a
// shared setting changes the EKF's too.
TEST(ModelSettings, DefaultsShareTheModelAndStateTheScaleWalk) {
  graph::BatchSmootherOptions s;
  const baseline::EkfOptions e = EkfWithSharedModel(s);
  EXPECT_EQ(e.drop_saturated, s.drop_saturated);
  EXPECT_EQ(e.bias_scale_sigma0, s.bias_prior_sigma_scale);
  EXPECT_EQ(e.bias_additive_sigma0, s.bias_prior_sigma_additive);
  EXPECT_EQ(e.bias_additive_rw, s.bias_rw_sigma_additive);
  // The struct's own defaults are the shared model too (tests and benches use EkfOptions()).
  EXPECT_EQ(EkfOptionsJson(baseline::EkfOptions()), EkfOptionsJson(e));
  const std::vector<ModelSetting> m = CompareModels(s, e, baseline::ThesisKfOptions());
  std::set<std::string> differs;
  for (const ModelSetting& x : m) {
    if (x.differs) differs.insert(x.name);
  }
  EXPECT_EQ(differs, (std::set<std::string>{"bias_rw_sigma_scale", "bias_rw_sigma_scale_per_m",
                                            "ofs_loss"}));
  const std::vector<std::string> lines = ModelDifferences(m);
  ASSERT_EQ(lines.size(), 3u);
  // 0.02^2 = 0.003^2 + 0.05^2 v: v = 0.156 m/s.
  EXPECT_NE(lines[0].find("constant speed of 0.16 m/s"), std::string::npos) << lines[0];

  s.drop_saturated = false;
  s.bias_prior_sigma_scale = 0.05;
  const baseline::EkfOptions e2 = EkfWithSharedModel(s);
  EXPECT_FALSE(e2.drop_saturated);
  EXPECT_EQ(e2.bias_scale_sigma0, 0.05);
  // An EKF set apart by hand is stated.
  baseline::EkfOptions apart = e2;
  apart.drop_saturated = true;
  bool stated = false;
  for (const ModelSetting& x : CompareModels(s, apart, baseline::ThesisKfOptions())) {
    if (x.name == "drop_saturated") stated = x.differs;
  }
  EXPECT_TRUE(stated);
}

// `ofsfuse run` on a folder whose camera.csv has gross outliers: report_data.json lists every fix
// the smoother gated (smooth_fixes.csv gated = 1) and every fix the EKF gated (ekf_fixes.csv) with
// its time and NIS, each above its estimator's gate; the simulated outliers are among them; the
// html has the flagged-fix table and the provenance.
TEST(ReportData, RunWithGatedFixesListsEveryGatedFix) {
  const fs::path root = testutil::ScratchDir("report_data");
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.duration_s = 40.0;
  c.camera_rate_hz = 1.0;
  c.camera_outlier_fraction = 0.1;
  c.seed = 5;
  const sim::SimRun run = sim::Simulate(c);
  const fs::path d = root / "run";
  fs::create_directories(d);
  io::WriteRigYaml((d / "rig.yaml").string(), run.rig);
  io::WriteOfsCsv((d / "ofs.csv").string(), run.ofs);
  io::WriteCameraCsv((d / "camera.csv").string(), run.camera);
  io::WriteTrajectoryCsv((d / "truth.csv").string(), run.truth);
  int n_outliers = 0;
  for (bool o : run.camera_outlier) n_outliers += o ? 1 : 0;
  ASSERT_GE(n_outliers, 2);

  std::string out, err;
  const int rc = testutil::Sh(testutil::Cli("run " + d.string()), &out, &err);
  ASSERT_EQ(rc, 0) << err;
  const fs::path o = d / "out";
  const json data = json::parse(io::ReadFile((o / "report_data.json").string()));

  // The gated fixes per the stage tables.
  std::map<std::string, std::map<double, double>> expected;  // estimator -> t -> nis
  std::set<double> flagged_t;  // gated by either, or a smoother outlier: the html's flagged rows
  {
    const std::string sf = io::ReadFile((o / "smooth_fixes.csv").string());
    ASSERT_EQ(sf.substr(0, sf.find('\n')), "t,ex,ey,eyaw,r_sigma,outlier,nis,gated");
    size_t pos = sf.find('\n') + 1;
    while (pos < sf.size()) {
      const size_t end = sf.find('\n', pos);
      const std::string line = sf.substr(pos, end - pos);
      pos = end + 1;
      std::vector<std::string> f;
      for (size_t a = 0, b; ; a = b + 1) {
        b = line.find(',', a);
        f.push_back(line.substr(a, b == std::string::npos ? std::string::npos : b - a));
        if (b == std::string::npos) break;
      }
      ASSERT_EQ(f.size(), 8u) << line;
      if (f[7] == "1") expected["smoother"][std::stod(f[0])] = std::stod(f[6]);
      if (f[7] == "1" || f[5] == "1") flagged_t.insert(std::stod(f[0]));
    }
    const std::string ef = io::ReadFile((o / "ekf_fixes.csv").string());
    ASSERT_EQ(ef.substr(0, ef.find('\n')), "t,nis,use");
    pos = ef.find('\n') + 1;
    while (pos < ef.size()) {
      const size_t end = ef.find('\n', pos);
      const std::string line = ef.substr(pos, end - pos);
      pos = end + 1;
      const size_t c1 = line.find(','), c2 = line.find(',', c1 + 1);
      const std::string use = line.substr(c2 + 1);
      if (use == "gated" || use == "reinit") {
        const double t = std::stod(line.substr(0, c1));
        expected["ekf_rts"][t] = std::stod(line.substr(c1 + 1, c2 - c1 - 1));
        flagged_t.insert(t);
      }
    }
  }
  ASSERT_GE(expected["smoother"].size(), 2u) << "the smoother gated no fix: the test needs some";
  ASSERT_GE(expected["ekf_rts"].size(), 1u) << "the EKF gated no fix: the test needs some";

  std::map<std::string, std::map<double, double>> listed;
  for (const json& g : data["gated_fixes"]) {
    listed[g["estimator"].get<std::string>()][g["t"].get<double>()] = g["nis"].get<double>();
  }
  for (const std::string est : {"smoother", "ekf_rts"}) {
    ASSERT_EQ(listed[est].size(), expected[est].size()) << est << " " << data["gated_fixes"];
    const double gate = data["gates"][est + "_nis"].get<double>();
    for (const auto& [t, nis] : expected[est]) {
      ASSERT_TRUE(listed[est].count(t)) << est << " t=" << t;
      EXPECT_NEAR(listed[est][t], nis, 1e-9 * std::max(1.0, nis)) << est << " t=" << t;
      EXPECT_GT(nis, gate) << est << " t=" << t;  // gated means above the gate
    }
  }
  // Every simulated outlier far beyond the camera noise (>= 5 cm) is gated by the smoother.
  for (size_t j = 0; j < run.camera.size(); ++j) {
    if (!run.camera_outlier[j]) continue;
    EXPECT_TRUE(expected["smoother"].count(run.camera[j].t)) << "outlier fix " << j << " t="
                                                              << run.camera[j].t;
  }
  EXPECT_EQ(data["gates"]["smoother_nis"], 25.0);  // camera_gate_sigma 5
  EXPECT_NEAR(data["chi2"]["p99"].get<double>(), 11.3449, 1e-4);

  // The provenance: command, every option of every estimator.
  const json& p = data["provenance"];
  EXPECT_NE(p["command"].get<std::string>().find("run " + d.string()), std::string::npos)
      << p["command"];
  EXPECT_EQ(p["estimators"]["smoother"].size(), graph::SmootherOptionFields().size());
  EXPECT_EQ(p["estimators"]["ekf_rts"]["rts"], true);
  EXPECT_FALSE(p["model_differences"].empty());

  // The html: the flagged-fix table has one row per fix gated by either estimator, the model
  // table and every option name of every estimator.
  std::string page;
  ASSERT_EQ(testutil::Sh("/usr/bin/python3 scripts/report.py --check " + (o / "report.html").string(),
                         &page),
            0);
  const json pj = json::parse(page);
  const std::string html = io::ReadFile((o / "report.html").string());
  EXPECT_NE(html.find("id=\"flagged_fixes\""), std::string::npos);
  EXPECT_NE(html.find("id=\"model\""), std::string::npos);
  for (const std::string est : {"smoother", "ekf_rts", "thesis_kf"}) {
    for (const auto& [k, v] : p["estimators"][est].items()) {
      EXPECT_NE(html.find("<td>" + k + "</td>"), std::string::npos) << est << " " << k;
    }
  }
  bool found = false;
  for (const json& t : pj["tables"]) {
    if (!t.empty() && !t[0].empty() && t[0][0].get<std::string>().rfind("t", 0) == 0 &&
        t[0].size() == 7u && t.size() == flagged_t.size() + 1) {
      found = true;
    }
  }
  EXPECT_TRUE(found) << flagged_t.size() << " flagged fixes; tables: " << pj["tables"].dump().substr(0, 2000);
  fs::remove_all(root);
}

}  // namespace
}  // namespace ofsfuse::pipeline
