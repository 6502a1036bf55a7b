// Zhang chessboard calibration of the overhead camera (DESIGN.md "Camera model"; the seed's
// procedure) with OpenCV: corners by cv::findChessboardCornersSB, falling back to
// cv::findChessboardCorners + cv::cornerSubPix, then cv::calibrateCamera with the 5-parameter
// distortion (k1, k2, p1, p2, k3).
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "frontend/camera_model.h"

namespace ofsfuse::frontend {

// Chessboard corner detector. kSectorBased: cv::findChessboardCornersSB (NORMALIZE_IMAGE |
// ACCURACY), falling back to kClassic for an image where it finds no board. kClassic:
// cv::findChessboardCorners (ADAPTIVE_THRESH | NORMALIZE_IMAGE | FAST_CHECK) + cv::cornerSubPix
// (11x11 half-window), what OpenCV's calibration sample (and its left_intrinsics.yml) uses.
// On shared/data/chessboard_left the two give fx = 531.9 and 536.1 px (RMS 0.26 vs 0.41 px).
enum class CornerDetector { kSectorBased, kClassic };

struct CalibrationOptions {
  CornerDetector detector = CornerDetector::kSectorBased;
  // Inner corners per row (columns) x per column (rows): "9x6" -> cv::Size(9, 6).
  cv::Size board{0, 0};
  double square_m = 0.0;  // edge of one square, m; sets the unit of the extrinsics only
  // CALIB_FIX_ASPECT_RATIO: fy/fx fixed at 1 (square pixels). Removes one weakly observed
  // parameter; wrong for sensors with non-square pixels.
  bool fix_aspect_ratio = false;
  // CALIB_ZERO_TANGENT_DIST: p1 = p2 = 0. For good lenses mounted square to the sensor.
  bool zero_tangent = false;
  // CALIB_FIX_K3: k3 = 0. k2 and k3 trade off when the views do not reach the image corners.
  bool fix_k3 = false;
};

struct CalibrationResult {
  CameraIntrinsics intrinsics;
  int flags = 0;  // the cv::calibrateCamera flags used
  // sqrt(mean over all corners of the squared reprojection error), px: cv::calibrateCamera's
  // return value, also written as avg_reprojection_error (what OpenCV's sample calls it).
  double rms_px = 0.0;
  std::vector<std::string> used_images;           // boards found, in input order
  std::vector<double> per_view_rms_px;            // one per used image
  std::vector<std::string> skipped_images;        // no board found
  std::vector<std::vector<cv::Point2f>> corners;  // per used image, row-major from the first
  std::vector<cv::Vec3d> rvecs, tvecs;            // board pose in the camera per used image
  // Standard deviations of the intrinsics, cv::calibrateCamera's stdDeviationsIntrinsics: fx,
  // fy, cx, cy, k1, k2, p1, p2, k3 (px for the first four), from the Jacobian at the solution and
  // the reprojection residuals' variance. 0 for a parameter the flags fix (k3 with --fix-k3,
  // p1, p2 with --zero-tangent; fy with --fix-aspect-ratio, which ties it to fx).
  std::vector<double> sd_intrinsics;
};

// Names of the entries of CalibrationResult::sd_intrinsics, in order.
const std::vector<std::string>& IntrinsicsNames();

// "AxB" with integers A, B >= 2 -> cv::Size(A, B). InputError otherwise.
cv::Size ParseBoardSize(const std::string& text);

// The images to calibrate from: a directory (its *.jpg *.jpeg *.png *.bmp *.tif *.tiff *.pgm
// *.ppm files, sorted by name), an OpenCV image list (.xml/.yaml/.yml with a sequence of paths,
// as OpenCV's imagelist_creator writes), or a text file with one path per line (blank lines and
// lines starting with '#' ignored). Relative paths in a list are relative to the list's folder.
// InputError when the path does not exist or gives no images.
std::vector<std::string> ListCalibrationImages(const std::string& dir_or_list);

// Finds the inner corners of a board of size `board` in an 8-bit grey image. Returns false when
// no complete board is found.
bool FindChessboard(const cv::Mat& grey, cv::Size board, CornerDetector detector,
                    std::vector<cv::Point2f>* corners);
// "sb" | "classic" -> CornerDetector; InputError otherwise.
CornerDetector ParseCornerDetector(const std::string& text);

// Calibrates from image files. Progress (one line per image) and a warning per image without a
// board go to *log (nullptr: silent). InputError for a bad board size or square (a square edge
// above kMaxSquareM: millimetres given for metres; below kMinSquareM: metres given as km, or
// 25 mm as 0.000025), an image that cannot be read, images of
// different sizes, or fewer than 3 images with a board (with the hint that --board counts inner
// corners, and the board size that was found instead when one less per side finds it).
constexpr double kMaxSquareM = 0.5;
constexpr double kMinSquareM = 0.001;  // a printed chessboard's square is >= 1 mm
CalibrationResult CalibrateCamera(const std::vector<std::string>& image_paths,
                                  const CalibrationOptions& options, std::ostream* log);

// The closing lines of calibrate-camera: images used and skipped, RMS, and each intrinsic with
// its standard deviation ("fx 531.91 +- 0.72 px", "k1 -0.3110 +- 0.0041").
std::string FormatCalibrationSummary(const CalibrationResult& result, size_t images);

// The text of camera.yaml (OpenCV FileStorage YAML): camera_matrix, distortion_coefficients,
// image_width, image_height, avg_reprojection_error, per_view_reprojection_errors,
// intrinsics_std_deviations (+ _names), board_width, board_height, square_size, flags, the flag
// names, nr_of_frames and the image lists. ReadCameraYaml and cv::FileStorage read it back.
// For a command that stages it with its sidecar (io/output_set.h).
std::string CameraYamlText(const CalibrationResult& result, const CalibrationOptions& options);
// Only the four intrinsics keys (e.g. for a simulated camera).
std::string CameraYamlText(const CameraIntrinsics& intrinsics);
// The same texts written atomically (via a temp file and a rename).
void WriteCameraYaml(const std::string& path, const CalibrationResult& result,
                     const CalibrationOptions& options);
void WriteCameraYaml(const std::string& path, const CameraIntrinsics& intrinsics);

// For camera.yaml.json (io/files.h SidecarJsonText). The options: every field that changes
// the result (board, square_m, detector, the three flags).
nlohmann::json CalibrationOptionsJson(const CalibrationOptions& options);
// The result: images given/used/skipped (with the skipped names), image size, the
// cv::calibrateCamera flags, rms_reprojection_error_px, one
// {image, rms_px} per used view, and each intrinsic of IntrinsicsNames() as {value, sd}.
nlohmann::json CalibrationSummaryJson(const CalibrationResult& result, size_t images);

}  // namespace ofsfuse::frontend
