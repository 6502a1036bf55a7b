#include "frontend/camera_model.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <string>

#include <opencv2/core/persistence.hpp>
#include <yaml-cpp/yaml.h>

#include "core/error.h"
#include "frontend/internal.h"

namespace ofsfuse::frontend {
namespace {

// "NAME:LINE: " when the key's line is known, else "NAME: ".
std::string Where(const std::string& text, const std::string& name, const std::string& key) {
  const int line = internal::LineOfKey(text, key);
  return line > 0 ? name + ":" + std::to_string(line) + ": " : name + ": ";
}

// fs[key] asserts (cv::Exception) that every top-level node is a map: a file whose root is a
// sequence or a scalar is bad input, not an internal error.
cv::FileNode Top(const cv::FileStorage& fs, const std::string& name, const std::string& key) {
  try {
    return fs[key];
  } catch (const cv::Exception& e) {
    throw InputError(name + ": expected a map of camera_matrix, distortion_coefficients, " +
                     "image_width, image_height (" + e.err + ")");
  }
}

cv::Mat ReadMatrix(const cv::FileStorage& fs, const std::string& text, const std::string& name,
                   const std::string& key, const char* expected) {
  const cv::FileNode node = Top(fs, name, key);
  if (node.empty())
    throw InputError(name + ": missing key '" + key + "' (expected " + expected + ")");
  cv::Mat m;
  try {
    if (node.isMap()) {
      // OpenCV allocates rows x cols before it reads the data: a bad size in a small file would
      // allocate (and the checks below touch) gigabytes. Our matrices have at most 14 entries.
      const cv::FileNode rows = node["rows"], cols = node["cols"], data = node["data"];
      if (!rows.isInt() || !cols.isInt() || static_cast<int>(rows) < 1 ||
          static_cast<int>(cols) < 1 || static_cast<int>(rows) > 16 ||
          static_cast<int>(cols) > 16 || !data.isSeq() ||
          data.size() != static_cast<size_t>(static_cast<int>(rows) * static_cast<int>(cols)))
        throw InputError(Where(text, name, key) + "'" + key + "': expected " + expected +
                         " (rows and cols 1..16, data with rows x cols numbers)");
      node >> m;  // an opencv-matrix
    } else if (node.isSeq()) {
      std::vector<double> v;
      node >> v;
      m = cv::Mat(v, true).reshape(1, 1);
    }
  } catch (const InputError&) {
    throw;
  } catch (const cv::Exception& e) {
    throw InputError(Where(text, name, key) + "'" + key + "': expected " + expected + " (" +
                     e.err + ")");
  } catch (const std::exception& e) {
    throw InputError(Where(text, name, key) + "'" + key + "': expected " + expected + " (" +
                     e.what() + ")");
  }
  if (m.empty() || m.channels() != 1)
    throw InputError(Where(text, name, key) + "'" + key + "': expected " + expected);
  m.convertTo(m, CV_64F);
  for (int r = 0; r < m.rows; ++r)
    for (int c = 0; c < m.cols; ++c)
      if (!std::isfinite(m.at<double>(r, c)))
        throw InputError(Where(text, name, key) + "'" + key + "': non-finite entry");
  return m;
}

int ReadPositiveInt(const cv::FileStorage& fs, const std::string& text, const std::string& name,
                    const std::string& key) {
  const cv::FileNode node = Top(fs, name, key);
  if (node.empty())
    throw InputError(name + ": missing key '" + key + "' (expected a positive integer, pixels)");
  if (!node.isInt() || static_cast<int>(node) <= 0)
    throw InputError(Where(text, name, key) + "'" + key +
                     "': expected a positive integer (pixels)");
  return static_cast<int>(node);
}

}  // namespace

CameraIntrinsics ParseCameraYaml(const std::string& text, const std::string& name) {
  cv::FileStorage fs;
  try {
    std::string body = text;
    // OpenCV's YAML reader wants its "%YAML:1.0" header; accept a plain YAML file as well.
    const size_t first = body.find_first_not_of(" \t\r\n");
    if (first == std::string::npos) throw InputError(name + ": empty file");
    // OpenCV's parsers read C strings: a NUL byte inside the text crashed its XML parser (null
    // pointer read in FileStorage::open). A camera file is text, so refuse it first.
    const size_t nul = body.find('\0');
    if (nul != std::string::npos) {
      const size_t line = 1 + std::count(body.begin(), body.begin() + nul, '\n');
      throw InputError(name + ":" + std::to_string(line) + ": expected text, found a NUL byte");
    }
    if (body[first] != '<' && body[first] != '{') {
      // OpenCV 4.6's YAML parser loops forever on some malformed text (a 66-byte example is in
      // tests/regression/camera_yaml/). Only text that yaml-cpp accepts as YAML is handed to it;
      // its "%YAML:1.0" directive line is not standard YAML and is blanked for yaml-cpp.
      std::string yaml = body;
      if (yaml.compare(first, 6, "%YAML:") == 0) {
        const size_t eol = yaml.find('\n', first);
        yaml.replace(first, (eol == std::string::npos ? yaml.size() : eol) - first, "");
      }
      try {
        YAML::Load(yaml);
      } catch (const YAML::Exception& e) {
        const std::string at = e.mark.line < 0 ? "" :
            ":" + std::to_string(e.mark.line + 1) + ":" + std::to_string(e.mark.column + 1);
        throw InputError(name + at + ": expected valid YAML (" + e.msg + ")");
      }
      if (body.compare(first, 5, "%YAML") != 0) body = "%YAML:1.0\n" + body;
    }
    if (!fs.open(body, cv::FileStorage::READ | cv::FileStorage::MEMORY))
      throw InputError(name + ": not an OpenCV FileStorage file (YAML, XML or JSON)");
  } catch (const InputError&) {
    throw;
  } catch (const cv::Exception& e) {
    throw InputError(name + ": cannot parse: " + e.err);
  } catch (const std::exception& e) {
    // OpenCV's parser lets std::length_error out on some malformed strings.
    throw InputError(name + ": cannot parse: " + e.what());
  }
  CameraIntrinsics intr;
  const cv::Mat K = ReadMatrix(fs, text, name, "camera_matrix", "a 3x3 opencv-matrix");
  if (K.rows != 3 || K.cols != 3)
    throw InputError(Where(text, name, "camera_matrix") + "'camera_matrix': expected 3x3, got " +
                     std::to_string(K.rows) + "x" + std::to_string(K.cols));
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) intr.K(r, c) = K.at<double>(r, c);
  if (!(intr.K(0, 0) > 0.0) || !(intr.K(1, 1) > 0.0) || intr.K(1, 0) != 0.0 ||
      intr.K(2, 0) != 0.0 || intr.K(2, 1) != 0.0 || intr.K(2, 2) != 1.0)
    throw InputError(Where(text, name, "camera_matrix") +
                     "'camera_matrix': expected [fx s cx; 0 fy cy; 0 0 1] with fx, fy > 0");
  const cv::Mat d =
      ReadMatrix(fs, text, name, "distortion_coefficients", "4, 5, 8, 12 or 14 coefficients");
  const int n = static_cast<int>(d.total());
  if ((d.rows != 1 && d.cols != 1) || (n != 4 && n != 5 && n != 8 && n != 12 && n != 14))
    throw InputError(Where(text, name, "distortion_coefficients") +
                     "'distortion_coefficients': expected 4, 5, 8, 12 or 14 coefficients, got " +
                     std::to_string(d.rows) + "x" + std::to_string(d.cols));
  intr.dist = d.reshape(1, 1).clone();
  intr.width = ReadPositiveInt(fs, text, name, "image_width");
  intr.height = ReadPositiveInt(fs, text, name, "image_height");
  return intr;
}

CameraIntrinsics ReadCameraYaml(const std::string& path) {
  return ParseCameraYaml(internal::ReadWholeFile(path), path);
}

}  // namespace ofsfuse::frontend
