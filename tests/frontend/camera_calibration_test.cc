#include "frontend/camera_calibration.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/core/persistence.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "frontend/camera_model.h"

namespace ofsfuse::frontend {
namespace {
namespace fs = std::filesystem;

const std::string kBoardDir = OFSFUSE_SOURCE_DIR "/../shared/data/chessboard_left";

#define SKIP_WITHOUT_DATA()                                                                 \
  if (!fs::exists(kBoardDir + "/left01.jpg"))                                               \
  GTEST_SKIP() << "real data " << kBoardDir << " absent (see shared/data/README.md)"

fs::path TempDir(const std::string& tag) {
  const fs::path dir = fs::temp_directory_path() /
                       ("ofsfuse_calib_" + tag + "_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

CalibrationOptions BoardOptions(CornerDetector detector = CornerDetector::kClassic) {
  CalibrationOptions o;
  o.detector = detector;
  o.board = cv::Size(9, 6);
  o.square_m = 0.025;
  o.fix_aspect_ratio = true;  // flags 2, as upstream's left_intrinsics.yml
  return o;
}

// The sector-based detector (the default) on the 13 images. Its corners differ systematically
// from cornerSubPix's (RMS 0.26 instead of 0.41 px), and with the weakly constrained k2/k3 the
// solution moves: measured fx = 531.88 (-4.0 px, 0.75%), cx = 341.99, cy = 233.06, k1 = -0.311
// against the reference's 535.92, 342.28, 235.57, -0.266. The README's 3 px on fx is derived from
// a classic-detector reproduction, so here fx gets 6 px (1.1%) and k1 0.06; cx, cy keep 3 px.
TEST(CalibrateCamera, SectorBasedDetectorOnChessboardLeft) {
  SKIP_WITHOUT_DATA();
  std::ostringstream log;
  const CalibrationResult r = CalibrateCamera(ListCalibrationImages(kBoardDir),
                                              BoardOptions(CornerDetector::kSectorBased), &log);
  EXPECT_EQ(r.used_images.size(), 13u) << log.str();
  const cv::Matx33d& K = r.intrinsics.K;
  std::printf("sb: fx %.4f fy %.4f cx %.4f cy %.4f rms %.4f k1 %.6f\n", K(0, 0), K(1, 1),
              K(0, 2), K(1, 2), r.rms_px, r.intrinsics.dist.at<double>(0, 0));
  EXPECT_NEAR(K(0, 0), 535.916, 6.0);
  EXPECT_DOUBLE_EQ(K(0, 0), K(1, 1));
  EXPECT_NEAR(K(0, 2), 342.283, 3.0);
  EXPECT_NEAR(K(1, 2), 235.571, 3.0);
  EXPECT_NEAR(r.intrinsics.dist.at<double>(0, 0), -0.2664, 0.06);
  EXPECT_LT(r.rms_px, 0.6);
}

// The 13 OpenCV sample images with the classic detector (as OpenCV's sample that made it)
// against OpenCV's published left_intrinsics.yml (fx = fy = 535.916, cx = 342.283,
// cy = 235.571, k1 = -0.2664, 0.393 px); tolerances from the data README.
TEST(CalibrateCamera, ReproducesOpenCvReferenceOnChessboardLeft) {
  SKIP_WITHOUT_DATA();
  const std::vector<std::string> images = ListCalibrationImages(kBoardDir);
  ASSERT_EQ(images.size(), 13u);
  std::ostringstream log;
  const CalibrationResult r = CalibrateCamera(images, BoardOptions(), &log);
  EXPECT_EQ(r.used_images.size(), 13u) << log.str();
  EXPECT_TRUE(r.skipped_images.empty());
  const cv::Matx33d& K = r.intrinsics.K;
  std::printf("classic: fx %.4f fy %.4f cx %.4f cy %.4f rms %.4f dist", K(0, 0), K(1, 1), K(0, 2),
              K(1, 2), r.rms_px);
  for (int i = 0; i < 5; ++i) std::printf(" %.6f", r.intrinsics.dist.at<double>(0, i));
  std::printf("\n");
  EXPECT_NEAR(K(0, 0), 535.916, 3.0);
  EXPECT_DOUBLE_EQ(K(0, 0), K(1, 1));  // CALIB_FIX_ASPECT_RATIO with fy/fx = 1
  EXPECT_NEAR(K(0, 2), 342.283, 3.0);
  EXPECT_NEAR(K(1, 2), 235.571, 3.0);
  EXPECT_LT(r.rms_px, 0.6);
  EXPECT_NEAR(r.intrinsics.dist.at<double>(0, 0), -0.2664, 0.01);
  EXPECT_EQ(r.intrinsics.width, 640);
  EXPECT_EQ(r.intrinsics.height, 480);
  ASSERT_EQ(r.per_view_rms_px.size(), 13u);
  // The per-view RMS values combine to the global RMS (equal corner counts per view).
  double sq = 0.0;
  for (double e : r.per_view_rms_px) sq += e * e;
  EXPECT_NEAR(std::sqrt(sq / 13.0), r.rms_px, 1e-6);

  // What we write, cv::FileStorage reads back (the camera.yaml contract) and so does our reader.
  const fs::path dir = TempDir("yaml");
  const std::string path = (dir / "camera.yaml").string();
  WriteCameraYaml(path, r, BoardOptions());
  cv::FileStorage store(path, cv::FileStorage::READ);
  ASSERT_TRUE(store.isOpened());
  cv::Mat K_read, dist_read;
  store["camera_matrix"] >> K_read;
  store["distortion_coefficients"] >> dist_read;
  ASSERT_EQ(K_read.rows, 3);
  ASSERT_EQ(K_read.cols, 3);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_DOUBLE_EQ(K_read.at<double>(i, j), K(i, j));
  ASSERT_EQ(dist_read.total(), 5u);
  for (int i = 0; i < 5; ++i)
    EXPECT_DOUBLE_EQ(dist_read.at<double>(i), r.intrinsics.dist.at<double>(0, i));
  EXPECT_EQ(static_cast<int>(store["image_width"]), 640);
  EXPECT_EQ(static_cast<int>(store["image_height"]), 480);
  EXPECT_EQ(static_cast<int>(store["flags"]), 2);
  EXPECT_DOUBLE_EQ(static_cast<double>(store["avg_reprojection_error"]), r.rms_px);
  const CameraIntrinsics back = ReadCameraYaml(path);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_DOUBLE_EQ(back.K(i, j), K(i, j));
  EXPECT_EQ(back.width, 640);
  fs::remove_all(dir);
}

// The standard deviations of the intrinsics (OpenCV's stdDeviationsIntrinsics) in the result,
// the YAML and the summary. On the 13 sample views (0.39 px RMS) fx is known to ~1 px: measured
// sd fx 0.84 px with the sb detector (fx and fy free); a fixed parameter has sd 0. The two
// detectors' fx differ by 4 px (5 sd): the sd is the noise of one detector's corners, not its
// bias (the truth study, docs/calibration.md).
TEST(CalibrateCamera, StandardDeviationsOfTheIntrinsics) {
  SKIP_WITHOUT_DATA();
  CalibrationOptions o = BoardOptions(CornerDetector::kSectorBased);
  o.fix_aspect_ratio = false;
  o.fix_k3 = true;
  const CalibrationResult r = CalibrateCamera(ListCalibrationImages(kBoardDir), o, nullptr);
  ASSERT_EQ(r.sd_intrinsics.size(), 9u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_GT(r.sd_intrinsics[i], 0.2) << IntrinsicsNames()[i];
    EXPECT_LT(r.sd_intrinsics[i], 3.0) << IntrinsicsNames()[i];
  }
  EXPECT_GT(r.sd_intrinsics[4], 0.0);   // k1
  EXPECT_LT(r.sd_intrinsics[4], 0.05);  // k1 = -0.31: well determined
  EXPECT_EQ(r.sd_intrinsics[8], 0.0);   // k3 fixed
  const fs::path dir = TempDir("sd");
  const std::string yaml = (dir / "camera.yaml").string();
  WriteCameraYaml(yaml, r, o);
  cv::FileStorage store(yaml, cv::FileStorage::READ);
  cv::Mat sd;
  store["intrinsics_std_deviations"] >> sd;
  ASSERT_EQ(sd.total(), 9u);
  for (int i = 0; i < 9; ++i) EXPECT_DOUBLE_EQ(sd.at<double>(i), r.sd_intrinsics[i]);
  std::vector<std::string> names;
  store["intrinsics_std_deviations_names"] >> names;
  EXPECT_EQ(names, IntrinsicsNames());
  EXPECT_NO_THROW(ReadCameraYaml(yaml));  // the extra keys do not bother our reader
  const std::string summary = FormatCalibrationSummary(r, 13);
  char fx[64];
  std::snprintf(fx, sizeof fx, "fx %10.3f +- %.3f px", r.intrinsics.K(0, 0), r.sd_intrinsics[0]);
  EXPECT_NE(summary.find(fx), std::string::npos) << summary;
  fs::remove_all(dir);
}

// A square edge in millimetres is refused with the unit named; a board counted in squares gets
// the inner-corner hint and the size that is found.
TEST(CalibrateCamera, UnitAndBoardSizeHints) {
  CalibrationOptions o = BoardOptions();
  o.square_m = 25.0;
  try {
    CalibrateCamera({"x.jpg"}, o, nullptr);
    ADD_FAILURE() << "--square 25 accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("the unit is metres"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--square 0.025"), std::string::npos) << e.what();
  }
  o.square_m = 2.5e-5;  // 25 mm given in km
  try {
    CalibrateCamera({"x.jpg"}, o, nullptr);
    ADD_FAILURE() << "--square 2.5e-5 accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("below 0.001 m"), std::string::npos) << e.what();
  }
  o.square_m = 0.5;  // a large board, still metres
  EXPECT_THROW(CalibrateCamera({"/nonexistent.jpg"}, o, nullptr), InputError);  // the image
  SKIP_WITHOUT_DATA();
  o = BoardOptions();
  o.board = cv::Size(10, 7);  // squares, not inner corners
  const std::vector<std::string> images = {kBoardDir + "/left01.jpg", kBoardDir + "/left02.jpg",
                                           kBoardDir + "/left03.jpg"};
  try {
    CalibrateCamera(images, o, nullptr);
    ADD_FAILURE() << "10x7 found";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("inner corners"), std::string::npos) << what;
    EXPECT_NE(what.find("try --board 9x6"), std::string::npos) << what;
  }
}

TEST(CalibrateCamera, ListsAndSkipsAnImageWithoutBoard) {
  SKIP_WITHOUT_DATA();
  const fs::path dir = TempDir("skip");
  for (const char* f : {"left01.jpg", "left02.jpg", "left03.jpg", "left04.jpg", "left05.jpg"})
    fs::copy_file(kBoardDir + "/" + f, dir / f);
  cv::Mat noise(480, 640, CV_8UC1);
  cv::randu(noise, 0, 255);
  cv::imwrite((dir / "left00_noise.png").string(), noise);
  std::ostringstream log;
  const CalibrationResult r = CalibrateCamera(ListCalibrationImages(dir.string()),
                                              BoardOptions(), &log);
  EXPECT_EQ(r.used_images.size(), 5u);
  ASSERT_EQ(r.skipped_images.size(), 1u);
  EXPECT_EQ(fs::path(r.skipped_images[0]).filename(), "left00_noise.png");
  EXPECT_NE(log.str().find("warning: " + r.skipped_images[0]), std::string::npos) << log.str();
  const std::string yaml = (dir / "camera.yaml").string();
  WriteCameraYaml(yaml, r, BoardOptions());
  cv::FileStorage store(yaml, cv::FileStorage::READ);
  std::vector<std::string> skipped;
  store["skipped_images"] >> skipped;
  ASSERT_EQ(skipped.size(), 1u);
  EXPECT_EQ(skipped[0], r.skipped_images[0]);
  fs::remove_all(dir);
}

TEST(CalibrateCamera, ImageListFileIsRelativeToItsFolder) {
  SKIP_WITHOUT_DATA();
  const fs::path dir = TempDir("list");
  std::ofstream(dir / "list.txt") << "# comment\n\n" << kBoardDir << "/left01.jpg\nleft02.jpg\n";
  const std::vector<std::string> images = ListCalibrationImages((dir / "list.txt").string());
  ASSERT_EQ(images.size(), 2u);
  EXPECT_EQ(images[0], kBoardDir + "/left01.jpg");
  EXPECT_EQ(images[1], (dir / "left02.jpg").string());
  fs::remove_all(dir);
}

TEST(CalibrateCamera, RejectsBadInput) {
  EXPECT_THROW(ParseBoardSize("9"), InputError);
  EXPECT_THROW(ParseBoardSize("9x"), InputError);
  EXPECT_THROW(ParseBoardSize("1x6"), InputError);
  EXPECT_THROW(ParseBoardSize("9x6x2"), InputError);
  EXPECT_THROW(ParseBoardSize("-9x6"), InputError);
  EXPECT_EQ(ParseBoardSize("9x6"), cv::Size(9, 6));
  EXPECT_THROW(ListCalibrationImages("/nonexistent/dir"), InputError);
  const fs::path empty = TempDir("empty");
  EXPECT_THROW(ListCalibrationImages(empty.string()), InputError);
  fs::remove_all(empty);
  CalibrationOptions o = BoardOptions();
  EXPECT_THROW(CalibrateCamera({}, o, nullptr), InputError);
  o.square_m = 0.0;
  EXPECT_THROW(CalibrateCamera({"x.jpg"}, o, nullptr), InputError);
  o = BoardOptions();
  o.board = cv::Size(9, 1);
  EXPECT_THROW(CalibrateCamera({"x.jpg"}, o, nullptr), InputError);
  EXPECT_THROW(CalibrateCamera({"/nonexistent.jpg"}, BoardOptions(), nullptr), InputError);
}

TEST(ReadCameraYaml, ReadsOpenCvSampleFileAndRejectsBadOnes) {
  SKIP_WITHOUT_DATA();
  // OpenCV's own sample output (older OpenCV) reads with our reader.
  const CameraIntrinsics ref = ReadCameraYaml(kBoardDir + "/left_intrinsics.yml");
  EXPECT_NEAR(ref.K(0, 0), 535.91573396163199, 1e-9);
  EXPECT_NEAR(ref.K(1, 2), 235.57082909788173, 1e-9);
  EXPECT_EQ(ref.dist.total(), 5u);
  EXPECT_EQ(ref.width, 640);

  const std::string good =
      "%YAML:1.0\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n"
      "   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n"
      "distortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
      "   data: [ 0., 0., 0., 0., 0. ]\n";
  EXPECT_NO_THROW(ParseCameraYaml(good, "c.yaml"));
  auto expect_error = [](const std::string& text, const std::string& fragment) {
    try {
      ParseCameraYaml(text, "c.yaml");
      ADD_FAILURE() << "no error, expected '" << fragment << "'";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  std::string t = good;
  expect_error(t.replace(t.find("camera_matrix"), 13, "camera_matrxx"),
               "c.yaml: missing key 'camera_matrix'");
  t = good;
  expect_error(t.replace(t.find("500., 0., 320."), 4, "-50."), "c.yaml:4: 'camera_matrix'");
  t = good;
  expect_error(t.replace(t.find("cols: 5"), 7, "cols: 3").replace(t.find("0., 0., 0., 0., 0."), 18, "0., 0., 0."),
               "c.yaml:9: 'distortion_coefficients': expected 4, 5, 8, 12 or 14");
  t = good;
  expect_error(t.replace(t.find("640"), 3, "-1"), "c.yaml:2: 'image_width'");
  expect_error("%YAML:1.0\ncamera_matrix: [1, 2\n", "c.yaml");
  EXPECT_THROW(ReadCameraYaml("/nonexistent/camera.yaml"), InputError);
}

}  // namespace
}  // namespace ofsfuse::frontend
