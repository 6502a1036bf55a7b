// scripts/plot_formation.py, the figures of a multi-robot run (`ofsfuse run` writes them into
// OUT/figures): every robot in one XY figure, the relative pose errors against truth, the
// formation's shape; its own recomputation of the relative RMSE from relative.csv and the truth
// equals metrics.json's (the figures plot what the metrics measure); a bad input exits 2 naming
// the file.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include <fmt/format.h>

#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using testutil::RunOfsfuse;
using testutil::Slurp;

TEST(PlotFormationScript, RunWritesTheFiguresAndTheirErrorsAreTheMetrics) {
  const fs::path d = testutil::ScratchDir("plot_formation");
  const std::string run = (d / "run").string(), out = (d / "out").string();
  ASSERT_EQ(RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "3", "--robots", "3",
                        "--duration", "10", "--camera-rate", "1", "--out", run, "--quiet"})
                .rc,
            0);
  const auto r = RunOfsfuse({"run", run, "--out", out, "--quiet"}, 300);
  ASSERT_EQ(r.rc, 0) << r.err;
  for (const char* f : {"formation_xy.png", "relative_errors.png", "formation_shape.png"}) {
    const fs::path p = d / "out" / "figures" / f;
    ASSERT_TRUE(fs::is_regular_file(p)) << p;
    EXPECT_EQ(Slurp(p).substr(0, 4), "\x89PNG") << f;
  }
  const nlohmann::json m = nlohmann::json::parse(Slurp(d / "out" / "metrics.json"));
  const nlohmann::json s =
      nlohmann::json::parse(Slurp(d / "out" / "figures" / "formation_summary.json"));
  ASSERT_EQ(s["pairs"].size(), 3u);
  for (size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(s["pairs"][k]["from"], m["pairs"][k]["from"]);
    EXPECT_EQ(s["pairs"][k]["to"], m["pairs"][k]["to"]);
    EXPECT_EQ(s["pairs"][k]["epochs"], m["pairs"][k]["epochs"]);
    for (const char* key : {"relative_rmse_xy_mm", "independent_relative_rmse_xy_mm"}) {
      const double a = s["pairs"][k][key].get<double>(), b = m["pairs"][k][key].get<double>();
      EXPECT_NEAR(a, b, 1e-9 * b) << key;  // the same sums in another order
    }
  }
  // report.html (report.py --check, the project's HTML reader): well-formed, the relative and
  // absolute tables hold metrics.json's numbers, and each figure is embedded byte for byte.
  std::string check, cerr_text;
  ASSERT_EQ(testutil::Sh("/usr/bin/python3 " + std::string(OFSFUSE_SOURCE_DIR) +
                             "/scripts/report.py --check " + (d / "out" / "report.html").string(),
                         &check, &cerr_text),
            0)
      << check << cerr_text;
  const nlohmann::json h = nlohmann::json::parse(check);
  EXPECT_TRUE(h["errors"].empty()) << h["errors"];
  ASSERT_EQ(h["tables"].size(), 2u);
  const nlohmann::json& rel = h["tables"][0];
  ASSERT_EQ(rel.size(), 4u);  // header + 3 pairs
  EXPECT_EQ(rel[0][3], "joint xy RMSE mm");
  for (size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(rel[k + 1][0], m["pairs"][k]["from"]);
    EXPECT_EQ(rel[k + 1][1], m["pairs"][k]["to"]);
    EXPECT_EQ(std::stod(rel[k + 1][3].get<std::string>()),
              std::stod(fmt::format("{:.3f}", m["pairs"][k]["relative_rmse_xy_mm"].get<double>())));
    EXPECT_EQ(std::stod(rel[k + 1][4].get<std::string>()),
              std::stod(fmt::format("{:.3f}",
                                    m["pairs"][k]["independent_relative_rmse_xy_mm"].get<double>())));
  }
  const nlohmann::json& ab = h["tables"][1];
  ASSERT_EQ(ab.size(), 4u);  // header + 3 robots
  for (size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(ab[k + 1][0], m["robots"][k]["robot"]);
    EXPECT_EQ(std::stod(ab[k + 1][1].get<std::string>()),
              std::stod(fmt::format("{:.3f}", m["robots"][k]["absolute_rmse_xy_mm"].get<double>())));
  }
  ASSERT_EQ(h["images"].size(), 3u);
  const std::string prefix = "data:image/png;base64,";
  for (size_t k = 0; k < 3; ++k) {
    const std::string src = h["images"][k];
    ASSERT_EQ(src.rfind(prefix, 0), 0u) << src.substr(0, 40);
    const char* f[3] = {"formation_xy.png", "relative_errors.png", "formation_shape.png"};
    EXPECT_EQ(testutil::Base64Decode(src.substr(prefix.size())),
              Slurp(d / "out" / "figures" / f[k]))
        << f[k];
  }
  // SVG is text: the titles name what is drawn.
  std::string sout, serr;
  const std::string script = std::string(OFSFUSE_SOURCE_DIR) + "/scripts/plot_formation.py";
  ASSERT_EQ(testutil::Sh("/usr/bin/python3 " + script + " --run " + run + " --results " + out +
                             " --out " + (d / "svg").string() + " --format svg",
                         &sout, &serr),
            0)
      << serr;
  EXPECT_EQ(serr, "");
  const std::string svg = Slurp(d / "svg" / "relative_errors.svg");
  for (const char* t : {"r1 in r0's frame: position error", "r2 in r1's frame: yaw error",
                        "independent smoothers"})
    EXPECT_NE(svg.find(t), std::string::npos) << t;
  EXPECT_NE(Slurp(d / "svg" / "formation_shape.svg").find("distance error [mm]"),
            std::string::npos);
  // A missing input: exit 2 naming the file.
  fs::remove(d / "out" / "relative.csv");
  EXPECT_EQ(testutil::Sh("/usr/bin/python3 " + script + " --run " + run + " --results " + out +
                             " --out " + (d / "x").string(),
                         nullptr, &serr),
            2);
  EXPECT_NE(serr.find("relative.csv"), std::string::npos) << serr;
  fs::remove_all(d);
}

}  // namespace
}  // namespace ofsfuse
