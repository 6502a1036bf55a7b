// AprilTag detection on libapriltag 3 (Debian's build: it exports the detector, the family
// constructors and apriltag_to_image, but none of the image_u8_* helpers, so a cv::Mat is
// wrapped as an image_u8_t here). All libapriltag objects are owned by RAII handles.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

// Forward declarations of libapriltag's types (its headers stay out of ours).
struct apriltag_detector;
struct apriltag_family;

namespace ofsfuse::frontend {

// Detector settings; defaults are apriltag_detector_create()'s. Comments after apriltag.h.
struct AprilTagOptions {
  // Tag family: tag36h11 (default, DESIGN.md), tag25h9, tag16h5, tag36h10, tagCircle21h7,
  // tagCircle49h12, tagStandard41h12, tagStandard52h13, tagCustom48h12.
  std::string family = "tag36h11";
  // Quads are found on an image decimated by this factor: faster (about quadratically), at a
  // cost of pose accuracy and a slightly lower detection rate. Decoding still uses the full image.
  // 1 = full resolution (best corners; what the upstream regression data uses).
  float quad_decimate = 2.0f;
  // Gaussian blur (standard deviation, px) of the image used for quad detection. Very noisy
  // images benefit from ~0.8; 0 = none. A negative value sharpens.
  float quad_sigma = 0.0f;
  // Worker threads of the detector.
  int nthreads = 1;
  // Snap the quad edges to nearby strong gradients: cheap and recommended when decimating
  // (the initial quad is then coarse). libapriltag ignores it when quad_decimate = 1.
  bool refine_edges = true;
  // Sharpening of the sampled tag payload before decoding: helps small tags, may hurt in poor
  // light. libapriltag's default 0.25.
  double decode_sharpening = 0.25;
  // Bit errors corrected when decoding. Larger values admit more false positives and cost a lot
  // of memory (>= 3 is prohibitive for 36h11); 2 is libapriltag's default.
  int max_hamming = 2;
};

struct TagDetection {
  int id = -1;
  int hamming = 0;              // bit errors corrected
  float decision_margin = 0.f;  // mean |bit intensity - threshold|; higher = better decode
  // Corners p[0..3] in px (origin at the top-left pixel's centre), libapriltag's order: the
  // images of the ideal tag corners (-1, 1), (1, 1), (1, -1), (-1, -1), i.e. in the tag's
  // canonical image (apriltag_to_image) bottom-left, bottom-right, top-right, top-left:
  // counter-clockwise as seen on screen (y down).
  std::array<cv::Point2d, 4> corners;
  cv::Point2d center;
};

// Families are created by name; InputError for an unknown name.
class AprilTagFamily {
 public:
  explicit AprilTagFamily(const std::string& name);
  ~AprilTagFamily();
  AprilTagFamily(const AprilTagFamily&) = delete;
  AprilTagFamily& operator=(const AprilTagFamily&) = delete;
  apriltag_family* get() const { return family_; }
  const std::string& name() const { return name_; }
  int num_codes() const;

 private:
  std::string name_;
  apriltag_family* family_ = nullptr;
  void (*destroy_)(apriltag_family*) = nullptr;
};

// Names AprilTagFamily accepts.
const std::vector<std::string>& SupportedTagFamilies();

class AprilTagDetector {
 public:
  // InputError for an unknown family or an option out of range (quad_decimate < 1,
  // nthreads < 1, max_hamming outside 0..3).
  explicit AprilTagDetector(const AprilTagOptions& options = AprilTagOptions());
  ~AprilTagDetector();
  AprilTagDetector(const AprilTagDetector&) = delete;
  AprilTagDetector& operator=(const AprilTagDetector&) = delete;

  // Detects tags in an 8-bit single-channel image, continuous or not (any row stride, e.g. an
  // ROI); detections in the order libapriltag returns them. Corners are in the coordinates of
  // `grey` (an ROI's own origin). std::invalid_argument for another image type.
  std::vector<TagDetection> Detect(const cv::Mat& grey);

  const AprilTagOptions& options() const { return options_; }

 private:
  AprilTagOptions options_;
  std::unique_ptr<AprilTagFamily> family_;
  apriltag_detector* detector_ = nullptr;
};

// The family's canonical image of tag `id` (apriltag_to_image: one pixel per bit cell,
// total_width x total_width, white border included) as an 8-bit cv::Mat. InputError for an id
// outside the family.
cv::Mat RenderTag(const AprilTagFamily& family, int id);
// Cells between the outer edges of the black border (width_at_border) and the total width of
// RenderTag's image (total_width), in cells.
int TagBorderWidthCells(const AprilTagFamily& family);
int TagTotalWidthCells(const AprilTagFamily& family);

}  // namespace ofsfuse::frontend
