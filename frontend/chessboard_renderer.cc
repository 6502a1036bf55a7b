#include "frontend/chessboard_renderer.h"

#include <cmath>
#include <filesystem>
#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace ofsfuse::frontend {
namespace {

// Grey level of the board at board coordinates (x, y), m: 1 white, 0 black, -1 off the board.
// Square (i, j) spans [(i-1) s, i s) x [(j-1) s, j s) for i in 0..W, j in 0..H; (0, 0) black.
double BoardValue(double x, double y, const ChessboardScene& s) {
  const double q = s.square_m;
  const int i = static_cast<int>(std::floor(x / q)) + 1;
  const int j = static_cast<int>(std::floor(y / q)) + 1;
  const int m = s.margin_squares;
  if (i < -m || j < -m || i > s.board.width + m || j > s.board.height + m) return -1.0;
  if (i < 0 || j < 0 || i > s.board.width || j > s.board.height) return 1.0;  // margin
  return ((i + j) % 2 == 0) ? 0.0 : 1.0;
}

}  // namespace

cv::Mat RenderChessboard(const CameraIntrinsics& in, const cv::Matx33d& R, const cv::Vec3d& t,
                         const ChessboardScene& scene, std::uint64_t seed) {
  const int w = in.width, h = in.height;
  // Board coordinates at every pixel corner (u, v) = (i - 0.5, j - 0.5).
  std::vector<cv::Point2d> corners;
  corners.reserve(static_cast<size_t>(w + 1) * (h + 1));
  for (int j = 0; j <= h; ++j)
    for (int i = 0; i <= w; ++i) corners.emplace_back(i - 0.5, j - 0.5);
  std::vector<cv::Point2d> normalized;
  cv::undistortPoints(corners, normalized, cv::Mat(in.K), in.dist, cv::noArray(), cv::noArray(),
                      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-14));
  // Plane z = 0: m ~ [r1 r2 t] (x, y, 1).
  const cv::Matx33d H(R(0, 0), R(0, 1), t[0], R(1, 0), R(1, 1), t[1], R(2, 0), R(2, 1), t[2]);
  const cv::Matx33d Hinv = H.inv();
  std::vector<cv::Point2d> board(normalized.size());
  for (size_t k = 0; k < normalized.size(); ++k) {
    const cv::Vec3d b = Hinv * cv::Vec3d(normalized[k].x, normalized[k].y, 1.0);
    board[k] = {b[0] / b[2], b[1] / b[2]};
  }
  constexpr int kSub = 8;
  cv::Mat img(h, w, CV_64F);
  for (int j = 0; j < h; ++j) {
    for (int i = 0; i < w; ++i) {
      const cv::Point2d& p00 = board[static_cast<size_t>(j) * (w + 1) + i];
      const cv::Point2d& p10 = board[static_cast<size_t>(j) * (w + 1) + i + 1];
      const cv::Point2d& p01 = board[static_cast<size_t>(j + 1) * (w + 1) + i];
      const cv::Point2d& p11 = board[static_cast<size_t>(j + 1) * (w + 1) + i + 1];
      double sum = 0.0;
      for (int b = 0; b < kSub; ++b) {
        const double fy = (b + 0.5) / kSub;
        for (int a = 0; a < kSub; ++a) {
          const double fx = (a + 0.5) / kSub;
          const cv::Point2d p = (1 - fy) * ((1 - fx) * p00 + fx * p10) +
                                fy * ((1 - fx) * p01 + fx * p11);
          const double v = BoardValue(p.x, p.y, scene);
          sum += v < 0.0 ? scene.background : scene.black + v * (scene.white - scene.black);
        }
      }
      img.at<double>(j, i) = sum / (kSub * kSub);
    }
  }
  if (scene.psf_sigma_px > 0.0) {
    cv::GaussianBlur(img, img, cv::Size(0, 0), scene.psf_sigma_px, scene.psf_sigma_px,
                     cv::BORDER_REPLICATE);
  }
  if (scene.noise_sigma > 0.0) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> noise(0.0, scene.noise_sigma);
    for (int j = 0; j < h; ++j)
      for (int i = 0; i < w; ++i) img.at<double>(j, i) += noise(rng);
  }
  cv::Mat out;
  img.convertTo(out, CV_8U);  // rounds and saturates
  return out;
}

std::vector<BoardPose> ChessboardViews(const CameraIntrinsics& in, const ChessboardScene& scene,
                                       const ViewOptions& vo, std::uint64_t seed) {
  const int n = vo.views;
  const double max_tilt_rad = vo.max_tilt_rad;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  const double q = scene.square_m, m = scene.margin_squares + 1;
  // The board's outline (margin included), centred on its middle.
  const double x0 = -m * q, x1 = (scene.board.width - 1 + m) * q;
  const double y0 = -m * q, y1 = (scene.board.height - 1 + m) * q;
  const cv::Vec3d centre((x0 + x1) / 2, (y0 + y1) / 2, 0.0);
  const std::vector<cv::Point3d> outline = {{x0, y0, 0}, {x1, y0, 0}, {x1, y1, 0}, {x0, y1, 0},
                                            {(x0 + x1) / 2, y0, 0}, {(x0 + x1) / 2, y1, 0},
                                            {x0, (y0 + y1) / 2, 0}, {x1, (y0 + y1) / 2, 0}};
  const double fx = in.K(0, 0);
  const double diag = std::hypot(x1 - x0, y1 - y0);
  std::vector<BoardPose> views;
  for (int attempt = 0; static_cast<int>(views.size()) < n && attempt < 100000; ++attempt) {
    // Board diagonal filling min_fill..max_fill of the image's; tilts about its x and y axes, a spin about z.
    const double fill = vo.min_fill + (vo.max_fill - vo.min_fill) * (uni(rng) + 1.0) / 2.0;
    const double z = fx * diag / (fill * std::hypot(in.width, in.height));
    const cv::Vec3d rvec(max_tilt_rad * uni(rng), max_tilt_rad * uni(rng), 0.5 * uni(rng));
    cv::Matx33d R;
    cv::Rodrigues(rvec, R);
    // Centre anywhere in the image.
    const double u = in.width * (0.5 + 0.4 * uni(rng)), v = in.height * (0.5 + 0.4 * uni(rng));
    const cv::Vec3d dir((u - in.K(0, 2)) / fx, (v - in.K(1, 2)) / in.K(1, 1), 1.0);
    const cv::Vec3d t = z * dir - R * centre;
    std::vector<cv::Point2d> px;
    cv::Vec3d rv;
    cv::Rodrigues(R, rv);
    cv::projectPoints(outline, rv, t, cv::Mat(in.K), in.dist, px);
    bool inside = true;
    for (const cv::Point2d& p : px) {
      inside = inside && p.x > 0.05 * in.width && p.x < 0.95 * in.width &&
               p.y > 0.05 * in.height && p.y < 0.95 * in.height;
    }
    if (inside) views.push_back({R, t});
  }
  return views;
}

}  // namespace ofsfuse::frontend

namespace ofsfuse::frontend {

std::vector<std::string> RenderChessboardViews(const CameraIntrinsics& truth,
                                               const ChessboardScene& scene,
                                               const ViewOptions& views, std::uint64_t seed,
                                               const std::string& dir) {
  std::vector<std::string> paths;
  const std::vector<BoardPose> poses = ChessboardViews(truth, scene, views, seed);
  for (size_t v = 0; v < poses.size(); ++v) {
    const std::string path = (std::filesystem::path(dir) /
                              ("view" + std::to_string(seed) + "_" + std::to_string(v) + ".png"))
                                 .string();
    if (!std::filesystem::exists(path)) {
      cv::imwrite(path, RenderChessboard(truth, poses[v].R, poses[v].t, scene, seed * 1000 + v));
    }
    paths.push_back(path);
  }
  return paths;
}

}  // namespace ofsfuse::frontend
