// Detection speed with the pose (issue 15 target: 1280x720 testbed frames, 7 tags, >= 60
// frames/s on 2 cores, <= 10 ms CPU per frame single-threaded at decimate 2): the full-frame
// search vs the ROI path (frontend/roi_tracker.h), measured in the same run on the same frames.
//
// Renders a phase2 run at the camera rate (pipeline::RenderLabRun: the seed camera, the testbed
// tags, noise 2 grey levels; --lab adds the lab's errors of `simulate --images`), keeps the
// frames in memory, then for each variant runs detection + the planar fix (pipeline::FrameFixer)
// over every frame, single-threaded: CPU time of the thread per frame (CLOCK_THREAD_CPUTIME_ID)
// and wall; the fixes' RMSE against the truth and their largest difference from the
// full-frame reference's. Then the 2-worker live pool (pipeline::RunLiveDetector, an in-memory
// source at max rate, queue 2) in frames/s, ROI off and on. Prints the ratios ROI / full.
//
//   build/bench/bench_roi_detection [--duration 4] [--rate 30] [--seed 1] [--lab] [--passes 2]
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/se2.h"
#include "frontend/frame_renderer.h"
#include "frontend/lab_errors.h"
#include "pipeline/detect.h"
#include "pipeline/lab_run.h"
#include "pipeline/live_detector.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

double ThreadCpuS() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

struct Frames {
  std::vector<cv::Mat> grey;
  std::vector<double> t;
  std::vector<SE2d> truth;
  std::string camera_yaml, markers_yaml;
};

struct Variant {
  const char* name;
  float decimate;
  float quad_sigma;
  bool roi;
};

struct Result {
  double cpu_ms = 0.0, wall_ms = 0.0;
  long full = 0, fixes = 0;
  double rmse_x_mm = 0.0, rmse_y_mm = 0.0, rmse_yaw_deg = 0.0;
  double max_diff_mm = 0.0, max_diff_deg = 0.0;  // vs the reference fixes
  std::vector<CameraFix> fixes_of_pass;
};

Result RunVariant(const Frames& f, const Variant& v, int passes, const Result* reference) {
  pipeline::DetectOptions o;
  o.tag.quad_decimate = v.decimate;
  o.tag.quad_sigma = v.quad_sigma;
  o.roi.enabled = v.roi;
  Result r;
  double cpu = 0.0, wall = 0.0;
  long frames = 0;
  for (int p = 0; p < passes; ++p) {
    pipeline::FrameFixer fixer(f.camera_yaml, f.markers_yaml, o);
    frontend::TrackingTagDetector detector(fixer.tag_options(), o.roi);
    pipeline::DetectResult dr;
    r.full = 0;
    const double c0 = ThreadCpuS();
    const auto w0 = std::chrono::steady_clock::now();
    for (size_t k = 0; k < f.grey.size(); ++k) {
      frontend::RoiFrameStats s;
      const auto dets = detector.Detect(f.grey[k], f.t[k], &s);
      r.full += s.full;
      fixer.Solve(dets, f.t[k], "frame", &dr);
    }
    cpu += ThreadCpuS() - c0;
    wall += std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
    frames += static_cast<long>(f.grey.size());
    r.fixes_of_pass = dr.fixes;
  }
  r.cpu_ms = 1e3 * cpu / frames;
  r.wall_ms = 1e3 * wall / frames;
  r.fixes = static_cast<long>(r.fixes_of_pass.size());
  double sx = 0, sy = 0, syaw = 0;
  size_t j = 0, i_ref = 0;
  for (const CameraFix& c : r.fixes_of_pass) {
    while (j < f.t.size() && f.t[j] != c.t) ++j;
    if (j == f.t.size()) break;
    const SE2d& T = f.truth[j];
    sx += std::pow(c.T_GB.x() - T.x(), 2);
    sy += std::pow(c.T_GB.y() - T.y(), 2);
    syaw += std::pow(WrapAngle(c.T_GB.yaw() - T.yaw()), 2);
    if (reference) {
      const auto& ref = reference->fixes_of_pass;
      while (i_ref < ref.size() && ref[i_ref].t < c.t) ++i_ref;
      if (i_ref < ref.size() && ref[i_ref].t == c.t) {
        r.max_diff_mm = std::max(r.max_diff_mm, 1e3 * std::hypot(c.T_GB.x() - ref[i_ref].T_GB.x(),
                                                                 c.T_GB.y() - ref[i_ref].T_GB.y()));
        r.max_diff_deg = std::max(
            r.max_diff_deg, std::abs(WrapAngle(c.T_GB.yaw() - ref[i_ref].T_GB.yaw())) * 180 / kPi);
      }
    }
  }
  const double n = std::max<long>(1, r.fixes);
  r.rmse_x_mm = 1e3 * std::sqrt(sx / n);
  r.rmse_y_mm = 1e3 * std::sqrt(sy / n);
  r.rmse_yaw_deg = std::sqrt(syaw / n) * 180.0 / kPi;
  return r;
}

// The frames from memory, as fast as the pool takes them.
class MemorySource : public pipeline::FrameSource {
 public:
  explicit MemorySource(const Frames& f) : f_(f) {}
  bool Next(pipeline::LiveFrame* out, const std::atomic<bool>& stop) override {
    if (stop || k_ >= f_.grey.size()) return false;
    out->grey = f_.grey[k_];
    out->t_capture = f_.t[k_];
    out->name = "frame" + std::to_string(k_);
    out->captured = pipeline::LiveClock::now();
    ++k_;
    return true;
  }
  bool real_time() const override { return false; }

 private:
  const Frames& f_;
  size_t k_ = 0;
};

double ProcessCpuS() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

// Frames/s of the pool (wall) and its CPU (all threads) per frame, ms.
double PoolFps(const Frames& f, bool roi, int workers, int passes, long* fixes, double* cpu_ms) {
  double wall = 0.0;
  long frames = 0;
  const double c0 = ProcessCpuS();
  for (int p = 0; p < passes; ++p) {
    MemorySource source(f);
    pipeline::LiveDetectorOptions o;
    o.workers = workers;
    o.queue = 2;
    o.detect.roi.enabled = roi;
    const std::atomic<bool> stop{false};
    const pipeline::LiveStats s = pipeline::RunLiveDetector(
        source, f.camera_yaml, f.markers_yaml, o, [](const pipeline::LiveResult&) {}, stop);
    wall += s.wall_s;
    frames += s.detected;
    *fixes = s.fixes;
  }
  *cpu_ms = 1e3 * (ProcessCpuS() - c0) / frames;
  return frames / wall;
}

int Main(int argc, char** argv) {
  double duration = 4.0, rate = 30.0;
  int seed = 1, passes = 2;
  bool lab = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const bool has_value = i + 1 < argc;
    if (a == "--lab") lab = true;
    else if (a == "--duration" && has_value) duration = std::atof(argv[++i]);
    else if (a == "--rate" && has_value) rate = std::atof(argv[++i]);
    else if (a == "--seed" && has_value) seed = std::atoi(argv[++i]);
    else if (a == "--passes" && has_value) passes = std::atoi(argv[++i]);
    else {
      std::fprintf(stderr, "unknown option %s\n", a.c_str());
      return 2;
    }
  }
  if (passes < 1 || !(duration > 0) || !(rate > 0)) return 2;
  sim::SimConfig sc;
  sc.scenario = sim::Scenario::kPhase2;
  sc.seed = static_cast<std::uint64_t>(seed);
  sc.duration_s = duration;
  sc.camera_rate_hz = rate;
  const sim::SimRun run = sim::Simulate(sc);
  frontend::LabErrorOptions lab_options = lab ? frontend::LabErrorOptions() : frontend::IdealLab();
  lab_options.seed = static_cast<std::uint64_t>(seed);
  frontend::RenderOptions ro;
  ro.seed = static_cast<std::uint64_t>(seed);
  const std::string dir =
      (std::filesystem::temp_directory_path() / ("bench_roi_detection_" + std::to_string(getpid())))
          .string();
  std::filesystem::remove_all(dir);
  std::fprintf(stderr, "rendering %.0f s at %.0f Hz...\n", duration, rate);
  const pipeline::LabRun lr =
      pipeline::RenderLabRun(dir, run, frontend::SeedCamera(), frontend::TestbedMarkers(0.05),
                             pipeline::SimulatedCameraPose(1.16 + 0.05), ro, lab_options, nullptr);
  Frames f;
  f.camera_yaml = dir + "/camera.yaml";
  f.markers_yaml = dir + "/markers.yaml";
  for (const frontend::RenderedFrame& rf : lr.files.frames) {
    f.grey.push_back(cv::imread(dir + "/" + rf.file, cv::IMREAD_GRAYSCALE));
    f.t.push_back(rf.t);
    f.truth.push_back(rf.T_GB);
  }
  std::printf("%zu frames 1280x720 (phase2 seed %d, %.0f Hz, %s), %d passes, single thread\n\n",
              f.grey.size(), seed, rate, lab ? "lab errors" : "ideal lab, noise 2", passes);
  std::printf("| variant | CPU ms/frame | wall ms/frame | full searches | fixes | RMSE x, y mm | "
              "RMSE yaw deg | max diff vs full d2 mm, deg |\n|---|---:|---:|---:|---:|---|---:|---|\n");
  const Variant variants[] = {{"full, decimate 2", 2.0f, 0.0f, false},
                              {"ROI, decimate 2", 2.0f, 0.0f, true},
                              {"full, decimate 2, quad_sigma 0.8", 2.0f, 0.8f, false},
                              {"ROI, decimate 2, quad_sigma 0.8", 2.0f, 0.8f, true},
                              {"ROI, decimate 1", 1.0f, 0.0f, true}};
  Result reference;
  double cpu_full = 0, cpu_roi = 0, wall_full = 0, wall_roi = 0;
  for (const Variant& v : variants) {
    const Result r = RunVariant(f, v, passes, v.roi || v.quad_sigma != 0 || v.decimate != 2
                                                  ? &reference : nullptr);
    if (!v.roi && v.decimate == 2.0f && v.quad_sigma == 0.0f) {
      reference = r;
      cpu_full = r.cpu_ms;
      wall_full = r.wall_ms;
    }
    if (v.roi && v.decimate == 2.0f && v.quad_sigma == 0.0f) {
      cpu_roi = r.cpu_ms;
      wall_roi = r.wall_ms;
    }
    std::printf("| %s | %.2f | %.2f | %ld | %ld | %.3f, %.3f | %.4f | %.2g, %.2g |\n", v.name,
                r.cpu_ms, r.wall_ms, r.full, r.fixes, r.rmse_x_mm, r.rmse_y_mm, r.rmse_yaw_deg,
                r.max_diff_mm, r.max_diff_deg);
    std::fflush(stdout);
  }
  long fixes_full = 0, fixes_roi = 0;
  double cpu_pool_full = 0, cpu_pool_roi = 0, cpu_pool_roi1 = 0;
  const double fps_full = PoolFps(f, false, 2, passes, &fixes_full, &cpu_pool_full);
  const double fps_roi = PoolFps(f, true, 2, passes, &fixes_roi, &cpu_pool_roi);
  const double fps_roi1 = PoolFps(f, true, 1, passes, &fixes_roi, &cpu_pool_roi1);
  std::printf("\nlive pool, in-memory source at max, queue 2 (frames/s wall; process CPU ms per "
              "frame, all threads):\n  full frame, 2 workers: %.1f frames/s, %.2f ms CPU (%ld "
              "fixes)\n  ROI, 2 workers: %.1f frames/s, %.2f ms CPU\n  ROI, 1 worker: %.1f "
              "frames/s, %.2f ms CPU (%ld fixes)\n",
              fps_full, cpu_pool_full, fixes_full, fps_roi, cpu_pool_roi, fps_roi1, cpu_pool_roi1,
              fixes_roi);
  std::printf("RATIO ROI / full (decimate 2, with the pose): CPU per frame %.3f, wall per frame "
              "%.3f; pool frames/s %.2f\n",
              cpu_roi / cpu_full, wall_roi / wall_full, fps_roi / fps_full);
  std::filesystem::remove_all(dir);
  return 0;
}

}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) { return ofsfuse::Main(argc, argv); }
