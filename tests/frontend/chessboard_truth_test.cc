// The chessboard truth study (issue 15 item 6): views rendered with known intrinsics and
// distortion (frontend/chessboard_renderer.h), calibrated with each corner detector; the error of
// fx, fy, cx, cy, k1 against the rendering's truth. docs/calibration.md has the table.
#include "frontend/chessboard_renderer.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "../cli_test_util.h"
#include "frontend/camera_calibration.h"

namespace ofsfuse::frontend {
namespace {
namespace fs = std::filesystem;

// A 640x480 camera like OpenCV's sample one (fx 532, k1 -0.29) with a principal point off the
// centre, so that a detector that pulls corners towards the centre shows in cx, cy.
CameraIntrinsics TruthCamera() {
  CameraIntrinsics c;
  c.width = 640;
  c.height = 480;
  c.K = cv::Matx33d(532.0, 0, 328.5, 0, 531.0, 236.5, 0, 0, 1);
  c.dist = (cv::Mat_<double>(1, 5) << -0.29, 0.11, 0.0, 0.0, 0.0);
  return c;
}

struct Errors {
  double fx, fy, cx, cy, k1;
};

Errors ErrorsOf(const CalibrationResult& r, const CameraIntrinsics& truth) {
  return {r.intrinsics.K(0, 0) - truth.K(0, 0), r.intrinsics.K(1, 1) - truth.K(1, 1),
          r.intrinsics.K(0, 2) - truth.K(0, 2), r.intrinsics.K(1, 2) - truth.K(1, 2),
          r.intrinsics.dist.at<double>(0) - truth.dist.at<double>(0)};
}

// Renders the views of `seed` into dir and calibrates them with `detector` (the CLI's default
// flags: 5 distortion parameters free).
CalibrationResult CalibrateRendered(const fs::path& dir, CornerDetector detector,
                                    const ViewOptions& views, std::uint64_t seed,
                                    const ChessboardScene& scene) {
  CalibrationOptions o;
  o.detector = detector;
  o.board = scene.board;
  o.square_m = scene.square_m;
  return CalibrateCamera(RenderChessboardViews(TruthCamera(), scene, views, seed, dir.string()),
                         o, nullptr);
}

// The renderer: the corners it draws are where the camera model projects the board's corners.
// Classic + cornerSubPix on a noise-free view finds them to 0.02-0.055 px (measured; its own
// error on a tilted, blurred corner and the 8x8 area sampling), so 0.1 px catches what a renderer
// gets wrong: the pixel-centre convention (0.5 px), a distortion sign or order (pixels).
TEST(ChessboardRenderer, CornersAreWhereTheModelProjectsThem) {
  const CameraIntrinsics truth = TruthCamera();
  ChessboardScene scene;
  scene.noise_sigma = 0.0;
  ViewOptions vo;
  vo.views = 3;
  const std::vector<BoardPose> poses = ChessboardViews(truth, scene, vo, 7);
  ASSERT_EQ(poses.size(), 3u);
  for (const BoardPose& p : poses) {
    const cv::Mat img = RenderChessboard(truth, p.R, p.t, scene, 1);
    std::vector<cv::Point2f> found;
    ASSERT_TRUE(FindChessboard(img, scene.board, CornerDetector::kClassic, &found));
    std::vector<cv::Point3d> obj;
    for (int r = 0; r < scene.board.height; ++r)
      for (int c = 0; c < scene.board.width; ++c) obj.emplace_back(c * scene.square_m, r * scene.square_m, 0);
    cv::Vec3d rv;
    cv::Rodrigues(p.R, rv);
    std::vector<cv::Point2d> proj;
    cv::projectPoints(obj, rv, p.t, cv::Mat(truth.K), truth.dist, proj);
    double sq = 0.0;
    for (size_t k = 0; k < proj.size(); ++k) {
      const double dx = found[k].x - proj[k].x, dy = found[k].y - proj[k].y;
      sq += dx * dx + dy * dy;
    }
    const double rms = std::sqrt(sq / proj.size());
    std::printf("rendered view: classic corners vs projection RMS %.4f px\n", rms);
    EXPECT_LT(rms, 0.1);
  }
}

// The default detector on rendered views (15 views, boards filling 35-70 % of the image
// diagonal, 3 seeds of poses and noise): its mean fx (and fy) error over the seeds must be below
// 3 sd of that mean, the sd being the calibrations' own fx sd (OpenCV's stdDeviationsIntrinsics,
// from the corner residuals: the bound the corner noise sets) / sqrt(3): no detector bias beyond
// the noise. The comparison of both detectors over 5 seeds and two board sizes is
// bench/chessboard_truth.cc (docs/calibration.md): sb +1.13 +- 1.00 px in fx on these boards,
// classic (cornerSubPix 11x11) +1.66 +- 1.11 px with 5x the sd in cx and 10x the k1 error, because
// its 23 px window is larger than the smallest views' squares.
TEST(ChessboardTruth, DefaultDetectorIsUnbiasedOnRenderedViews) {
  const fs::path dir = testutil::ScratchDir("chess_truth");
  const CameraIntrinsics truth = TruthCamera();
  const ChessboardScene scene;
  const CornerDetector d = CalibrationOptions().detector;
  ASSERT_EQ(d, CornerDetector::kSectorBased);  // the detector the truth study chose
  Errors mean{0, 0, 0, 0, 0};
  double sd_fx = 0.0;
  const int seeds = 3;
  for (int seed = 1; seed <= seeds; ++seed) {
    const CalibrationResult r = CalibrateRendered(dir, d, ViewOptions(), seed, scene);
    ASSERT_GE(r.used_images.size(), 14u);
    const Errors e = ErrorsOf(r, truth);
    std::printf("sb seed %d: fx %+.3f fy %+.3f cx %+.3f cy %+.3f px, k1 %+.5f; sd fx %.3f, RMS "
                "%.3f px\n",
                seed, e.fx, e.fy, e.cx, e.cy, e.k1, r.sd_intrinsics[0], r.rms_px);
    EXPECT_LT(r.rms_px, 0.25);  // rendered corners with 2 grey levels of noise: ~0.11 px
    mean.fx += e.fx / seeds;
    mean.fy += e.fy / seeds;
    sd_fx += r.sd_intrinsics[0] / seeds;
  }
  std::printf("sb mean: fx %+.3f fy %+.3f px; sd fx %.3f px per calibration\n", mean.fx, mean.fy,
              sd_fx);
  EXPECT_LT(std::abs(mean.fx), 3.0 * sd_fx / std::sqrt(3.0));
  EXPECT_LT(std::abs(mean.fy), 3.0 * sd_fx / std::sqrt(3.0));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace ofsfuse::frontend
