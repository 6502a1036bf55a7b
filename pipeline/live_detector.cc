#include "pipeline/live_detector.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <deque>
#include <exception>
#include <filesystem>
#include <map>
#include <thread>

#include <fmt/core.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/error.h"
#include "frontend/apriltag_detector.h"
#include "io/csv.h"
#include "io/files.h"
#include "pipeline/latency_histogram.h"

namespace ofsfuse::pipeline {

void PaceAnchor::Set(LiveClock::time_point wall0, double t0) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (set_) return;
    wall0_ = wall0;
    t0_ = t0;
    set_ = true;
  }
  cv_.notify_all();
}

bool PaceAnchor::Wait(LiveClock::time_point* wall0, double* t0, const std::atomic<bool>& stop) {
  std::unique_lock<std::mutex> lock(mutex_);
  while (!set_ && !stop) cv_.wait_for(lock, std::chrono::milliseconds(20));
  if (!set_) return false;
  *wall0 = wall0_;
  *t0 = t0_;
  return true;
}

void PaceAnchor::End(double t_end) {
  t_end_ = t_end;
  ended_ = true;
}

bool PaceAnchor::IsAfterEnd(double t) const { return ended_ && t > t_end_; }

namespace {

bool IsCharDevice(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISCHR(st.st_mode);
}

// Waits until the frame stamped t is due; false when stopped first.
class Pacer {
 public:
  Pacer(std::optional<double> rate, std::shared_ptr<PaceAnchor> anchor)
      : rate_(rate), anchor_(std::move(anchor)) {}
  bool Wait(double t, const std::atomic<bool>& stop) {
    if (!rate_) return !stop;
    if (!anchored_) {
      if (anchor_) {
        if (!anchor_->Wait(&wall0_, &t0_, stop)) return false;
      } else {
        wall0_ = LiveClock::now();
        t0_ = t;
      }
      anchored_ = true;
    }
    const auto due = wall0_ + std::chrono::duration_cast<LiveClock::duration>(
                                  std::chrono::duration<double>((t - t0_) / *rate_));
    while (!stop && LiveClock::now() < due) {
      if (anchor_ && anchor_->IsAfterEnd(t)) return false;
      std::this_thread::sleep_for(
          std::min<LiveClock::duration>(due - LiveClock::now(), std::chrono::milliseconds(20)));
    }
    return !stop && !(anchor_ && anchor_->IsAfterEnd(t));
  }
  bool paced() const { return rate_.has_value(); }

 private:
  std::optional<double> rate_;
  std::shared_ptr<PaceAnchor> anchor_;
  bool anchored_ = false;
  LiveClock::time_point wall0_;
  double t0_ = 0.0;
};

class FramesCsvSource : public FrameSource {
 public:
  FramesCsvSource(const std::string& path, const LiveSourceOptions& o)
      : path_(path), frames_(ReadFramesCsv(path)), pacer_(o.rate, o.anchor) {}
  bool Next(LiveFrame* f, const std::atomic<bool>& stop) override {
    if (next_ >= frames_.size()) return false;
    const FrameRef& ref = frames_[next_];
    if (!pacer_.Wait(ref.t, stop)) return false;
    f->grey = cv::imread(ref.file, cv::IMREAD_GRAYSCALE);
    if (f->grey.empty()) {
      throw InputError(fmt::format("{}: cannot read image (frame {} of {})", ref.file, next_ + 1,
                                   path_));
    }
    f->t_capture = ref.t;
    f->name = ref.file;
    f->captured = LiveClock::now();
    ++next_;
    return true;
  }
  bool real_time() const override { return pacer_.paced(); }
  long size() const override { return static_cast<long>(frames_.size()); }

 private:
  std::string path_;
  std::vector<FrameRef> frames_;
  size_t next_ = 0;
  Pacer pacer_;
};

class VideoSource : public FrameSource {
 public:
  VideoSource(const std::string& path, const LiveSourceOptions& o)
      : path_(path), pacer_(o.rate, o.anchor) {
    if (!std::filesystem::is_regular_file(path)) {
      throw InputError(path + ": no such video file (a live source is a V4L2 device, a "
                       "frames.csv or a video file)");
    }
    std::string times = o.times;
    if (times.empty()) {
      const auto beside = std::filesystem::path(path).parent_path() / "video_times.csv";
      if (std::filesystem::is_regular_file(beside)) times = beside.string();
    }
    if (!times.empty()) {
      times_ = ReadVideoTimes(times);
      times_path_ = times;
    }
    if (!cap_.open(path) || !cap_.isOpened()) {
      throw InputError(path + ": cannot open video (OpenCV VideoCapture)");
    }
    fps_ = cap_.get(cv::CAP_PROP_FPS);
    if (times_.empty() && !(fps_ > 0.0)) {
      throw InputError(path + ": the video has no frame rate; give its frame times (--times, "
                       "a CSV with a column t)");
    }
  }
  bool Next(LiveFrame* f, const std::atomic<bool>& stop) override {
    if (stop) return false;
    if (!cap_.read(frame_)) return false;
    if (!times_.empty() && k_ >= times_.size()) {
      throw InputError(fmt::format("{}: more frames than the {} rows of {}", path_, times_.size(),
                                   times_path_));
    }
    const double t = times_.empty() ? static_cast<double>(k_) / fps_ : times_[k_];
    if (!pacer_.Wait(t, stop)) return false;
    if (frame_.channels() == 1) {
      f->grey = frame_.clone();
    } else {
      cv::cvtColor(frame_, f->grey, cv::COLOR_BGR2GRAY);
    }
    f->t_capture = t;
    f->name = fmt::format("{}#{}", path_, k_);
    f->captured = LiveClock::now();
    ++k_;
    return true;
  }
  bool real_time() const override { return pacer_.paced(); }
  long size() const override { return static_cast<long>(times_.size()); }

 private:
  std::string path_, times_path_;
  cv::VideoCapture cap_;
  std::vector<double> times_;
  double fps_ = 0.0;
  size_t k_ = 0;
  cv::Mat frame_;
  Pacer pacer_;
};

class DeviceSource : public FrameSource {
 public:
  DeviceSource(const std::string& path, const LiveSourceOptions& o) : path_(path) {
    // The system's reason first (no such device, permission): VideoCapture only says "false".
    const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK);
    if (fd < 0) {
      throw InputError(fmt::format("{}: cannot open camera device: {}", path,
                                   std::strerror(errno)));
    }
    ::close(fd);
    if (!cap_.open(path, cv::CAP_V4L2) || !cap_.isOpened()) {
      throw InputError(path + ": cannot open as a V4L2 camera (OpenCV VideoCapture, CAP_V4L2)");
    }
    if (o.width > 0) cap_.set(cv::CAP_PROP_FRAME_WIDTH, o.width);
    if (o.height > 0) cap_.set(cv::CAP_PROP_FRAME_HEIGHT, o.height);
    if (o.fps > 0.0) cap_.set(cv::CAP_PROP_FPS, o.fps);
  }
  bool Next(LiveFrame* f, const std::atomic<bool>& stop) override {
    if (stop || !cap_.read(frame_)) return false;
    const double ms = cap_.get(cv::CAP_PROP_POS_MSEC);
    f->captured = LiveClock::now();
    f->t_capture = ms > 0.0 ? ms * 1e-3
                            : std::chrono::duration<double>(f->captured.time_since_epoch()).count();
    if (frame_.channels() == 1) {
      f->grey = frame_.clone();
    } else {
      cv::cvtColor(frame_, f->grey, cv::COLOR_BGR2GRAY);
    }
    f->name = fmt::format("{}#{}", path_, k_++);
    return true;
  }
  bool real_time() const override { return true; }

 private:
  std::string path_;
  cv::VideoCapture cap_;
  cv::Mat frame_;
  long k_ = 0;
};

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

std::unique_ptr<FrameSource> OpenFrameSource(const std::string& source,
                                             const LiveSourceOptions& options) {
  if (source.empty()) throw InputError("live source: empty (a device, a frames.csv or a video)");
  if (source.rfind("/dev/", 0) == 0 || IsCharDevice(source)) {
    return std::make_unique<DeviceSource>(source, options);
  }
  if (EndsWith(source, ".csv")) return std::make_unique<FramesCsvSource>(source, options);
  return std::make_unique<VideoSource>(source, options);
}

namespace {

// The frames between the source, the workers and the in-order solve.
class Pipeline {
 public:
  struct Slot {
    bool done = false, dropped = false;
    LiveFrame frame;  // grey released after detection
    std::vector<frontend::TagDetection> dets;
  };

  // capacity: queued frames; max_in_flight: frames taken by the workers and not yet handed to
  // the solve (detecting, or detected and waiting for an earlier frame): with one more in the
  // solve, at most capacity + max_in_flight + 1 frames are held whatever the timing.
  Pipeline(int capacity, int max_in_flight, bool real_time, const frontend::RoiOptions& roi,
           int roi_align_px, std::function<void(long)> before_detect)
      : capacity_(capacity),
        max_in_flight_(max_in_flight),
        real_time_(real_time),
        predictor_(roi, roi_align_px),
        before_detect_(std::move(before_detect)) {}

  // Source thread. Waits for room (not real time) or pushes out the oldest (real time).
  void Push(LiveFrame f) {
    std::unique_lock<std::mutex> lock(mutex_);
    if (!real_time_) {
      room_.wait(lock, [&] { return static_cast<int>(queue_.size()) < capacity_ || failed_; });
    } else if (static_cast<int>(queue_.size()) >= capacity_) {
      const long old = queue_.front();
      queue_.pop_front();
      Slot& s = slots_[old];
      s.dropped = s.done = true;
      finished_[old] = Finished{true, 0.0, {}};
      s.frame.grey.release();
      ++dropped_;
      solved_.notify_all();
    }
    const long seq = next_seq_++;
    slots_[seq].frame = std::move(f);
    queue_.push_back(seq);
    max_queued_ = std::max(max_queued_, static_cast<int>(queue_.size()));
    work_.notify_one();
  }
  void Close() {
    std::lock_guard<std::mutex> lock(mutex_);
    closed_ = true;
    work_.notify_all();
    solved_.notify_all();
  }
  void Fail(std::exception_ptr e) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!error_) error_ = e;
    failed_ = true;
    work_.notify_all();
    solved_.notify_all();
    room_.notify_all();
  }
  bool failed() {
    std::lock_guard<std::mutex> lock(mutex_);
    return failed_;
  }
  std::exception_ptr error() {
    std::lock_guard<std::mutex> lock(mutex_);
    return error_;
  }

  // Worker thread: detects queued frames until closed and empty (or failed).
  void Work(const frontend::AprilTagOptions& tag, const FrameFixer& fixer) {
    try {
      frontend::AprilTagDetector detector(tag);
      for (;;) {
        long seq;
        cv::Mat grey;
        std::string name;
        double t = 0.0;
        frontend::RoiPlan plan;
        {
          std::unique_lock<std::mutex> lock(mutex_);
          work_.wait(lock, [&] {
            return (!queue_.empty() && in_flight_ < max_in_flight_) ||
                   (closed_ && queue_.empty()) || failed_;
          });
          if (failed_ || queue_.empty()) return;
          seq = queue_.front();
          queue_.pop_front();
          ++in_flight_;
          grey = slots_[seq].frame.grey;
          name = slots_[seq].frame.name;
          t = slots_[seq].frame.t_capture;
          // Frame seq is predicted from the frames up to seq - workers, applied in order: the
          // same plan whichever worker finishes first, so a replay repeats bit for bit; with
          // one worker, the previous frame, as `detect --frames`. Frames are handed to the solve
          // in order, so the ones in flight are the last taken: with none dropped (a file at
          // max) and at most `workers` in flight, those up to seq - workers are all finished
          // and this does not wait. After a drop it may wait for a frame another worker is
          // detecting (a real-time run, whose drops depend on timing anyway).
          const long base = seq - max_in_flight_;
          solved_.wait(lock, [&] { return failed_ || ApplyFinishedThrough(base); });
          if (failed_) return;
          plan = predictor_.Plan(t, grey.size());
          room_.notify_one();
        }
        if (before_detect_) before_detect_(seq);
        fixer.CheckSize(grey, name);
        frontend::RoiFrameStats roi_stats;
        std::vector<frontend::TagDetection> dets =
            frontend::DetectWithPlan(detector, grey, plan, &roi_stats);
        {
          std::lock_guard<std::mutex> lock(mutex_);
          finished_[seq] = Finished{false, t, dets};
          full_searches_ += roi_stats.full;
          roi_fallbacks_ += roi_stats.fallback;
          Slot& s = slots_[seq];
          s.dets = std::move(dets);
          s.frame.grey.release();
          s.done = true;
          solved_.notify_all();
        }
      }
    } catch (...) {
      Fail(std::current_exception());
    }
  }

  // Solving thread: the next slot in order when it is done; false at the end.
  bool NextDone(Slot* out) {
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      if (failed_) return false;
      auto it = slots_.find(next_out_);
      if (it != slots_.end() && it->second.done) {
        *out = std::move(it->second);
        slots_.erase(it);
        ++next_out_;
        if (!out->dropped) {
          --in_flight_;
          work_.notify_all();
        }
        return true;
      }
      if (closed_ && next_out_ >= next_seq_) return false;
      solved_.wait(lock);
    }
  }

  long dropped() {
    std::lock_guard<std::mutex> lock(mutex_);
    return dropped_;
  }
  int max_queued() {
    std::lock_guard<std::mutex> lock(mutex_);
    return max_queued_;
  }
  long full_searches() {
    std::lock_guard<std::mutex> lock(mutex_);
    return full_searches_;
  }
  long roi_fallbacks() {
    std::lock_guard<std::mutex> lock(mutex_);
    return roi_fallbacks_;
  }

 private:
  const int capacity_;
  const int max_in_flight_;
  const bool real_time_;
  // Detected (or dropped) frames not yet applied to the predictor, by index.
  struct Finished {
    bool dropped = false;
    double t = 0.0;
    std::vector<frontend::TagDetection> dets;
  };
  // Applies the finished frames up to `last` in order; false while one of them is not finished.
  bool ApplyFinishedThrough(long last) {
    while (next_apply_ <= last) {
      const auto it = finished_.find(next_apply_);
      if (it == finished_.end()) return false;
      if (!it->second.dropped) predictor_.Update(it->second.t, it->second.dets);
      finished_.erase(it);
      ++next_apply_;
    }
    return true;
  }
  frontend::TagPredictor predictor_;  // under mutex_
  std::map<long, Finished> finished_;
  long next_apply_ = 0;
  std::function<void(long)> before_detect_;
  int in_flight_ = 0;
  long full_searches_ = 0, roi_fallbacks_ = 0;
  std::mutex mutex_;
  std::condition_variable work_, solved_, room_;
  std::deque<long> queue_;     // frames waiting for a worker
  std::map<long, Slot> slots_;  // taken, not yet handed out in order
  long next_seq_ = 0, next_out_ = 0, dropped_ = 0;
  int max_queued_ = 0;
  bool closed_ = false, failed_ = false;
  std::exception_ptr error_;
};

}  // namespace

namespace {

// What RunLiveDetector and CheckLiveDetectorInputs refuse before the first frame.
void CheckLiveOptions(const LiveDetectorOptions& options) {
  if (options.workers < 1 || options.workers > 64) {
    throw InputError(fmt::format("--workers: expected 1..64, got {}", options.workers));
  }
  if (options.queue < 0) throw InputError(fmt::format("--queue: expected >= 0, got {}", options.queue));
}
void CheckLiveFixer(const FrameFixer& fixer, const std::string& markers_yaml) {
  if (fixer.multi_robot()) {
    throw InputError(markers_yaml + ": `robots` (several robots) is not supported live yet; "
                                    "detect the frames with ofsfuse detect --frames");
  }
  frontend::AprilTagDetector check(fixer.tag_options());  // bad options fail here, not in a worker
}

}  // namespace

void CheckLiveDetectorInputs(const std::string& camera_yaml, const std::string& markers_yaml,
                             const LiveDetectorOptions& options) {
  CheckLiveOptions(options);
  CheckLiveFixer(FrameFixer(camera_yaml, markers_yaml, options.detect), markers_yaml);
}

LiveStats RunLiveDetector(FrameSource& source, const std::string& camera_yaml,
                          const std::string& markers_yaml, const LiveDetectorOptions& options,
                          const std::function<void(const LiveResult&)>& on_result,
                          const std::atomic<bool>& stop) {
  CheckLiveOptions(options);
  FrameFixer fixer(camera_yaml, markers_yaml, options.detect);
  CheckLiveFixer(fixer, markers_yaml);
  LiveStats stats;
  stats.queue_capacity = options.queue > 0 ? options.queue : options.workers;
  Pipeline pipe(stats.queue_capacity, options.workers, source.real_time(), options.detect.roi,
                frontend::RoiAlignment(fixer.tag_options()), options.before_detect);
  const double shift = options.exposure_offset_s + options.time_offset_s;
  const auto wall0 = LiveClock::now();
  LatencyHistogram latency;
  long detected = 0, fixes = 0, rejected = 0;

  std::vector<std::thread> workers;
  for (int i = 0; i < options.workers; ++i) {
    workers.emplace_back([&pipe, &fixer] { pipe.Work(fixer.tag_options(), fixer); });
  }
  std::thread solver([&] {
    try {
      Pipeline::Slot slot;
      DetectResult r;
      long frame = -1;
      while (pipe.NextDone(&slot)) {
        ++frame;
        if (slot.dropped) continue;
        LiveResult out;
        out.frame = frame;
        const size_t n_fix = r.fixes.size();
        const double t = slot.frame.t_capture + shift;
        out.has_fix = fixer.Solve(slot.dets, t, slot.frame.name, &r);
        if (out.has_fix) {
          out.fix = r.fixes[n_fix];
          r.fixes.clear();
          ++fixes;
        } else {
          out.rejected = r.rejected.back();
          r.rejected.clear();
          ++rejected;
        }
        ++detected;
        out.latency_s =
            std::chrono::duration<double>(LiveClock::now() - slot.frame.captured).count();
        latency.Add(out.latency_s);
        on_result(out);
      }
    } catch (...) {
      pipe.Fail(std::current_exception());
    }
  });

  long frames = 0;
  try {
    LiveFrame f;
    while (!stop && !pipe.failed() && source.Next(&f, stop)) {
      ++frames;
      pipe.Push(std::move(f));
      f = LiveFrame();
    }
  } catch (...) {
    pipe.Fail(std::current_exception());
  }
  pipe.Close();
  for (std::thread& w : workers) w.join();
  solver.join();
  if (std::exception_ptr e = pipe.error()) std::rethrow_exception(e);
  stats.frames = frames;
  stats.detected = detected;
  stats.fixes = fixes;
  stats.rejected = rejected;
  stats.dropped = pipe.dropped();
  stats.max_queued = pipe.max_queued();
  stats.full_searches = pipe.full_searches();
  stats.roi_fallbacks = pipe.roi_fallbacks();
  stats.latency_p50_s = latency.Percentile(0.5);
  stats.latency_p99_s = latency.Percentile(0.99);
  stats.latency_max_s = latency.Percentile(1.0);
  stats.wall_s = std::chrono::duration<double>(LiveClock::now() - wall0).count();
  return stats;
}

}  // namespace ofsfuse::pipeline
