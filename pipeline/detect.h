// Camera fixes from the frames of a run folder: the loop of `ofsfuse detect` (AprilTags, ground
// PnP -> T_CG, planar 3-DoF body fit or 6-DoF PnP + projection, frontend/), as a library call
// that reports every frame without a fix instead of printing it, and that also reads a video.
#pragma once

#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/types.h"
#include "frontend/apriltag_detector.h"
#include "frontend/camera_model.h"
#include "frontend/markers.h"
#include "frontend/planar_pnp.h"
#include "frontend/roi_tracker.h"
#include "frontend/tag_pose.h"

namespace ofsfuse::pipeline {

struct FrameRef {
  double t = 0.0;
  std::string file;  // absolute, or relative to the working directory
};

// frames.csv: header t,file; t strictly increasing; file relative to the csv's folder. Throws
// InputError("PATH:LINE:COLUMN: ...").
std::vector<FrameRef> ReadFramesCsv(const std::string& path);
// video_times.csv: a header with a column t (other columns ignored: a frames.csv works too),
// one row per frame of the video, t strictly increasing.
std::vector<double> ReadVideoTimes(const std::string& path);

// The default corner sigma of `detect` (and `run`, `online --camera live:`), px: not the corner
// noise (libapriltag's corners are good to ~0.05-0.3 px, frontend::PnpOptions' 0.3) but the
// sigma that makes the fixes' covariance cover a lab's errors (calibration, ground-tag survey,
// body-tag placement: docs/lab_errors.md). On rendered lab frames, seeds 1-8 and 21-28 gave
// 1.75 px; on held-out seeds 31-46 the fixes' mean NEES is then inside its 95 % band
// (tests/pipeline/lab_run_test.cc), while 0.3 px is ~40x overconfident. Ideal rendered frames
// (`simulate --images --ideal-camera`) are then ~30x conservative: give --corner-sigma 0.3.
constexpr double kLabCornerSigmaPx = 1.75;
inline frontend::PnpOptions DefaultDetectPnp() {
  frontend::PnpOptions p;
  p.corner_sigma_px = kLabCornerSigmaPx;
  return p;
}

struct DetectOptions {
  frontend::AprilTagOptions tag;  // family is taken from markers.yaml
  frontend::PnpOptions pnp = DefaultDetectPnp();
  // Detection in regions of interest around the tags predicted from the previous frame, with
  // a full-frame search when a tag is lost and periodically (frontend/roi_tracker.h): the same
  // fixes within the detector's noise at ~1/5 of the CPU (bench/README.md). --roi on|off.
  frontend::RoiOptions roi;
  bool planar = true;          // planar 3-DoF body fit (default) or 6-DoF PnP + projection
  bool fixed_ground = false;   // T_CG once, from the first frame with ground tags
  double max_tilt_deg = 5.0;   // 6-DoF only: drop fixes whose body z axis tilts more than this
};

// Every option that changes the fixes (not nthreads), for sidecars and stage keys.
nlohmann::json DetectOptionsJson(const DetectOptions& o);

// A frame that gave no fix, and why.
struct RejectedFrame {
  enum Kind { kNoGround, kNoBody, kTilted };
  double t = 0.0;
  std::string file;  // image file, or "video.mp4#k"
  std::string reason;  // "no ground tag seen yet" | "no body tag" | "body tilt X deg > Y deg"
  Kind kind = kNoGround;  // the reason, for counting
};

// How well a fix's frame was seen, for progress lines and diagnostics.
struct FixStats {
  int tags = 0;               // tags detected in the frame (any id)
  int body_corners_used = 0;  // planar: corners in the fit; 6-DoF: PnP inliers
  int body_corners_seen = 0;  // corners of the body tags detected
  double body_rms_px = 0.0;   // reprojection RMS of the body fit
  double tilt_deg = 0.0;      // 6-DoF: body z axis to the table normal; planar: 0
  // Several robots: d fix / d (rvec_CG, tvec_CG) of the planar fit (frontend/planar_pnp.h).
  Eigen::Matrix<double, 3, 6> ground_jacobian = Eigen::Matrix<double, 3, 6>::Zero();
};

// Several robots: a frame with >= 1 robot fix (every such frame: camera.csv's fixes and
// camera_frames.csv's rows describe the same frames; a T_CG reused from an earlier frame gives
// that fit's covariance, the rows of frames sharing one fit then correlated, unmodelled).
// Its error d_g (6-vector of rvec, tvec) moves robot r's fix by G_r d_g (FixStats::
// ground_jacobian), so two fixes of the frame have the cross-covariance G_a ground_cov G_b^T.
// camera_frames.csv holds its rigid 2-D part (docs/multi_robot.md "Detection"):
//   Sigma_f = B ground_cov B^T,  B = (sum_r J_r^T J_r)^-1 sum_r J_r^T G_r
// (the least-squares rigid motion of G that moves each fix of the frame by G_r d_g; J_r of
// io::SharedJacobian at the fix), exact for one robot; each fix's camera.csv covariance is its
// corner-noise part plus J_r Sigma_f J_r^T.
struct SharedFrameError {
  double t = 0.0;
  Cov3 cov = Cov3::Zero();  // Sigma_f
  Eigen::Matrix<double, 6, 6> ground_cov = Eigen::Matrix<double, 6, 6>::Zero();
  int fixes = 0;
};

struct DetectResult {
  std::vector<CameraFix> fixes;  // with covariance
  std::vector<FixStats> fix_stats;  // one per fix, in the same order
  std::vector<RejectedFrame> rejected;
  int frames = 0;
  double mean_body_rms_px = 0.0;  // over the fixes
  std::string family;  // the tag family of markers.yaml
  // Several robots (markers.yaml with `robots`; planar pose only): up to one fix per robot per
  // frame, in the map's robot order within a frame; fix k is robots[fix_robot[k]]'s. A frame
  // with some robots unseen adds a RejectedFrame kNoBody per missing robot (reason "robot R:
  // no body tag") and still gives the others' fixes. One-robot maps: both empty.
  std::vector<std::string> robots;
  std::vector<int> fix_robot;
  std::vector<SharedFrameError> shared;  // one per frame with a fix
};

// The per-frame steps after tag detection, in frame order (the ground pose T_CG carries over
// from frame to frame): ground PnP, then the planar body fit or 6-DoF PnP + projection. Split
// from the detection so that a pool can detect frames in parallel (pipeline/live_detector.h)
// and this part still sees them in order: the fixes are then the same as the sequential loop's.
class FrameFixer {
 public:
  // Reads the intrinsics and the marker map (InputError naming the file).
  FrameFixer(const std::string& camera_yaml, const std::string& markers_yaml,
             const DetectOptions& options);
  // The detector options with the family of markers.yaml.
  const frontend::AprilTagOptions& tag_options() const { return tag_options_; }
  const frontend::CameraIntrinsics& camera() const { return camera_; }
  // InputError when the image size differs from the intrinsics.
  void CheckSize(const cv::Mat& grey, const std::string& name) const;
  // Whether markers.yaml has `robots` (then SolveRobots, not Solve).
  bool multi_robot() const { return !markers_.robots.empty(); }
  const std::vector<std::string>& robots() const { return markers_.robots; }
  // One frame's detections: appends a fix (true) or a RejectedFrame (false) to *r. InputError
  // for a multi-robot map.
  bool Solve(const std::vector<frontend::TagDetection>& dets, double t, const std::string& name,
             DetectResult* r);
  // Several robots: every visible robot's fix from the frame's one T_CG, and the frame's
  // SharedFrameError; false when no robot was fixed.
  bool SolveRobots(const std::vector<frontend::TagDetection>& dets, double t,
                   const std::string& name, DetectResult* r);
  // Sets r->mean_body_rms_px over the fixes solved so far.
  void Finish(DetectResult* r) const;

 private:
  std::string camera_yaml_;
  frontend::CameraIntrinsics camera_;
  frontend::MarkerMap markers_;
  DetectOptions options_;
  frontend::AprilTagOptions tag_options_;
  frontend::PlanarPnpOptions planar_options_;
  std::optional<frontend::ObjectPose> ground_;
  double sum_rms_ = 0.0;
  // The frame's T_CG (ground_ updated when the frame has ground tags and !fixed_ground); true
  // when fitted in this frame.
  bool UpdateGround(const std::vector<frontend::TagDetection>& dets);
};

// Runs detection on frames (images read with cv::imread) or on a video (cv::VideoCapture; times
// from video_times, or frame index / fps when empty). Progress every 10% to *log (nullptr: none).
// InputError for an image that cannot be read or whose size differs from the intrinsics, and for
// a video whose frame count differs from video_times.
DetectResult DetectFrames(const std::vector<FrameRef>& frames, const std::string& camera_yaml,
                          const std::string& markers_yaml, const DetectOptions& options,
                          std::ostream* log);
DetectResult DetectVideo(const std::string& video, const std::vector<double>& video_times,
                         const std::string& camera_yaml, const std::string& markers_yaml,
                         const DetectOptions& options, std::ostream* log);

}  // namespace ofsfuse::pipeline
