// End to end: frames rendered from known poses (tags warped into a pinhole view, 4x supersampled
// and box-filtered) -> `ofsfuse detect` -> camera.csv, checked against the truth.
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "frontend/apriltag_detector.h"
#include "frontend/camera_calibration.h"
#include "frontend/markers.h"
#include "io/files.h"

namespace ofsfuse::frontend {
namespace {
namespace fs = std::filesystem;

MarkerMap Map() {
  MarkerMap map;
  auto add = [&](int id, double size, MarkerFrame f, double x, double y, double z, double yaw) {
    map.tags.push_back({id, size, f, Eigen::Vector3d(x, y, z), yaw});
  };
  add(0, 0.10, MarkerFrame::kGround, -0.55, -0.30, 0.0, 0.0);
  add(1, 0.10, MarkerFrame::kGround, 0.55, -0.30, 0.0, 0.3);
  add(2, 0.10, MarkerFrame::kGround, 0.55, 0.30, 0.0, -1.0);
  add(3, 0.10, MarkerFrame::kGround, -0.55, 0.30, 0.0, 2.0);
  add(10, 0.07, MarkerFrame::kBody, 0.0, 0.10, 0.05, 0.0);
  add(11, 0.07, MarkerFrame::kBody, -0.09, -0.06, 0.05, 2.1);
  add(12, 0.07, MarkerFrame::kBody, 0.09, -0.06, 0.05, -2.1);
  return map;
}

// Frame of the seed's camera (no distortion, so a tag maps to the image by a homography),
// looking straight down from 1.16 m, slightly rotated: T_CG as (rvec, tvec).
cv::Mat RenderFrame(const MarkerMap& map, const CameraIntrinsics& cam, const SE2d& T_GB,
                    const cv::Vec3d& rvec_CG, const cv::Vec3d& tvec_CG) {
  const int ss = 4, cell = 16;
  AprilTagFamily family(map.family);
  cv::Mat hi(cam.height * ss, cam.width * ss, CV_8UC1, cv::Scalar(255));
  for (const Marker& m : map.tags) {
    std::vector<cv::Point3d> p;
    for (const Eigen::Vector3d& c : MarkerCorners(m)) {
      Eigen::Vector3d g = c;
      if (m.frame == MarkerFrame::kBody) {
        const Eigen::Vector2d xy = T_GB * Eigen::Vector2d(c.x(), c.y());
        g = Eigen::Vector3d(xy.x(), xy.y(), c.z());
      }
      p.emplace_back(g.x(), g.y(), g.z());
    }
    std::vector<cv::Point2d> px;
    cv::projectPoints(p, rvec_CG, tvec_CG, cv::Mat(cam.K), cam.dist, px);
    cv::Mat tag;
    cv::resize(RenderTag(family, m.id), tag, cv::Size(), cell, cell, cv::INTER_NEAREST);
    // Black-square corners in the tag image (pixel-centre coordinates), libapriltag's order:
    // bottom-left, bottom-right, top-right, top-left.
    const double lo = cell - 0.5, up = 9 * cell - 0.5;
    const std::vector<cv::Point2f> src = {{float(lo), float(up)}, {float(up), float(up)},
                                          {float(up), float(lo)}, {float(lo), float(lo)}};
    std::vector<cv::Point2f> dst;
    for (const cv::Point2d& q : px)  // low-res pixel centre -> high-res pixel centre
      dst.emplace_back(float((q.x + 0.5) * ss - 0.5), float((q.y + 0.5) * ss - 0.5));
    cv::warpPerspective(tag, hi, cv::getPerspectiveTransform(src, dst), hi.size(),
                        cv::INTER_LINEAR, cv::BORDER_TRANSPARENT);
  }
  cv::Mat lo;
  cv::resize(hi, lo, cv::Size(cam.width, cam.height), 0, 0, cv::INTER_AREA);
  return lo;
}

TEST(DetectCli, RecoversRenderedPosesWithinPropagatedCovariance) {
  if (!fs::exists(OFSFUSE_BINARY)) GTEST_SKIP() << OFSFUSE_BINARY << " not built";
  CameraIntrinsics cam;
  cam.K = cv::Matx33d(949.0, 0.0, 639.5, 0.0, 949.0, 359.5, 0.0, 0.0, 1.0);
  cam.width = 1280;
  cam.height = 720;
  const MarkerMap map = Map();
  const Eigen::Matrix3d R_GC = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal() *
                               Eigen::AngleAxisd(0.03, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Eigen::Vector3d t_GC(0.02, -0.01, 1.16);
  const Eigen::Matrix3d R_CG = R_GC.transpose();
  const Eigen::Vector3d t_CG = -R_CG * t_GC;
  cv::Matx33d R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R(i, j) = R_CG(i, j);
  cv::Vec3d rvec_CG;
  cv::Rodrigues(R, rvec_CG);
  const cv::Vec3d tvec_CG(t_CG.x(), t_CG.y(), t_CG.z());

  const fs::path dir = fs::temp_directory_path() / "ofsfuse_detect_cli_test";
  fs::remove_all(dir);
  fs::create_directories(dir / "frames");
  WriteCameraYaml((dir / "camera.yaml").string(), cam);
  WriteMarkersYaml((dir / "markers.yaml").string(), map);
  const std::vector<SE2d> truth = {SE2d(0.0, 0.0, 0.0), SE2d(0.15, -0.08, 0.7),
                                   SE2d(-0.2, 0.1, -2.4)};
  std::ofstream frames(dir / "frames.csv");
  frames << "t,file\n";
  for (size_t i = 0; i < truth.size(); ++i) {
    const std::string name = "frames/" + std::to_string(i) + ".png";
    cv::imwrite((dir / name).string(), RenderFrame(map, cam, truth[i], rvec_CG, tvec_CG));
    frames << 0.5 * i << "," << name << "\n";
  }
  frames.close();
  const std::string cmd = std::string(OFSFUSE_BINARY) + " detect --intrinsics " +
                          (dir / "camera.yaml").string() + " --markers " +
                          (dir / "markers.yaml").string() + " --frames " +
                          (dir / "frames.csv").string() + " --quad-decimate 1 --out " +
                          (dir / "camera.csv").string() + " 2> " + (dir / "log.txt").string();
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  const std::vector<CameraFix> fixes = io::ReadCameraCsv((dir / "camera.csv").string());
  ASSERT_EQ(fixes.size(), truth.size());
  for (size_t i = 0; i < truth.size(); ++i) {
    ASSERT_TRUE(fixes[i].has_cov);
    const Eigen::Vector3d e(fixes[i].T_GB.x() - truth[i].x(), fixes[i].T_GB.y() - truth[i].y(),
                            WrapAngle(fixes[i].T_GB.yaw() - truth[i].yaw()));
    const Eigen::Vector3d sd = fixes[i].cov.diagonal().cwiseSqrt();
    std::printf("frame %zu: error %.3f mm %.3f mm %.4f deg; sd %.3f mm %.3f mm %.4f deg\n", i,
                1e3 * e.x(), 1e3 * e.y(), e.z() * 180.0 / kPi, 1e3 * sd.x(), 1e3 * sd.y(),
                sd.z() * 180.0 / kPi);
    // 5 sd of the reported covariance (corner sigma 0.3 px; rendered corners are good to
    // ~0.2 px), i.e. about 3 mm and 0.3 deg here.
    for (int k = 0; k < 3; ++k) EXPECT_LT(std::abs(e(k)), 5.0 * sd(k)) << "frame " << i;
  }
  fs::remove_all(dir);
}

TEST(DetectCli, BadInputExitsWithCode2) {
  if (!fs::exists(OFSFUSE_BINARY)) GTEST_SKIP() << OFSFUSE_BINARY << " not built";
  const std::string cmd = std::string(OFSFUSE_BINARY) +
                          " detect --intrinsics /nonexistent.yaml --markers /nonexistent.yaml "
                          "--frames /nonexistent.csv --out /tmp/x.csv 2>/dev/null";
  const int rc = std::system(cmd.c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2);
}

}  // namespace
}  // namespace ofsfuse::frontend
