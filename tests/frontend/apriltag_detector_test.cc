#include "frontend/apriltag_detector.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace ofsfuse::frontend {
namespace {
namespace fs = std::filesystem;

const std::string kTagDir = OFSFUSE_SOURCE_DIR "/../shared/data/apriltag/data";
const char* const kPhotos[] = {"33369213973_9d9bb4cc96_c", "34085369442_304b6bafd9_c",
                               "34139872896_defdb2f8d9_c"};

struct Expected {
  int id;
  std::array<cv::Point2d, 4> corners;
};

// "ID, (x0 y0), (x1 y1), (x2 y2), (x3 y3)" per line (upstream test/data/*.txt).
std::vector<Expected> ReadExpected(const std::string& path) {
  std::ifstream in(path);
  std::vector<Expected> out;
  std::string line;
  while (std::getline(in, line)) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    for (char& c : line)
      if (c == ',' || c == '(' || c == ')') c = ' ';
    std::istringstream ss(line);
    Expected e;
    ss >> e.id;
    for (auto& p : e.corners) ss >> p.x >> p.y;
    EXPECT_FALSE(ss.fail()) << path << ": bad line '" << line << "'";
    out.push_back(e);
  }
  return out;
}

double MaxCornerDeviation(const TagDetection& d, const Expected& e) {
  double m = 0.0;
  for (int k = 0; k < 4; ++k)
    m = std::max({m, std::abs(d.corners[k].x - e.corners[k].x),
                  std::abs(d.corners[k].y - e.corners[k].y)});
  return m;
}

// The upstream regression's settings (data README): tag36h11, quad_decimate 1, refine_edges
// false, everything else at apriltag_detector_create()'s defaults.
AprilTagOptions UpstreamOptions() {
  AprilTagOptions o;
  o.quad_decimate = 1.0f;
  o.refine_edges = false;
  return o;
}

// Upstream passes at 0.1 px with AprilTag's own pjpeg decoder (it takes the JPEG's Y channel).
// OpenCV decodes with libjpeg-turbo (IMREAD_GRAYSCALE also takes Y directly, but its IDCT and
// upsampling round differently, +-1 grey level here and there), so a corner may move a little.
// Measured with Debian's libjpeg-turbo 2.1 / OpenCV 4.6: 44 of the 47 detections within 0.1 px,
// max 0.139 px (one tag per photo above 0.1). The tolerance is the upstream 0.1 px loosened to
// 0.2 px for the decoder, still far below the ~1 px a wrong corner model or order would give.
constexpr double kCornerTolPx = 0.2;

TEST(AprilTagDetector, MatchesUpstreamRegressionPhotos) {
  if (!fs::exists(kTagDir))
    GTEST_SKIP() << "real data " << kTagDir << " absent (see shared/data/README.md)";
  AprilTagDetector detector(UpstreamOptions());
  double max_dev = 0.0, sum_dev = 0.0;
  int total = 0, above_upstream_tol = 0;
  for (const char* photo : kPhotos) {
    const cv::Mat grey = cv::imread(kTagDir + "/" + photo + ".jpg", cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(grey.empty()) << photo;
    const std::vector<Expected> expected = ReadExpected(kTagDir + "/" + photo + ".txt");
    const std::vector<TagDetection> dets = detector.Detect(grey);
    EXPECT_EQ(dets.size(), expected.size()) << photo;
    // Match each expected tag to the detection of the same id with the closest corners (all ids
    // are 0 here, so the corners decide); every detection is used once.
    std::vector<bool> used(dets.size(), false);
    double photo_max = 0.0;
    for (const Expected& e : expected) {
      int best = -1;
      double best_dev = 1e9;
      for (size_t i = 0; i < dets.size(); ++i) {
        if (used[i] || dets[i].id != e.id) continue;
        const double dev = MaxCornerDeviation(dets[i], e);
        if (dev < best_dev) best_dev = dev, best = static_cast<int>(i);
      }
      ASSERT_GE(best, 0) << photo << ": no detection for an expected tag";
      used[best] = true;
      EXPECT_LE(best_dev, kCornerTolPx) << photo << " tag at (" << e.corners[0].x << ", "
                                       << e.corners[0].y << ")";
      EXPECT_LE(dets[best].hamming, 2);
      EXPECT_GT(dets[best].decision_margin, 0.f);
      photo_max = std::max(photo_max, best_dev);
      sum_dev += best_dev;
      if (best_dev > 0.1) ++above_upstream_tol;
      ++total;
    }
    std::printf("%s: %zu detections (expected %zu), max corner deviation %.4f px\n", photo,
                dets.size(), expected.size(), photo_max);
    max_dev = std::max(max_dev, photo_max);
  }
  EXPECT_EQ(total, 47);
  std::printf("all photos: max corner deviation %.4f px, mean of per-tag max %.4f px, %d of %d "
              "tags above 0.1 px\n", max_dev, sum_dev / total, above_upstream_tol, total);
  EXPECT_LE(above_upstream_tol, 5);  // the decoder moves a few tags, not the whole set
}

// The wrapper passes Mat::step as the stride: an ROI (stride != width) detects exactly what a
// continuous copy of it does, in the ROI's coordinates.
TEST(AprilTagDetector, NonContinuousRoiEqualsCopy) {
  const std::string path = kTagDir + "/" + kPhotos[1] + ".jpg";
  if (!fs::exists(path)) GTEST_SKIP() << "real data " << path << " absent";
  const cv::Mat grey = cv::imread(path, cv::IMREAD_GRAYSCALE);
  // Origin on libapriltag's 4-px threshold tiles, so that the full image's tiles line up.
  const cv::Rect rect(4, 8, grey.cols - 40, grey.rows - 30);
  const cv::Mat roi = grey(rect);
  ASSERT_FALSE(roi.isContinuous());
  ASSERT_NE(roi.step[0], static_cast<size_t>(roi.cols));
  const cv::Mat copy = roi.clone();
  ASSERT_TRUE(copy.isContinuous());
  AprilTagDetector detector(UpstreamOptions());
  const std::vector<TagDetection> a = detector.Detect(roi);
  const std::vector<TagDetection> b = detector.Detect(copy);
  ASSERT_GT(a.size(), 10u);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].id, b[i].id);
    for (int k = 0; k < 4; ++k) {
      EXPECT_EQ(a[i].corners[k].x, b[i].corners[k].x);
      EXPECT_EQ(a[i].corners[k].y, b[i].corners[k].y);
    }
  }
  // And an ROI's detections are the full image's, shifted by the ROI origin.
  const std::vector<TagDetection> full = detector.Detect(grey);
  int matched = 0;
  for (const TagDetection& d : a)
    for (const TagDetection& f : full)
      if (std::abs(f.corners[0].x - rect.x - d.corners[0].x) < 1e-6 &&
          std::abs(f.corners[0].y - rect.y - d.corners[0].y) < 1e-6)
        ++matched;
  EXPECT_GE(matched, static_cast<int>(a.size()) - 2);  // tags touching the ROI border may differ
}

// The canonical image of `id`, each cell `cell_hi` pixels, on white, `pad_hi` pixels of margin,
// box-averaged down by `factor` (INTER_AREA with an integer factor is an exact box filter): in
// the low-resolution image, with pixel-edge coordinates (pixel i covers [i, i + 1)), the black
// square spans [(pad_hi + cell_hi) / factor, (pad_hi + 9 cell_hi) / factor] exactly.
cv::Mat RenderAntialiased(const AprilTagFamily& family, int id, int cell_hi, int pad_hi,
                          int factor) {
  const cv::Mat tag = RenderTag(family, id);
  cv::Mat big;
  cv::resize(tag, big, cv::Size(), cell_hi, cell_hi, cv::INTER_NEAREST);
  const int side = (big.cols + 2 * pad_hi + factor - 1) / factor * factor;
  cv::Mat hi(side, side, CV_8UC1, cv::Scalar(255));
  big.copyTo(hi(cv::Rect(pad_hi, pad_hi, big.cols, big.rows)));
  cv::Mat lo;
  cv::resize(hi, lo, cv::Size(side / factor, side / factor), 0, 0, cv::INTER_AREA);
  return lo;
}

// Pins down libapriltag's corner order and pixel convention on a rendered tag: p[0..3] are the
// canonical image's bottom-left, bottom-right, top-right, top-left outer corners of the black
// border, and coordinates have their origin at the top-left CORNER of the first pixel (pixel i
// spans [i, i + 1)); OpenCV's camera model puts pixel centres at integers, i.e. subtract 0.5.
TEST(AprilTagDetector, CornerOrderAndPixelConventionOnRenderedTag) {
  AprilTagFamily family("tag36h11");
  ASSERT_EQ(TagTotalWidthCells(family), 10);
  ASSERT_EQ(TagBorderWidthCells(family), 8);
  const int id = 7, cell_hi = 203, pad_hi = 603, factor = 10;
  const cv::Mat img = RenderAntialiased(family, id, cell_hi, pad_hi, factor);
  const double lo = (pad_hi + cell_hi) / double(factor);      // 80.6
  const double hi = (pad_hi + 9 * cell_hi) / double(factor);  // 243.0
  AprilTagOptions o;
  o.quad_decimate = 1.0f;
  AprilTagDetector detector(o);
  const std::vector<TagDetection> dets = detector.Detect(img);
  ASSERT_EQ(dets.size(), 1u);
  EXPECT_EQ(dets[0].id, id);
  EXPECT_EQ(dets[0].hamming, 0);
  const cv::Point2d expected[4] = {{lo, hi}, {hi, hi}, {hi, lo}, {lo, lo}};
  cv::Point2d mean(0, 0);
  for (int k = 0; k < 4; ++k) {
    std::printf("corner %d: (%.3f, %.3f) pixel-edge model (%.1f, %.1f)\n", k,
                dets[0].corners[k].x, dets[0].corners[k].y, expected[k].x, expected[k].y);
    // Order: each corner within 0.4 px of its model corner (the corners are 162 px apart).
    // libapriltag's contour-based quad fit (refine_edges is ignored at quad_decimate 1) leaves
    // up to ~0.25 px per corner on this image.
    EXPECT_NEAR(dets[0].corners[k].x, expected[k].x, 0.4) << "corner " << k;
    EXPECT_NEAR(dets[0].corners[k].y, expected[k].y, 0.4) << "corner " << k;
    mean += 0.25 * dets[0].corners[k];
  }
  // Convention: the corners' mean (their per-corner errors largely cancel) is within 0.1 px of
  // the square's centre in pixel-edge coordinates, 0.5 px away from the pixel-centre value.
  std::printf("corner mean (%.3f, %.3f), pixel-edge centre %.2f, pixel-centre centre %.2f\n",
              mean.x, mean.y, 0.5 * (lo + hi), 0.5 * (lo + hi) - 0.5);
  EXPECT_NEAR(mean.x, 0.5 * (lo + hi), 0.1);
  EXPECT_NEAR(mean.y, 0.5 * (lo + hi), 0.1);
  // center = H(0, 0), the diagonals' intersection: the per-corner errors move it by more.
  EXPECT_NEAR(dets[0].center.x, 0.5 * (lo + hi), 0.25);
  EXPECT_NEAR(dets[0].center.y, 0.5 * (lo + hi), 0.25);
  // Rotating the image by 90 degrees clockwise rotates the corners with it: the order follows
  // the tag, not the image. In pixel-edge coordinates (x, y) -> (H - y, x).
  cv::Mat rot;
  cv::rotate(img, rot, cv::ROTATE_90_CLOCKWISE);
  const std::vector<TagDetection> drot = detector.Detect(rot);
  ASSERT_EQ(drot.size(), 1u);
  for (int k = 0; k < 4; ++k) {
    EXPECT_NEAR(drot[0].corners[k].x, img.rows - expected[k].y, 0.4) << "corner " << k;
    EXPECT_NEAR(drot[0].corners[k].y, expected[k].x, 0.4) << "corner " << k;
  }
}

TEST(AprilTagDetector, RejectsBadOptionsAndImages) {
  AprilTagOptions o;
  o.family = "tag99h1";
  EXPECT_THROW(AprilTagDetector{o}, InputError);
  o = AprilTagOptions();
  o.quad_decimate = 0.5f;
  EXPECT_THROW(AprilTagDetector{o}, InputError);
  o = AprilTagOptions();
  o.nthreads = 0;
  EXPECT_THROW(AprilTagDetector{o}, InputError);
  AprilTagDetector detector;
  EXPECT_THROW(detector.Detect(cv::Mat(10, 10, CV_8UC3)), std::invalid_argument);
  EXPECT_TRUE(detector.Detect(cv::Mat(100, 100, CV_8UC1, cv::Scalar(128))).empty());
  AprilTagFamily family("tag36h11");
  EXPECT_EQ(family.num_codes(), 587);
  EXPECT_THROW(RenderTag(family, 587), InputError);
  for (const std::string& name : SupportedTagFamilies()) EXPECT_NO_THROW(AprilTagFamily{name});
}

}  // namespace
}  // namespace ofsfuse::frontend
