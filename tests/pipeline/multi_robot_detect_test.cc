// Several robots in one rendered frame (issue 16 item 3): pipeline::RenderFormationLabRun draws
// every robot's body tags, pipeline::DetectFrames gives one fix per robot per frame from the
// frame's one T_CG (FrameFixer::SolveRobots), and the cross-covariance of two robots' fixes of
// one frame is the T_CG covariance propagated into both (checked against a Monte Carlo over the
// corner noise); `simulate --robots --images`, `detect`, `run` and `smooth --folder` end to end.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <string>
#include <vector>

#include "frontend/apriltag_detector.h"
#include "frontend/frame_renderer.h"
#include "frontend/lab_errors.h"
#include "frontend/markers.h"
#include "io/files.h"
#include "io/robots.h"
#include "pipeline/detect.h"
#include "pipeline/lab_run.h"
#include "sim/formation.h"
#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {
namespace fs = std::filesystem;
using testutil::RunOfsfuse;
using testutil::ScratchDir;
using testutil::Slurp;

// chi2(3) 99.9 % quantile.
constexpr double kChi2_3_999 = 16.27;

struct Rendered {
  fs::path dir;
  sim::FormationRun run;
};

// 3 robots, 4 frames at 1 Hz, ideal camera (no lab errors): the frames' only error is the
// renderer's pixel noise (2 grey levels) and blur.
Rendered RenderThree(const std::string& name) {
  Rendered r;
  r.dir = ScratchDir(name);
  sim::FormationConfig c;
  c.base.seed = 3;
  c.base.duration_s = 4.0;
  c.base.camera_rate_hz = 1.0;
  c.robots = 3;
  r.run = sim::SimulateFormation(c);
  frontend::RenderOptions o;
  o.plate_radius_m = frontend::kFormationPlateRadiusM;
  const frontend::MarkerMap markers = frontend::FormationMarkers(r.run.names);
  const pipeline::LabRun lab = pipeline::RenderFormationLabRun(
      r.dir.string(), r.run, frontend::SeedCamera(), markers,
      pipeline::SimulatedCameraPose(frontend::kFormationCameraHeightM + 0.05), o,
      frontend::IdealLab(), nullptr);
  io::WriteFileAtomic((r.dir / "frames.csv").string(), lab.files.frames_csv);
  io::WriteFileAtomic((r.dir / "camera.yaml").string(), lab.files.camera_yaml);
  io::WriteFileAtomic((r.dir / "markers.yaml").string(), lab.files.markers_yaml);
  return r;
}

pipeline::DetectOptions IdealDetect() {
  pipeline::DetectOptions o;
  o.pnp.corner_sigma_px = 0.3;  // corner noise only (ideal frames, pipeline/detect.h)
  return o;
}

double Mahalanobis2(const Eigen::Vector3d& e, const Cov3& cov) { return e.dot(cov.ldlt().solve(e)); }

TEST(MultiRobotDetect, OneFixPerRobotPerFrameWithinTheCornerNoise) {
  const Rendered r = RenderThree("mr_detect");
  const pipeline::DetectResult d =
      pipeline::DetectFrames(pipeline::ReadFramesCsv((r.dir / "frames.csv").string()),
                             (r.dir / "camera.yaml").string(), (r.dir / "markers.yaml").string(),
                             IdealDetect(), nullptr);
  const size_t frames = r.run.frames.size();
  ASSERT_EQ(frames, 4u);
  EXPECT_EQ(d.robots, r.run.names);
  ASSERT_EQ(d.fixes.size(), 3 * frames);
  EXPECT_TRUE(d.rejected.empty());
  ASSERT_EQ(d.shared.size(), frames);
  double worst = 0.0;
  for (size_t k = 0; k < d.fixes.size(); ++k) {
    const size_t j = k / 3, robot = k % 3;
    ASSERT_EQ(d.fix_robot[k], static_cast<int>(robot));
    EXPECT_NEAR(d.fixes[k].t, r.run.frames[j].t, 1e-8);  // frames.csv: t to 9 digits
    const SE2d& truth = r.run.robots[robot].camera_truth[j];
    const Eigen::Vector3d e(d.fixes[k].T_GB.x() - truth.x(), d.fixes[k].T_GB.y() - truth.y(),
                            WrapAngle(d.fixes[k].T_GB.yaw() - truth.yaw()));
    // The covariance from 0.3 px corner noise (conservative for these frames: measured
    // errors 0.01-0.2 mm against sd 0.3-0.43 mm) bounds every fix at chi2(3) 99.9 %.
    const double m2 = Mahalanobis2(e, d.fixes[k].cov);
    worst = std::max(worst, m2);
    EXPECT_LT(m2, kChi2_3_999) << "fix " << k << " error " << e.transpose();
    // Each fix's covariance is its own part plus the frame's shared part J Sigma_f J^T.
    EXPECT_GT(d.fixes[k].cov(0, 0), (io::SharedJacobian(d.fixes[k].T_GB) * d.shared[j].cov *
                                     io::SharedJacobian(d.fixes[k].T_GB).transpose())(0, 0));
  }
  RecordProperty("worst_mahalanobis2", std::to_string(worst));
}

// The cross-covariance of two robots' fixes of one frame: a Monte Carlo over the corner noise
// (every detected corner of the frame perturbed by N(0, 0.3 px), the same sigma the covariances
// assume) against (a) the T_CG covariance propagated into both fixes, G_a Cov_g G_b^T, and (b)
// camera_frames.csv's rigid model J_a Sigma_f J_b^T.
TEST(MultiRobotDetect, CrossCovarianceIsTheGroundFitsPropagated) {
  const Rendered r = RenderThree("mr_cross");
  const std::vector<pipeline::FrameRef> frames =
      pipeline::ReadFramesCsv((r.dir / "frames.csv").string());
  const pipeline::DetectOptions options = IdealDetect();
  pipeline::FrameFixer fixer((r.dir / "camera.yaml").string(), (r.dir / "markers.yaml").string(),
                             options);
  frontend::AprilTagDetector detector(fixer.tag_options());
  const cv::Mat grey = cv::imread(frames[1].file, cv::IMREAD_GRAYSCALE);
  const std::vector<frontend::TagDetection> dets = detector.Detect(grey);
  pipeline::DetectResult nominal;
  ASSERT_TRUE(fixer.SolveRobots(dets, frames[1].t, "nominal", &nominal));
  ASSERT_EQ(nominal.fixes.size(), 3u);
  ASSERT_EQ(nominal.shared.size(), 1u);
  const Eigen::Matrix<double, 6, 6>& cov_g = nominal.shared[0].ground_cov;

  std::mt19937_64 rng(16);
  std::normal_distribution<double> n(0.0, options.pnp.corner_sigma_px);
  constexpr int kSamples = 600;
  std::vector<Eigen::Matrix<double, 9, 1>> z;
  for (int s = 0; s < kSamples; ++s) {
    std::vector<frontend::TagDetection> noisy = dets;
    for (frontend::TagDetection& t : noisy)
      for (cv::Point2d& c : t.corners) c += cv::Point2d(n(rng), n(rng));
    pipeline::DetectResult one;
    ASSERT_TRUE(fixer.SolveRobots(noisy, frames[1].t, "mc", &one));
    ASSERT_EQ(one.fixes.size(), 3u);
    Eigen::Matrix<double, 9, 1> v;
    for (int k = 0; k < 3; ++k) {
      const SE2d& T = one.fixes[k].T_GB;
      const SE2d& T0 = nominal.fixes[k].T_GB;
      v.segment<3>(3 * k) << T.x() - T0.x(), T.y() - T0.y(), WrapAngle(T.yaw() - T0.yaw());
    }
    z.push_back(v);
  }
  Eigen::Matrix<double, 9, 1> mean = Eigen::Matrix<double, 9, 1>::Zero();
  for (const auto& v : z) mean += v;
  mean /= kSamples;
  Eigen::Matrix<double, 9, 9> emp = Eigen::Matrix<double, 9, 9>::Zero();
  for (const auto& v : z) emp += (v - mean) * (v - mean).transpose();
  emp /= kSamples - 1;

  double worst_model = 0.0;
  for (int a = 0; a < 3; ++a) {
    for (int b = a + 1; b < 3; ++b) {
      const Eigen::Matrix<double, 3, 6>& Ga = nominal.fix_stats[a].ground_jacobian;
      const Eigen::Matrix<double, 3, 6>& Gb = nominal.fix_stats[b].ground_jacobian;
      const Cov3 exact = Ga * cov_g * Gb.transpose();
      const Cov3 model = io::SharedJacobian(nominal.fixes[a].T_GB) * nominal.shared[0].cov *
                         io::SharedJacobian(nominal.fixes[b].T_GB).transpose();
      const Cov3 mc = emp.block<3, 3>(3 * a, 3 * b);
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
          // Standard error of a sample covariance: sqrt((s_ii s_jj + c_ij^2) / N); 4.5 of them.
          const double se = std::sqrt((emp(3 * a + i, 3 * a + i) * emp(3 * b + j, 3 * b + j) +
                                       mc(i, j) * mc(i, j)) / kSamples);
          EXPECT_NEAR(mc(i, j), exact(i, j), 4.5 * se) << a << b << " (" << i << "," << j << ")";
        }
      }
      // The x/y cross terms are a real share of each fix's variance (measured 0.6-0.8).
      EXPECT_GT(exact(0, 0), 0.3 * std::sqrt(nominal.fixes[a].cov(0, 0) * nominal.fixes[b].cov(0, 0)));
      // The rigid 2-D model of camera_frames.csv against the exact propagation (Frobenius,
      // relative to the x/y cross variances): measured 0.137 (seed 3, frame 1, worst pair; the
      // T_CG error is not a rigid motion of the table: tilt and height errors scale and shear
      // it); bound 2x.
      const double scale = std::sqrt(exact(0, 0) * exact(0, 0) + exact(1, 1) * exact(1, 1));
      worst_model = std::max(worst_model, (model - exact).norm() / scale);
    }
  }
  EXPECT_LT(worst_model, 0.28);
  RecordProperty("rigid_model_error", std::to_string(worst_model));
  // The marginals: each fix's camera.csv covariance (own + J Sigma_f J^T) against the Monte
  // Carlo's, position variances within 4.5 standard errors (sqrt(2/N) relative) plus the
  // rigid model's share of the ground part.
  for (int k = 0; k < 3; ++k) {
    for (int i = 0; i < 2; ++i) {
      const double v = emp(3 * k + i, 3 * k + i), c = nominal.fixes[k].cov(i, i);
      EXPECT_NEAR(v, c, 4.5 * std::sqrt(2.0 / kSamples) * c + worst_model * c) << k << i;
    }
  }
}

TEST(MultiRobotDetect, SimulateImagesDetectRunAndSmoothEndToEnd) {
  const fs::path d = ScratchDir("mr_e2e");
  const std::string run = (d / "run").string();
  const auto sim = RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "4", "--robots", "2",
                               "--duration", "6", "--camera-rate", "1", "--images",
                               "--ideal-camera", "--out", run, "--quiet"},
                              300);
  ASSERT_EQ(sim.rc, 0) << sim.err;
  for (const char* f : {"frames.csv", "camera.yaml", "markers.yaml", "frames/000005.png"})
    EXPECT_TRUE(fs::exists(d / "run" / f)) << f;
  EXPECT_NE(Slurp(d / "run" / "markers.yaml").find("robots:"), std::string::npos);

  // detect: one fix per robot per frame and a camera_frames.csv beside --out.
  fs::create_directories(d / "det");
  const auto det = RunOfsfuse({"detect", "--intrinsics", run + "/camera.yaml", "--markers",
                               run + "/markers.yaml", "--frames", run + "/frames.csv", "--out",
                               (d / "det" / "camera.csv").string(), "--corner-sigma", "0.3",
                               "--quiet"});
  ASSERT_EQ(det.rc, 0) << det.err;
  const std::vector<io::RobotFix> fixes = io::ReadRobotCameraCsv((d / "det" / "camera.csv").string());
  EXPECT_EQ(fixes.size(), 12u);
  EXPECT_EQ(io::ReadCameraFramesCsv((d / "det" / "camera_frames.csv").string()).size(), 6u);
  const auto six = RunOfsfuse({"detect", "--intrinsics", run + "/camera.yaml", "--markers",
                               run + "/markers.yaml", "--frames", run + "/frames.csv", "--out",
                               (d / "det" / "six.csv").string(), "--pose", "6dof", "--quiet"});
  EXPECT_EQ(six.rc, 2);
  EXPECT_NE(six.err.find("--pose planar"), std::string::npos) << six.err;

  // run on the rendered folder without camera.csv: detection, the joint smoother, metrics.
  fs::remove(d / "run" / "camera.csv");
  fs::remove(d / "run" / "camera_frames.csv");
  const auto r = RunOfsfuse({"run", run, "--out", (d / "out").string(), "--corner-sigma", "0.3",
                             "--quiet"},
                            300);
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(Slurp(d / "out" / "camera.csv"), Slurp(d / "det" / "camera.csv"));
  EXPECT_EQ(Slurp(d / "out" / "camera_frames.csv"), Slurp(d / "det" / "camera_frames.csv"));
  const nlohmann::json m = nlohmann::json::parse(Slurp(d / "out" / "metrics.json"));
  ASSERT_EQ(m["pairs"].size(), 1u);
  // Fixes good to ~0.3 mm / 0.1 deg (sd) every 1 s with the OFS between: the relative
  // position error measured 0.616 mm (joint; independent 0.629); bound 2x.
  EXPECT_LT(m["pairs"][0]["relative_rmse_xy_mm"].get<double>(), 1.25) << m.dump();
  EXPECT_GT(m["pairs"][0]["relative_rmse_xy_mm"].get<double>(), 0.0);

  // smooth --folder: the estimation part of run, the same outputs (on the detected fixes as
  // camera.csv: read back from text, a fix's yaw is not bit for bit the detector's rotation).
  fs::copy_file(d / "out" / "camera.csv", d / "run" / "camera.csv");
  fs::copy_file(d / "out" / "camera_frames.csv", d / "run" / "camera_frames.csv");
  const auto rc = RunOfsfuse({"run", run, "--out", (d / "out_csv").string(), "--quiet"}, 300);
  ASSERT_EQ(rc.rc, 0) << rc.err;
  const auto s = RunOfsfuse({"smooth", "--folder", run, "--out", (d / "smooth").string(),
                             "--covariance", "--quiet"},
                            300);
  ASSERT_EQ(s.rc, 0) << s.err;
  for (const char* f : {"traj_r0.csv", "traj_r1.csv", "independent_r1.csv", "relative.csv",
                        "camera_correction.csv", "metrics.json"})
    EXPECT_EQ(Slurp(d / "smooth" / f), Slurp(d / "out_csv" / f)) << f;
}

}  // namespace
}  // namespace ofsfuse

namespace ofsfuse {
namespace {

// Refusals, each exit 2 naming the file or flag, before anything is written.
TEST(MultiRobotDetect, MissingCameraSourcesAndOneRobotPathsAreRefused) {
  const fs::path d = ScratchDir("mr_refuse");
  const std::string run = (d / "run").string();
  ASSERT_EQ(RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "1", "--robots", "2",
                        "--duration", "3", "--camera-rate", "1", "--out", run, "--quiet"})
                .rc,
            0);
  frontend::WriteMarkersYaml((d / "markers.yaml").string(), frontend::FormationMarkers({"r0", "r1"}));
  fs::remove(d / "run" / "camera.csv");
  // Neither camera.csv nor frames.csv.
  auto r = RunOfsfuse({"run", run, "--out", (d / "out").string(), "--quiet"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("camera.csv: missing"), std::string::npos) << r.err;
  // smooth --folder does not detect.
  testutil::Put(d / "run" / "frames.csv", "t,file\n0,frames/000000.png\n");
  testutil::Put(d / "run" / "camera.yaml", "%YAML:1.0\n");
  testutil::Put(d / "run" / "markers.yaml", Slurp(d / "markers.yaml"));
  r = RunOfsfuse({"smooth", "--folder", run, "--out", (d / "sm").string(), "--quiet"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("camera.csv: missing (smooth does not detect"), std::string::npos) << r.err;
  fs::remove(d / "run" / "markers.yaml");
  // frames.csv without markers.yaml.
  testutil::Put(d / "run" / "frames.csv", "t,file\n0,frames/000000.png\n");
  testutil::Put(d / "run" / "camera.yaml", Slurp(d / "markers.yaml"));
  r = RunOfsfuse({"run", run, "--out", (d / "out").string(), "--quiet"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("markers.yaml: missing"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d / "out" / "relative.csv"));
  // A one-robot render with a multi-robot map.
  r = RunOfsfuse({"simulate", "--scenario", "phase2", "--seed", "1", "--duration", "2",
                  "--images", "--markers", (d / "markers.yaml").string(), "--out",
                  (d / "one").string(), "--quiet"});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("needs simulate --robots"), std::string::npos) << r.err;
  fs::remove_all(d);
}

}  // namespace
}  // namespace ofsfuse
