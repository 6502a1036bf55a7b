#include "frontend/tag_pose.h"

#include <cmath>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

namespace ofsfuse::frontend {
namespace {

// The seed's camera: 1280x720, 68 deg horizontal FOV (fx = 640 / tan(34 deg) = 949), 1.16 m
// above the table, with a mild barrel distortion.
CameraIntrinsics SeedCamera() {
  CameraIntrinsics c;
  c.K = cv::Matx33d(949.0, 0.0, 639.5, 0.0, 949.0, 359.5, 0.0, 0.0, 1.0);
  c.dist = (cv::Mat_<double>(1, 5) << -0.08, 0.02, 0.0005, -0.0003, 0.0);
  c.width = 1280;
  c.height = 720;
  return c;
}

MarkerMap TestMap() {
  MarkerMap map;
  auto add = [&](int id, double size, MarkerFrame f, double x, double y, double z, double yaw) {
    map.tags.push_back({id, size, f, Eigen::Vector3d(x, y, z), yaw});
  };
  add(0, 0.10, MarkerFrame::kGround, -0.55, -0.30, 0.0, 0.0);
  add(1, 0.10, MarkerFrame::kGround, 0.55, -0.30, 0.0, 0.3);
  add(2, 0.10, MarkerFrame::kGround, 0.55, 0.30, 0.0, -1.0);
  add(3, 0.10, MarkerFrame::kGround, -0.55, 0.30, 0.0, 2.0);
  add(10, 0.06, MarkerFrame::kBody, 0.0, 0.10, 0.05, 0.0);
  add(11, 0.06, MarkerFrame::kBody, -0.09, -0.06, 0.05, 2.1);
  add(12, 0.06, MarkerFrame::kBody, 0.09, -0.06, 0.05, -2.1);
  return map;
}

// Camera looking down (z_C = -z_G, x_C = x_G, y_C = -y_G) at (0.03, -0.02, 1.16) in G, tilted
// by a few degrees: T_CG as (rvec, tvec).
void CameraPose(cv::Vec3d* rvec_CG, cv::Vec3d* tvec_CG) {
  const Eigen::Matrix3d R_GC_nominal = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
  const Eigen::Matrix3d tilt =
      (Eigen::AngleAxisd(0.04, Eigen::Vector3d::UnitX()) *
       Eigen::AngleAxisd(-0.03, Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(0.02, Eigen::Vector3d::UnitZ()))
          .toRotationMatrix();
  const Eigen::Matrix3d R_GC = R_GC_nominal * tilt;
  const Eigen::Vector3d t_GC(0.03, -0.02, 1.16);
  const Eigen::Matrix3d R_CG = R_GC.transpose();
  const Eigen::Vector3d t_CG = -R_CG * t_GC;
  cv::Matx33d R;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R(i, j) = R_CG(i, j);
  cv::Rodrigues(R, *rvec_CG);
  *tvec_CG = cv::Vec3d(t_CG.x(), t_CG.y(), t_CG.z());
}

// Detections of every tag for body pose T_GB (planar), corners projected with OpenCV and
// converted to libapriltag's pixel convention, plus N(0, sigma^2) per axis.
std::vector<TagDetection> Render(const MarkerMap& map, const CameraIntrinsics& cam,
                                 const SE2d& T_GB, double sigma, std::mt19937* rng) {
  cv::Vec3d rvec_CG, tvec_CG;
  CameraPose(&rvec_CG, &tvec_CG);
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<TagDetection> dets;
  for (const Marker& m : map.tags) {
    std::vector<cv::Point3d> p_G;
    for (const Eigen::Vector3d& c : MarkerCorners(m)) {
      Eigen::Vector3d g = c;
      if (m.frame == MarkerFrame::kBody) {
        const Eigen::Vector2d xy = T_GB * Eigen::Vector2d(c.x(), c.y());
        g = Eigen::Vector3d(xy.x(), xy.y(), c.z());
      }
      p_G.emplace_back(g.x(), g.y(), g.z());
    }
    std::vector<cv::Point2d> px;
    cv::projectPoints(p_G, rvec_CG, tvec_CG, cv::Mat(cam.K), cam.dist, px);
    TagDetection d;
    d.id = m.id;
    for (int k = 0; k < 4; ++k)
      d.corners[k] = OpenCvToAprilTagPixel(px[k] + cv::Point2d(noise(*rng), noise(*rng)));
    dets.push_back(d);
  }
  return dets;
}

TEST(TagPose, ExactCornersGiveExactPose) {
  const CameraIntrinsics cam = SeedCamera();
  const MarkerMap map = TestMap();
  const SE2d truth(0.12, -0.07, 0.6);
  std::mt19937 rng(1);
  const std::vector<TagDetection> dets = Render(map, cam, truth, 0.0, &rng);
  PnpOptions o;
  const auto g = SolveTagPnp(dets, map, MarkerFrame::kGround, cam, o);
  const auto b = SolveTagPnp(dets, map, MarkerFrame::kBody, cam, o);
  ASSERT_TRUE(g && b);
  EXPECT_EQ(g->num_corners, 16);
  EXPECT_EQ(g->num_inliers, 16);
  EXPECT_EQ(b->num_corners, 12);
  EXPECT_LT(g->rms_px, 1e-6);
  const PlanarFix fix = ComposePlanarFix(*g, *b);
  EXPECT_NEAR(fix.T_GB.x(), truth.x(), 1e-8);
  EXPECT_NEAR(fix.T_GB.y(), truth.y(), 1e-8);
  EXPECT_NEAR(fix.T_GB.yaw(), truth.yaw(), 1e-8);
  EXPECT_NEAR(fix.tilt_rad, 0.0, 1e-7);
  EXPECT_NEAR(fix.z_m, 0.0, 1e-8);
  // Ignoring the 0.5 px convention shift would move the fix by ~0.5 mm: checked by dropping it.
  std::vector<TagDetection> shifted = dets;
  for (TagDetection& d : shifted)
    for (cv::Point2d& p : d.corners) p = AprilTagToOpenCvPixel(p);
  const PlanarFix bad = ComposePlanarFix(*SolveTagPnp(shifted, map, MarkerFrame::kGround, cam, o),
                                         *SolveTagPnp(shifted, map, MarkerFrame::kBody, cam, o));
  EXPECT_GT(std::hypot(bad.T_GB.x() - truth.x(), bad.T_GB.y() - truth.y()), 1e-5);
}

// Monte Carlo: corners with sigma = 0.3 px, 400 trials. The propagated covariance must match the
// sample covariance of the errors: for N = 400 a sample variance has relative sd sqrt(2/N) = 7%,
// so each variance ratio must lie in [0.75, 1.33] (> 3.5 sd); the mean NEES has sd
// sqrt(6/N) = 0.12 around 3 (3 dof) and must lie in [2.6, 3.4]; the mean error must be within
// 4 sd / sqrt(N) of zero (PnP's bias at this noise is far below that).
TEST(TagPose, PropagatedCovarianceMatchesMonteCarlo) {
  const CameraIntrinsics cam = SeedCamera();
  const MarkerMap map = TestMap();
  const SE2d truth(0.12, -0.07, 0.6);
  const double sigma = 0.3;
  PnpOptions o;
  o.corner_sigma_px = sigma;
  std::mt19937 rng(42);
  const int n = 400;
  std::vector<Eigen::Vector3d> errors;
  Eigen::Matrix3d mean_cov = Eigen::Matrix3d::Zero();
  double nees = 0.0;
  for (int i = 0; i < n; ++i) {
    const std::vector<TagDetection> dets = Render(map, cam, truth, sigma, &rng);
    const auto g = SolveTagPnp(dets, map, MarkerFrame::kGround, cam, o);
    const auto b = SolveTagPnp(dets, map, MarkerFrame::kBody, cam, o);
    ASSERT_TRUE(g && b);
    ASSERT_EQ(g->num_inliers, 16);
    const PlanarFix fix = ComposePlanarFix(*g, *b);
    const Eigen::Vector3d e(fix.T_GB.x() - truth.x(), fix.T_GB.y() - truth.y(),
                            WrapAngle(fix.T_GB.yaw() - truth.yaw()));
    errors.push_back(e);
    mean_cov += fix.cov / n;
    nees += e.dot(fix.cov.ldlt().solve(e)) / n;
  }
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& e : errors) mean += e / n;
  Eigen::Matrix3d sample = Eigen::Matrix3d::Zero();
  for (const auto& e : errors) sample += (e - mean) * (e - mean).transpose() / (n - 1);
  std::printf("propagated sd: x %.3f mm, y %.3f mm, yaw %.4f deg\n",
              1e3 * std::sqrt(mean_cov(0, 0)), 1e3 * std::sqrt(mean_cov(1, 1)),
              180.0 / kPi * std::sqrt(mean_cov(2, 2)));
  std::printf("sample sd:     x %.3f mm, y %.3f mm, yaw %.4f deg; mean NEES %.3f\n",
              1e3 * std::sqrt(sample(0, 0)), 1e3 * std::sqrt(sample(1, 1)),
              180.0 / kPi * std::sqrt(sample(2, 2)), nees);
  for (int k = 0; k < 3; ++k) {
    const double ratio = sample(k, k) / mean_cov(k, k);
    EXPECT_GT(ratio, 0.75) << "axis " << k;
    EXPECT_LT(ratio, 1.33) << "axis " << k;
    EXPECT_LT(std::abs(mean(k)), 4.0 * std::sqrt(mean_cov(k, k) / n)) << "axis " << k;
  }
  EXPECT_GT(nees, 2.6);
  EXPECT_LT(nees, 3.4);
}

TEST(TagPose, RansacDropsAWrongTagAndMissingTagsGiveNoPose) {
  const CameraIntrinsics cam = SeedCamera();
  const MarkerMap map = TestMap();
  const SE2d truth(-0.05, 0.04, -2.5);
  std::mt19937 rng(3);
  std::vector<TagDetection> dets = Render(map, cam, truth, 0.2, &rng);
  // Ground tag 1 detected 25 px off (a misdetection): RANSAC drops its 4 corners.
  for (TagDetection& d : dets)
    if (d.id == 1)
      for (cv::Point2d& p : d.corners) p += cv::Point2d(25.0, -10.0);
  PnpOptions o;
  const auto g = SolveTagPnp(dets, map, MarkerFrame::kGround, cam, o);
  const auto b = SolveTagPnp(dets, map, MarkerFrame::kBody, cam, o);
  ASSERT_TRUE(g && b);
  EXPECT_EQ(g->num_inliers, 12);
  const PlanarFix fix = ComposePlanarFix(*g, *b);
  // 5 sd of the propagated covariance.
  EXPECT_NEAR(fix.T_GB.x(), truth.x(), 5.0 * std::sqrt(fix.cov(0, 0)));
  EXPECT_NEAR(fix.T_GB.y(), truth.y(), 5.0 * std::sqrt(fix.cov(1, 1)));
  EXPECT_NEAR(WrapAngle(fix.T_GB.yaw() - truth.yaw()), 0.0, 5.0 * std::sqrt(fix.cov(2, 2)));
  // No body tag in view: no body pose; unknown ids are ignored.
  std::vector<TagDetection> ground_only;
  for (const TagDetection& d : dets)
    if (map.Find(d.id)->frame == MarkerFrame::kGround) ground_only.push_back(d);
  TagDetection unknown = dets[0];
  unknown.id = 99;
  ground_only.push_back(unknown);
  EXPECT_FALSE(SolveTagPnp(ground_only, map, MarkerFrame::kBody, cam, o));
  EXPECT_EQ(SolveTagPnp(ground_only, map, MarkerFrame::kGround, cam, o)->num_corners, 16);
}

}  // namespace
}  // namespace ofsfuse::frontend
