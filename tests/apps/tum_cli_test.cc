// TUM both ways (issue 18 item 3): `simulate` writes truth.tum, every trajectory writer has --tum
// (kf, ekf, smooth, online), and `evaluate` reads TUM (by the .tum extension or --format tum)
// with the same numbers as on the CSV of the same run, to 1e-9 (TUM keeps t, x, y exactly and
// yaw to rounding; NEES needs a covariance that TUM does not carry, so it is null there).
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "io/files.h"
#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testutil::CliResult;
using testutil::RunOfsfuse;

class TumCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(testutil::ScratchDir("tum_cli"));
    const CliResult r = RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "4",
                                    "--duration", "15", "--camera-rate", "1", "--out", P("")});
    ASSERT_EQ(r.rc, 0) << r.err;
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static std::string P(const std::string& name) { return (*dir_ / name).string(); }
  static std::vector<std::string> Inputs() {
    return {"--rig", P("rig.yaml"), "--ofs", P("ofs.csv"), "--camera", P("camera.csv")};
  }
  static json EvaluateJson(std::vector<std::string> args) {
    args.insert(args.begin(), "evaluate");
    args.push_back("--json");
    const CliResult r = RunOfsfuse(args);
    EXPECT_EQ(r.rc, 0) << r.err;
    return r.rc == 0 ? json::parse(r.out) : json::array();
  }
  // Every number of a (CSV) evaluate row equals the TUM row's to 1e-9; NEES is null for TUM.
  static void ExpectSameMetrics(const json& csv, const json& tum) {
    ASSERT_EQ(csv.size(), tum.size());
    for (size_t i = 0; i < csv.size(); ++i) {
      int compared = 0;
      for (const auto& [key, v] : csv[i].items()) {
        if (!v.is_number()) continue;
        if (key.find("nees") != std::string::npos) {
          EXPECT_TRUE(tum[i][key].is_null() || tum[i][key].is_number()) << key;
          continue;
        }
        ASSERT_TRUE(tum[i][key].is_number()) << key << " " << tum[i].dump();
        EXPECT_NEAR(v.get<double>(), tum[i][key].get<double>(), 1e-9) << key;
        ++compared;
      }
      EXPECT_GE(compared, 8) << csv[i].dump();
    }
  }
  static fs::path* dir_;
};
fs::path* TumCli::dir_ = nullptr;

TEST_F(TumCli, SimulateWritesTruthTumThatMatchesTruthCsv) {
  const Trajectory csv = io::ReadTrajectoryCsv(P("truth.csv"));
  const Trajectory tum = io::ReadTrajectory(P("truth.tum"));  // by the extension
  ASSERT_EQ(csv.points.size(), tum.points.size());
  for (size_t k = 0; k < csv.points.size(); ++k) {
    ASSERT_EQ(csv.points[k].t, tum.points[k].t);
    ASSERT_EQ(csv.points[k].T_GB.x(), tum.points[k].T_GB.x());
    ASSERT_NEAR(WrapAngle(csv.points[k].T_GB.yaw() - tum.points[k].T_GB.yaw()), 0.0, 1e-14);
  }
}

// The estimators' --tum files, evaluated against truth.tum, give the numbers of their CSVs
// against truth.csv.
TEST_F(TumCli, EvaluateOnTumEqualsEvaluateOnCsvOfTheSameRun) {
  std::vector<std::string> csv_args = {"--truth", P("truth.csv")};
  std::vector<std::string> tum_args = {"--truth", P("truth.tum")};
  for (const std::string cmd : {"kf", "ekf", "smooth"}) {
    std::vector<std::string> a = {cmd};
    for (const std::string& s : Inputs()) a.push_back(s);
    a.insert(a.end(), {"--out", P(cmd + ".csv"), "--tum", P(cmd + ".tum")});
    if (cmd != "kf") a.push_back("--quiet");
    const CliResult r = RunOfsfuse(a);
    ASSERT_EQ(r.rc, 0) << cmd << ": " << r.err;
    csv_args.insert(csv_args.end(), {"--est", P(cmd + ".csv")});
    tum_args.insert(tum_args.end(), {"--est", P(cmd + ".tum")});
  }
  const json from_csv = EvaluateJson(csv_args);
  const json from_tum = EvaluateJson(tum_args);
  ASSERT_EQ(from_csv.size(), 3u) << from_csv.dump();
  ExpectSameMetrics(from_csv, from_tum);
  EXPECT_GT(from_csv[0]["rmse_pos_m"].get<double>(), 1e-4);  // a real error, not a copy
  // The EKF's CSV has a covariance: its NEES is a number, the TUM file's is null.
  EXPECT_TRUE(from_csv[1]["mean_nees"].is_number()) << from_csv[1].dump();
  EXPECT_TRUE(from_tum[1]["mean_nees"].is_null()) << from_tum[1].dump();

  // --format tum reads every file as TUM whatever its name; --format csv refuses a TUM file
  // with file:line.
  fs::copy_file(P("kf.tum"), P("kf_tum.txt"));
  const json named = EvaluateJson({"--truth", P("truth.tum"), "--est", P("kf_tum.txt"),
                                   "--format", "tum"});
  ASSERT_EQ(named.size(), 1u);
  EXPECT_NEAR(named[0]["rmse_pos_m"].get<double>(), from_csv[0]["rmse_pos_m"].get<double>(), 1e-9);
  const CliResult wrong =
      RunOfsfuse({"evaluate", "--truth", P("truth.csv"), "--est", P("kf.tum"), "--format", "csv"});
  EXPECT_EQ(wrong.rc, 2) << wrong.err;
  EXPECT_NE(wrong.err.find(P("kf.tum") + ":1:"), std::string::npos) << wrong.err;
  // A malformed TUM line: exit 2, the message names file, line and field.
  testutil::Put(P("bad.tum"), "0 0 0 0 0 0 0 1\n1 0 x 0 0 0 0 1\n");
  const CliResult bad = RunOfsfuse({"evaluate", "--truth", P("truth.csv"), "--est", P("bad.tum")});
  EXPECT_EQ(bad.rc, 2) << bad.err;
  EXPECT_NE(bad.err.find(P("bad.tum") + ":2:5: field 'y'"), std::string::npos) << bad.err;
}

// online --tum streams the --out poses in TUM format: the same poses as --out.
TEST_F(TumCli, OnlineTumHoldsTheOutPoses) {
  std::vector<std::string> a = {"online"};
  for (const std::string& s : Inputs()) a.push_back(s);
  a.insert(a.end(), {"--deterministic", "--out", P("online.csv"), "--tum", P("online.tum")});
  const CliResult r = RunOfsfuse(a);
  ASSERT_EQ(r.rc, 0) << r.err;
  const Trajectory csv = io::ReadTrajectoryCsv(P("online.csv"));
  const Trajectory tum = io::ReadTum(P("online.tum"));
  ASSERT_EQ(csv.points.size(), tum.points.size());
  ASSERT_GT(csv.points.size(), 1000u);
  for (size_t k = 0; k < csv.points.size(); ++k) {
    ASSERT_EQ(csv.points[k].t, tum.points[k].t);
    ASSERT_EQ(csv.points[k].T_GB.y(), tum.points[k].T_GB.y());
    ASSERT_NEAR(WrapAngle(csv.points[k].T_GB.yaw() - tum.points[k].T_GB.yaw()), 0.0, 1e-14);
  }
  // --tum naming an input is refused before anything is written.
  a.back() = P("ofs.csv");
  const CliResult same = RunOfsfuse(a);
  EXPECT_EQ(same.rc, 2) << same.err;
  EXPECT_NE(same.err.find("--tum"), std::string::npos) << same.err;
}

}  // namespace
}  // namespace ofsfuse
