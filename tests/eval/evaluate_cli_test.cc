// CLI round trip: ofsfuse simulate -> kf -> evaluate --json, as a user runs it.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "tests/cli_test_util.h"

namespace {

namespace fs = std::filesystem;

// Runs ofsfuse with args (shell words); stdout to *out; stderr dropped. tests/cli_test_util.h.
int RunCli(const std::string& args, std::string* out = nullptr) {
  return ofsfuse::testutil::Sh(ofsfuse::testutil::Cli(args), out);
}

bool HasSubcommand(const std::string& name) { return RunCli(name + " --help") == 0; }

TEST(EvaluateCli, SimulateKfEvaluateRoundTrip) {
  for (const char* sub : {"simulate", "kf", "evaluate"}) {
    if (!HasSubcommand(sub)) GTEST_SKIP() << "ofsfuse lacks the '" << sub << "' subcommand";
  }
  const fs::path dir = fs::temp_directory_path() / ("ofsfuse_eval_cli_" + std::to_string(getpid()));
  fs::remove_all(dir);
  const std::string d = dir.string();
  ASSERT_EQ(RunCli("simulate --scenario phase1 --seed 2 --out " + d), 0);
  ASSERT_EQ(RunCli("kf --rig " + d + "/rig.yaml --ofs " + d + "/ofs.csv --camera " + d +
                   "/camera.csv --out " + d + "/kf.csv --tum " + d + "/kf.tum"),
            0);
  EXPECT_TRUE(fs::exists(dir / "kf.csv.json"));
  EXPECT_TRUE(fs::exists(dir / "kf.tum"));
  std::string out;
  ASSERT_EQ(RunCli("evaluate --truth " + d + "/truth.csv --est " + d + "/kf.csv --est " + d +
                       "/truth.csv --name thesis --name truth --json",
                   &out),
            0);
  const nlohmann::json j = nlohmann::json::parse(out);
  ASSERT_EQ(j.size(), 2u);
  EXPECT_EQ(j[0]["name"], "thesis");
  EXPECT_DOUBLE_EQ(j[0]["coverage"].get<double>(), 1.0);
  // The seed's phase-1 level (per axis < 5 mm, yaw < 0.5 deg).
  EXPECT_LT(j[0]["rmse_x_m"].get<double>(), 5e-3);
  EXPECT_LT(j[0]["rmse_y_m"].get<double>(), 5e-3);
  EXPECT_LT(j[0]["rmse_yaw_deg"].get<double>(), 0.5);
  EXPECT_GT(j[0]["rmse_pos_m"].get<double>(), 1e-4);  // not trivially the truth
  // Truth against itself: zero error to the writer's precision, no covariance -> null NEES.
  EXPECT_LT(j[1]["max_pos_m"].get<double>(), 1e-12);
  EXPECT_TRUE(j[1]["mean_nees"].is_null());
  // Table mode prints a header and one row per estimate; bad input exits with 2.
  ASSERT_EQ(RunCli("evaluate --truth " + d + "/truth.csv --est " + d + "/kf.csv", &out), 0);
  EXPECT_NE(out.find("kf "), std::string::npos);
  EXPECT_EQ(RunCli("evaluate --truth " + d + "/missing.csv --est " + d + "/kf.csv"), 2);
  EXPECT_EQ(RunCli("evaluate --truth " + d + "/truth.csv --est " + d + "/kf.csv --name a --name b"),
            2);
  EXPECT_EQ(RunCli("kf --rig " + d + "/rig.yaml --ofs " + d + "/ofs.csv --camera " + d +
                   "/camera.csv --out " + d + "/x.csv --integration literal"),
            2);
  fs::remove_all(dir);
}

}  // namespace
