// Planar 3-DoF refinement vs 6-DoF PnP + projection on projected synthetic corners with known
// Gaussian noise (the frames of frame_renderer_test give the same comparison on rendered images).
#include "frontend/planar_pnp.h"

#include <cmath>
#include <cstdio>
#include <random>

#include <Eigen/Dense>
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include "frontend/frame_renderer.h"
#include "frontend/tag_pose.h"

namespace ofsfuse::frontend {
namespace {

struct Scene {
  CameraIntrinsics camera = SeedCamera();
  MarkerMap markers = TestbedMarkers(0.05);
  Eigen::Isometry3d T_GC = DownwardCameraPose(1.21, 0.012, -0.008, 0.02);
  cv::Vec3d rvec_CG, tvec_CG;
  Scene() { ToRvecTvec(T_GC.inverse(), &rvec_CG, &tvec_CG); }
};

// Every tag's corners projected by OpenCV for body pose T_GB, in libapriltag's convention, plus
// N(0, sigma^2) per axis; tags in `skip` are left out.
std::vector<TagDetection> Detections(const Scene& s, const SE2d& T_GB, double sigma,
                                     std::mt19937_64* rng, const std::vector<int>& skip = {}) {
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<TagDetection> out;
  for (const Marker& m : s.markers.tags) {
    if (std::find(skip.begin(), skip.end(), m.id) != skip.end()) continue;
    std::vector<cv::Point3d> p;
    for (const Eigen::Vector3d& c : MarkerCorners(m)) {
      Eigen::Vector3d g = c;
      if (m.frame == MarkerFrame::kBody) g.head<2>() = T_GB * c.head<2>();
      p.emplace_back(g.x(), g.y(), g.z());
    }
    std::vector<cv::Point2d> px;
    cv::projectPoints(p, s.rvec_CG, s.tvec_CG, cv::Mat(s.camera.K), s.camera.dist, px);
    TagDetection d;
    d.id = m.id;
    for (int k = 0; k < 4; ++k)
      d.corners[k] = OpenCvToAprilTagPixel(px[k] + cv::Point2d(sigma * n(*rng), sigma * n(*rng)));
    out.push_back(d);
  }
  return out;
}

ObjectPose ExactGround(const Scene& s) {
  ObjectPose g;
  g.rvec = s.rvec_CG;
  g.tvec = s.tvec_CG;
  return g;
}

Eigen::Vector3d Error(const SE2d& est, const SE2d& truth) {
  return Eigen::Vector3d(est.x() - truth.x(), est.y() - truth.y(), WrapAngle(est.yaw() - truth.yaw()));
}

SE2d RandomPose(std::mt19937_64* rng) {
  std::uniform_real_distribution<double> ux(-0.5, 0.5), uy(-0.28, 0.28), uyaw(-kPi, kPi);
  return SE2d(ux(*rng), uy(*rng), uyaw(*rng));
}

TEST(PlanarPnp, ExactOnNoiseFreeCorners) {
  const Scene s;
  std::mt19937_64 rng(3);
  for (int i = 0; i < 20; ++i) {
    const SE2d truth = RandomPose(&rng);
    const auto res = SolvePlanarPnp(Detections(s, truth, 0.0, &rng), s.markers, s.camera,
                                    ExactGround(s));
    ASSERT_TRUE(res);
    const Eigen::Vector3d e = Error(res->T_GB, truth);
    EXPECT_LT(e.head<2>().norm(), 1e-9);
    EXPECT_LT(std::abs(e.z()), 1e-9);
    EXPECT_LT(res->rms_px, 1e-6);
    EXPECT_EQ(res->num_corners, 12);
  }
}

TEST(PlanarPnp, SingleTagAndOutlierTag) {
  const Scene s;
  std::mt19937_64 rng(4);
  const SE2d truth(0.2, -0.1, 0.8);
  // One body tag alone still gives the 3 DoF.
  auto one = SolvePlanarPnp(Detections(s, truth, 0.0, &rng, {11, 12}), s.markers, s.camera,
                            ExactGround(s));
  ASSERT_TRUE(one);
  EXPECT_LT(Error(one->T_GB, truth).norm(), 1e-9);
  // A tag whose corners are shifted by 8 px (a misdetection) is dropped.
  std::vector<TagDetection> dets = Detections(s, truth, 0.1, &rng);
  for (TagDetection& d : dets)
    if (d.id == 11)
      for (cv::Point2d& c : d.corners) c += cv::Point2d(8.0, -3.0);
  auto res = SolvePlanarPnp(dets, s.markers, s.camera, ExactGround(s));
  ASSERT_TRUE(res);
  EXPECT_EQ(res->tag_ids, (std::vector<int>{10, 12}));
  EXPECT_EQ(res->num_corners, 8);
  // 0.1 px corners: ~0.1 mm; the 8 px outlier kept would cost several mm.
  EXPECT_LT(Error(res->T_GB, truth).head<2>().norm(), 1e-3);
}

struct Stats {
  Eigen::Vector3d sq = Eigen::Vector3d::Zero();  // sum of squared errors per axis
  double nees = 0.0;
  int n = 0;
  void Add(const Eigen::Vector3d& e, const Cov3& cov) {
    sq += e.cwiseAbs2();
    nees += e.dot(cov.ldlt().solve(e));
    ++n;
  }
  Eigen::Vector3d Rmse() const { return (sq / n).cwiseSqrt(); }
  double MeanNees() const { return nees / n; }
};

void Print(const char* what, const Stats& s) {
  const Eigen::Vector3d r = s.Rmse();
  std::printf("%-28s RMSE x %.3f mm  y %.3f mm  yaw %.4f deg   mean NEES %.2f (n = %d)\n", what,
              1e3 * r.x(), 1e3 * r.y(), r.z() * 180.0 / kPi, s.MeanNees(), s.n);
}

// Monte Carlo over random poses, corners with sigma = 0.3 px (the detector's typical level):
// both estimators' covariances must be consistent (mean 3-DoF NEES in the 99.9% band of
// chi2(3N)/N: [2.59, 3.44] for N = 400) and the planar one must be more accurate.
TEST(PlanarPnp, MoreAccurateThanSixDofWithConsistentCovariance) {
  const Scene s;
  const double sigma = 0.3;
  PnpOptions pnp;
  pnp.corner_sigma_px = sigma;
  PlanarPnpOptions planar;
  planar.corner_sigma_px = sigma;
  std::mt19937_64 rng(5);
  Stats six_fixed, planar_fixed, six_est, planar_est;
  const int N = 400;
  for (int i = 0; i < N; ++i) {
    const SE2d truth = RandomPose(&rng);
    const std::vector<TagDetection> dets = Detections(s, truth, sigma, &rng);
    // T_CG exact (measured once, fixed) and T_CG from this frame's (noisy) ground tags.
    const auto ground = SolveTagPnp(dets, s.markers, MarkerFrame::kGround, s.camera, pnp);
    const auto body = SolveTagPnp(dets, s.markers, MarkerFrame::kBody, s.camera, pnp);
    ASSERT_TRUE(ground && body);
    const PlanarFix f6_fixed = ComposePlanarFix(ExactGround(s), *body, false);
    const PlanarFix f6_est = ComposePlanarFix(*ground, *body, true);
    const auto p_fixed = SolvePlanarPnp(dets, s.markers, s.camera, ExactGround(s), planar, false);
    const auto p_est = SolvePlanarPnp(dets, s.markers, s.camera, *ground, planar, true);
    ASSERT_TRUE(p_fixed && p_est);
    six_fixed.Add(Error(f6_fixed.T_GB, truth), f6_fixed.cov);
    six_est.Add(Error(f6_est.T_GB, truth), f6_est.cov);
    planar_fixed.Add(Error(p_fixed->T_GB, truth), p_fixed->cov);
    planar_est.Add(Error(p_est->T_GB, truth), p_est->cov);
  }
  Print("6-DoF, T_CG exact", six_fixed);
  Print("planar, T_CG exact", planar_fixed);
  Print("6-DoF, T_CG per frame", six_est);
  Print("planar, T_CG per frame", planar_est);
  for (const Stats* st : {&six_fixed, &planar_fixed, &six_est, &planar_est}) {
    EXPECT_GT(st->MeanNees(), 2.59);
    EXPECT_LT(st->MeanNees(), 3.44);
  }
  // T_CG exact (the camera's pose known, e.g. averaged over many frames): the planar fit removes
  // the tilt/translation trade-off of the small body-tag pattern, ~6x in position here; a factor
  // 3 is far beyond the ~5% sampling error of an RMSE over 400 trials.
  for (int k = 0; k < 2; ++k) EXPECT_LT(3.0 * planar_fixed.Rmse()(k), six_fixed.Rmse()(k)) << k;
  EXPECT_LT(planar_fixed.Rmse()(2), six_fixed.Rmse()(2));
  // T_CG from each frame's 4 ground tags. Before SQPNP became a second all-corner hypothesis of
  // SolveTagPnp (frontend/tag_pose.cc), the refined IPPE pose of the ground tags erred by ~1 mm
  // at the body and dominated both (6-DoF 1.08/1.48 mm, planar 1.23/1.47 mm); now 6-DoF
  // 0.741/0.582 mm and planar 0.221/0.169 mm (ratio 0.30/0.29): the planar fit stays the more
  // accurate one, bound ~2x the measured ratio.
  for (int k = 0; k < 2; ++k) EXPECT_LT(planar_est.Rmse()(k), 0.6 * six_est.Rmse()(k)) << k;
  EXPECT_LT(planar_est.Rmse()(2), six_est.Rmse()(2));
}

}  // namespace
}  // namespace ofsfuse::frontend
