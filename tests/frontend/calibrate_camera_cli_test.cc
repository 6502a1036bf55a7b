// ofsfuse calibrate-camera's outputs (issue 17 clean-up): camera.yaml and its sidecar
// camera.yaml.json are one output set (io/output_set.h). --out naming an input image, the image
// list or an existing directory is refused before calibrating; the sidecar holds the options, the
// RMS and per-view reprojection errors and the intrinsics with sd, the same numbers as
// camera.yaml; a failed or killed run leaves the previous files (or none), never a new
// camera.yaml alone, a half-written one or a temp. Data: the real OpenCV chessboard images in
// ../shared/data/chessboard_left (9x6 inner corners).
#include <signal.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core/persistence.hpp>

#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using testutil::CliResult;
using testutil::Leftovers;
using testutil::Put;
using testutil::RunOfsfuse;
using testutil::Slurp;

fs::path Data() { return fs::path(OFSFUSE_SOURCE_DIR) / "../shared/data/chessboard_left"; }

class CalibrateCameraCli : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!fs::exists(OFSFUSE_BINARY)) GTEST_SKIP() << OFSFUSE_BINARY << " not built";
    if (!fs::exists(Data())) GTEST_SKIP() << Data() << " absent";
    dir_ = testutil::ScratchDir("calibrate_camera_cli");
    fs::create_directories(dir_ / "images");
    // Six views: enough for a well-posed calibration, quick to run.
    for (const char* f : {"left01.jpg", "left02.jpg", "left03.jpg", "left04.jpg", "left05.jpg",
                          "left06.jpg"}) {
      fs::copy_file(Data() / f, dir_ / "images" / f);
    }
  }
  void TearDown() override {
    if (!dir_.empty() && !HasFailure()) fs::remove_all(dir_);
  }
  std::string P(const std::string& name) const { return (dir_ / name).string(); }
  CliResult Calibrate(const std::string& images, const std::string& out,
                      const std::vector<std::string>& extra = {}) {
    std::vector<std::string> args = {"calibrate-camera", "--images", images, "--board", "9x6",
                                     "--square", "0.025", "--out", out};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunOfsfuse(args);
  }

  fs::path dir_;
};

TEST_F(CalibrateCameraCli, RefusesAnOutputThatIsAnInputOrADirectoryBeforeCalibrating) {
  const std::string image = P("images/left03.jpg");
  const std::string image_bytes = Slurp(image);
  {
    SCOPED_TRACE("--out is an input image");
    const CliResult r = Calibrate(P("images"), image);
    EXPECT_EQ(r.rc, 2) << r.err;
    EXPECT_NE(r.err.find("--out '" + image + "' is the same file as --images"), std::string::npos)
        << r.err;
    EXPECT_EQ(r.err.find("[1/"), std::string::npos) << "calibration started: " << r.err;
    EXPECT_EQ(Slurp(image), image_bytes);
    EXPECT_FALSE(fs::exists(image + ".json"));
  }
  {
    SCOPED_TRACE("--out is the image list");
    std::string list;
    for (const char* f : {"left01.jpg", "left02.jpg", "left03.jpg"}) list += P("images/") + f + "\n";
    Put(dir_ / "list.txt", list);
    const CliResult r = Calibrate(P("list.txt"), P("list.txt"));
    EXPECT_EQ(r.rc, 2) << r.err;
    EXPECT_NE(r.err.find("is the same file as --images '" + P("list.txt") + "'"),
              std::string::npos)
        << r.err;
    EXPECT_EQ(Slurp(dir_ / "list.txt"), list);  // the old code wrote camera.yaml over it
  }
  {
    SCOPED_TRACE("--out is an existing directory");
    fs::create_directories(dir_ / "adir");
    const CliResult r = Calibrate(P("images"), P("adir"));
    EXPECT_EQ(r.rc, 2) << r.err;
    EXPECT_NE(r.err.find("--out '" + P("adir") + "' is a directory"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find("[1/"), std::string::npos) << "calibration started: " << r.err;
    EXPECT_TRUE(fs::is_directory(dir_ / "adir"));
    EXPECT_TRUE(fs::is_empty(dir_ / "adir"));
  }
  {
    SCOPED_TRACE("the sidecar path is an existing directory");
    fs::create_directories(dir_ / "cam.yaml.json");
    const CliResult r = Calibrate(P("images"), P("cam.yaml"));
    EXPECT_EQ(r.rc, 2) << r.err;
    EXPECT_NE(r.err.find("--out (sidecar) '" + P("cam.yaml.json") + "' is a directory"),
              std::string::npos)
        << r.err;
    EXPECT_FALSE(fs::exists(dir_ / "cam.yaml"));
  }
  EXPECT_TRUE(Leftovers(dir_).empty());
}

// The sidecar against camera.yaml (which the existing CalibrateCamera test checks against
// OpenCV's published intrinsics): the same RMS, per-view errors and intrinsics with sd, and the
// flags as given. Independent check of the per-view errors: every view has 54 corners, so the
// overall RMS is the root mean square of the per-view RMS values.
TEST_F(CalibrateCameraCli, WritesTheSidecarWithTheNumbersOfCameraYaml) {
  const CliResult r = Calibrate(P("images"), P("cam.yaml"), {"--fix-k3", "--corner-detector",
                                                             "classic"});
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_NE(r.err.find("wrote " + P("cam.yaml") + " and " + P("cam.yaml.json")),
            std::string::npos)
      << r.err;
  cv::FileStorage yaml(P("cam.yaml"), cv::FileStorage::READ);
  ASSERT_TRUE(yaml.isOpened());
  cv::Mat K, dist, per_view, sd;
  yaml["camera_matrix"] >> K;
  yaml["distortion_coefficients"] >> dist;
  yaml["per_view_reprojection_errors"] >> per_view;
  yaml["intrinsics_std_deviations"] >> sd;
  const double rms = static_cast<double>(yaml["avg_reprojection_error"]);
  ASSERT_EQ(per_view.total(), 6u);
  ASSERT_EQ(sd.total(), 9u);

  const nlohmann::json j = nlohmann::json::parse(Slurp(dir_ / "cam.yaml.json"));
  EXPECT_EQ(j["program"], "ofsfuse");
  EXPECT_TRUE(j.contains("version"));
  const nlohmann::json& c = j["config"];
  EXPECT_EQ(c["command"], "calibrate-camera");
  EXPECT_EQ(c["images"], P("images"));
  EXPECT_EQ(c["board_width"], 9);
  EXPECT_EQ(c["board_height"], 6);
  EXPECT_EQ(c["square_m"], 0.025);
  EXPECT_EQ(c["corner_detector"], "classic");
  EXPECT_EQ(c["fix_k3"], true);
  EXPECT_EQ(c["fix_aspect_ratio"], false);
  EXPECT_EQ(c["zero_tangent"], false);
  const nlohmann::json& s = j["summary"];
  EXPECT_EQ(s["images"], 6);
  EXPECT_EQ(s["images_used"], 6);
  EXPECT_EQ(s["images_skipped"], 0);
  EXPECT_EQ(s["image_width"], 640);
  EXPECT_EQ(s["image_height"], 480);
  EXPECT_EQ(s["flags"], static_cast<int>(yaml["flags"]));
  // YAML keeps ~16 significant digits: relative 1e-12.
  EXPECT_NEAR(s["rms_reprojection_error_px"].get<double>(), rms, 1e-12 * rms);
  ASSERT_EQ(s["per_view_reprojection_errors"].size(), 6u);
  double sum_sq = 0.0;
  for (size_t v = 0; v < 6; ++v) {
    const nlohmann::json& view = s["per_view_reprojection_errors"][v];
    const double e = view["rms_px"].get<double>();
    EXPECT_NEAR(e, per_view.at<double>(static_cast<int>(v)), 1e-12);
    EXPECT_EQ(fs::path(view["image"].get<std::string>()).filename(),
              "left0" + std::to_string(v + 1) + ".jpg");
    sum_sq += e * e;
  }
  // calibrateCamera's RMS and our reprojection agree to float precision of the corners
  // (1e-7 relative of ~300 px): 1e-4 px is far below any real disagreement (0.2 px RMS).
  EXPECT_NEAR(std::sqrt(sum_sq / 6.0), rms, 1e-4);
  const nlohmann::json& in = s["intrinsics"];
  const double values[9] = {K.at<double>(0, 0), K.at<double>(1, 1), K.at<double>(0, 2),
                            K.at<double>(1, 2), dist.at<double>(0), dist.at<double>(1),
                            dist.at<double>(2), dist.at<double>(3), dist.at<double>(4)};
  const char* names[9] = {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"};
  for (int i = 0; i < 9; ++i) {
    SCOPED_TRACE(names[i]);
    EXPECT_NEAR(in[names[i]]["value"].get<double>(), values[i], 1e-9 * (1.0 + std::abs(values[i])));
    EXPECT_NEAR(in[names[i]]["sd"].get<double>(), sd.at<double>(i), 1e-12);
  }
  EXPECT_EQ(in["k3"]["value"].get<double>(), 0.0);  // --fix-k3
  EXPECT_EQ(in["k3"]["sd"].get<double>(), 0.0);
  EXPECT_GT(in["fx"]["sd"].get<double>(), 0.0);
  EXPECT_TRUE(Leftovers(dir_).empty());
}

// A failed run (two boards, three needed) and a run killed by SIGTERM at any moment leave the
// previous camera.yaml and sidecar, or (killed at the very end) the complete new pair: never a
// new camera.yaml with the old sidecar, a half-written file or a temp. The old pair is left only
// by a run the signal stopped (-1); the new pair by a run that finished (0) or was stopped after
// its commit (-1).
TEST_F(CalibrateCameraCli, AFailedOrKilledRunLeavesThePreviousFiles) {
  const std::string yaml = P("out/cam.yaml"), json = P("out/cam.yaml.json");
  fs::create_directories(dir_ / "out");
  auto put_old = [&] {
    Put(yaml, "old camera.yaml\n");
    Put(json, "old sidecar\n");
  };
  auto is_old = [&] {
    return Slurp(yaml) == "old camera.yaml\n" && Slurp(json) == "old sidecar\n";
  };
  {
    SCOPED_TRACE("two boards");
    fs::create_directories(dir_ / "two");
    for (const char* f : {"left01.jpg", "left02.jpg"}) fs::copy_file(Data() / f, dir_ / "two" / f);
    put_old();
    const CliResult r = Calibrate(P("two"), yaml);
    EXPECT_EQ(r.rc, 2) << r.err;
    EXPECT_NE(r.err.find("found in 2 of 2 images; at least 3 are needed"), std::string::npos)
        << r.err;
    EXPECT_TRUE(is_old());
    fs::remove(yaml);
    fs::remove(json);
    EXPECT_EQ(Calibrate(P("two"), yaml).rc, 2);
    EXPECT_FALSE(fs::exists(yaml));
    EXPECT_FALSE(fs::exists(json));
  }
  EXPECT_TRUE(Leftovers(dir_).empty());

  // A reference run for its duration and its output.
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(Calibrate(P("images"), P("ref.yaml")).rc, 0);
  const double run_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  int old_sets = 0, new_sets = 0;
  for (const double fraction : {0.2, 0.6, 0.9, 0.97, 1.0, 1.05, 1.15, 1.3}) {
    const double delay_s = run_s * fraction;
    SCOPED_TRACE("SIGTERM after " + std::to_string(delay_s) + " s");
    put_old();
    const testutil::ChildProcess child = testutil::StartOfsfuse(
        {"calibrate-camera", "--images", P("images"), "--board", "9x6", "--square", "0.025",
         "--out", yaml},
        false, P("run.err"));
    ASSERT_GT(child.pid, 0);
    std::this_thread::sleep_for(std::chrono::duration<double>(delay_s));
    ::kill(child.pid, SIGTERM);
    const int rc = testutil::WaitChild(child.pid);
    EXPECT_TRUE(rc == 0 || rc == -1) << rc << " " << Slurp(P("run.err"));  // -1: the signal
    if (is_old()) {
      ++old_sets;
      EXPECT_EQ(rc, -1);
    } else {
      // The new pair, complete, with exit 0 or killed (-1): a SIGTERM that arrives while the
      // commit renames the temps (signals blocked) is delivered as soon as the pair is in place.
      ++new_sets;
      // camera.yaml as the reference but for its time stamp.
      cv::FileStorage a(yaml, cv::FileStorage::READ), b(P("ref.yaml"), cv::FileStorage::READ);
      ASSERT_TRUE(a.isOpened());
      EXPECT_EQ(static_cast<double>(a["avg_reprojection_error"]),
                static_cast<double>(b["avg_reprojection_error"]));
      const nlohmann::json j = nlohmann::json::parse(Slurp(json));
      EXPECT_EQ(j["summary"]["images_used"], 6);
    }
    EXPECT_TRUE(Leftovers(dir_).empty());
  }
  std::printf("calibrate-camera run %.2f s; SIGTERM left the old pair %d times, the new pair %d "
              "times\n",
              run_s, old_sets, new_sets);
  EXPECT_GT(old_sets, 0);  // the first delays fall in the corner search
}

}  // namespace
}  // namespace ofsfuse
