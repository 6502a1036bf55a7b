// Camera intrinsics (DESIGN.md "Camera model"): pinhole + OpenCV distortion, stored in OpenCV
// FileStorage YAML (camera_matrix, distortion_coefficients, image_width, image_height) so that
// OpenCV's own tools read and write the same file.
#pragma once

#include <string>

#include <opencv2/core.hpp>

namespace ofsfuse::frontend {

struct CameraIntrinsics {
  cv::Matx33d K = cv::Matx33d::eye();  // [fx 0 cx; 0 fy cy; 0 0 1], pixels
  // OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]); 1xN CV_64F, N in
  // {4, 5, 8, 12, 14}. calibrate-camera writes N = 5.
  cv::Mat dist = cv::Mat::zeros(1, 5, CV_64F);
  int width = 0, height = 0;  // pixels
};

// Reads camera.yaml: YAML as OpenCV's FileStorage writes it ("%YAML:1.0" header, "!!opencv-matrix"
// maps of rows, cols, dt, data) or plain YAML, and JSON, all read with yaml-cpp (OpenCV 4.6's
// own YAML parser hangs on some malformed text, docs/reliability.md F7); XML (text starting
// with '<') with cv::FileStorage. Other keys are ignored. Throws InputError("PATH[:LINE]: ...")
// for a file that does not parse, a missing or duplicated key, a camera matrix that is not 3x3
// with fx, fy > 0 and last row (0 0 1), a distortion vector of another length, non-finite
// values or a non-positive image size. LINE is that of the key.
CameraIntrinsics ReadCameraYaml(const std::string& path);
// Parses the text of such a file; name is used in messages. The "%YAML:1.0" header is optional.
CameraIntrinsics ParseCameraYaml(const std::string& text, const std::string& name);

}  // namespace ofsfuse::frontend
