// A real lab's error sources in rendered runs (pipeline/lab_run.h, frontend/lab_errors.h): each
// source moves the detected fixes the way its geometry predicts, the ideal lab renders today's
// frames, the default lab's fix error is the seed camera's order (tab. 5.4: x 2.5 mm, y 1.0 mm,
// yaw 0.35 deg), and the detector's covariance is checked against the realised error (NEES).
#include "pipeline/lab_run.h"

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "eval/metrics.h"
#include "frontend/frame_renderer.h"
#include "frontend/lab_errors.h"
#include "frontend/markers.h"
#include "frontend/planar_pnp.h"
#include "frontend/tag_pose.h"
#include "pipeline/detect.h"
#include "sim/exposure.h"
#include "sim/simulator.h"
#include "tests/cli_test_util.h"

namespace ofsfuse::pipeline {
namespace {

namespace fs = std::filesystem;
using frontend::LabErrorOptions;

struct Detected {
  LabRun lab;
  std::string dir;
  std::vector<SE2d> fix;    // fix of frame k (every frame gives one here)
  std::vector<Cov3> cov;
  std::vector<SE2d> truth;  // frames_truth.csv pose of frame k
  sim::SimRun run;
};

const Eigen::Isometry3d kT_GC = SimulatedCameraPose(1.16 + 0.05);

void Redetect(Detected* d, double corner_sigma);

// phase2 seed `seed`, frames every 1/rate s over `duration` s, rendered with `lab` (its seed =
// `seed`), detected with the default options (corner sigma `corner_sigma`).
Detected RenderAndDetect(const fs::path& base, const std::string& name, LabErrorOptions lab,
                         std::uint64_t seed, double duration, double rate,
                         double corner_sigma = 0.3) {
  Detected d;
  sim::SimConfig sc;
  sc.seed = seed;
  sc.duration_s = duration;
  sc.camera_rate_hz = rate;
  d.run = sim::Simulate(sc);
  lab.seed = seed;
  frontend::RenderOptions ro;
  ro.seed = seed;
  d.dir = (base / name).string();
  d.lab = RenderLabRun(d.dir, d.run, frontend::SeedCamera(), frontend::TestbedMarkers(0.05), kT_GC,
                       ro, lab, nullptr);
  Redetect(&d, corner_sigma);
  return d;
}

// Detects d's frames again with corner sigma `corner_sigma` (the fixes and covariances).
void Redetect(Detected* dp, double corner_sigma) {
  Detected& d = *dp;
  d.fix.clear();
  d.cov.clear();
  d.truth.clear();
  std::vector<FrameRef> refs;
  for (const auto& f : d.lab.files.frames) refs.push_back({f.t, d.dir + "/" + f.file});
  DetectOptions o;
  o.pnp.corner_sigma_px = corner_sigma;
  const DetectResult r = DetectFrames(refs, d.dir + "/camera.yaml", d.dir + "/markers.yaml", o, nullptr);
  EXPECT_EQ(r.fixes.size(), d.lab.files.frames.size()) << d.dir;
  for (size_t k = 0; k < r.fixes.size() && k < d.lab.files.frames.size(); ++k) {
    EXPECT_EQ(r.fixes[k].t, d.lab.files.frames[k].t);
    d.fix.push_back(r.fixes[k].T_GB);
    d.cov.push_back(r.fixes[k].cov);
    d.truth.push_back(d.lab.files.frames[k].T_GB);
  }
}

Eigen::Vector3d Error(const SE2d& fix, const SE2d& truth) {
  return {fix.x() - truth.x(), fix.y() - truth.y(), WrapAngle(fix.yaw() - truth.yaw())};
}

double RmsPos(const Detected& d) {
  double s = 0.0;
  for (size_t k = 0; k < d.fix.size(); ++k) s += Error(d.fix[k], d.truth[k]).head<2>().squaredNorm();
  return std::sqrt(s / std::max<size_t>(1, d.fix.size()));
}

// The planar rigid transform A with to ~ A from (least squares over the corners of `ids`).
SE2d RigidFit(const frontend::MarkerMap& from, const frontend::MarkerMap& to, frontend::MarkerFrame f) {
  std::vector<Eigen::Vector2d> a, b;
  for (size_t i = 0; i < from.tags.size(); ++i) {
    if (from.tags[i].frame != f) continue;
    const auto ca = frontend::MarkerCorners(from.tags[i]), cb = frontend::MarkerCorners(to.tags[i]);
    for (int c = 0; c < 4; ++c) {
      a.push_back(ca[c].head<2>());
      b.push_back(cb[c].head<2>());
    }
  }
  Eigen::Vector2d ma = Eigen::Vector2d::Zero(), mb = Eigen::Vector2d::Zero();
  for (size_t i = 0; i < a.size(); ++i) {
    ma += a[i] / a.size();
    mb += b[i] / b.size();
  }
  double sdot = 0.0, scross = 0.0;
  for (size_t i = 0; i < a.size(); ++i) {
    const Eigen::Vector2d p = a[i] - ma, q = b[i] - mb;
    sdot += p.dot(q);
    scross += p.x() * q.y() - p.y() * q.x();
  }
  const double th = std::atan2(scross, sdot);
  const Eigen::Vector2d t = mb - Rotation2(th) * ma;
  return SE2d(t.x(), t.y(), th);
}

// The fix the detector gives on noise-free corners: the true tags (`truth`) projected by the
// rendering camera at body pose T_GB, solved with the files' camera and markers (`files`).
SE2d GeometricFix(const frontend::CameraIntrinsics& render_camera, const frontend::MarkerMap& truth,
                  const frontend::CameraIntrinsics& camera, const frontend::MarkerMap& files,
                  const SE2d& T_GB) {
  const frontend::FrameRenderer r(render_camera, kT_GC, truth);
  std::vector<frontend::TagDetection> dets;
  for (int id : r.VisibleTags(T_GB)) {
    frontend::TagDetection t;
    t.id = id;
    const std::vector<cv::Point2d> px = r.ProjectCorners(*truth.Find(id), T_GB);
    for (int c = 0; c < 4; ++c) t.corners[c] = frontend::OpenCvToAprilTagPixel(px[c]);
    dets.push_back(t);
  }
  const auto g = frontend::SolveTagPnp(dets, files, frontend::MarkerFrame::kGround, camera,
                                       frontend::PnpOptions());
  EXPECT_TRUE(g.has_value());
  if (!g) return SE2d();
  const auto b = frontend::SolvePlanarPnp(dets, files, camera, *g);
  EXPECT_TRUE(b.has_value());
  return b ? b->T_GB : SE2d();
}

frontend::MarkerMap TrueMarkersOf(LabErrorOptions lab, std::uint64_t seed) {
  lab.seed = seed;
  return frontend::TrueMarkers(frontend::TestbedMarkers(0.05), lab);
}

TEST(LabRun, IdealLabRendersTodaysFrames) {
  sim::SimConfig sc;
  sc.seed = 2;
  sc.duration_s = 2.0;
  sc.camera_rate_hz = 0.5;
  const sim::SimRun run = sim::Simulate(sc);
  const fs::path dir = testutil::ScratchDir("lab");
  frontend::RenderOptions ro;
  ro.seed = 2;
  const LabRun lab = RenderLabRun((dir / "a").string(), run, frontend::SeedCamera(),
                                  frontend::TestbedMarkers(0.05), kT_GC, ro, frontend::IdealLab(), nullptr);
  const frontend::FrameRenderer renderer(frontend::SeedCamera(), kT_GC, frontend::TestbedMarkers(0.05), ro);
  const cv::Mat today = renderer.Render(run.camera_truth[0], 0);
  const cv::Mat ideal = cv::imread((dir / "a" / lab.files.frames[0].file).string(), cv::IMREAD_GRAYSCALE);
  ASSERT_EQ(ideal.size(), today.size());
  EXPECT_EQ(cv::norm(ideal, today, cv::NORM_INF), 0.0);
}

// markers.yaml holds the surveyed ground tags, the frames show them where they are: the ground
// PnP puts the camera off by what fits the surveyed tags to their images, and every fix moves
// by what that camera error does at the body's place. Predicted from the geometry alone (the
// true corners projected exactly, solved with the surveyed map), the realised error follows to
// ~0.1 mm; the shift is common to the run (one survey) and far above the ideal frames' error.
TEST(LabRun, SurveyErrorShiftsTheFixesAsTheGeometryPredicts) {
  const fs::path dir = testutil::ScratchDir("lab");
  LabErrorOptions lab = frontend::IdealLab();
  lab.survey = 1.0;
  const Detected ideal = RenderAndDetect(dir, "ideal", frontend::IdealLab(), 3, 12.0, 0.25);
  const Detected d = RenderAndDetect(dir, "survey", lab, 3, 12.0, 0.25);
  const frontend::MarkerMap files = frontend::TestbedMarkers(0.05), truth = TrueMarkersOf(lab, 3);
  ASSERT_EQ(d.fix.size(), 3u);
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (size_t k = 0; k < d.fix.size(); ++k) mean += Error(d.fix[k], d.truth[k]).head<2>() / 3.0;
  for (size_t k = 0; k < d.fix.size(); ++k) {
    const SE2d pred = GeometricFix(frontend::SeedCamera(), truth, frontend::SeedCamera(), files,
                                   d.truth[k]);
    const Eigen::Vector3d e = Error(d.fix[k], d.truth[k]), ep = Error(pred, d.truth[k]);
    std::printf("survey frame %zu: error %.3f, %.3f mm, %.4f deg; predicted %.3f, %.3f mm, %.4f deg\n",
                k, 1e3 * e.x(), 1e3 * e.y(), e.z() * 180 / kPi, 1e3 * ep.x(), 1e3 * ep.y(),
                ep.z() * 180 / kPi);
    EXPECT_GT(ep.head<2>().norm(), 10.0 * RmsPos(ideal));
    EXPECT_LT((e - ep).head<2>().norm(), 0.1e-3) << k;
    EXPECT_LT(std::abs(e.z() - ep.z()), 0.02 * kPi / 180) << k;
    // One survey, one shift: the frames' errors differ by a fraction of their common part.
    EXPECT_LT((e.head<2>() - mean).norm(), 0.5 * mean.norm()) << k;
  }
}

// The body tags sit at K (where markers.yaml says) in B: every fix is T_true K, one offset in
// the body frame (heights exact here, so the prediction is exact to first order).
TEST(LabRun, PlacementErrorIsOneOffsetInTheBodyFrame) {
  const fs::path dir = testutil::ScratchDir("lab");
  LabErrorOptions lab = frontend::IdealLab();
  lab.placement = 1.0;
  lab.body_height_sd_m = 0.0;
  // The first lab seed whose draw moves the body by > 0.3 mm (the test needs a visible one).
  std::uint64_t seed = 4;
  auto offset = [&](std::uint64_t s) {
    return RigidFit(frontend::TestbedMarkers(0.05), TrueMarkersOf(lab, s), frontend::MarkerFrame::kBody);
  };
  while (offset(seed).translation().norm() < 0.3e-3) ++seed;
  const SE2d K = offset(seed);
  const Detected d = RenderAndDetect(dir, "placement", lab, seed, 12.0, 0.25);
  std::printf("placement (lab seed %d): predicted body offset %.3f, %.3f mm, %.4f deg\n",
              static_cast<int>(seed), 1e3 * K.x(),
              1e3 * K.y(), K.yaw() * 180 / kPi);
  ASSERT_EQ(d.fix.size(), 3u);
  for (size_t k = 0; k < d.fix.size(); ++k) {
    const SE2d off = d.truth[k].Inverse() * d.fix[k];
    std::printf("placement frame %zu: offset in B %.3f, %.3f mm, %.4f deg\n", k, 1e3 * off.x(),
                1e3 * off.y(), off.yaw() * 180 / kPi);
    EXPECT_LT((off.translation() - K.translation()).norm(), 0.1e-3) << k;
    EXPECT_LT(std::abs(WrapAngle(off.yaw() - K.yaw())), 0.03 * kPi / 180) << k;
  }
}

// Intrinsics off by a calibration's error: the fixes move by ~0.5 mm, far above the ideal's.
TEST(LabRun, CalibrationErrorMovesTheFixes) {
  const fs::path dir = testutil::ScratchDir("lab");
  LabErrorOptions lab = frontend::IdealLab();
  lab.calibration = 1.0;
  const Detected ideal = RenderAndDetect(dir, "ideal", frontend::IdealLab(), 5, 12.0, 0.25);
  const Detected d = RenderAndDetect(dir, "calib", lab, 5, 12.0, 0.25);
  std::printf("calibration: RMSE %.3f mm (ideal %.3f mm)\n", 1e3 * RmsPos(d), 1e3 * RmsPos(ideal));
  EXPECT_GT(RmsPos(d), 0.15e-3);
  EXPECT_GT(RmsPos(d), 5.0 * RmsPos(ideal));
}

// A 40 ms exposure smears the body tags over ~2-3 mm: the frame differs from the unblurred one,
// and its fix sits at the mid-exposure pose (the stamp), not at either end of the motion.
TEST(LabRun, MotionBlurIsCentredOnTheStamp) {
  const fs::path dir = testutil::ScratchDir("lab");
  LabErrorOptions lab = frontend::IdealLab();
  lab.blur = 1.0;
  lab.exposure_s = 0.04;
  const Detected sharp = RenderAndDetect(dir, "sharp", frontend::IdealLab(), 6, 12.0, 0.25);
  const Detected d = RenderAndDetect(dir, "blur", lab, 6, 12.0, 0.25);
  ASSERT_EQ(d.fix.size(), sharp.fix.size());
  int moving = 0;
  for (size_t k = 0; k < d.fix.size(); ++k) {
    const std::vector<SE2d> p =
        sim::ExposurePoses(d.run.truth, d.lab.files.frames[k].t, d.truth[k], lab.exposure_s);
    const double half = 0.5 * (p.back().translation() - p.front().translation()).norm();
    const cv::Mat a = cv::imread(d.dir + "/" + d.lab.files.frames[k].file, cv::IMREAD_GRAYSCALE);
    const cv::Mat b = cv::imread(sharp.dir + "/" + sharp.lab.files.frames[k].file, cv::IMREAD_GRAYSCALE);
    const double diff = cv::norm(a, b, cv::NORM_INF);
    const double e = Error(d.fix[k], d.truth[k]).head<2>().norm();
    std::printf("blur frame %zu: %zu poses, half travel %.3f mm, max pixel change %.0f, fix "
                "error %.3f mm (sharp %.3f mm)\n", k, p.size(), 1e3 * half, diff, 1e3 * e,
                1e3 * Error(sharp.fix[k], sharp.truth[k]).head<2>().norm());
    if (half < 0.5e-3) continue;
    ++moving;
    EXPECT_GT(diff, 30.0) << k;  // edges smeared by > 1 px change by tens of grey levels
    EXPECT_LT(e, 0.25 * half) << k;  // a stamp at the start or end would be off by `half`
  }
  EXPECT_GE(moving, 1);
}

// Lighting: the frames' brightness changes by ~10 % from frame to frame, the fixes do not.
TEST(LabRun, LightingChangesTheFramesNotTheFixes) {
  const fs::path dir = testutil::ScratchDir("lab");
  LabErrorOptions lab = frontend::IdealLab();
  lab.lighting = 1.0;
  const Detected ideal = RenderAndDetect(dir, "ideal", frontend::IdealLab(), 7, 24.0, 0.25);
  const Detected d = RenderAndDetect(dir, "light", lab, 7, 24.0, 0.25);
  auto spread = [](const Detected& r) {
    std::vector<double> m;
    for (const auto& f : r.lab.files.frames)
      m.push_back(cv::mean(cv::imread(r.dir + "/" + f.file, cv::IMREAD_GRAYSCALE))[0]);
    double mean = 0.0, var = 0.0;
    for (double v : m) mean += v / m.size();
    for (double v : m) var += (v - mean) * (v - mean) / (m.size() - 1);
    return std::sqrt(var) / mean;
  };
  const double s_ideal = spread(ideal), s_light = spread(d);
  std::printf("lighting: frame brightness spread %.4f (ideal %.4f); fix RMSE %.3f mm (ideal %.3f)\n",
              s_light, s_ideal, 1e3 * RmsPos(d), 1e3 * RmsPos(ideal));
  // gain sd 0.10 over 6 frames: the sample sd is within [0.04, 0.2] with > 99 % probability.
  EXPECT_GT(s_light, 0.04);
  EXPECT_LT(s_light, 0.2);
  EXPECT_LT(s_ideal, 0.01);
  EXPECT_LT(RmsPos(d), 0.1e-3);
}

// The default lab (`simulate --images`) over 16 lab seeds (31-46; the first frame of each: the
// errors are common to a run's frames, so seeds, not frames, are the independent draws): the fix
// error is the seed camera's order (tab. 5.4: x 2.5 mm, y 1.0 mm, yaw 0.35 deg), and the
// detector's covariance, checked by the mean NEES over the seeds (chi2(48)/16 if consistent):
// with a corner noise only sigma (0.3 px) it is overconfident, far beyond the band; with the
// default (the lab's corner sigma, 1.75 px, docs/lab_errors.md, from seeds 1-8 and 21-28: these
// seeds are held out) it is inside the 95 % band.
TEST(LabRun, DefaultLabErrorIsTheSeedCamerasAndTheDefaultCovarianceIsConsistent) {
  ASSERT_EQ(pipeline::DetectOptions().pnp.corner_sigma_px, 1.75);
  const fs::path dir = testutil::ScratchDir("lab");
  constexpr int kSeeds = 16;
  const double lo = eval::ChiSquareQuantile(0.025, 3 * kSeeds) / kSeeds;
  const double hi = eval::ChiSquareQuantile(0.975, 3 * kSeeds) / kSeeds;
  double sx = 0, sy = 0, syaw = 0, nees_default = 0, nees_lab = 0;
  int n = 0;
  for (int s = 31; s < 31 + kSeeds; ++s) {
    Detected d = RenderAndDetect(dir, "s" + std::to_string(s), LabErrorOptions(), s, 1.0, 0.25);
    ASSERT_EQ(d.fix.size(), 1u);
    const Eigen::Vector3d e0 = Error(d.fix[0], d.truth[0]);
    sx += e0.x() * e0.x();
    sy += e0.y() * e0.y();
    syaw += e0.z() * e0.z();
    ++n;
    nees_default += e0.dot(d.cov[0].inverse() * e0) / kSeeds;
    Redetect(&d, pipeline::DetectOptions().pnp.corner_sigma_px);
    nees_lab += e0.dot(d.cov[0].inverse() * e0) / kSeeds;
    EXPECT_LT((Error(d.fix[0], d.truth[0]) - e0).norm(), 1e-9);  // the sigma moves no fix
  }
  const double rx = std::sqrt(sx / n), ry = std::sqrt(sy / n), ryaw = std::sqrt(syaw / n);
  std::printf("default lab: RMSE x %.3f mm, y %.3f mm, yaw %.4f deg over %d fixes; mean NEES "
              "%.1f (corner sigma 0.3 px), %.2f (1.75 px, the default); band [%.2f, %.2f]\n", 1e3 * rx,
              1e3 * ry, ryaw * 180 / kPi, n, nees_default, nees_lab, lo, hi);
  EXPECT_GT(rx, 2.5e-3 / 2);
  EXPECT_LT(rx, 2.5e-3 * 2);
  EXPECT_GT(ry, 1.0e-3 / 2);
  EXPECT_LT(ry, 1.0e-3 * 2);
  EXPECT_GT(ryaw, 0.35 * kPi / 180 / 2);
  EXPECT_LT(ryaw, 0.35 * kPi / 180 * 2);
  EXPECT_GT(nees_default, hi);
  EXPECT_GT(nees_lab, lo);
  EXPECT_LT(nees_lab, hi);
}

// The CLI: the default turns every source on; --ideal-camera turns them off and a source flag
// given with it turns that one on; markers.yaml / camera.yaml hold the surveyed / nominal ones
// while the sidecar records where the tags really were; a negative scale is refused (exit 2).
TEST(LabRun, SimulateFlagsSelectTheSources) {
  const fs::path dir = testutil::ScratchDir("lab");
  auto lab_of = [&](const std::string& name, std::vector<std::string> extra) {
    std::vector<std::string> a = {"simulate", "--scenario", "phase2", "--seed", "3", "--duration",
                                  "1", "--camera-rate", "0.5", "--images", "--out",
                                  (dir / name).string()};
    a.insert(a.end(), extra.begin(), extra.end());
    const testutil::CliResult r = testutil::RunOfsfuse(a);
    EXPECT_EQ(r.rc, 0) << r.err;
    return nlohmann::json::parse(testutil::Slurp(dir / name / "truth.csv.json"))["summary"]["lab_errors"];
  };
  const nlohmann::json def = lab_of("default", {});
  EXPECT_EQ(def["calibration"], 1.0);
  EXPECT_EQ(def["survey"], 1.0);
  EXPECT_EQ(def["placement"], 1.0);
  EXPECT_EQ(def["lighting"], 1.0);
  EXPECT_EQ(def["exposure_s"], 0.008);
  EXPECT_NE(def["render_fx"].get<double>(), frontend::SeedCamera().K(0, 0));
  const nlohmann::json one = lab_of("survey", {"--ideal-camera", "--survey-error", "1"});
  EXPECT_EQ(one["survey"], 1.0);
  EXPECT_EQ(one["calibration"], 0.0);
  EXPECT_EQ(one["placement"], 0.0);
  EXPECT_EQ(one["lighting"], 0.0);
  EXPECT_EQ(one["exposure_s"], 0.0);
  EXPECT_EQ(one["render_fx"].get<double>(), frontend::SeedCamera().K(0, 0));
  // markers.yaml: the surveyed (nominal) map; the sidecar: the true ground tags, mm off.
  const frontend::MarkerMap files = frontend::ReadMarkersYaml((dir / "survey" / "markers.yaml").string());
  const frontend::MarkerMap nominal = frontend::TestbedMarkers(0.05);
  ASSERT_EQ(files.tags.size(), nominal.tags.size());
  ASSERT_EQ(one["true_markers"].size(), nominal.tags.size());
  for (size_t i = 0; i < files.tags.size(); ++i) {
    EXPECT_NEAR((files.tags[i].position - nominal.tags[i].position).norm(), 0.0, 1e-9);
    const double moved = std::hypot(one["true_markers"][i]["x"].get<double>() - nominal.tags[i].position.x(),
                                    one["true_markers"][i]["y"].get<double>() - nominal.tags[i].position.y());
    if (nominal.tags[i].frame == frontend::MarkerFrame::kGround) {
      EXPECT_GT(moved, 1e-5) << i;
      EXPECT_LT(moved, 10e-3) << i;  // 1.5 mm sd per axis: < 10 mm always in practice
    } else {
      EXPECT_EQ(moved, 0.0) << i;
    }
  }
  const testutil::CliResult bad = testutil::RunOfsfuse(
      {"simulate", "--scenario", "phase2", "--duration", "1", "--images", "--survey-error", "-1",
       "--out", (dir / "bad").string()});
  EXPECT_EQ(bad.rc, 2) << bad.err;
  EXPECT_NE(bad.err.find("--survey-error"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir / "bad" / "frames"));
}

}  // namespace
}  // namespace ofsfuse::pipeline
