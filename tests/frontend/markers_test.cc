#include "frontend/markers.h"

#include <cmath>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/error.h"
#include "frontend/camera_model.h"

namespace ofsfuse::frontend {
namespace {
using ::testing::HasSubstr;

const char* const kGood =
    "family: tag36h11\n"
    "tags:\n"
    "  - id: 0\n"
    "    size: 0.08\n"
    "    frame: body\n"
    "    pose: [0.0, 0.1, 0.05, 0.0]\n"
    "  - id: 5\n"
    "    size: 0.1\n"
    "    frame: ground\n"
    "    pose: [-0.5, 0.3, 0, 1.5707963267948966]\n";

TEST(MarkersYaml, ParsesAndRoundTrips) {
  const MarkerMap m = ParseMarkersYaml(kGood, "m.yaml");
  EXPECT_EQ(m.family, "tag36h11");
  ASSERT_EQ(m.tags.size(), 2u);
  EXPECT_EQ(m.tags[1].id, 5);
  EXPECT_EQ(m.tags[1].frame, MarkerFrame::kGround);
  EXPECT_DOUBLE_EQ(m.tags[1].size_m, 0.1);
  EXPECT_DOUBLE_EQ(m.tags[1].position.x(), -0.5);
  EXPECT_EQ(m.Find(0), &m.tags[0]);
  EXPECT_EQ(m.Find(1), nullptr);
  const MarkerMap back = ParseMarkersYaml(FormatMarkersYaml(m), "back.yaml");
  ASSERT_EQ(back.tags.size(), 2u);
  EXPECT_EQ(back.tags[1].yaw_rad, m.tags[1].yaw_rad);
  EXPECT_EQ(back.tags[0].position, m.tags[0].position);
}

// Corner k of a yaw = pi/2 ground tag: tag frame (-s/2, -s/2) -> rotated by +90 deg.
TEST(MarkersYaml, CornersFollowLibapriltagOrder) {
  const MarkerMap m = ParseMarkersYaml(kGood, "m.yaml");
  const auto c = MarkerCorners(m.tags[1]);  // centre (-0.5, 0.3), s = 0.1, yaw 90 deg
  EXPECT_NEAR(c[0].x(), -0.5 + 0.05, 1e-12);  // (-h, -h) -> (h, -h)
  EXPECT_NEAR(c[0].y(), 0.3 - 0.05, 1e-12);
  EXPECT_NEAR(c[2].x(), -0.5 - 0.05, 1e-12);  // (h, h) -> (-h, h)
  EXPECT_NEAR(c[2].y(), 0.3 + 0.05, 1e-12);
  const auto b = MarkerCorners(m.tags[0]);
  EXPECT_NEAR(b[1].x(), 0.04, 1e-12);  // (h, -h)
  EXPECT_NEAR(b[1].y(), 0.06, 1e-12);
  EXPECT_NEAR(b[1].z(), 0.05, 1e-12);
}

void ExpectError(const std::string& text, const std::string& fragment) {
  try {
    ParseMarkersYaml(text, "m.yaml");
    ADD_FAILURE() << "no error for:\n" << text;
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos)
        << "message '" << e.what() << "' lacks '" << fragment << "'";
  }
}

std::string Replace(std::string s, const std::string& from, const std::string& to) {
  s.replace(s.find(from), from.size(), to);
  return s;
}

TEST(MarkersYaml, RejectsBadInputWithLineAndColumn) {
  const std::string good = kGood;
  ExpectError(Replace(good, "    frame: ground", "    frame: ground\n    colour: red"),
              "m.yaml:10:5: unknown key 'colour'");
  ExpectError(Replace(good, "family: tag36h11", "family: tag36h11\nscale: 2"),
              "m.yaml:2:1: unknown key 'scale'");
  ExpectError(Replace(good, "id: 5", "id: 0"), "m.yaml:7:9: duplicate tag id 0 (first at line 3)");
  // tag36h11 has 587 codes (0..586): an id beyond can never be detected (issue 17).
  ExpectError(Replace(good, "id: 5", "id: 587"),
              "m.yaml:7:9: 'id': expected an id of family tag36h11 (0..586), got 587");
  ExpectError(Replace(good, "frame: ground", "frame: table"),
              "m.yaml:9:12: 'frame': expected body or ground, got 'table'");
  ExpectError(Replace(good, "size: 0.1", "size: 0"), "m.yaml:8:11: 'size': expected > 0 m");
  ExpectError(Replace(good, "size: 0.1", "size: -0.1"), "m.yaml:8:11: 'size': expected > 0 m");
  ExpectError(Replace(good, "size: 0.08", "size: abc"), "m.yaml:4:11: 'size': expected a finite");
  ExpectError(Replace(good, "[0.0, 0.1, 0.05, 0.0]", "[0.0, 0.1, 0.05]"),
              "m.yaml:6:11: 'pose': expected [x, y, z, yaw]");
  ExpectError(Replace(good, "[0.0, 0.1, 0.05, 0.0]", "[0.0, .nan, 0.05, 0.0]"), "m.yaml:6:");
  ExpectError(Replace(good, "id: 5", "id: 1.5"), "m.yaml:7:9: 'id': expected a non-negative");
  ExpectError(Replace(good, "id: 5", "id: -1"), "m.yaml:7:9: 'id'");
  ExpectError(Replace(good, "    size: 0.1\n", ""), "m.yaml:7:5: tag is missing 'size'");
  ExpectError(Replace(good, "tag36h11", "tag37h11"), "m.yaml:1:9: unknown tag family 'tag37h11'");
  ExpectError(Replace(good, "    size: 0.1\n", "    size: 0.1\n    size: 0.2\n"),
              "m.yaml:9:5: duplicate key 'size'");
  ExpectError("family: tag36h11\ntags: []\n", "m.yaml:2:7: 'tags': expected a non-empty list");
  ExpectError("family: tag36h11\ntags:\n  - id: [1\n", "m.yaml:");
  ExpectError("family: tag36h11\n", "missing 'tags'");
  EXPECT_THROW(ReadMarkersYaml("/nonexistent/markers.yaml"), InputError);
}

// Regression (fuzz/camera_yaml_fuzz.cc, tests/regression/camera_yaml/; here because the brief
// keeps fuzz regressions of frontend/ in this file): OpenCV allocates an opencv-matrix's
// rows x cols before it reads its data, so a mangled size in a 100-byte camera.yaml allocated
// 48 GB (ASan: out of memory). The size is now checked against the data first.
std::string CameraYamlError(const std::string& text) {
  try {
    ParseCameraYaml(text, "c.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

TEST(CameraYaml, MatrixSizeIsCheckedBeforeOpenCvAllocatesIt) {
  const std::string head = "%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows: 3\n";
  const std::string tail = "   dt: d\n   data: [ 1, 2 ]\n";
  // The fuzzer's input: a byte 0xa2 after "cols:".
  EXPECT_NE(CameraYamlError(head + "   cols:\xa2 3\n" + tail).find("c.yaml"), std::string::npos);
  // Without the check this read a 3 x 100000 matrix and complained that it is not 3x3.
  EXPECT_NE(CameraYamlError(head + "   cols: 100000\n" + tail).find("rows and cols 1..16"),
            std::string::npos);
  EXPECT_NE(CameraYamlError(head + "   cols: 3\n" + tail).find("c.yaml:2: 'camera_matrix'"),
            std::string::npos);  // 9 entries announced, 2 given
}

// Regression (tests/regression/camera_yaml/): a file whose top level is a sequence made
// FileStorage::operator[] throw cv::Exception (an assertion) out of ParseCameraYaml.
TEST(CameraYaml, TopLevelThatIsNotAMapIsAnInputError) {
  EXPECT_NE(CameraYamlError("%YAML:1.0\n- 1\n- 2\n").find("c.yaml: expected a map"),
            std::string::npos);
  EXPECT_NE(CameraYamlError("%YAML:1.0\n---\nimage_width: 1\n---\n- 1\n").find("c.yaml:"),
            std::string::npos);
}

// Regression (tests/regression/camera_yaml/crash-c010...): OpenCV's YAML parser threw
// std::length_error (not cv::Exception) out of ParseCameraYaml on a tag of 0xff bytes.
TEST(CameraYaml, ParserLengthErrorIsAnInputError) {
  const std::string text = "%YAML:1.0\ncamera_matrix: !!o" + std::string(117, '\xff') +
                           "pcv-matrix\n   rows: 3\n   : 3\n   cols: 3\n   dt: d\n"
                           "   data: \xa3 1, 2 ]\n";
  EXPECT_NE(CameraYamlError(text).find("c.yaml:"), std::string::npos);
}

// Regression (tests/regression/camera_yaml/crash-3593...): NUL bytes inside an XML file made
// OpenCV's parser read a null pointer (SEGV). Text with a NUL byte is refused before OpenCV.
TEST(CameraYaml, NulByteIsRefusedBeforeOpenCvParsesTheText) {
  const std::string text("<?xml version=\"1.0\"?>\n<opencv_storage>\n<a>\0</a>\n", 48);
  EXPECT_NE(CameraYamlError(text).find("c.yaml:3: expected text, found a NUL byte"),
            std::string::npos);
}

// Regression (tests/regression/camera_yaml/timeout-2023...): OpenCV's YAML parser never
// returned on this 66-byte text. YAML that yaml-cpp rejects no longer reaches OpenCV.
TEST(CameraYaml, MalformedYamlIsRejectedBeforeOpenCvParsesIt) {
  const std::string text =
      "%YAML:1.0\n---camera_matrecvv-a: [ 1, 2 ]\n 1, -a: [ 1, 2 ]\n 1, 2 ]\n";
  EXPECT_NE(CameraYamlError(text).find("expected valid YAML"), std::string::npos);
}


// Several robots: body tags per robot under `robots`, ground tags in `tags`; round trip exact;
// malformed maps name line and column.
constexpr const char* kRobotsYaml =
    "family: tag36h11\n"
    "tags:\n"
    "  - {id: 0, size: 0.08, frame: ground, pose: [0.5, 0.3, 0, 0]}\n"
    "robots:\n"
    "  r0:\n"
    "    tags:\n"
    "      - {id: 10, size: 0.05, frame: body, pose: [0, 0, 0.05, 0]}\n"
    "  r1:\n"
    "    tags:\n"
    "      - {id: 11, size: 0.05, frame: body, pose: [0.1, 0, 0.05, 0.5]}\n"
    "      - {id: 12, size: 0.05, frame: body, pose: [-0.1, 0, 0.05, 0]}\n";

std::string MarkersError(const std::string& text) {
  try {
    ParseMarkersYaml(text, "m.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  return "<no InputError>";
}

TEST(MarkersYaml, RobotsFormParsesAndRoundTrips) {
  const MarkerMap m = ParseMarkersYaml(kRobotsYaml, "m.yaml");
  ASSERT_EQ(m.robots, (std::vector<std::string>{"r0", "r1"}));
  ASSERT_EQ(m.tags.size(), 4u);
  EXPECT_EQ(m.Find(0)->robot, "");
  EXPECT_EQ(m.Find(10)->robot, "r0");
  EXPECT_EQ(m.Find(12)->robot, "r1");
  EXPECT_DOUBLE_EQ(m.Find(11)->yaw_rad, 0.5);
  const MarkerMap back = ParseMarkersYaml(FormatMarkersYaml(m), "m.yaml");
  EXPECT_EQ(FormatMarkersYaml(back), FormatMarkersYaml(m));
  EXPECT_EQ(back.Find(12)->robot, "r1");
}

TEST(MarkersYaml, RobotsFormErrorsNameLineAndColumn) {
  const std::string y = kRobotsYaml;
  EXPECT_THAT(MarkersError(Replace(y, "  r1:", "  r 1:")), HasSubstr("m.yaml:8:3: robot name"));
  EXPECT_THAT(MarkersError(Replace(y, "id: 12", "id: 10")), HasSubstr("m.yaml:11:14: duplicate tag id 10"));
  EXPECT_THAT(MarkersError(Replace(y, "id: 11, size: 0.05, frame: body", "id: 11, size: 0.05, frame: ground")),
              HasSubstr("m.yaml:10:37: robot r1: expected body tags only"));
  EXPECT_THAT(MarkersError(Replace(y, "frame: ground", "frame: body")),
              HasSubstr("m.yaml:3:32: a body tag at the top level"));
  EXPECT_THAT(MarkersError(Replace(y, "  r0:\n    tags:", "  r0:\n    tagz:")),
              HasSubstr("m.yaml:6:5: unknown key 'tagz' in robot r0"));
  EXPECT_THAT(MarkersError(y + "  r0:\n    tags: []\n"), HasSubstr("m.yaml:"));
}

}  // namespace
}  // namespace ofsfuse::frontend
