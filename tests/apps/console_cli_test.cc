// The console of the estimator commands (issue 18 item 8): one human summary paragraph on stderr
// (the JSON stays in the sidecar), --quiet everywhere silences it (warnings excepted), correct
// plurals, and `smooth` says why `evaluate` will show its NEES as "-".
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

TEST(ConsoleCli, SummaryParagraphsQuietAndTheNeesNote) {
  const fs::path d = testutil::ScratchDir("console_cli");
  auto P = [&](const std::string& n) { return (d / n).string(); };
  ASSERT_EQ(RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "2", "--duration", "10",
                        "--camera-rate", "1", "--out", P("run")})
                .rc,
            0);
  auto cmd = [&](const std::string& c, std::vector<std::string> more) {
    std::vector<std::string> a = {c, "--rig", P("run/rig.yaml"), "--ofs", P("run/ofs.csv"),
                                  "--camera", P("run/camera.csv")};
    a.insert(a.end(), more.begin(), more.end());
    return RunOfsfuse(a);
  };
  const CliResult kf = cmd("kf", {"--out", P("kf.csv")});
  ASSERT_EQ(kf.rc, 0) << kf.err;
  EXPECT_NE(kf.err.find("kf: 1001 epochs in"), std::string::npos) << kf.err;
  EXPECT_NE(kf.err.find("10 fixes: 9 resets"), std::string::npos) << kf.err;  // 1 Hz, t < 10 s
  EXPECT_NE(kf.err.find("wrote " + P("kf.csv")), std::string::npos) << kf.err;
  EXPECT_EQ(kf.err.find('{'), std::string::npos) << kf.err;  // no JSON on the console
  const CliResult ekf = cmd("ekf", {"--out", P("ekf.csv"), "--rts"});
  ASSERT_EQ(ekf.rc, 0) << ekf.err;
  EXPECT_NE(ekf.err.find("0 re-initialisations"), std::string::npos) << ekf.err;  // plural
  EXPECT_NE(ekf.err.find("gated (innovation NIS > 50)"), std::string::npos) << ekf.err;
  const CliResult sm = cmd("smooth", {"--out", P("smooth.csv")});
  ASSERT_EQ(sm.rc, 0) << sm.err;
  EXPECT_NE(sm.err.find("shows its NEES as \"-\""), std::string::npos) << sm.err;
  const CliResult smc = cmd("smooth", {"--out", P("smooth_cov.csv"), "--covariance"});
  ASSERT_EQ(smc.rc, 0) << smc.err;
  EXPECT_EQ(smc.err.find("NEES as"), std::string::npos) << smc.err;
  // online: the run in words (10 s at 100 Hz, 1 Hz fixes), no JSON on the console.
  const CliResult on = cmd("online", {"--out", P("online.csv"), "--rate", "max", "--deterministic"});
  ASSERT_EQ(on.rc, 0) << on.err;
  EXPECT_NE(on.err.find("online: 1001 epochs, "), std::string::npos) << on.err;
  EXPECT_NE(on.err.find("10 camera fixes used"), std::string::npos) << on.err;
  EXPECT_NE(on.err.find("summary in " + P("online.csv") + ".json"), std::string::npos) << on.err;
  EXPECT_EQ(on.err.find('{'), std::string::npos) << on.err;
  for (const auto& [c, out] : {std::pair{"kf", "q_kf.csv"}, std::pair{"ekf", "q_ekf.csv"},
                               std::pair{"smooth", "q_smooth.csv"},
                               std::pair{"online", "q_online.csv"}}) {
    const CliResult q = cmd(c, {"--out", P(out), "--quiet"});
    ASSERT_EQ(q.rc, 0) << c << ": " << q.err;
    EXPECT_EQ(q.err, "") << c;
  }
  // evaluate: the note on stderr says why NEES is "-", the table on stdout stays a table.
  const CliResult ev = RunOfsfuse({"evaluate", "--truth", P("run/truth.csv"), "--est",
                                   P("smooth.csv"), "--est", P("smooth_cov.csv")});
  ASSERT_EQ(ev.rc, 0) << ev.err;
  EXPECT_NE(ev.err.find("nees of smooth is \"-\""), std::string::npos) << ev.err;
  EXPECT_EQ(ev.err.find("smooth_cov"), std::string::npos) << ev.err;
  EXPECT_EQ(RunOfsfuse({"evaluate", "--truth", P("run/truth.csv"), "--est", P("smooth.csv"),
                        "--quiet"})
                .err,
            "");
  fs::remove_all(d);
}

// --quiet on the commands that make data (simulate, detect, calibrate-camera): nothing on
// stderr, the files written as without it.
TEST(ConsoleCli, QuietOnTheDataCommands) {
  const fs::path d = testutil::ScratchDir("console_quiet");
  auto P = [&](const std::string& n) { return (d / n).string(); };
  const CliResult sim = RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "1", "--duration",
                                    "2", "--camera-rate", "2", "--images", "--ideal-camera",
                                    "--out", P("run"), "--quiet"});
  ASSERT_EQ(sim.rc, 0) << sim.err;
  EXPECT_EQ(sim.err, "");
  EXPECT_TRUE(fs::exists(P("run/frames.csv")));
  const CliResult det = RunOfsfuse({"detect", "--intrinsics", P("run/camera.yaml"), "--markers",
                                    P("run/markers.yaml"), "--frames", P("run/frames.csv"),
                                    "--out", P("cam.csv"), "--quiet"});
  ASSERT_EQ(det.rc, 0) << det.err;
  EXPECT_EQ(det.err, "");
  EXPECT_TRUE(fs::exists(P("cam.csv")));
  const CliResult loud = RunOfsfuse({"detect", "--intrinsics", P("run/camera.yaml"), "--markers",
                                     P("run/markers.yaml"), "--frames", P("run/frames.csv"),
                                     "--out", P("cam2.csv")});
  ASSERT_EQ(loud.rc, 0) << loud.err;
  EXPECT_NE(loud.err.find("detect: "), std::string::npos) << loud.err;
  EXPECT_EQ(testutil::Slurp(P("cam.csv")), testutil::Slurp(P("cam2.csv")));
  const fs::path images = fs::path(OFSFUSE_SOURCE_DIR) / "../shared/data/chessboard_left";
  if (fs::exists(images)) {
    const CliResult cal = RunOfsfuse({"calibrate-camera", "--images", images.string(), "--board",
                                      "9x6", "--square", "0.025", "--out", P("camera.yaml"),
                                      "--quiet"});
    ASSERT_EQ(cal.rc, 0) << cal.err;
    EXPECT_EQ(cal.err, "");
    EXPECT_TRUE(fs::exists(P("camera.yaml")));
  }
  fs::remove_all(d);
}

}  // namespace
}  // namespace ofsfuse
