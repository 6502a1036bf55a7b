#include "frontend/camera_model.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <string>
#include <vector>

#include <opencv2/core/persistence.hpp>
#include <yaml-cpp/yaml.h>

#include "core/error.h"
#include "frontend/internal.h"

namespace ofsfuse::frontend {
namespace {

constexpr const char* kKeys = "camera_matrix, distortion_coefficients, image_width, image_height";

// A numeric matrix as read from the file, before the checks of what it must hold.
struct RawMatrix {
  int rows = 0, cols = 0;
  std::vector<double> data;  // row-major
};

// The four keys of the file, each with the line of its key (1-based; 0 = not known), from
// whichever reader parsed the text.
struct RawCamera {
  RawMatrix K, dist;
  int width = 0, height = 0;
  int line_K = 0, line_dist = 0, line_width = 0, line_height = 0;
};

std::string At(const std::string& name, int line) {
  return line > 0 ? name + ":" + std::to_string(line) + ": " : name + ": ";
}

// --- YAML (and JSON, a subset of YAML's flow style) with yaml-cpp -------------------------
// OpenCV 4.6's own YAML parser loops forever on some malformed text (tests/regression/
// camera_yaml/timeout-*), so it never sees YAML; yaml-cpp reads the same files: the
// "%YAML:1.0" header (not standard YAML) is blanked, "!!opencv-matrix" is an ordinary tag, an
// opencv-matrix is a map of rows, cols, dt and data.

int Line(const YAML::Node& n) { return n.Mark().line >= 0 ? n.Mark().line + 1 : 0; }

RawMatrix YamlMatrix(const YAML::Node& node, const std::string& where, const std::string& key,
                     const char* expected) {
  const std::string bad = where + "'" + key + "': expected " + expected;
  RawMatrix m;
  if (node.IsMap()) {
    // Our matrices have at most 14 entries; the size is checked against the data before
    // anything is allocated (a mangled size made OpenCV allocate 48 GB, F2).
    const YAML::Node rows = node["rows"], cols = node["cols"], data = node["data"];
    int r = 0, c = 0;
    if (rows && cols && rows.IsScalar() && cols.IsScalar()) {
      try {
        r = rows.as<int>();
        c = cols.as<int>();
      } catch (const YAML::Exception&) {
        r = c = 0;
      }
    }
    if (r < 1 || c < 1 || r > 16 || c > 16 || !data || !data.IsSequence() ||
        data.size() != static_cast<size_t>(r * c))
      throw InputError(bad + " (rows and cols 1..16, data with rows x cols numbers)");
    m.rows = r;
    m.cols = c;
    for (const YAML::Node& v : data) {
      if (!v.IsScalar()) throw InputError(bad + " (data must be numbers)");
      m.data.push_back(v.as<double>());
    }
  } else if (node.IsSequence()) {
    if (node.size() < 1 || node.size() > 16)
      throw InputError(bad + " (a list of 1..16 numbers)");
    for (const YAML::Node& v : node) {
      if (!v.IsScalar()) throw InputError(bad + " (a list of numbers)");
      m.data.push_back(v.as<double>());
    }
    m.rows = 1;
    m.cols = static_cast<int>(m.data.size());
  } else {
    throw InputError(bad);
  }
  return m;
}

int YamlPositiveInt(const YAML::Node& node, const std::string& where, const std::string& key) {
  int v = 0;
  if (node.IsScalar()) {
    try {
      v = node.as<int>();
    } catch (const YAML::Exception&) {
      v = 0;
    }
  }
  if (v <= 0) throw InputError(where + "'" + key + "': expected a positive integer (pixels)");
  return v;
}

RawCamera ParseYaml(std::string yaml, const std::string& name) {
  const size_t first = yaml.find_first_not_of(" \t\r\n");
  if (yaml.compare(first, 6, "%YAML:") == 0) {
    const size_t eol = yaml.find('\n', first);
    yaml.replace(first, (eol == std::string::npos ? yaml.size() : eol) - first, "");
  }
  YAML::Node root;
  try {
    root = YAML::Load(yaml);
  } catch (const YAML::Exception& e) {
    const std::string at = e.mark.line < 0 ? "" :
        ":" + std::to_string(e.mark.line + 1) + ":" + std::to_string(e.mark.column + 1);
    throw InputError(name + at + ": expected valid YAML (" + e.msg + ")");
  }
  if (!root.IsMap()) throw InputError(name + ": expected a map of " + kKeys);
  RawCamera cam;
  bool have_K = false, have_dist = false, have_w = false, have_h = false;
  try {
    for (const auto& kv : root) {
      if (!kv.first.IsScalar()) continue;
      const std::string key = kv.first.Scalar();
      const int line = Line(kv.first);
      const std::string where = At(name, line);
      bool* seen = key == "camera_matrix"             ? &have_K
                   : key == "distortion_coefficients" ? &have_dist
                   : key == "image_width"             ? &have_w
                   : key == "image_height"            ? &have_h
                                                      : nullptr;
      if (seen == nullptr) continue;  // calibrate-camera's other keys, OpenCV's extras
      if (*seen) throw InputError(where + "duplicate key '" + key + "'");
      *seen = true;
      if (key == "camera_matrix") {
        cam.K = YamlMatrix(kv.second, where, key, "a 3x3 opencv-matrix");
        cam.line_K = line;
      } else if (key == "distortion_coefficients") {
        cam.dist = YamlMatrix(kv.second, where, key, "4, 5, 8, 12 or 14 coefficients");
        cam.line_dist = line;
      } else if (key == "image_width") {
        cam.width = YamlPositiveInt(kv.second, where, key);
        cam.line_width = line;
      } else {
        cam.height = YamlPositiveInt(kv.second, where, key);
        cam.line_height = line;
      }
    }
  } catch (const YAML::Exception& e) {  // a number that does not convert
    throw InputError(At(name, e.mark.line >= 0 ? e.mark.line + 1 : 0) + "expected a number (" +
                     e.msg + ")");
  }
  if (!have_K) throw InputError(name + ": missing key 'camera_matrix' (expected a 3x3 opencv-matrix)");
  if (!have_dist)
    throw InputError(name + ": missing key 'distortion_coefficients' (expected 4, 5, 8, 12 or 14 "
                            "coefficients)");
  if (!have_w)
    throw InputError(name + ": missing key 'image_width' (expected a positive integer, pixels)");
  if (!have_h)
    throw InputError(name + ": missing key 'image_height' (expected a positive integer, pixels)");
  return cam;
}

// --- XML with OpenCV's FileStorage --------------------------------------------------------

// fs[key] asserts (cv::Exception) that every top-level node is a map.
cv::FileNode Top(const cv::FileStorage& fs, const std::string& name, const std::string& key) {
  try {
    return fs[key];
  } catch (const cv::Exception& e) {
    throw InputError(name + ": expected a map of " + kKeys + " (" + e.err + ")");
  }
}

RawMatrix XmlMatrix(const cv::FileStorage& fs, const std::string& text, const std::string& name,
                    const std::string& key, const char* expected, int* line) {
  const cv::FileNode node = Top(fs, name, key);
  if (node.empty())
    throw InputError(name + ": missing key '" + key + "' (expected " + expected + ")");
  *line = internal::LineOfKey(text, key);
  const std::string where = At(name, *line);
  cv::Mat m;
  try {
    if (node.isMap()) {
      // OpenCV allocates rows x cols before it reads the data (F2): check the size first.
      const cv::FileNode rows = node["rows"], cols = node["cols"], data = node["data"];
      if (!rows.isInt() || !cols.isInt() || static_cast<int>(rows) < 1 ||
          static_cast<int>(cols) < 1 || static_cast<int>(rows) > 16 ||
          static_cast<int>(cols) > 16 || !data.isSeq() ||
          data.size() != static_cast<size_t>(static_cast<int>(rows) * static_cast<int>(cols)))
        throw InputError(where + "'" + key + "': expected " + expected +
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
    throw InputError(where + "'" + key + "': expected " + expected + " (" + e.err + ")");
  } catch (const std::exception& e) {
    throw InputError(where + "'" + key + "': expected " + expected + " (" + e.what() + ")");
  }
  if (m.empty() || m.channels() != 1 || m.total() > 256)
    throw InputError(where + "'" + key + "': expected " + expected);
  m.convertTo(m, CV_64F);
  RawMatrix out;
  out.rows = m.rows;
  out.cols = m.cols;
  for (int r = 0; r < m.rows; ++r)
    for (int c = 0; c < m.cols; ++c) out.data.push_back(m.at<double>(r, c));
  return out;
}

int XmlPositiveInt(const cv::FileStorage& fs, const std::string& text, const std::string& name,
                   const std::string& key, int* line) {
  const cv::FileNode node = Top(fs, name, key);
  if (node.empty())
    throw InputError(name + ": missing key '" + key + "' (expected a positive integer, pixels)");
  *line = internal::LineOfKey(text, key);
  if (!node.isInt() || static_cast<int>(node) <= 0)
    throw InputError(At(name, *line) + "'" + key + "': expected a positive integer (pixels)");
  return static_cast<int>(node);
}

RawCamera ParseXml(const std::string& text, const std::string& name) {
  // OpenCV 4.6's XML parser dereferences null on some truncated files ("<?xml ve=": SIGSEGV,
  // found by fuzzing, tests/regression/camera_yaml/): an unclosed declaration or a missing
  // <opencv_storage> element is refused before it sees the text.
  const size_t decl = text.find("<?");
  if (decl != std::string::npos && text.find("?>", decl) == std::string::npos) {
    throw InputError(name + ": not an OpenCV FileStorage XML file (unclosed '<?' declaration)");
  }
  const size_t open_tag = text.find("<opencv_storage>");
  if (open_tag == std::string::npos ||
      text.find("</opencv_storage>", open_tag) == std::string::npos) {
    throw InputError(name +
                     ": not an OpenCV FileStorage XML file (no <opencv_storage> ... "
                     "</opencv_storage>)");
  }
  cv::FileStorage fs;
  try {
    if (!fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY | cv::FileStorage::FORMAT_XML))
      throw InputError(name + ": not an OpenCV FileStorage XML file");
  } catch (const InputError&) {
    throw;
  } catch (const cv::Exception& e) {
    throw InputError(name + ": cannot parse: " + e.err);
  } catch (const std::exception& e) {  // OpenCV lets std::length_error out on some strings
    throw InputError(name + ": cannot parse: " + e.what());
  }
  RawCamera cam;
  cam.K = XmlMatrix(fs, text, name, "camera_matrix", "a 3x3 opencv-matrix", &cam.line_K);
  cam.dist = XmlMatrix(fs, text, name, "distortion_coefficients", "4, 5, 8, 12 or 14 coefficients",
                       &cam.line_dist);
  cam.width = XmlPositiveInt(fs, text, name, "image_width", &cam.line_width);
  cam.height = XmlPositiveInt(fs, text, name, "image_height", &cam.line_height);
  return cam;
}

}  // namespace

CameraIntrinsics ParseCameraYaml(const std::string& text, const std::string& name) {
  const size_t first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) throw InputError(name + ": empty file");
  // A camera file is text; OpenCV's parsers read C strings (a NUL byte inside the text crashed
  // its XML parser, F5).
  const size_t nul = text.find('\0');
  if (nul != std::string::npos) {
    const size_t line = 1 + std::count(text.begin(), text.begin() + nul, '\n');
    throw InputError(name + ":" + std::to_string(line) + ": expected text, found a NUL byte");
  }
  const RawCamera raw = text[first] == '<' ? ParseXml(text, name) : ParseYaml(text, name);

  for (const RawMatrix* m : {&raw.K, &raw.dist})
    for (double v : m->data)
      if (!std::isfinite(v))
        throw InputError(At(name, m == &raw.K ? raw.line_K : raw.line_dist) + "'" +
                         (m == &raw.K ? "camera_matrix" : "distortion_coefficients") +
                         "': non-finite entry");
  CameraIntrinsics intr;
  const std::string at_K = At(name, raw.line_K);
  if (raw.K.rows != 3 || raw.K.cols != 3)
    throw InputError(at_K + "'camera_matrix': expected 3x3, got " + std::to_string(raw.K.rows) +
                     "x" + std::to_string(raw.K.cols));
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) intr.K(r, c) = raw.K.data[r * 3 + c];
  if (!(intr.K(0, 0) > 0.0) || !(intr.K(1, 1) > 0.0) || intr.K(1, 0) != 0.0 ||
      intr.K(2, 0) != 0.0 || intr.K(2, 1) != 0.0 || intr.K(2, 2) != 1.0)
    throw InputError(at_K + "'camera_matrix': expected [fx s cx; 0 fy cy; 0 0 1] with fx, fy > 0");
  const int n = static_cast<int>(raw.dist.data.size());
  if ((raw.dist.rows != 1 && raw.dist.cols != 1) ||
      (n != 4 && n != 5 && n != 8 && n != 12 && n != 14))
    throw InputError(At(name, raw.line_dist) +
                     "'distortion_coefficients': expected 4, 5, 8, 12 or 14 coefficients, got " +
                     std::to_string(raw.dist.rows) + "x" + std::to_string(raw.dist.cols));
  intr.dist = cv::Mat(1, n, CV_64F);
  for (int k = 0; k < n; ++k) intr.dist.at<double>(0, k) = raw.dist.data[k];
  intr.width = raw.width;
  intr.height = raw.height;
  return intr;
}

CameraIntrinsics ReadCameraYaml(const std::string& path) {
  return ParseCameraYaml(internal::ReadWholeFile(path), path);
}

}  // namespace ofsfuse::frontend
