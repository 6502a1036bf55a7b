// Fix error of rendered frames with a real lab's errors (frontend/lab_errors.h; bench/README.md
// "Rendered frames with a lab's errors", docs/lab_errors.md).
//
//   bench_lab_errors [--seeds N] [--duration S] [--camera-rate HZ] [--corner-sigma PX] [--dir D]
//
// Per lab seed s = 1..N: a phase2 run of seed s (sim::Simulate), its frames rendered at the fix
// times (pipeline::RenderLabRun, the seed's camera and testbed markers as `simulate --images`)
// once ideal, once with each error source alone at its default and once with all of them (the
// default of `simulate --images`), then `detect` (pipeline::DetectFrames, planar fit, corner
// sigma --corner-sigma). Prints one markdown row per configuration: RMSE of x, y, yaw against
// the true pose of each frame pooled over seeds and frames, the mean over seeds of the per-run
// mean error magnitude (the part common to a run's frames), and the NEES of the detector's
// covariance on the first frame of each seed (independent errors: chi2(3N)/N under a consistent
// covariance; the 95 % band is printed) and the corner sigma that would make that mean 3 (the
// covariance scales with sigma^2, the ground pose's included). Progress to stderr.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "eval/metrics.h"
#include "frontend/frame_renderer.h"
#include "frontend/lab_errors.h"
#include "pipeline/detect.h"
#include "pipeline/lab_run.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

struct Config {
  const char* name;
  frontend::LabErrorOptions lab;
};

std::vector<Config> Configs() {
  std::vector<Config> c;
  const frontend::LabErrorOptions ideal = frontend::IdealLab();
  c.push_back({"ideal (--ideal-camera)", ideal});
  auto one = [&](const char* name, double frontend::LabErrorOptions::*field) {
    frontend::LabErrorOptions o = ideal;
    o.*field = 1.0;
    c.push_back({name, o});
  };
  one("calibration only", &frontend::LabErrorOptions::calibration);
  one("survey only", &frontend::LabErrorOptions::survey);
  one("placement only", &frontend::LabErrorOptions::placement);
  one("blur only (8 ms)", &frontend::LabErrorOptions::blur);
  one("lighting only", &frontend::LabErrorOptions::lighting);
  c.push_back({"all (default)", frontend::LabErrorOptions()});
  return c;
}

int Main(int argc, char** argv) {
  int seeds = 6;
  double duration = 20.0, rate = 0.25, corner_sigma = 0.3;
  std::string dir = (std::filesystem::temp_directory_path() / "bench_lab_errors").string();
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--seeds") seeds = std::atoi(argv[i + 1]);
    else if (a == "--duration") duration = std::atof(argv[i + 1]);
    else if (a == "--camera-rate") rate = std::atof(argv[i + 1]);
    else if (a == "--corner-sigma") corner_sigma = std::atof(argv[i + 1]);
    else if (a == "--dir") dir = argv[i + 1];
    else {
      std::fprintf(stderr, "unknown option %s\n", a.c_str());
      return 2;
    }
  }
  if (seeds < 1) return 2;
  const frontend::CameraIntrinsics camera = frontend::SeedCamera();
  const frontend::MarkerMap markers = frontend::TestbedMarkers(0.05);
  const Eigen::Isometry3d T_GC = pipeline::SimulatedCameraPose(1.16 + 0.05);
  pipeline::DetectOptions det;
  det.pnp.corner_sigma_px = corner_sigma;
  const double lo = eval::ChiSquareQuantile(0.025, 3 * seeds) / seeds;
  const double hi = eval::ChiSquareQuantile(0.975, 3 * seeds) / seeds;
  std::printf("phase2, %d lab seeds x %.0f s at %.2f Hz, corner sigma %.2f px; NEES 95%% band "
              "[%.2f, %.2f]\n\n", seeds, duration, rate, corner_sigma, lo, hi);
  std::printf("| frames | fixes | RMSE x mm | RMSE y mm | RMSE yaw deg | per-run mean |e| mm | "
              "reported sd x, y mm | NEES (first frames) | sigma for NEES 3 px |\n"
              "|---|---|---|---|---|---|---|---|---|\n");
  for (const Config& cfg : Configs()) {
    double sx = 0, sy = 0, syaw = 0, common = 0, nees = 0, vx = 0, vy = 0;
    int n = 0;
    for (int s = 1; s <= seeds; ++s) {
      sim::SimConfig sc;
      sc.scenario = sim::Scenario::kPhase2;
      sc.seed = static_cast<std::uint64_t>(s);
      sc.duration_s = duration;
      sc.camera_rate_hz = rate;
      const sim::SimRun run = sim::Simulate(sc);
      frontend::LabErrorOptions lab = cfg.lab;
      lab.seed = static_cast<std::uint64_t>(s);
      frontend::RenderOptions ro;
      ro.seed = static_cast<std::uint64_t>(s);
      const std::string d = dir + "/run";
      std::filesystem::remove_all(d);
      const pipeline::LabRun lr = pipeline::RenderLabRun(d, run, camera, markers, T_GC, ro, lab, nullptr);
      std::vector<pipeline::FrameRef> refs;
      for (const auto& f : lr.files.frames) refs.push_back({f.t, d + "/" + f.file});
      const pipeline::DetectResult r =
          pipeline::DetectFrames(refs, d + "/camera.yaml", d + "/markers.yaml", det, nullptr);
      double mx = 0, my = 0;
      int k = 0;
      for (const CameraFix& fix : r.fixes) {
        size_t j = 0;
        while (j < lr.files.frames.size() && lr.files.frames[j].t != fix.t) ++j;
        if (j == lr.files.frames.size()) continue;
        const SE2d& T = lr.files.frames[j].T_GB;
        const Eigen::Vector3d e(fix.T_GB.x() - T.x(), fix.T_GB.y() - T.y(),
                                WrapAngle(fix.T_GB.yaw() - T.yaw()));
        sx += e.x() * e.x();
        sy += e.y() * e.y();
        syaw += e.z() * e.z();
        vx += fix.cov(0, 0);
        vy += fix.cov(1, 1);
        mx += e.x();
        my += e.y();
        if (k == 0) nees += e.dot(fix.cov.inverse() * e);
        ++k;
        ++n;
      }
      if (k > 0) common += std::hypot(mx / k, my / k);
      std::fprintf(stderr, "%s seed %d: %d fixes\n", cfg.name, s, k);
    }
    if (n == 0) continue;
    std::printf("| %s | %d | %.3f | %.3f | %.4f | %.3f | %.3f, %.3f | %.1f | %.2f |\n", cfg.name, n,
                1e3 * std::sqrt(sx / n), 1e3 * std::sqrt(sy / n),
                std::sqrt(syaw / n) * 180.0 / kPi, 1e3 * common / seeds,
                1e3 * std::sqrt(vx / n), 1e3 * std::sqrt(vy / n), nees / seeds,
                corner_sigma * std::sqrt(nees / seeds / 3.0));
    std::fflush(stdout);
  }
  std::filesystem::remove_all(dir);
  return 0;
}

}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) { return ofsfuse::Main(argc, argv); }
