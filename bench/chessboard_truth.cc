// The chessboard truth study (issue 15 item 6): calibration from rendered views with known
// intrinsics and distortion (frontend/chessboard_renderer.h), each corner detector on the same
// images; the error of fx, fy, cx, cy, k1 against the truth, mean and sd over seeds, for small
// squares (board 35-70 % of the image diagonal, squares ~15-35 px) and large ones (60-90 %,
// ~30-50 px). Plain main (no Google Benchmark fixtures): an accuracy study, not a timing.
//   build/bench/bench_chessboard_truth [--seeds N] [--views V]
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "frontend/camera_calibration.h"
#include "frontend/chessboard_renderer.h"

using namespace ofsfuse::frontend;

int main(int argc, char** argv) {
  int seeds = 5, views = 15;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--seeds")) seeds = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--views")) views = std::atoi(argv[i + 1]);
  }
  CameraIntrinsics truth;  // as tests/frontend/chessboard_truth_test.cc
  truth.width = 640;
  truth.height = 480;
  truth.K = cv::Matx33d(532.0, 0, 328.5, 0, 531.0, 236.5, 0, 0, 1);
  truth.dist = (cv::Mat_<double>(1, 5) << -0.29, 0.11, 0.0, 0.0, 0.0);
  const ChessboardScene scene;
  struct Setup {
    const char* name;
    double min_fill, max_fill;
  };
  const std::filesystem::path root =
      std::filesystem::temp_directory_path() / ("chessboard_truth_" + std::to_string(::getpid()));
  std::printf("truth fx %.1f fy %.1f cx %.1f cy %.1f k1 %.3f; %d views x %d seeds, blur %.1f px, "
              "noise %.1f grey\n",
              truth.K(0, 0), truth.K(1, 1), truth.K(0, 2), truth.K(1, 2),
              truth.dist.at<double>(0), views, seeds, scene.psf_sigma_px, scene.noise_sigma);
  std::printf("%-14s %-8s %5s | %-16s %-16s %-16s %-16s %-18s | %8s %8s\n", "boards", "detector",
              "used", "fx err mean sd", "fy err", "cx err", "cy err", "k1 err", "sd fx", "RMS px");
  for (const Setup& s : {Setup{"small (35-70%)", 0.35, 0.7}, Setup{"large (60-90%)", 0.6, 0.9}}) {
    const std::filesystem::path dir = root / s.name;
    std::filesystem::create_directories(dir);
    ViewOptions vo;
    vo.views = views;
    vo.min_fill = s.min_fill;
    vo.max_fill = s.max_fill;
    for (CornerDetector d : {CornerDetector::kSectorBased, CornerDetector::kClassic}) {
      std::vector<std::vector<double>> err(5);
      double sd_fx = 0, rms = 0;
      int used = 0;
      for (int seed = 1; seed <= seeds; ++seed) {
        CalibrationOptions o;
        o.detector = d;
        o.board = scene.board;
        o.square_m = scene.square_m;
        const CalibrationResult r = CalibrateCamera(
            RenderChessboardViews(truth, scene, vo, seed, dir.string()), o, nullptr);
        const double e[5] = {r.intrinsics.K(0, 0) - truth.K(0, 0), r.intrinsics.K(1, 1) - truth.K(1, 1),
                             r.intrinsics.K(0, 2) - truth.K(0, 2), r.intrinsics.K(1, 2) - truth.K(1, 2),
                             r.intrinsics.dist.at<double>(0) - truth.dist.at<double>(0)};
        for (int k = 0; k < 5; ++k) err[k].push_back(e[k]);
        sd_fx += r.sd_intrinsics[0] / seeds;
        rms += r.rms_px / seeds;
        used += static_cast<int>(r.used_images.size());
      }
      std::string cells;
      for (int k = 0; k < 5; ++k) {
        double m = 0, v = 0;
        for (double x : err[k]) m += x / err[k].size();
        for (double x : err[k]) v += (x - m) * (x - m) / std::max<size_t>(1, err[k].size() - 1);
        char c[64];
        std::snprintf(c, sizeof c, k < 4 ? "%+7.3f %7.3f  " : "%+8.5f %8.5f  ", m, std::sqrt(v));
        cells += c;
      }
      std::printf("%-14s %-8s %5d | %s| %8.3f %8.3f\n", s.name,
                  d == CornerDetector::kClassic ? "classic" : "sb", used, cells.c_str(), sd_fx, rms);
    }
  }
  std::filesystem::remove_all(root);
  return 0;
}
