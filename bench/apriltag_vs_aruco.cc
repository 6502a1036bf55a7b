// libapriltag (frontend::AprilTagDetector) vs OpenCV's aruco module (cv::aruco::detectMarkers
// with DICT_APRILTAG_36h11, its AprilTag corner refinement) on
//   - rendered 1280x720 frames of the simulated testbed (frontend::FrameRenderer, 7 tags each),
//   - the real photos of libapriltag's regression data (shared/data/apriltag/data/*.jpg, with
//     the expected detections in the .txt next to each).
// Time per frame (one frame per iteration, cycling through the set), tags found per frame, and
// for the rendered frames the mean corner error against the projection (px). After the run the
// aruco / libapriltag time ratios are printed. Both run single-threaded; on a loaded machine the
// CPU column is the one to compare (real time includes waiting for a core).
//
//   build-x/bench/bench_apriltag_vs_aruco [--benchmark_min_time=2]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include <benchmark/benchmark.h>
#include <opencv2/aruco.hpp>
#include <opencv2/imgcodecs.hpp>

#include "frontend/apriltag_detector.h"
#include "frontend/frame_renderer.h"
#include "frontend/tag_pose.h"

namespace ofsfuse::frontend {
namespace {

struct Frame {
  cv::Mat grey;
  std::map<int, std::vector<cv::Point2d>> truth;  // id -> corners (OpenCV px), rendered only
  int expected = 0;                               // tags in the frame
};

const std::vector<Frame>& RenderedFrames() {
  static const std::vector<Frame> frames = [] {
    const MarkerMap map = TestbedMarkers(0.05);
    const FrameRenderer r(SeedCamera(), DownwardCameraPose(1.21, 0.012, -0.008, 0.02), map);
    std::vector<Frame> out;
    for (int k = 0; k < 8; ++k) {
      const SE2d T_GB(0.45 * std::cos(0.7 * k), 0.25 * std::sin(1.1 * k), 0.8 * k);
      Frame f;
      f.grey = r.Render(T_GB, k);
      for (int id : r.VisibleTags(T_GB)) f.truth[id] = r.ProjectCorners(*map.Find(id), T_GB);
      f.expected = static_cast<int>(f.truth.size());
      out.push_back(f);
    }
    return out;
  }();
  return frames;
}

const std::vector<Frame>& Photos() {
  static const std::vector<Frame> frames = [] {
    std::vector<Frame> out;
    const std::filesystem::path dir =
        std::filesystem::path(OFSFUSE_SOURCE_DIR) / ".." / "shared" / "data" / "apriltag" / "data";
    std::vector<std::filesystem::path> files;
    if (std::filesystem::exists(dir))
      for (const auto& e : std::filesystem::directory_iterator(dir))
        if (e.path().extension() == ".jpg") files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& p : files) {
      Frame f;
      f.grey = cv::imread(p.string(), cv::IMREAD_GRAYSCALE);
      std::ifstream txt(std::filesystem::path(p).replace_extension(".txt"));
      std::string line;
      while (std::getline(txt, line)) f.expected += !line.empty();
      if (!f.grey.empty()) out.push_back(f);
    }
    return out;
  }();
  return frames;
}

// Distance of each detected corner to the nearest true corner of the same id (rendered frames;
// independent of the corner order, which differs between the two libraries).
void Score(const Frame& f, int id, const std::array<cv::Point2d, 4>& corners_cv, double* sum,
           int* n) {
  const auto it = f.truth.find(id);
  if (it == f.truth.end()) return;
  for (int k = 0; k < 4; ++k) {
    double best = 1e9;
    for (const cv::Point2d& t : it->second) best = std::min(best, cv::norm(corners_cv[k] - t));
    *sum += best;
    ++*n;
  }
}

void Report(benchmark::State& state, const std::vector<Frame>& frames, long found, long expected,
            double corner_sum, int corner_n) {
  state.SetItemsProcessed(state.iterations());
  state.counters["tags_per_frame"] = double(found) / state.iterations();
  state.counters["expected_per_frame"] = double(expected) / state.iterations();
  if (corner_n > 0) state.counters["corner_err_px"] = corner_sum / corner_n;
  state.SetLabel(std::to_string(frames.size()) + " frames " + std::to_string(frames[0].grey.cols) +
                 "x" + std::to_string(frames[0].grey.rows));
}

void BM_AprilTag(benchmark::State& state, bool photos, float decimate) {
  const std::vector<Frame>& frames = photos ? Photos() : RenderedFrames();
  if (frames.empty()) {
    state.SkipWithError("no frames (shared/data/apriltag/data missing?)");
    return;
  }
  AprilTagOptions o;
  o.quad_decimate = decimate;
  AprilTagDetector detector(o);
  long found = 0, expected = 0;
  double corner_sum = 0.0;
  int corner_n = 0;
  size_t k = 0;
  for (auto _ : state) {
    const Frame& f = frames[k++ % frames.size()];
    const std::vector<TagDetection> dets = detector.Detect(f.grey);
    benchmark::DoNotOptimize(dets.data());
    found += static_cast<long>(dets.size());
    expected += f.expected;
    for (const TagDetection& d : dets) {
      std::array<cv::Point2d, 4> c;
      for (int j = 0; j < 4; ++j) c[j] = AprilTagToOpenCvPixel(d.corners[j]);
      Score(f, d.id, c, &corner_sum, &corner_n);
    }
  }
  Report(state, frames, found, expected, corner_sum, corner_n);
}

void BM_Aruco(benchmark::State& state, bool photos) {
  const std::vector<Frame>& frames = photos ? Photos() : RenderedFrames();
  if (frames.empty()) {
    state.SkipWithError("no frames (shared/data/apriltag/data missing?)");
    return;
  }
  const cv::Ptr<cv::aruco::Dictionary> dict =
      cv::aruco::getPredefinedDictionary(cv::aruco::DICT_APRILTAG_36h11);
  const cv::Ptr<cv::aruco::DetectorParameters> params = cv::aruco::DetectorParameters::create();
  // Sub-pixel corners by aruco's own AprilTag-style refinement (its most accurate mode).
  params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_APRILTAG;
  long found = 0, expected = 0;
  double corner_sum = 0.0, shifted_sum = 0.0;
  int corner_n = 0, shifted_n = 0;
  size_t k = 0;
  std::vector<std::vector<cv::Point2f>> corners;
  std::vector<int> ids;
  for (auto _ : state) {
    const Frame& f = frames[k++ % frames.size()];
    cv::aruco::detectMarkers(f.grey, dict, corners, ids, params);
    benchmark::DoNotOptimize(ids.data());
    found += static_cast<long>(ids.size());
    expected += f.expected;
    for (size_t i = 0; i < ids.size(); ++i) {
      // Scored in OpenCV's pixel convention and, since CORNER_REFINE_APRILTAG runs libapriltag's
      // quad fitting, also as if in libapriltag's (origin at the first pixel's corner).
      std::array<cv::Point2d, 4> c, c_shifted;
      for (int j = 0; j < 4; ++j) {
        c[j] = cv::Point2d(corners[i][j]);
        c_shifted[j] = AprilTagToOpenCvPixel(c[j]);
      }
      Score(f, ids[i], c, &corner_sum, &corner_n);
      Score(f, ids[i], c_shifted, &shifted_sum, &shifted_n);
    }
  }
  Report(state, frames, found, expected, corner_sum, corner_n);
  if (shifted_n > 0) state.counters["corner_err_px_if_apriltag_conv"] = shifted_sum / shifted_n;
}

// Console output plus the real time of each run, for the ratios.
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      std::string name = r.benchmark_name();
      const size_t p = name.find("/real_time");
      if (p != std::string::npos) name.erase(p);
      cpu_[name] = r.GetAdjustedCPUTime();
      real_[name] = r.GetAdjustedRealTime();
    }
    ConsoleReporter::ReportRuns(runs);
  }
  void Finalize() override {
    ConsoleReporter::Finalize();
    for (const char* set : {"rendered", "photos"}) {
      const std::string a = std::string("Aruco/") + set;
      for (const char* dec : {"1", "2"}) {
        const std::string t = std::string("AprilTag/") + set + "/decimate:" + dec;
        if (cpu_.count(a) && cpu_.count(t) && cpu_[t] > 0.0 && real_[t] > 0.0)
          std::printf("%s: aruco / libapriltag (decimate %s) time per frame: CPU %.2f, real %.2f\n",
                      set, dec, cpu_[a] / cpu_[t], real_[a] / real_[t]);
      }
    }
  }

 private:
  std::map<std::string, double> cpu_, real_;
};

}  // namespace
}  // namespace ofsfuse::frontend

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  // Both single-threaded (libapriltag nthreads = 1 by default; aruco uses cv::parallel_for_),
  // so that the CPU time of the benchmark thread is the whole cost on a loaded machine.
  cv::setNumThreads(1);
  using ofsfuse::frontend::BM_AprilTag;
  using ofsfuse::frontend::BM_Aruco;
  for (const bool photos : {false, true}) {
    const std::string set = photos ? "photos" : "rendered";
    for (const float dec : {1.0f, 2.0f})
      benchmark::RegisterBenchmark(("AprilTag/" + set + "/decimate:" + std::to_string(int(dec))).c_str(),
                                   BM_AprilTag, photos, dec)
          ->Unit(benchmark::kMillisecond)
          ->UseRealTime();
    benchmark::RegisterBenchmark(("Aruco/" + set).c_str(), BM_Aruco, photos)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  ofsfuse::frontend::RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  return 0;
}
