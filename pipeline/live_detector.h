// The live detector behind `ofsfuse detect --live SOURCE` and `ofsfuse online --camera
// live:SOURCE` (docs/live.md): frames from a source, AprilTag detection on a pool of worker
// threads, the per-frame solve (pipeline/detect.h FrameFixer) in frame order, one camera.csv
// row per fix handed to a callback as soon as it is solved.
//
// Sources (OpenFrameSource):
//   - a V4L2 device (/dev/videoN, or any character device): cv::VideoCapture with CAP_V4L2 at
//     the requested width/height/fps; the capture time is the driver's buffer timestamp
//     (CAP_PROP_POS_MSEC, CLOCK_MONOTONIC), or the host's steady clock when the driver gives none;
//   - a frames.csv (t,file): the images, each released at its row's t;
//   - a video file (anything else): frame k at row k of a times file (one column t: the
//     video_times.csv of a run folder, or the frames.csv written beside the video by
//     `ofsfuse simulate --video`), or at k / fps without one.
// A file source is paced at `rate` (data time per wall time; nullopt: as fast as the pool takes
// frames, none dropped). A device or a paced file is real time: a frame captured while the
// queue is full pushes out the oldest queued one, which is dropped and counted. The queue
// holds at most `queue` frames and a worker takes a frame only while fewer than `workers` are
// taken and not yet solved, so at most queue + workers + 1 frames are held at any time and the
// latency from capture to the fix's row is bounded by about (queue + workers) detection times.
// Detection uses regions of interest around the tags of the newest finished frame
// (DetectOptions::roi, frontend/roi_tracker.h).
//
// Clock model. The fix's t is on the OFS clock at mid-exposure:
//     t_fix = t_capture + exposure_offset_s + time_offset_s
// t_capture is the source's stamp (the frames.csv or times row, or the device's buffer
// timestamp); exposure_offset_s is the fixed delay from that stamp to mid-exposure (negative
// when the stamp is taken at the end of the readout, e.g. -exposure/2 - readout); time_offset_s
// is td, the camera clock's offset that `ofsfuse smooth --estimate-time-offset` reports
// (`time_offset_s`: a fix stamped t shows the pose at t + td), plus, for a device, the offset
// from CLOCK_MONOTONIC to the OFS clock.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/types.h"
#include "pipeline/detect.h"

namespace ofsfuse::pipeline {

using LiveClock = std::chrono::steady_clock;

// One frame from a source.
struct LiveFrame {
  cv::Mat grey;                  // CV_8UC1
  double t_capture = 0.0;        // the source's stamp, s
  std::string name;              // image file, "video.mkv#k" or "/dev/video0#k"
  LiveClock::time_point captured;  // when the frame became available (latency origin)
};

// Where data time meets wall time for a paced file source: the frame stamped t is due at
// wall0 + (t - t0) / rate. Shared with `ofsfuse online` so that the OFS replay and the frames
// run on one clock; without it the source anchors at its first frame.
class PaceAnchor {
 public:
  void Set(LiveClock::time_point wall0, double t0);
  // Waits until Set() was called or *stop; false when stopped.
  bool Wait(LiveClock::time_point* wall0, double* t0, const std::atomic<bool>& stop);
  // The other stream ended at data time t_end: frames stamped later are not taken (the source
  // ends), so a replay finishes the frames up to the end of the OFS log and no more.
  void End(double t_end);
  bool IsAfterEnd(double t) const;

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  bool set_ = false;
  std::atomic<bool> ended_{false};
  std::atomic<double> t_end_{0.0};
  LiveClock::time_point wall0_;
  double t0_ = 0.0;
};

struct LiveSourceOptions {
  std::optional<double> rate;  // file sources: data time per wall time; nullopt = max
  std::string times;           // video: a CSV with a column t (empty: video_times.csv beside
                               // the video if present, else k / fps)
  int width = 0, height = 0;   // device: requested size (0: the driver's default)
  double fps = 0.0;            // device: requested rate (0: the driver's default)
  std::shared_ptr<PaceAnchor> anchor;  // paced file sources; null: anchor at the first frame
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // The next frame, waiting until it is due (paced sources); false at the end or when *stop.
  // InputError for a frame that cannot be read.
  virtual bool Next(LiveFrame* frame, const std::atomic<bool>& stop) = 0;
  // True: frames come in real time whether or not the pool keeps up (drop when behind).
  virtual bool real_time() const = 0;
  // Frames in the source, if known (progress); 0 otherwise.
  virtual long size() const { return 0; }
};

// Opens SOURCE (see above). InputError naming the source, with the system's error text for a
// device that cannot be opened, before any frame is read.
std::unique_ptr<FrameSource> OpenFrameSource(const std::string& source,
                                             const LiveSourceOptions& options);

struct LiveDetectorOptions {
  DetectOptions detect;
  int workers = 2;        // detection threads, one frame each (libapriltag nthreads: detect.tag)
  int queue = 0;          // frames waiting for a worker; 0: = workers
  double exposure_offset_s = 0.0;
  double time_offset_s = 0.0;
  // Instrumentation: called by a worker with the frame's index just before it detects the
  // frame (after taking it from the queue). Tests hold a worker here to build an exact
  // schedule of drops (live_detector_test); empty: none.
  std::function<void(long frame)> before_detect;
};

// One frame's outcome, in frame order.
struct LiveResult {
  long frame = 0;            // 0-based index in the source (dropped frames count too)
  bool has_fix = false;
  CameraFix fix;             // has_fix: t on the OFS clock (clock model above), with covariance
  RejectedFrame rejected;    // !has_fix: why (t likewise corrected)
  double latency_s = 0.0;    // from capture to the solve's end (before the callback)
};

struct LiveStats {
  long frames = 0;           // taken from the source
  long detected = 0;         // went through detection
  long fixes = 0;
  long rejected = 0;         // detected, no fix (no ground or body tag, tilt)
  long dropped = 0;          // fell behind: pushed out of the full queue, never detected
  int queue_capacity = 0;
  int max_queued = 0;        // the most frames ever waiting
  long full_searches = 0;    // frames searched whole (ROI off, periodic, lost tag)
  long roi_fallbacks = 0;    // of which: a predicted tag was not in its ROI
  double latency_p50_s = 0.0, latency_p99_s = 0.0, latency_max_s = 0.0;  // over detected frames
  double wall_s = 0.0;
};

// The checks RunLiveDetector makes before its first frame (--workers, --queue, camera.yaml,
// markers.yaml, no `robots`, the detector options), for a caller to make before it opens its
// outputs: a bad input is an InputError with nothing written. Throws what RunLiveDetector would.
void CheckLiveDetectorInputs(const std::string& camera_yaml, const std::string& markers_yaml,
                             const LiveDetectorOptions& options);

// Runs `source` to its end or until *stop (then the frames already taken are finished and
// reported). on_result is called from one thread, in frame order, for every detected frame
// (not the dropped ones). Throws InputError for a bad frame (wrong size, unreadable file),
// after stopping the pool.
LiveStats RunLiveDetector(FrameSource& source, const std::string& camera_yaml,
                          const std::string& markers_yaml, const LiveDetectorOptions& options,
                          const std::function<void(const LiveResult&)>& on_result,
                          const std::atomic<bool>& stop);

}  // namespace ofsfuse::pipeline
