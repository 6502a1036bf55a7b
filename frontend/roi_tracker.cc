#include "frontend/roi_tracker.h"

#include <algorithm>
#include <cmath>
#include <tuple>

#include "core/error.h"

namespace ofsfuse::frontend {

namespace {

// The longest gap over which a velocity is trusted (and extrapolated), s: past it the tag is
// predicted where it was last seen.
constexpr double kMaxVelocityGapS = 1.0;

int FloorTo(double v, int a) { return static_cast<int>(std::floor(v / a)) * a; }
int CeilTo(double v, int a) { return static_cast<int>(std::ceil(v / a)) * a; }

// Merges overlapping (or touching) rectangles into their bounding boxes until none overlap.
std::vector<cv::Rect> MergeOverlapping(std::vector<cv::Rect> rects) {
  bool merged = true;
  while (merged) {
    merged = false;
    for (size_t i = 0; i < rects.size() && !merged; ++i) {
      for (size_t j = i + 1; j < rects.size(); ++j) {
        const cv::Rect& a = rects[i];
        const cv::Rect& b = rects[j];
        const bool overlap = a.x <= b.x + b.width && b.x <= a.x + a.width &&
                             a.y <= b.y + b.height && b.y <= a.y + a.height;
        if (overlap) {
          rects[i] = a | b;
          rects.erase(rects.begin() + static_cast<long>(j));
          merged = true;
          break;
        }
      }
    }
  }
  std::sort(rects.begin(), rects.end(), [](const cv::Rect& a, const cv::Rect& b) {
    return std::tie(a.y, a.x) < std::tie(b.y, b.x);
  });
  return rects;
}

}  // namespace

int RoiAlignment(const AprilTagOptions& tag) {
  return 4 * static_cast<int>(std::ceil(std::max(1.0f, tag.quad_decimate)));
}

TagPredictor::TagPredictor(const RoiOptions& options, int align_px)
    : options_(options), align_px_(std::max(1, align_px)) {
  if (!(options.margin_px >= 0.0)) {
    throw InputError("ROI margin must be >= 0 px, got " + std::to_string(options.margin_px));
  }
  if (options.full_every < 1) {
    throw InputError("ROI full-frame period must be >= 1 frame, got " +
                     std::to_string(options.full_every));
  }
}

void TagPredictor::Reset() {
  tracks_.clear();
  has_last_ = false;
}

RoiPlan TagPredictor::Plan(double t, cv::Size image) {
  RoiPlan plan;
  const bool periodic = since_full_ + 1 >= options_.full_every;
  // Frames farther apart than a trusted velocity (a 0.2 Hz camera): the body tags have moved
  // anywhere, an ROI pass would only add its cost to the full search of the fallback.
  const bool stale = has_last_ && t - t_last_ > kMaxVelocityGapS;
  if (!options_.enabled || tracks_.empty() || periodic || stale) {
    since_full_ = 0;
    return plan;  // full
  }
  const cv::Rect frame(0, 0, image.width, image.height);
  std::vector<cv::Rect> boxes;
  for (const auto& [id, tr] : tracks_) {
    const double dt = t - tr.t;
    const cv::Point2d shift = (dt > 0.0 && dt <= kMaxVelocityGapS) ? tr.velocity * dt
                                                                    : cv::Point2d(0.0, 0.0);
    double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
    for (const cv::Point2d& c : tr.corners) {
      x0 = std::min(x0, c.x + shift.x);
      y0 = std::min(y0, c.y + shift.y);
      x1 = std::max(x1, c.x + shift.x);
      y1 = std::max(y1, c.y + shift.y);
    }
    const double m = options_.margin_px + 0.5 * std::hypot(shift.x, shift.y);
    const cv::Rect box(cv::Point(FloorTo(x0 - m, align_px_), FloorTo(y0 - m, align_px_)),
                       cv::Point(CeilTo(x1 + m, align_px_), CeilTo(y1 + m, align_px_)));
    const cv::Rect clipped = box & frame;
    if (clipped.area() == 0) continue;  // predicted out of view: the fallback finds out
    boxes.push_back(clipped);
    plan.expected.push_back(id);
  }
  plan.rois = MergeOverlapping(std::move(boxes));
  double area = 0.0;
  for (const cv::Rect& r : plan.rois) area += r.area();
  if (plan.rois.empty() || area > options_.max_area_fraction * frame.area()) {
    since_full_ = 0;
    return RoiPlan();
  }
  plan.full = false;
  ++since_full_;
  return plan;
}

void TagPredictor::Update(double t, const std::vector<TagDetection>& dets) {
  if (has_last_ && !(t > t_last_)) return;  // an older frame finished late
  std::map<int, Track> next;
  for (const TagDetection& d : dets) {
    if (next.count(d.id)) continue;  // a duplicated id: the first (sorted) one
    Track tr;
    tr.corners = d.corners;
    tr.center = d.center;
    tr.t = t;
    const auto old = tracks_.find(d.id);
    if (old != tracks_.end()) {
      const Track& o = old->second;
      const double dt = t - o.t;
      const bool recent = dt > 0.0 && dt <= kMaxVelocityGapS;
      const cv::Point2d predicted = o.center + (recent ? o.velocity * dt : cv::Point2d(0, 0));
      // A tag found farther from its prediction than the margin jumped (found by the full
      // search): its displacement is no velocity to extrapolate.
      if (recent && cv::norm(d.center - predicted) <= options_.margin_px) {
        tr.velocity = (d.center - o.center) / dt;
      }
    }
    next[d.id] = tr;
  }
  tracks_ = std::move(next);
  t_last_ = t;
  has_last_ = true;
}

void SortDetections(std::vector<TagDetection>* dets) {
  std::sort(dets->begin(), dets->end(), [](const TagDetection& a, const TagDetection& b) {
    return std::tie(a.id, a.center.x, a.center.y) < std::tie(b.id, b.center.x, b.center.y);
  });
}

std::vector<TagDetection> DetectInRois(AprilTagDetector& detector, const cv::Mat& grey,
                                       const std::vector<cv::Rect>& rois) {
  std::vector<TagDetection> out;
  const cv::Rect frame(0, 0, grey.cols, grey.rows);
  for (const cv::Rect& r : rois) {
    const cv::Rect roi = r & frame;
    if (roi.area() == 0) continue;
    const cv::Point2d offset(roi.x, roi.y);
    for (TagDetection d : detector.Detect(grey(roi))) {
      for (cv::Point2d& c : d.corners) c += offset;
      d.center += offset;
      out.push_back(d);
    }
  }
  SortDetections(&out);
  return out;
}

std::vector<TagDetection> DetectWithPlan(AprilTagDetector& detector, const cv::Mat& grey,
                                         const RoiPlan& plan, RoiFrameStats* stats) {
  RoiFrameStats s;
  std::vector<TagDetection> dets;
  if (!plan.full) {
    dets = DetectInRois(detector, grey, plan.rois);
    double area = 0.0;
    for (const cv::Rect& r : plan.rois) area += r.area();
    s.roi_area_fraction = area / (static_cast<double>(grey.cols) * grey.rows);
    // Every predicted tag must be found again; else it is lost (moved farther than the margin,
    // occluded, out of view): search the whole frame now.
    for (int id : plan.expected) {
      const bool found = std::any_of(dets.begin(), dets.end(),
                                     [id](const TagDetection& d) { return d.id == id; });
      if (!found) {
        s.fallback = true;
        break;
      }
    }
  }
  if (plan.full || s.fallback) {
    s.full = true;
    dets = detector.Detect(grey);
    SortDetections(&dets);
  }
  if (stats) *stats = s;
  return dets;
}

TrackingTagDetector::TrackingTagDetector(const AprilTagOptions& tag, const RoiOptions& roi)
    : detector_(tag), predictor_(roi, RoiAlignment(tag)) {}

std::vector<TagDetection> TrackingTagDetector::Detect(const cv::Mat& grey, double t,
                                                      RoiFrameStats* stats) {
  const RoiPlan plan = predictor_.Plan(t, grey.size());
  std::vector<TagDetection> dets = DetectWithPlan(detector_, grey, plan, stats);
  predictor_.Update(t, dets);
  return dets;
}

}  // namespace ofsfuse::frontend
