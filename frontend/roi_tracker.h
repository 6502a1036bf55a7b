// AprilTag detection in regions of interest around each tag's predicted position (issue 15,
// detection speed): a full 1280x720 noisy frame costs ~35 ms at quad_decimate 2, most of it on
// the candidate quads that the image noise makes all over the frame; the 7 tags of the testbed
// cover a few percent of it. So, per frame:
//   1. predict every tag seen in the last frame: its corners moved by its image velocity
//      (constant velocity from its last two sightings) over the time since;
//   2. one box per tag: the predicted corners' bounding box grown by margin_px (plus half the
//      predicted shift); overlapping boxes merged; every box aligned outward to a multiple of
//      4 * ceil(quad_decimate) px, so that the decimated ROI is a crop of the decimated frame on
//      libapriltag's 4 px threshold tiles: inside the box the detector sees what it sees on the
//      full frame, and the tags' corners come out the same (tested);
//   3. detect in each box (the ROI's own origin, shifted back to the frame's);
//   4. a full-frame search instead when nothing is tracked, every full_every frames (finds tags
//      that came into view), more than 1 s after the last frame (a slow camera: the robot may
//      be anywhere), when the boxes would cover more than max_area_fraction of the
//      frame, and at once (same frame) when a predicted tag was not found in its box: a lost
//      tag is re-acquired on the frame it is lost, never waits for the periodic search.
// Detections come out sorted by id (then centre), whichever path found them, so that the pose
// solved from them does not depend on the path.
#pragma once

#include <array>
#include <map>
#include <vector>

#include <opencv2/core.hpp>

#include "frontend/apriltag_detector.h"

namespace ofsfuse::frontend {

struct RoiOptions {
  // false: every frame is a full-frame search (the reference the ROI path is tested against).
  bool enabled = true;
  // Grows each predicted tag's box on every side, px: covers the prediction's error (the
  // robot's acceleration between frames) and the tag's white margin plus libapriltag's
  // threshold tiles (>= ~20 px). Larger: safer, slower (area). 48 px is 0.06 m at 1.2 mm/px:
  // a robot accelerating at 3 m/s^2 moves the tag 0.017 m off a constant-velocity prediction
  // in 0.1 s (a 10 Hz camera).
  double margin_px = 48.0;
  // A full-frame search every this many frames (1: always), to find tags that entered the view
  // or were occluded. Its cost (~35 ms) is spread over the frames in between.
  int full_every = 30;
  // Full frame instead when the boxes would cover more than this fraction of it (ROIs cost
  // about their area; past half the frame they save little).
  double max_area_fraction = 0.5;
};

// What the next frame's detection searches.
struct RoiPlan {
  bool full = true;
  std::vector<cv::Rect> rois;  // !full: disjoint, aligned, inside the image
  std::vector<int> expected;   // ids predicted in the rois (sorted)
};

// The state of step 1-2: tracks from the newest detected frame. Not thread-safe (a pool locks
// it: pipeline/live_detector.cc).
class TagPredictor {
 public:
  // align_px: the alignment of the boxes (RoiAlignment(tag options)).
  TagPredictor(const RoiOptions& options, int align_px);
  // The plan for a frame at time t of size `image`; counts frames for the periodic search.
  RoiPlan Plan(double t, cv::Size image);
  // The detections of the frame at time t (sorted by id); ignored when a newer frame was
  // already applied (a pool finishes frames out of order). The tracks become exactly these
  // tags (a tag not found is no longer predicted; the periodic search finds it again).
  void Update(double t, const std::vector<TagDetection>& dets);
  // Drops every track (the next plan is a full-frame search).
  void Reset();
  const RoiOptions& options() const { return options_; }

 private:
  struct Track {
    std::array<cv::Point2d, 4> corners;
    cv::Point2d center;
    double t = 0.0;
    cv::Point2d velocity{0.0, 0.0};  // px/s
  };
  RoiOptions options_;
  int align_px_;
  std::map<int, Track> tracks_;
  double t_last_ = 0.0;
  bool has_last_ = false;
  int since_full_ = 0;
};

// 4 * ceil(quad_decimate) px: libapriltag's threshold tile (4 px of the decimated image).
int RoiAlignment(const AprilTagOptions& tag);

// Detections in each roi, corners and centres in the frame's coordinates, sorted by id.
std::vector<TagDetection> DetectInRois(AprilTagDetector& detector, const cv::Mat& grey,
                                       const std::vector<cv::Rect>& rois);
// Sorts by id, then centre (x, y).
void SortDetections(std::vector<TagDetection>* dets);

// What one frame's detection did.
struct RoiFrameStats {
  bool full = false;      // a full-frame search ran (planned, or as the fallback)
  bool fallback = false;  // the ROI pass lost a predicted tag: full-frame search on this frame
  double roi_area_fraction = 0.0;  // of the ROI pass (0 for a planned full search)
};

// Steps 3-4 for a plan: the ROI pass, and the full-frame search when planned or when a
// predicted tag is missing. Sorted by id.
std::vector<TagDetection> DetectWithPlan(AprilTagDetector& detector, const cv::Mat& grey,
                                         const RoiPlan& plan, RoiFrameStats* stats = nullptr);

// The sequential detector (pipeline/detect.h): predictor + detector, frame after frame.
class TrackingTagDetector {
 public:
  TrackingTagDetector(const AprilTagOptions& tag, const RoiOptions& roi);
  // The frame at time t (t increasing): with roi.enabled the ROI path, else a full search.
  std::vector<TagDetection> Detect(const cv::Mat& grey, double t, RoiFrameStats* stats = nullptr);

 private:
  AprilTagDetector detector_;
  TagPredictor predictor_;
};

}  // namespace ofsfuse::frontend
