// The live detector (pipeline/live_detector.h) and `ofsfuse detect --live`: a frames.csv source
// gives the fixes of `detect --frames` (same times, poses to 1e-9), a lossless video the same, a
// lossy (MJPG) video the same within the codec's error, UDP datagrams byte-identical to the CSV
// rows, back-pressure (a source faster than detection drops and counts frames, the backlog
// stays bounded), and a missing camera device is exit code 2 naming it.
#include "pipeline/live_detector.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <fmt/core.h>
#include <opencv2/imgcodecs.hpp>

#include "frontend/frame_renderer.h"
#include "io/files.h"
#include "tests/cli_test_util.h"
#include "tests/pipeline/live_test_util.h"

namespace ofsfuse::pipeline {
namespace {

namespace fs = std::filesystem;
using testutil::RunOfsfuse;
using testutil::Slurp;
using testutil::RunDir;

std::vector<CameraFix> DetectFramesCli(const fs::path& out) {
  const auto r = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                             "--markers", (RunDir() / "markers.yaml").string(), "--frames",
                             (RunDir() / "frames.csv").string(), "--out", out.string()});
  EXPECT_EQ(r.rc, 0) << r.err;
  return io::ReadCameraCsv(out.string());
}

// Same times exactly, poses (x, y in m; yaw in rad) to tol.
void ExpectSameFixes(const std::vector<CameraFix>& a, const std::vector<CameraFix>& b, double tol) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k].t, b[k].t) << k;
    EXPECT_NEAR(a[k].T_GB.x(), b[k].T_GB.x(), tol) << k;
    EXPECT_NEAR(a[k].T_GB.y(), b[k].T_GB.y(), tol) << k;
    EXPECT_NEAR(a[k].T_GB.yaw(), b[k].T_GB.yaw(), tol) << k;
  }
}

std::vector<CameraFix> DetectLiveCsv(const fs::path& out, const std::string& workers,
                                     const std::string& roi = "on") {
  const auto r = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                             "--markers", (RunDir() / "markers.yaml").string(), "--live",
                             (RunDir() / "frames.csv").string(), "--rate", "max", "--workers",
                             workers, "--roi", roi, "--out", out.string()});
  EXPECT_EQ(r.rc, 0) << r.err;
  return io::ReadCameraCsv(out.string());
}

TEST(DetectLive, FramesCsvSourceGivesTheFixesOfDetectFrames) {
  const fs::path d = testutil::ScratchDir("live");
  const std::vector<CameraFix> batch = DetectFramesCli(d / "batch.csv");
  ASSERT_EQ(batch.size(), 15u);
  // At max (no frame dropped) with one worker: each frame's ROIs are predicted from the frame
  // before, as in detect --frames: the same fixes, the same bytes.
  ExpectSameFixes(DetectLiveCsv(d / "live1.csv", "1"), batch, 1e-9);
  EXPECT_EQ(Slurp(d / "live1.csv"), Slurp(d / "batch.csv"));  // the same writer, byte for byte
  const std::string side = Slurp(d / "live1.csv.json");
  EXPECT_NE(side.find("\"dropped\": 0"), std::string::npos) << side;
  // Two workers: frames detected out of order, solved in order; each frame predicted from the
  // one two before. Its ROI fixes are the full frame's within the detector's noise: libapriltag
  // moves a corner by <= 0.054 px (roi_tracker_test), 0.18 of a corner noise of 0.3 px, so each
  // axis within 0.2 of its sd at 0.3 px (the default covariance scaled from the lab's sigma).
  const double scale = 0.3 / DetectOptions().pnp.corner_sigma_px;
  const std::vector<CameraFix> two = DetectLiveCsv(d / "live2.csv", "2");
  ASSERT_EQ(two.size(), batch.size());
  for (size_t k = 0; k < two.size(); ++k) {
    EXPECT_EQ(two[k].t, batch[k].t);
    for (int a = 0; a < 3; ++a) {
      const double e = a == 0 ? two[k].T_GB.x() - batch[k].T_GB.x()
                     : a == 1 ? two[k].T_GB.y() - batch[k].T_GB.y()
                              : two[k].T_GB.yaw() - batch[k].T_GB.yaw();
      EXPECT_LE(std::abs(e), 0.2 * scale * std::sqrt(batch[k].cov(a, a))) << k << " axis " << a;
    }
  }
  // ... and repeats bit for bit (the plans do not depend on which worker finishes first).
  DetectLiveCsv(d / "live2b.csv", "2");
  EXPECT_EQ(Slurp(d / "live2b.csv"), Slurp(d / "live2.csv"));
  // Without ROIs, two workers give detect --frames --roi off's bytes.
  const auto off = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                               "--markers", (RunDir() / "markers.yaml").string(), "--frames",
                               (RunDir() / "frames.csv").string(), "--roi", "off", "--out",
                               (d / "batch_off.csv").string()});
  ASSERT_EQ(off.rc, 0) << off.err;
  DetectLiveCsv(d / "live_off.csv", "2", "off");
  EXPECT_EQ(Slurp(d / "live_off.csv"), Slurp(d / "batch_off.csv"));
}

TEST(DetectLive, LosslessVideoGivesTheSameFixesAndTimes) {
  const fs::path d = testutil::ScratchDir("live");
  const std::vector<CameraFix> batch = DetectFramesCli(d / "batch.csv");
  // The times come from video_times.csv beside the video (written by simulate --video).
  const auto r = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                             "--markers", (RunDir() / "markers.yaml").string(), "--live",
                             (RunDir() / "video.mkv").string(), "--rate", "max", "--workers",
                             "1", "--out", (d / "video.csv").string()});
  ASSERT_EQ(r.rc, 0) << r.err;
  // FFV1 is lossless: the decoded frames are the PNGs' pixels.
  ExpectSameFixes(io::ReadCameraCsv((d / "video.csv").string()), batch, 1e-9);
}

TEST(DetectLive, MjpgVideoGivesTheSameFixesWithinTheCodecError) {
  const fs::path d = testutil::ScratchDir("live");
  const std::vector<CameraFix> batch = DetectFramesCli(d / "batch.csv");
  // The same frames through the lossy codec.
  std::vector<frontend::RenderedFrame> frames;
  for (const FrameRef& f : ReadFramesCsv((RunDir() / "frames.csv").string())) {
    frontend::RenderedFrame r;
    r.t = f.t;
    r.file = fs::relative(f.file, RunDir()).string();
    frames.push_back(r);
  }
  frontend::WriteRenderedVideo(RunDir().string(), frames, (d / "run.avi").string(), "mjpg");
  std::string times = "t\n";
  for (const auto& f : frames) times += fmt::format("{:.9g}\n", f.t);
  testutil::Put(d / "video_times.csv", times);
  const auto r = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                             "--markers", (RunDir() / "markers.yaml").string(), "--live",
                             (d / "run.avi").string(), "--rate", "max", "--out",
                             (d / "mjpg.csv").string()});
  ASSERT_EQ(r.rc, 0) << r.err;
  const std::vector<CameraFix> mjpg = io::ReadCameraCsv((d / "mjpg.csv").string());
  ASSERT_EQ(mjpg.size(), batch.size());
  // JPEG at OpenCV's quality 95 adds about a grey level of error per pixel, less than the
  // rendering's own noise (2 grey levels) that a corner noise of 0.3 px covers: each
  // difference must be within 3 sigma of the fix's standard deviation at 0.3 px per axis (the
  // default covariance scaled from the lab's corner sigma), and not be zero (the codec did
  // change the pixels).
  const double scale = 0.3 / DetectOptions().pnp.corner_sigma_px;
  double sum_sq = 0.0;
  for (size_t k = 0; k < mjpg.size(); ++k) {
    EXPECT_EQ(mjpg[k].t, batch[k].t);
    const double sx = scale * std::sqrt(batch[k].cov(0, 0));
    const double sy = scale * std::sqrt(batch[k].cov(1, 1));
    const double syaw = scale * std::sqrt(batch[k].cov(2, 2));
    EXPECT_LT(std::abs(mjpg[k].T_GB.x() - batch[k].T_GB.x()), 3 * sx) << k;
    EXPECT_LT(std::abs(mjpg[k].T_GB.y() - batch[k].T_GB.y()), 3 * sy) << k;
    EXPECT_LT(std::abs(mjpg[k].T_GB.yaw() - batch[k].T_GB.yaw()), 3 * syaw) << k;
    sum_sq += std::pow(mjpg[k].T_GB.x() - batch[k].T_GB.x(), 2);
  }
  EXPECT_GT(sum_sq, 0.0);
}

// Receives datagrams on 127.0.0.1 (an ephemeral port) until `quiet_ms` pass without one.
class UdpSink {
 public:
  UdpSink() {
    fd_ = ::socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    ::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a);
    socklen_t len = sizeof a;
    ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
    int size = 1 << 20;
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &size, sizeof size);
    timeval tv{0, 200000};
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    thread_ = std::thread([this] {
      char buf[4096];
      while (!done_) {
        const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
        if (n > 0) {
          std::lock_guard<std::mutex> lock(mutex_);
          got_.emplace_back(buf, static_cast<size_t>(n));
        }
      }
    });
  }
  ~UdpSink() {
    done_ = true;
    thread_.join();
    ::close(fd_);
  }
  int port() const { return port_; }
  std::vector<std::string> Take() {
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    std::lock_guard<std::mutex> lock(mutex_);
    return got_;
  }

 private:
  int fd_ = -1, port_ = 0;
  std::atomic<bool> done_{false};
  std::mutex mutex_;
  std::vector<std::string> got_;
  std::thread thread_;
};

TEST(DetectLive, UdpDatagramsAreTheCsvRowsByteForByte) {
  const fs::path d = testutil::ScratchDir("live");
  UdpSink sink;
  const auto r = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                             "--markers", (RunDir() / "markers.yaml").string(), "--live",
                             (RunDir() / "frames.csv").string(), "--rate", "max", "--udp",
                             "127.0.0.1:" + std::to_string(sink.port()), "--out",
                             (d / "live.csv").string()});
  ASSERT_EQ(r.rc, 0) << r.err;
  const std::vector<std::string> got = sink.Take();
  std::vector<std::string> rows;
  std::istringstream in(Slurp(d / "live.csv"));
  for (std::string line; std::getline(in, line);) rows.push_back(line);
  ASSERT_EQ(rows.size(), 16u);  // header + 15 fixes
  ASSERT_EQ(got.size(), rows.size());
  for (size_t k = 0; k < rows.size(); ++k) EXPECT_EQ(got[k], rows[k]) << k;
}

// A source that hands out copies of one frame as fast as it is asked: faster than detection.
class FloodSource : public FrameSource {
 public:
  FloodSource(cv::Mat grey, long n, bool real_time) : grey_(std::move(grey)), n_(n), rt_(real_time) {}
  bool Next(LiveFrame* f, const std::atomic<bool>& stop) override {
    if (stop || taken_ >= n_) return false;
    f->grey = grey_.clone();
    f->t_capture = 0.01 * static_cast<double>(taken_);
    f->name = "flood#" + std::to_string(taken_);
    f->captured = LiveClock::now();
    ++taken_;
    return true;
  }
  bool real_time() const override { return rt_; }
  long taken() const { return taken_; }

 private:
  cv::Mat grey_;
  long n_;
  bool rt_;
  std::atomic<long> taken_{0};
};

// A real-time source whose frames are released against the pool's state, so that what is
// dropped follows from the schedule, not from how fast this build detects. Next(k) waits, before
// releasing frame k, for the event `gate(k)` names (the worker holding a frame, a frame's
// result); the pool reports them through before_detect and the result callback.
class ScheduledSource : public FrameSource {
 public:
  enum class Wait { kNone, kWorkerHolds, kResultOut, kCallbackEntered };
  struct Gate {
    Wait wait = Wait::kNone;
    long frame = -1;  // the frame whose event is awaited
  };
  ScheduledSource(cv::Mat grey, long n, std::function<Gate(long)> gate)
      : grey_(std::move(grey)), n_(n), gate_(std::move(gate)) {}
  bool Next(LiveFrame* f, const std::atomic<bool>& stop) override {
    long k = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (stop || taken_ >= n_) {
        ended_ = true;  // also lets a held worker go
        cv_.notify_all();
        return false;
      }
      k = taken_;
    }
    const Gate g = gate_(k);  // may call Release
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [&] {
      switch (g.wait) {
        case Wait::kWorkerHolds: return held_.count(g.frame) > 0;
        case Wait::kResultOut: return last_out_ >= g.frame;
        case Wait::kCallbackEntered: return entered_.count(g.frame) > 0;
        case Wait::kNone: break;
      }
      return true;
    });
    f->grey = grey_.clone();
    f->t_capture = 0.01 * static_cast<double>(taken_);
    f->name = "scheduled#" + std::to_string(taken_);
    f->captured = LiveClock::now();
    ++taken_;
    return true;
  }
  bool real_time() const override { return true; }
  // before_detect: records that a worker holds `frame`; with `hold`, keeps it until Release(frame)
  // or the source's end.
  void WorkerHolds(long frame, bool hold) {
    std::unique_lock<std::mutex> lock(mutex_);
    held_.insert(frame);
    cv_.notify_all();
    if (hold) cv_.wait(lock, [&] { return released_.count(frame) > 0 || ended_; });
  }
  void Release(long frame) {
    std::lock_guard<std::mutex> lock(mutex_);
    released_.insert(frame);
    cv_.notify_all();
  }
  // The result callback: entered (returns the frames taken so far); Out when it returns.
  long Entered(long frame) {
    std::lock_guard<std::mutex> lock(mutex_);
    entered_.insert(frame);
    cv_.notify_all();
    return taken_;
  }
  void Out(long frame) {
    std::lock_guard<std::mutex> lock(mutex_);
    last_out_ = frame;
    cv_.notify_all();
  }
  // Waits until the source has ended (every frame taken).
  void WaitEnded() {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [&] { return ended_; });
  }

 private:
  cv::Mat grey_;
  long n_;
  std::function<Gate(long)> gate_;
  std::mutex mutex_;
  std::condition_variable cv_;
  long taken_ = 0, last_out_ = -1;
  bool ended_ = false;
  std::set<long> held_, released_, entered_;
};

// Frames held by the pipeline after frame r when r's result came out: the frames taken by then
// (taken_at[i] for output i) that come out later (the dropped ones never do).
long MaxHeldAfter(const std::vector<long>& order, const std::vector<long>& taken_at) {
  long worst = 0;
  for (size_t i = 0; i < order.size(); ++i) {
    long held = 0;
    for (size_t j = i + 1; j < order.size(); ++j) held += order[j] < taken_at[i];
    worst = std::max(worst, held);
  }
  return worst;
}

TEST(LiveDetector, AFasterSourceDropsFramesCountsThemAndKeepsTheBacklogBounded) {
  const cv::Mat grey = cv::imread((RunDir() / "frames" / "000000.png").string(), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(grey.empty());
  // Rounds of 7 frames: the round's first frame b is released when the previous round is out;
  // the other six while the one worker is held on b (before_detect), so they arrive faster than
  // it detects by construction: the queue (2) keeps the last two, the four before are pushed
  // out. Then the worker goes on: b, b + 5, b + 6 come out.
  constexpr long kPerRound = 7, kRounds = 4;
  using Gate = ScheduledSource::Gate;
  using Wait = ScheduledSource::Wait;
  ScheduledSource* src = nullptr;
  ScheduledSource source(grey, kPerRound * kRounds, [&](long k) -> Gate {
    const long b = k - k % kPerRound;
    if (k % kPerRound == 1) return {Wait::kWorkerHolds, b};
    if (k % kPerRound == 0 && k > 0) {
      src->Release(k - kPerRound);  // the previous round's first frame
      return {Wait::kResultOut, k - 1};
    }
    return {};
  });
  src = &source;
  LiveDetectorOptions o;
  o.workers = 1;
  o.queue = 2;
  o.before_detect = [&](long k) { source.WorkerHolds(k, k % kPerRound == 0); };
  std::vector<long> order, taken_at;
  const std::atomic<bool> stop{false};
  const LiveStats s = RunLiveDetector(
      source, (RunDir() / "camera.yaml").string(), (RunDir() / "markers.yaml").string(), o,
      [&](const LiveResult& r) {
        taken_at.push_back(source.Entered(r.frame));
        order.push_back(r.frame);
        source.Out(r.frame);
      },
      stop);
  std::vector<long> expected;
  for (long b = 0; b < kPerRound * kRounds; b += kPerRound) {
    expected.insert(expected.end(), {b, b + kPerRound - 2, b + kPerRound - 1});
  }
  EXPECT_EQ(s.frames, kPerRound * kRounds);
  EXPECT_EQ(s.dropped, kRounds * (kPerRound - 3));  // counted, exactly
  EXPECT_EQ(s.detected + s.dropped, s.frames);      // every frame used or counted as dropped
  EXPECT_EQ(order, expected);                       // in order, the newest kept
  EXPECT_EQ(s.max_queued, 2);
  // When b comes out, its round's six later frames have been taken and two of them are held:
  // within queue + workers + 1.
  EXPECT_EQ(MaxHeldAfter(order, taken_at), 2);
  EXPECT_LE(MaxHeldAfter(order, taken_at), o.queue + o.workers + 1);
  EXPECT_EQ(s.fixes, s.detected);  // the same frame every time: always a fix
}

TEST(LiveDetector, ASlowConsumerStopsTheWorkersAndTheQueueDropsTheRest) {
  const cv::Mat grey = cv::imread((RunDir() / "frames" / "000000.png").string(), cv::IMREAD_GRAYSCALE);
  ASSERT_FALSE(grey.empty());
  // Frame 0's result callback blocks until the source has released all 13 frames. Frames 1 and
  // 2 are released once a worker holds the one before, so both workers take one; while the
  // callback blocks, neither may take another (both frames are detected and not yet handed
  // out), so frames 3-12 meet a full queue: 3-10 are dropped, 11 and 12 kept.
  using Gate = ScheduledSource::Gate;
  using Wait = ScheduledSource::Wait;
  ScheduledSource source(grey, 13, [](long k) -> Gate {
    if (k == 1) return {Wait::kCallbackEntered, 0};
    if (k == 2) return {Wait::kWorkerHolds, 1};
    if (k == 3) return {Wait::kWorkerHolds, 2};
    return {};
  });
  LiveDetectorOptions o;
  o.workers = 2;
  o.queue = 2;
  o.before_detect = [&](long k) { source.WorkerHolds(k, false); };
  std::vector<long> order, taken_at;
  const std::atomic<bool> stop{false};
  const LiveStats s = RunLiveDetector(
      source, (RunDir() / "camera.yaml").string(), (RunDir() / "markers.yaml").string(), o,
      [&](const LiveResult& r) {
        taken_at.push_back(source.Entered(r.frame));
        if (r.frame == 0) source.WaitEnded();
        order.push_back(r.frame);
      },
      stop);
  EXPECT_EQ(order, (std::vector<long>{0, 1, 2, 11, 12}));
  EXPECT_EQ(s.dropped, 8);
  EXPECT_EQ(s.detected + s.dropped, s.frames);
  EXPECT_LE(MaxHeldAfter(order, taken_at), o.queue + o.workers + 1);
}

TEST(LiveDetector, AFileAtMaxRateWaitsForThePoolAndDropsNothing) {
  const cv::Mat grey = cv::imread((RunDir() / "frames" / "000000.png").string(), cv::IMREAD_GRAYSCALE);
  LiveDetectorOptions o;
  o.workers = 2;
  o.queue = 1;
  FloodSource source(grey, 12, /*real_time=*/false);
  std::vector<long> order;
  const std::atomic<bool> stop{false};
  const LiveStats s = RunLiveDetector(source, (RunDir() / "camera.yaml").string(),
                                      (RunDir() / "markers.yaml").string(), o,
                                      [&](const LiveResult& r) { order.push_back(r.frame); }, stop);
  EXPECT_EQ(s.dropped, 0);
  ASSERT_EQ(order.size(), 12u);
  for (long k = 0; k < 12; ++k) EXPECT_EQ(order[k], k);
}

TEST(SimulateVideo, ACodecTheBuildCannotWriteIsRefusedBeforeRendering) {
  const fs::path d = testutil::ScratchDir("live");
  // FFV1 does not go into an MP4 container with this OpenCV/FFmpeg.
  const auto r = RunOfsfuse({"simulate", "--scenario", "phase2", "--duration", "2", "--images",
                             "--out", (d / "run").string(), "--video", (d / "run" / "v.mp4").string()});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("cannot write ffv1 into '.mp4'"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("try --video-codec mjpg"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d / "run" / "frames"));  // nothing rendered
  EXPECT_FALSE(fs::exists(d / "run" / "v.mp4"));
  // --video without --images.
  const auto n = RunOfsfuse({"simulate", "--scenario", "phase2", "--out", (d / "r2").string(),
                             "--video", (d / "r2" / "v.mkv").string()});
  EXPECT_EQ(n.rc, 2);
  EXPECT_NE(n.err.find("--video needs --images"), std::string::npos) << n.err;
}

TEST(DetectLive, AMissingCameraDeviceIsExitTwoNamingIt) {
  const fs::path d = testutil::ScratchDir("live");
  const auto r = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                             "--markers", (RunDir() / "markers.yaml").string(), "--live",
                             "/dev/video97", "--width", "1280", "--height", "720", "--fps", "30",
                             "--out", (d / "x.csv").string()});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("/dev/video97: cannot open camera device: No such file or directory"),
            std::string::npos)
      << r.err;
  EXPECT_FALSE(fs::exists(d / "x.csv"));
}

TEST(DetectLive, AFrameOfTheWrongSizeIsExitTwoNamingTheFile) {
  const fs::path d = testutil::ScratchDir("live");
  cv::imwrite((d / "small.png").string(), cv::Mat(100, 100, CV_8UC1, cv::Scalar(128)));
  testutil::Put(d / "frames.csv", "t,file\n0.5,small.png\n");
  const auto r = RunOfsfuse({"detect", "--intrinsics", (RunDir() / "camera.yaml").string(),
                             "--markers", (RunDir() / "markers.yaml").string(), "--live",
                             (d / "frames.csv").string(), "--out", (d / "x.csv").string()});
  EXPECT_EQ(r.rc, 2);
  EXPECT_NE(r.err.find("small.png: image is 100x100"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace ofsfuse::pipeline
