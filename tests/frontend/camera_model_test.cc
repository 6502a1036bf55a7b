// frontend/camera_model.h: camera.yaml as OpenCV writes it, read with yaml-cpp (YAML, JSON) or
// cv::FileStorage (XML). Regression F7 (docs/reliability.md): OpenCV 4.6's YAML parser hung.
#include "frontend/camera_model.h"

#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core/persistence.hpp>

#include "core/error.h"

namespace ofsfuse::frontend {
namespace {

std::string Error(const std::string& text) {
  try {
    ParseCameraYaml(text, "c.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

CameraIntrinsics Sample() {
  CameraIntrinsics c;
  c.K = cv::Matx33d(912.25, 0.5, 641.125, 0, 910.75, 359.875, 0, 0, 1);
  c.dist = (cv::Mat_<double>(1, 5) << -0.21, 0.043, 1.5e-3, -2.25e-4, 1.0 / 3.0);
  c.width = 1280;
  c.height = 720;
  return c;
}

// Written by OpenCV's own FileStorage in the given format ("%YAML:1.0", !!opencv-matrix, ...).
std::string WrittenByOpenCv(const CameraIntrinsics& c, const char* ext) {
  cv::FileStorage store(ext, cv::FileStorage::WRITE | cv::FileStorage::MEMORY);
  store << "calibration_time" << "2026-12-12T10:00:00Z";
  store << "image_width" << c.width << "image_height" << c.height;
  store << "camera_matrix" << cv::Mat(c.K) << "distortion_coefficients" << c.dist;
  store << "images" << std::vector<std::string>{"a.png", "b.png"};
  store << "per_view_reprojection_errors" << cv::Mat(std::vector<float>{0.25f, 0.5f}, true);
  return store.releaseAndGetString();
}

void ExpectSame(const CameraIntrinsics& a, const CameraIntrinsics& b) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(a.K(r, c), b.K(r, c)) << r << "," << c;
  ASSERT_EQ(a.dist.cols, b.dist.cols);
  ASSERT_EQ(b.dist.rows, 1);
  for (int k = 0; k < a.dist.cols; ++k) EXPECT_EQ(a.dist.at<double>(0, k), b.dist.at<double>(0, k));
  EXPECT_EQ(a.width, b.width);
  EXPECT_EQ(a.height, b.height);
}

TEST(CameraModel, ReadsWhatOpenCvWritesInEveryFormatBitForBit) {
  const CameraIntrinsics c = Sample();
  for (const char* ext : {".yaml", ".json", ".xml"}) {
    SCOPED_TRACE(ext);
    const std::string text = WrittenByOpenCv(c, ext);
    if (std::string(ext) == ".yaml") {
      ASSERT_EQ(text.rfind("%YAML:1.0", 0), 0u);
      ASSERT_NE(text.find("!!opencv-matrix"), std::string::npos);
    }
    ExpectSame(c, ParseCameraYaml(text, "c"));
  }
}

TEST(CameraModel, AcceptsPlainYamlAndBothHeaderSpellings) {
  const std::string body =
      "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
      "  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_coefficients: [0.1, 0, 0, 0]\n";
  for (const std::string head : {"", "%YAML:1.0\n", "%YAML:1.0\n---\n", "%YAML 1.0\n---\n"}) {
    SCOPED_TRACE(head);
    const CameraIntrinsics c = ParseCameraYaml(head + body, "c");
    EXPECT_EQ(c.K(0, 2), 320.0);
    EXPECT_EQ(c.dist.cols, 4);
    EXPECT_EQ(c.dist.at<double>(0, 0), 0.1);
  }
}

TEST(CameraModel, ErrorsNameTheKeysLine) {
  const std::string good =
      "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
      "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n"
      "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
      "   data: [ 0., 0., 0., 0., .nan ]\n";
  EXPECT_NE(Error(good).find("c.yaml:10: 'distortion_coefficients': non-finite"), std::string::npos)
      << Error(good);
  EXPECT_NE(Error(good + "image_width: 3\n").find("c.yaml:15: duplicate key 'image_width'"),
            std::string::npos);
  std::string t = good;
  EXPECT_NE(Error(t.replace(t.find("500., 0., 320."), 4, "abc.")).find("c.yaml:9:"),
            std::string::npos)
      << Error(t);  // the line of the bad number
  t = good;
  EXPECT_NE(Error(t.replace(t.find("rows: 3"), 7, "rows: 2")).find("c.yaml:5: 'camera_matrix'"),
            std::string::npos);
}

// F7, tests/regression/camera_yaml/timeout-d5a2...: 38 bytes (a "%%YULL0" directive, a
// "---camera_mar..." line) on which OpenCV 4.6's FileStorage YAML parser never returned. yaml-cpp
// reads it as a scalar document: an InputError, at once.
TEST(CameraModel, F7InputThatHungOpenCvIsAnInputError) {
  std::ifstream in(OFSFUSE_SOURCE_DIR
                   "/tests/regression/camera_yaml/timeout-d5a2b6976852c1b64c8132e559780545474493dd",
                   std::ios::binary);
  ASSERT_TRUE(in);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_EQ(text.size(), 38u);
  EXPECT_NE(Error(text).find("c.yaml"), std::string::npos);
  EXPECT_EQ(Error(text).find("<no InputError>"), std::string::npos);
}

}  // namespace
}  // namespace ofsfuse::frontend
