#include "frontend/apriltag_detector.h"

#include <cstdlib>
#include <stdexcept>

#include <apriltag/apriltag.h>
#include <apriltag/tag16h5.h>
#include <apriltag/tag25h9.h>
#include <apriltag/tag36h10.h>
#include <apriltag/tag36h11.h>
#include <apriltag/tagCircle21h7.h>
#include <apriltag/tagCircle49h12.h>
#include <apriltag/tagCustom48h12.h>
#include <apriltag/tagStandard41h12.h>
#include <apriltag/tagStandard52h13.h>

#include "core/error.h"

namespace ofsfuse::frontend {
namespace {

struct FamilyEntry {
  const char* name;
  apriltag_family_t* (*create)();
  void (*destroy)(apriltag_family_t*);
};

const FamilyEntry kFamilies[] = {
    {"tag36h11", tag36h11_create, tag36h11_destroy},
    {"tag25h9", tag25h9_create, tag25h9_destroy},
    {"tag16h5", tag16h5_create, tag16h5_destroy},
    {"tag36h10", tag36h10_create, tag36h10_destroy},
    {"tagCircle21h7", tagCircle21h7_create, tagCircle21h7_destroy},
    {"tagCircle49h12", tagCircle49h12_create, tagCircle49h12_destroy},
    {"tagStandard41h12", tagStandard41h12_create, tagStandard41h12_destroy},
    {"tagStandard52h13", tagStandard52h13_create, tagStandard52h13_destroy},
    {"tagCustom48h12", tagCustom48h12_create, tagCustom48h12_destroy},
};

// Owns the zarray of detections that apriltag_detector_detect returns.
struct DetectionsDeleter {
  void operator()(zarray_t* z) const { apriltag_detections_destroy(z); }
};
using DetectionsPtr = std::unique_ptr<zarray_t, DetectionsDeleter>;

// Owns an apriltag_to_image result (Debian's lib does not export image_u8_destroy).
struct ImageDeleter {
  void operator()(image_u8_t* im) const {
    if (im) std::free(im->buf);
    std::free(im);
  }
};

}  // namespace

const std::vector<std::string>& SupportedTagFamilies() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> v;
    for (const FamilyEntry& f : kFamilies) v.emplace_back(f.name);
    return v;
  }();
  return names;
}

AprilTagFamily::AprilTagFamily(const std::string& name) : name_(name) {
  for (const FamilyEntry& f : kFamilies) {
    if (name == f.name) {
      family_ = f.create();
      destroy_ = f.destroy;
      break;
    }
  }
  if (!family_) {
    std::string list;
    for (const std::string& n : SupportedTagFamilies()) list += (list.empty() ? "" : ", ") + n;
    throw InputError("unknown AprilTag family '" + name + "' (expected one of " + list + ")");
  }
}

AprilTagFamily::~AprilTagFamily() {
  if (family_) destroy_(family_);
}

int AprilTagFamily::num_codes() const { return static_cast<int>(family_->ncodes); }

AprilTagDetector::AprilTagDetector(const AprilTagOptions& options) : options_(options) {
  if (!(options.quad_decimate >= 1.0f))
    throw InputError("AprilTag quad_decimate must be >= 1, got " +
                     std::to_string(options.quad_decimate));
  if (options.nthreads < 1)
    throw InputError("AprilTag nthreads must be >= 1, got " + std::to_string(options.nthreads));
  if (options.max_hamming < 0 || options.max_hamming > 3)
    throw InputError("AprilTag max_hamming must be in 0..3, got " +
                     std::to_string(options.max_hamming));
  family_ = std::make_unique<AprilTagFamily>(options.family);
  detector_ = apriltag_detector_create();
  if (!detector_) throw std::runtime_error("apriltag_detector_create failed");
  detector_->quad_decimate = options.quad_decimate;
  detector_->quad_sigma = options.quad_sigma;
  detector_->nthreads = options.nthreads;
  detector_->refine_edges = options.refine_edges;
  detector_->decode_sharpening = options.decode_sharpening;
  apriltag_detector_add_family_bits(detector_, family_->get(), options.max_hamming);
}

AprilTagDetector::~AprilTagDetector() {
  // The detector does not free its families; family_ is destroyed after this body.
  if (detector_) apriltag_detector_destroy(detector_);
}

std::vector<TagDetection> AprilTagDetector::Detect(const cv::Mat& grey) {
  if (grey.type() != CV_8UC1 || grey.dims != 2)
    throw std::invalid_argument("AprilTagDetector::Detect: expected an 8-bit 1-channel image");
  if (grey.empty()) return {};
  // libapriltag indexes buf[y * stride + x] and only reads the input image (it decimates or
  // blurs into copies), so a Mat's rows can be wrapped in place whatever its step.
  image_u8_t im{grey.cols, grey.rows, static_cast<int32_t>(grey.step[0]),
                const_cast<uint8_t*>(grey.ptr<uint8_t>(0))};
  DetectionsPtr dets(apriltag_detector_detect(detector_, &im));
  if (!dets) throw std::runtime_error("apriltag_detector_detect failed");
  std::vector<TagDetection> out;
  out.reserve(zarray_size(dets.get()));
  for (int i = 0; i < zarray_size(dets.get()); ++i) {
    apriltag_detection_t* d = nullptr;
    zarray_get(dets.get(), i, &d);
    TagDetection t;
    t.id = d->id;
    t.hamming = d->hamming;
    t.decision_margin = d->decision_margin;
    for (int k = 0; k < 4; ++k) t.corners[k] = cv::Point2d(d->p[k][0], d->p[k][1]);
    t.center = cv::Point2d(d->c[0], d->c[1]);
    out.push_back(t);
  }
  return out;
}

cv::Mat RenderTag(const AprilTagFamily& family, int id) {
  if (id < 0 || id >= family.num_codes())
    throw InputError("tag id " + std::to_string(id) + " is not in " + family.name() + " (0.." +
                     std::to_string(family.num_codes() - 1) + ")");
  std::unique_ptr<image_u8_t, ImageDeleter> im(apriltag_to_image(family.get(), id));
  if (!im) throw std::runtime_error("apriltag_to_image failed");
  cv::Mat wrapped(im->height, im->width, CV_8UC1, im->buf, static_cast<size_t>(im->stride));
  return wrapped.clone();
}

int TagBorderWidthCells(const AprilTagFamily& family) { return family.get()->width_at_border; }
int TagTotalWidthCells(const AprilTagFamily& family) { return family.get()->total_width; }

}  // namespace ofsfuse::frontend
