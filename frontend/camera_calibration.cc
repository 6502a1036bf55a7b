#include "frontend/camera_calibration.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/persistence.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "frontend/internal.h"

namespace ofsfuse::frontend {
namespace fs = std::filesystem;
namespace {

bool IsImageFile(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".bmp" || ext == ".tif" ||
         ext == ".tiff" || ext == ".pgm" || ext == ".ppm";
}

std::string Resolve(const fs::path& base_dir, const std::string& entry) {
  const fs::path p(entry);
  return p.is_absolute() ? p.string() : (base_dir / p).lexically_normal().string();
}

std::string Trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t\r");
  if (a == std::string::npos) return "";
  const size_t b = s.find_last_not_of(" \t\r");
  return s.substr(a, b - a + 1);
}

// Object points of the board's inner corners, row-major, in the board plane z = 0.
std::vector<cv::Point3f> BoardPoints(cv::Size board, double square_m) {
  std::vector<cv::Point3f> pts;
  for (int r = 0; r < board.height; ++r)
    for (int c = 0; c < board.width; ++c)
      pts.emplace_back(static_cast<float>(c * square_m), static_cast<float>(r * square_m), 0.f);
  return pts;
}

void CheckOptions(const CalibrationOptions& o) {
  if (o.board.width < 2 || o.board.height < 2)
    throw InputError("calibrate-camera: board must be AxB inner corners with A, B >= 2, got " +
                     std::to_string(o.board.width) + "x" + std::to_string(o.board.height));
  if (!(o.square_m > 0.0) || !std::isfinite(o.square_m))
    throw InputError("calibrate-camera: square size must be > 0 m, got " +
                     std::to_string(o.square_m));
  if (o.square_m > kMaxSquareM) {
    char hint[256];
    std::snprintf(hint, sizeof hint,
                  "calibrate-camera: --square %g m is above %g m: the unit is metres (a %g mm "
                  "square is --square %g)",
                  o.square_m, kMaxSquareM, o.square_m, o.square_m / 1000.0);
    throw InputError(hint);
  }
  if (o.square_m < kMinSquareM) {
    char hint[256];
    std::snprintf(hint, sizeof hint,
                  "calibrate-camera: --square %g m is below %g m (1 mm): the unit is metres (a "
                  "25 mm square is --square 0.025)",
                  o.square_m, kMinSquareM);
    throw InputError(hint);
  }
}

std::string BoardText(cv::Size b) { return std::to_string(b.width) + "x" + std::to_string(b.height); }

}  // namespace

const std::vector<std::string>& IntrinsicsNames() {
  static const std::vector<std::string> names = {"fx", "fy", "cx", "cy", "k1",
                                                 "k2", "p1", "p2", "k3"};
  return names;
}

cv::Size ParseBoardSize(const std::string& text) {
  const size_t x = text.find_first_of("xX");
  int a = 0, b = 0;
  bool ok = x != std::string::npos;
  if (ok) {
    const char* s = text.data();
    const auto ra = std::from_chars(s, s + x, a);
    const auto rb = std::from_chars(s + x + 1, s + text.size(), b);
    ok = ra.ec == std::errc() && ra.ptr == s + x && rb.ec == std::errc() &&
         rb.ptr == s + text.size() && a >= 2 && b >= 2;
  }
  if (!ok)
    throw InputError("--board: expected AxB inner corners with integers A, B >= 2 (e.g. 9x6), got '" +
                     text + "'");
  return {a, b};
}

std::vector<std::string> ListCalibrationImages(const std::string& dir_or_list) {
  const fs::path path(dir_or_list);
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(dir_or_list + ": no such file or directory");
  std::vector<std::string> images;
  if (fs::is_directory(path, ec)) {
    for (const auto& entry : fs::directory_iterator(path))
      if (entry.is_regular_file() && IsImageFile(entry.path())) images.push_back(entry.path().string());
    std::sort(images.begin(), images.end());
    if (images.empty())
      throw InputError(dir_or_list + ": directory holds no images (*.jpg *.png *.bmp *.tif *.pgm)");
    return images;
  }
  const fs::path base = path.parent_path();
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  if (ext == ".xml" || ext == ".yaml" || ext == ".yml") {
    try {
      cv::FileStorage store(dir_or_list, cv::FileStorage::READ);
      cv::FileNode seq = store.getFirstTopLevelNode();
      if (!seq.isSeq())
        throw InputError(dir_or_list + ": expected an OpenCV image list (a sequence of paths)");
      for (const cv::FileNode& n : seq) {
        if (!n.isString()) throw InputError(dir_or_list + ": image list entry is not a string");
        images.push_back(Resolve(base, n.string()));
      }
    } catch (const cv::Exception& e) {
      throw InputError(dir_or_list + ": cannot parse image list: " + e.err);
    }
  } else {
    std::istringstream in(internal::ReadWholeFile(dir_or_list));
    std::string line;
    while (std::getline(in, line)) {
      line = Trim(line);
      if (line.empty() || line[0] == '#') continue;
      images.push_back(Resolve(base, line));
    }
  }
  if (images.empty()) throw InputError(dir_or_list + ": image list is empty");
  return images;
}

CornerDetector ParseCornerDetector(const std::string& text) {
  if (text == "sb") return CornerDetector::kSectorBased;
  if (text == "classic") return CornerDetector::kClassic;
  throw InputError("--corner-detector: expected sb or classic, got '" + text + "'");
}

bool FindChessboard(const cv::Mat& grey, cv::Size board, CornerDetector detector,
                    std::vector<cv::Point2f>* corners) {
  corners->clear();
  // The sector-based detector localises corners without a subpixel pass.
  if (detector == CornerDetector::kSectorBased &&
      cv::findChessboardCornersSB(grey, board, *corners,
                                  cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_ACCURACY) &&
      corners->size() == static_cast<size_t>(board.area()))
    return true;
  corners->clear();
  if (!cv::findChessboardCorners(
          grey, board, *corners,
          cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK))
    return false;
  // 11x11 half-window, as OpenCV's calibration sample (and the reference) uses.
  cv::cornerSubPix(grey, *corners, cv::Size(11, 11), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 30, 1e-4));
  return corners->size() == static_cast<size_t>(board.area());
}

CalibrationResult CalibrateCamera(const std::vector<std::string>& image_paths,
                                  const CalibrationOptions& options, std::ostream* log) {
  CheckOptions(options);
  if (image_paths.empty()) throw InputError("calibrate-camera: no images");
  CalibrationResult result;
  cv::Size image_size;
  std::vector<std::vector<cv::Point3f>> object_points;
  const std::vector<cv::Point3f> board_points = BoardPoints(options.board, options.square_m);
  for (size_t i = 0; i < image_paths.size(); ++i) {
    const std::string& file = image_paths[i];
    const cv::Mat grey = cv::imread(file, cv::IMREAD_GRAYSCALE);
    if (grey.empty()) throw InputError(file + ": cannot read image");
    if (image_size.area() == 0) {
      image_size = grey.size();
    } else if (grey.size() != image_size) {
      throw InputError(file + ": image is " + std::to_string(grey.cols) + "x" +
                       std::to_string(grey.rows) + ", the first was " +
                       std::to_string(image_size.width) + "x" + std::to_string(image_size.height));
    }
    std::vector<cv::Point2f> corners;
    const bool found = FindChessboard(grey, options.board, options.detector, &corners);
    if (found) {
      result.used_images.push_back(file);
      result.corners.push_back(corners);
      object_points.push_back(board_points);
      if (log) *log << "[" << i + 1 << "/" << image_paths.size() << "] " << file << ": board found\n";
    } else {
      result.skipped_images.push_back(file);
      if (log)
        *log << "[" << i + 1 << "/" << image_paths.size() << "] warning: " << file << ": no "
             << options.board.width << "x" << options.board.height << " board found, skipped\n";
    }
  }
  if (result.used_images.size() < 3) {
    std::string msg = "calibrate-camera: a " + BoardText(options.board) + " board was found in " +
                      std::to_string(result.used_images.size()) + " of " +
                      std::to_string(image_paths.size()) +
                      " images; at least 3 are needed. --board counts the inner corners (where "
                      "four squares meet) per row x per column: a board of 10x7 squares has 9x6 "
                      "inner corners";
    // Squares counted instead of inner corners: one less per side finds the board.
    const cv::Size smaller(options.board.width - 1, options.board.height - 1);
    if (smaller.width >= 2 && smaller.height >= 2 && !result.skipped_images.empty()) {
      const cv::Mat grey = cv::imread(result.skipped_images.front(), cv::IMREAD_GRAYSCALE);
      std::vector<cv::Point2f> corners;
      if (!grey.empty() && FindChessboard(grey, smaller, options.detector, &corners)) {
        msg += "; a " + BoardText(smaller) + " board is found in " +
               result.skipped_images.front() + ": try --board " + BoardText(smaller);
      }
    }
    throw InputError(msg);
  }

  int flags = 0;
  if (options.fix_aspect_ratio) flags |= cv::CALIB_FIX_ASPECT_RATIO;
  if (options.zero_tangent) flags |= cv::CALIB_ZERO_TANGENT_DIST;
  if (options.fix_k3) flags |= cv::CALIB_FIX_K3;
  result.flags = flags;
  // With CALIB_FIX_ASPECT_RATIO OpenCV keeps the fy/fx of the initial matrix: 1.
  cv::Mat K = cv::Mat::eye(3, 3, CV_64F);
  cv::Mat dist = cv::Mat::zeros(1, 5, CV_64F);
  std::vector<cv::Mat> rvecs, tvecs;
  cv::Mat sd_intrinsics, sd_extrinsics, per_view;
  result.rms_px = cv::calibrateCamera(
      object_points, result.corners, image_size, K, dist, rvecs, tvecs, sd_intrinsics,
      sd_extrinsics, per_view, flags,
      cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, DBL_EPSILON));
  // fx fy cx cy k1 k2 p1 p2 k3 of OpenCV's 18 (k4-k6, s1-s4, tauX, tauY: not estimated here).
  for (int i = 0; i < 9 && i < static_cast<int>(sd_intrinsics.total()); ++i) {
    result.sd_intrinsics.push_back(sd_intrinsics.at<double>(i));
  }
  if (log) *log << "calibrate-camera: " << result.used_images.size() << " views, RMS "
                << result.rms_px << " px\n";
  result.intrinsics.K = cv::Matx33d(K);
  result.intrinsics.dist = dist.reshape(1, 1).clone();
  result.intrinsics.width = image_size.width;
  result.intrinsics.height = image_size.height;
  for (size_t v = 0; v < rvecs.size(); ++v) {
    result.rvecs.emplace_back(rvecs[v]);
    result.tvecs.emplace_back(tvecs[v]);
    std::vector<cv::Point2f> projected;
    cv::projectPoints(object_points[v], rvecs[v], tvecs[v], K, dist, projected);
    double sq = 0.0;
    for (size_t k = 0; k < projected.size(); ++k) {
      const cv::Point2f d = projected[k] - result.corners[v][k];
      sq += d.dot(d);
    }
    result.per_view_rms_px.push_back(std::sqrt(sq / projected.size()));
  }
  return result;
}

namespace {

// fx fy cx cy k1 k2 p1 p2 k3, in the order of IntrinsicsNames() (0 for a missing coefficient).
std::vector<double> IntrinsicsValues(const CameraIntrinsics& intr) {
  const cv::Matx33d& K = intr.K;
  std::vector<double> values = {K(0, 0), K(1, 1), K(0, 2), K(1, 2)};
  for (size_t i = 0; i < 5; ++i) {
    values.push_back(intr.dist.total() > i ? intr.dist.at<double>(i) : 0.0);
  }
  return values;
}

}  // namespace

std::string FormatCalibrationSummary(const CalibrationResult& r, size_t images) {
  char line[256];
  std::snprintf(line, sizeof line,
                "calibrate-camera: %zu of %zu images used (%zu skipped), RMS reprojection error "
                "%.4f px\n",
                r.used_images.size(), images, r.skipped_images.size(), r.rms_px);
  std::string s = line;
  const std::vector<double> values = IntrinsicsValues(r.intrinsics);
  s += "  intrinsics +- 1 sd (OpenCV stdDeviationsIntrinsics; 0: fixed by a flag):\n";
  for (int i = 0; i < 9; ++i) {
    const double sd = i < static_cast<int>(r.sd_intrinsics.size()) ? r.sd_intrinsics[i] : NAN;
    if (i < 4) {
      std::snprintf(line, sizeof line, "    %-2s %10.3f +- %.3f px\n", IntrinsicsNames()[i].c_str(),
                    values[i], sd);
    } else {
      std::snprintf(line, sizeof line, "    %-2s %10.5f +- %.5f\n", IntrinsicsNames()[i].c_str(),
                    values[i], sd);
    }
    s += line;
  }
  s.pop_back();
  return s;
}

namespace {

void WriteIntrinsicsKeys(cv::FileStorage& store, const CameraIntrinsics& intr) {
  store << "image_width" << intr.width;
  store << "image_height" << intr.height;
  store << "camera_matrix" << cv::Mat(intr.K);
  store << "distortion_coefficients" << intr.dist;
}

}  // namespace

std::string CameraYamlText(const CalibrationResult& result, const CalibrationOptions& options) {
  cv::FileStorage store(".yaml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY);
  const std::time_t now = std::time(nullptr);
  char stamp[64];
  std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  store << "calibration_time" << stamp;
  store << "nr_of_frames" << static_cast<int>(result.used_images.size());
  WriteIntrinsicsKeys(store, result.intrinsics);
  store << "board_width" << options.board.width;
  store << "board_height" << options.board.height;
  store << "square_size" << options.square_m;
  store << "flags" << result.flags;
  store << "fix_aspect_ratio" << static_cast<int>(options.fix_aspect_ratio);
  store << "zero_tangent_dist" << static_cast<int>(options.zero_tangent);
  store << "fix_k3" << static_cast<int>(options.fix_k3);
  store << "corner_detector" << (options.detector == CornerDetector::kClassic ? "classic" : "sb");
  store << "avg_reprojection_error" << result.rms_px;
  if (!result.sd_intrinsics.empty()) {
    // OpenCV's stdDeviationsIntrinsics order; also as named scalars for a reader by key.
    store << "intrinsics_std_deviations" << cv::Mat(result.sd_intrinsics, true);
    store << "intrinsics_std_deviations_names" << "[";
    for (size_t i = 0; i < result.sd_intrinsics.size(); ++i) store << IntrinsicsNames()[i];
    store << "]";
  }
  store << "per_view_reprojection_errors" << cv::Mat(result.per_view_rms_px, true);
  store << "images" << result.used_images;
  store << "skipped_images" << "[";
  for (const std::string& s : result.skipped_images) store << s;
  store << "]";
  return store.releaseAndGetString();
}

std::string CameraYamlText(const CameraIntrinsics& intrinsics) {
  cv::FileStorage store(".yaml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY);
  WriteIntrinsicsKeys(store, intrinsics);
  return store.releaseAndGetString();
}

void WriteCameraYaml(const std::string& path, const CalibrationResult& result,
                     const CalibrationOptions& options) {
  internal::WriteFileAtomic(path, CameraYamlText(result, options));
}

void WriteCameraYaml(const std::string& path, const CameraIntrinsics& intrinsics) {
  internal::WriteFileAtomic(path, CameraYamlText(intrinsics));
}

nlohmann::json CalibrationOptionsJson(const CalibrationOptions& o) {
  return {{"board_width", o.board.width},
          {"board_height", o.board.height},
          {"square_m", o.square_m},
          {"corner_detector", o.detector == CornerDetector::kClassic ? "classic" : "sb"},
          {"fix_aspect_ratio", o.fix_aspect_ratio},
          {"zero_tangent", o.zero_tangent},
          {"fix_k3", o.fix_k3}};
}

nlohmann::json CalibrationSummaryJson(const CalibrationResult& r, size_t images) {
  nlohmann::json views = nlohmann::json::array();
  for (size_t v = 0; v < r.used_images.size() && v < r.per_view_rms_px.size(); ++v) {
    views.push_back({{"image", r.used_images[v]}, {"rms_px", r.per_view_rms_px[v]}});
  }
  const std::vector<double> values = IntrinsicsValues(r.intrinsics);
  nlohmann::json intrinsics = nlohmann::json::object();
  for (size_t i = 0; i < IntrinsicsNames().size(); ++i) {
    // sd null when OpenCV gave none (a JSON number cannot be NaN).
    const nlohmann::json sd = i < r.sd_intrinsics.size() && std::isfinite(r.sd_intrinsics[i])
                                  ? nlohmann::json(r.sd_intrinsics[i])
                                  : nlohmann::json();
    intrinsics[IntrinsicsNames()[i]] = {{"value", values[i]}, {"sd", sd}};
  }
  return {{"images", images},
          {"images_used", r.used_images.size()},
          {"images_skipped", r.skipped_images.size()},
          {"skipped_images", r.skipped_images},
          {"image_width", r.intrinsics.width},
          {"image_height", r.intrinsics.height},
          {"flags", r.flags},
          {"rms_reprojection_error_px", r.rms_px},
          {"per_view_reprojection_errors", views},
          {"intrinsics", intrinsics}};
}

}  // namespace ofsfuse::frontend
