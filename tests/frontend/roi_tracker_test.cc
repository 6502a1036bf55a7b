// Detection in regions of interest (frontend/roi_tracker.h) on rendered 1280x720 testbed frames
// (7 tags, noise 2 grey levels): the ROI path finds the tags of the full-frame search with the
// same corners (within the detector's noise), a tag lost by a jump is found on the frame it is
// lost, a tag occluded at the start is re-acquired by the periodic search, and the boxes are
// aligned to libapriltag's threshold tiles.
#include "frontend/roi_tracker.h"

#include <cmath>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "frontend/frame_renderer.h"

namespace ofsfuse::frontend {
namespace {

const Eigen::Isometry3d kT_GC = DownwardCameraPose(1.21, 0.012, -0.008, 0.02);

// A robot moving at 0.25 m/s and 0.6 rad/s, seen at 30 Hz: frame k at t = k / 30.
SE2d PoseAt(double t) { return SE2d(-0.3 + 0.25 * t, 0.1 * std::sin(2.0 * t), 0.2 + 0.6 * t); }

// Largest corner distance between two detections lists of the same ids (px); -1 when the ids
// differ.
double MaxCornerDiff(const std::vector<TagDetection>& a, const std::vector<TagDetection>& b) {
  if (a.size() != b.size()) return -1.0;
  double m = 0.0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].id != b[i].id) return -1.0;
    for (int k = 0; k < 4; ++k) m = std::max(m, cv::norm(a[i].corners[k] - b[i].corners[k]));
  }
  return m;
}

std::vector<int> Ids(const std::vector<TagDetection>& d) {
  std::vector<int> ids;
  for (const TagDetection& t : d) ids.push_back(t.id);
  return ids;
}

TEST(RoiTracker, TheRoiPathFindsTheFullFrameTagsWithTheSameCorners) {
  const MarkerMap map = TestbedMarkers(0.05);
  const FrameRenderer r(SeedCamera(), kT_GC, map);
  TrackingTagDetector roi{AprilTagOptions(), RoiOptions()};
  RoiOptions off;
  off.enabled = false;
  TrackingTagDetector full(AprilTagOptions(), off);
  int roi_frames = 0;
  double worst = 0.0, area = 0.0;
  for (int k = 0; k < 12; ++k) {
    const double t = k / 30.0;
    const cv::Mat grey = r.Render(PoseAt(t), k);
    RoiFrameStats s;
    const std::vector<TagDetection> a = roi.Detect(grey, t, &s);
    const std::vector<TagDetection> b = full.Detect(grey, t);
    ASSERT_EQ(b.size(), 7u) << k;  // every tag in view
    ASSERT_EQ(Ids(a), Ids(b)) << k;
    worst = std::max(worst, MaxCornerDiff(a, b));
    roi_frames += !s.full;
    if (!s.full) area = std::max(area, s.roi_area_fraction);
    EXPECT_FALSE(s.fallback) << k;  // 8 mm of motion per frame: well inside the margin
  }
  EXPECT_EQ(roi_frames, 11);  // the first frame is the only full search (full_every 30)
  // The boxes are aligned to the decimated threshold tiles, so the detector sees the tag's
  // neighbourhood as on the full frame; libapriltag's quad fit still differs in the last digits
  // (the order of a cluster's points), which moves a corner by up to 0.028 px (measured): the
  // bound is the corner noise of these frames against the truth (0.054 px,
  // frame_renderer_test), i.e. the ROI corners are the full frame's within the detector's noise.
  EXPECT_LE(worst, 0.054);
  EXPECT_LT(area, 0.25);  // the point: a small part of the frame is searched
}

TEST(RoiTracker, ATagLostByAJumpIsFoundOnTheFrameItIsLost) {
  const MarkerMap map = TestbedMarkers(0.05);
  const FrameRenderer r(SeedCamera(), kT_GC, map);
  TrackingTagDetector roi{AprilTagOptions(), RoiOptions()};
  AprilTagDetector full{AprilTagOptions()};
  const SE2d a(-0.2, 0.0, 0.3), b(0.25, 0.15, 1.5);  // 0.48 m apart: ~400 px, past the margin
  RoiFrameStats s;
  roi.Detect(r.Render(a, 0), 0.0, &s);
  roi.Detect(r.Render(a, 1), 1 / 30.0, &s);
  EXPECT_FALSE(s.full);
  const cv::Mat jumped = r.Render(b, 2);
  const std::vector<TagDetection> d = roi.Detect(jumped, 2 / 30.0, &s);
  EXPECT_TRUE(s.fallback);
  EXPECT_TRUE(s.full);
  std::vector<TagDetection> ref = full.Detect(jumped);
  SortDetections(&ref);
  ASSERT_EQ(ref.size(), 7u);
  EXPECT_EQ(MaxCornerDiff(d, ref), 0.0);  // the full-frame search itself
  // Tracking resumes from there.
  roi.Detect(r.Render(b, 3), 3 / 30.0, &s);
  EXPECT_FALSE(s.full);
}

TEST(RoiTracker, ATagOccludedAtTheStartIsReacquiredByThePeriodicSearch) {
  const MarkerMap map = TestbedMarkers(0.05);
  const FrameRenderer r(SeedCamera(), kT_GC, map);
  RoiOptions o;
  o.full_every = 5;
  TrackingTagDetector roi(AprilTagOptions(), o);
  // A ground tag (far from the others) covered by a table-grey patch in frames 0-1.
  const Marker* hidden = nullptr;
  for (const Marker& m : map.tags)
    if (m.frame == MarkerFrame::kGround) hidden = &m;
  ASSERT_NE(hidden, nullptr);
  const SE2d T_GB(0.0, 0.0, 0.4);
  std::vector<cv::Point> poly;
  for (const cv::Point2d& c : r.ProjectCorners(*hidden, T_GB)) poly.emplace_back(c);
  std::vector<bool> found;
  for (int k = 0; k < 7; ++k) {
    cv::Mat grey = r.Render(T_GB, k);
    if (k < 2) {
      cv::fillConvexPoly(grey, poly, cv::Scalar(140));
      cv::polylines(grey, poly, true, cv::Scalar(140), 12);  // and its white margin
    }
    RoiFrameStats s;
    const std::vector<int> ids = Ids(roi.Detect(grey, k / 30.0, &s));
    found.push_back(std::find(ids.begin(), ids.end(), hidden->id) != ids.end());
    EXPECT_EQ(ids.size(), found.back() ? 7u : 6u) << k;
    EXPECT_EQ(s.full, k == 0 || k == 5) << k;  // first frame; then every 5th (frames 0, 5, ..)
    EXPECT_FALSE(s.fallback) << k;             // an untracked tag is not "lost"
  }
  // Hidden in frames 0-1; not searched for in 2-4 (its area is in no box); found by the
  // periodic full search of frame 5 and tracked after it.
  EXPECT_EQ(found, (std::vector<bool>{false, false, false, false, false, true, true}));
}

TEST(RoiTracker, BoxesAreAlignedToTheDecimatedThresholdTilesAndInsideTheFrame) {
  AprilTagOptions tag;
  EXPECT_EQ(RoiAlignment(tag), 8);  // decimate 2: 4 px tiles of the half-size image
  tag.quad_decimate = 1.0f;
  EXPECT_EQ(RoiAlignment(tag), 4);
  TagPredictor p(RoiOptions(), 8);
  TagDetection d;
  d.id = 3;
  d.corners = {cv::Point2d(5.3, 60.2), cv::Point2d(45.1, 61.0), cv::Point2d(44.7, 21.9),
               cv::Point2d(4.9, 20.5)};
  d.center = cv::Point2d(25.0, 40.9);
  p.Update(0.0, {d});
  const RoiPlan plan = p.Plan(0.1, cv::Size(1280, 720));
  ASSERT_FALSE(plan.full);
  ASSERT_EQ(plan.rois.size(), 1u);
  const cv::Rect& box = plan.rois[0];
  EXPECT_EQ(box.x, 0);  // 4.9 - 48 clipped at the frame's edge
  EXPECT_EQ(box.y, 0);
  EXPECT_EQ((box.x + box.width) % 8, 0);
  EXPECT_EQ((box.y + box.height) % 8, 0);
  EXPECT_GE(box.x + box.width, 45.1 + 48);
  EXPECT_GE(box.y + box.height, 61.0 + 48);
  EXPECT_EQ(plan.expected, std::vector<int>{3});
  // 5 s later (a 0.2 Hz camera) the robot may be anywhere: the whole frame.
  EXPECT_TRUE(p.Plan(5.0, cv::Size(1280, 720)).full);
}

}  // namespace
}  // namespace ofsfuse::frontend
