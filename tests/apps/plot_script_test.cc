// scripts/plot.py on the demo's data (scripts/demo.sh: simulate, kf, ekf --rts --bias-out,
// smooth --covariance --bias-out, online published + final): exit 0, nothing on stderr (no
// matplotlib warning), every figure written in each --format and a real file of that format;
// the bias figure has one row of panels per sensor.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using testutil::CliResult;
using testutil::RunOfsfuse;

TEST(PlotScript, DemoDataPlotsWithoutWarningsInEveryFormat) {
  const fs::path d = testutil::ScratchDir("plot_script");
  auto P = [&](const std::string& n) { return (d / n).string(); };
  ASSERT_EQ(RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "1", "--duration", "30",
                        "--out", P("run")})
                .rc,
            0);
  const std::vector<std::string> in = {"--rig", P("run/rig.yaml"), "--ofs", P("run/ofs.csv"),
                                       "--camera", P("run/camera.csv")};
  auto with = [&](std::vector<std::string> a, const std::vector<std::string>& more) {
    a.insert(a.begin() + 1, in.begin(), in.end());
    a.insert(a.end(), more.begin(), more.end());
    return a;
  };
  for (const auto& args :
       {with({"kf"}, {"--out", P("kf.csv"), "--quiet"}),
        with({"ekf"}, {"--out", P("ekf.csv"), "--rts", "--bias-out", P("ekf_bias.csv"), "--quiet"}),
        with({"smooth"}, {"--out", P("smooth.csv"), "--bias-out", P("smooth_bias.csv"),
                          "--covariance", "--quiet"}),
        with({"online"}, {"--out", P("online_published.csv"), "--final-out",
                          P("online_final.csv")})}) {
    const CliResult r = RunOfsfuse(args);
    ASSERT_EQ(r.rc, 0) << args[0] << ": " << r.err;
  }
  const std::string base =
      "/usr/bin/python3 " + std::string(OFSFUSE_SOURCE_DIR) + "/scripts/plot.py --truth " +
      P("run/truth.csv") + " --camera " + P("run/camera.csv") + " --est kf=" + P("kf.csv") +
      " --est ekf=" + P("ekf.csv") + " --est smooth=" + P("smooth.csv") +
      " --est online_final=" + P("online_final.csv") + " --bias smoother=" +
      P("smooth_bias.csv") + " --bias ekf=" + P("ekf_bias.csv") + " --title 'phase2 seed 1'";
  const std::vector<std::pair<std::string, std::string>> formats = {
      {"png", "\x89PNG"}, {"pdf", "%PDF"}, {"svg", "<?xml"}};
  for (const auto& [fmt, magic] : formats) {
    std::string out, err;
    const int rc = testutil::Sh(base + " --out " + P("plots_" + fmt) + " --format " + fmt, &out, &err);
    EXPECT_EQ(rc, 0) << fmt << ": " << err;
    EXPECT_EQ(err, "") << fmt;  // no warning of any kind
    for (const char* stem : {"xy", "pose", "errors", "bias"}) {
      const std::string f = P("plots_" + fmt + "/" + stem + "." + fmt);
      ASSERT_TRUE(fs::is_regular_file(f)) << f;
      EXPECT_NE(out.find(f), std::string::npos) << out;  // listed on stdout
      EXPECT_EQ(testutil::Slurp(f).substr(0, magic.size()), magic) << f;
    }
  }
  // SVG is text: the bias figure titles one panel per sensor and field, with the unit on the axis.
  const std::string svg = testutil::Slurp(P("plots_svg/bias.svg"));
  for (const char* s : {"sensor 0: scale error x", "sensor 2: scale error y", "sx [%]"}) {
    EXPECT_NE(svg.find(s), std::string::npos) << s;
  }
  // A bad --format is refused (argparse: exit 2).
  std::string err;
  EXPECT_EQ(testutil::Sh(base + " --out " + P("x") + " --format jpg", nullptr, &err), 2) << err;
  fs::remove_all(d);
}

}  // namespace
}  // namespace ofsfuse
