// Rendered chessboard views with known intrinsics and distortion (issue 15 item 6): the truth
// against which the corner detectors of frontend/camera_calibration.h are measured. Each pixel is
// the area fraction of white board it sees (8 x 8 samples, the board coordinates of each sample
// through the exact inverse of the camera model: cv::undistortPoints to 1e-14 at the pixel
// corners, then the plane's homography), optionally blurred by a Gaussian point-spread function
// and with Gaussian grey-level noise, 8-bit. No lighting gradient or vignetting.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "frontend/camera_model.h"

namespace ofsfuse::frontend {

struct ChessboardScene {
  cv::Size board{9, 6};       // inner corners, as CalibrationOptions::board
  double square_m = 0.025;
  int margin_squares = 1;     // white border around the squares, in squares
  double black = 30.0, white = 220.0, background = 110.0;  // grey levels
  double psf_sigma_px = 0.6;  // Gaussian blur of the lens and sensor (0: none)
  double noise_sigma = 2.0;   // grey-level noise sd (0: none)
};

// The board in the camera: x_C = R x_board + t (board plane z = 0, origin at the first inner
// corner, x along the rows). One 8-bit grey image of intrinsics.width x intrinsics.height.
cv::Mat RenderChessboard(const CameraIntrinsics& intrinsics, const cv::Matx33d& R,
                         const cv::Vec3d& t, const ChessboardScene& scene, std::uint64_t seed);

// Poses that put the whole board (and its margin) inside the image with a 5 % border, spread over
// the image, the board's diagonal min_fill..max_fill of the image's, tilted up to max_tilt_rad
// about both board axes: n views, deterministic in seed.
struct BoardPose {
  cv::Matx33d R;
  cv::Vec3d t;
};
struct ViewOptions {
  int views = 15;
  double max_tilt_rad = 0.6;
  double min_fill = 0.35, max_fill = 0.7;
};
std::vector<BoardPose> ChessboardViews(const CameraIntrinsics& intrinsics,
                                       const ChessboardScene& scene, const ViewOptions& views,
                                       std::uint64_t seed);

// Renders the views of `seed` into dir as PNG (lossless; kept when present, so several detectors
// see the same files) and returns their paths.
std::vector<std::string> RenderChessboardViews(const CameraIntrinsics& truth,
                                               const ChessboardScene& scene,
                                               const ViewOptions& views, std::uint64_t seed,
                                               const std::string& dir);

}  // namespace ofsfuse::frontend
