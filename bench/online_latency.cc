// Online smoother benchmark (issue 4 targets; figures in bench/README.md "Online latency").
//
//   bench_online_latency [--duration S] [--seeds N] [--window S] [--solve-rate HZ]
//                        [--iterations N] [--motion-xy Q --motion-yaw Q] [--scale-prior S]
//                        [--no-covariance 1] [--solver sparse|ceres] [--threads N]
//                        [--camera-rate HZ] [--no-latency 1] [--set KEY=VALUE ...]
//
// Latency mode (seed 1, phase2 100 Hz, --duration, default 600 s): every OFS row is formatted as
// the microcontroller sends it, then per epoch the publish latency is timed from "line parsed
// start" to "pose row written and flushed" (io::OfsCsvParser -> SlidingWindowSmoother::AddEpoch
// -> io::FormatTrajectoryRow -> fwrite + fflush to /dev/null), exactly the CLI's path. Solves
// run after the epoch is written (the CLI does the same) and are timed apart: marginalization +
// Ceres + covariance, split by trigger (camera fix or the periodic rate). Replay speed = data
// time / wall time at --rate max; RSS is sampled along the run (memory must stay flat).
// Accuracy mode (seeds 1..N, 120 s each): ATE RMSE of the final (lagged) and the published
// (real-time) estimates against the batch smoother and the thesis KF on the same run, with fixes
// at --camera-rate (default the scenario's 0.2 Hz); the thesis KF also at 0.2 Hz (the thesis'
// camera rate: the baseline of the issue 15 targets). --no-latency 1: accuracy mode only.
// --camera-rate also sets the latency run's fix rate (30: a fix per frame of a 30 Hz camera).
#include <sys/resource.h>
#include <time.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "baseline/thesis_kf.h"
#include "core/error.h"
#include "graph/batch_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "graph/smoother_config.h"
#include "graph/smoother_options.h"
#include "io/files.h"
#include "sim/simulator.h"

namespace {

using Clock = std::chrono::steady_clock;
using namespace ofsfuse;

// CPU time of the calling thread, s: what a solve costs independent of the machine's load (the
// window solver is single-threaded).
double ThreadCpuS() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

double Pct(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(std::ceil(q * v.size())) - 1);
  return v[k];
}

long RssKb() {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return std::atol(line.c_str() + 6);
  }
  return -1;
}

// Over the estimate's epochs from t_from on (the first fix: where the thesis KF starts, and
// before which the online estimate is the start prior's mean), matched to truth by t.
double Rmse(const Trajectory& est, const Trajectory& truth, double t_from) {
  double s = 0.0;
  size_t n = 0, j = 0;
  for (const TrajectoryPoint& p : est.points) {
    if (p.t < t_from) continue;
    while (j < truth.points.size() && truth.points[j].t < p.t - 1e-9) ++j;
    if (j == truth.points.size() || std::abs(truth.points[j].t - p.t) > 1e-9) continue;
    s += (p.T_GB.translation() - truth.points[j].T_GB.translation()).squaredNorm();
    ++n;
  }
  return n > 0 ? std::sqrt(s / n) : std::nan("");
}

struct OnlineRun {
  Trajectory published, final;
  std::vector<double> latency_s, fix_solve_s, rate_solve_s, fix_solve_cpu_s;
  std::vector<double> rss_t;
  std::vector<long> rss_kb;
  double wall_s = 0.0;
  double marg_s = 0.0, ceres_s = 0.0, cov_s = 0.0;
  int n_solves = 0;
  int symbolic_reuses = 0;  // solves that kept the previous symbolic analysis
  long iterations = 0;
};

OnlineRun Replay(const sim::SimRun& run, const graph::SlidingWindowOptions& options,
                 bool keep_trajectories) {
  OnlineRun out;
  std::vector<std::string> rows;
  for (const OfsEpoch& e : run.ofs.epochs) rows.push_back(io::FormatOfsRow(e, run.ofs.has_squal));
  io::OfsCsvParser parser("bench", static_cast<int>(run.rig.sensors.size()));
  parser.ParseHeader(io::OfsCsvHeader(run.ofs.num_sensors, run.ofs.has_squal), 1);
  graph::SlidingWindowSmoother s(run.rig, options);
  FILE* sink = std::fopen("/dev/null", "w");
  size_t next_fix = 0;
  out.latency_s.reserve(rows.size());
  const Clock::time_point wall0 = Clock::now();
  for (size_t k = 0; k < rows.size(); ++k) {
    const Clock::time_point t0 = Clock::now();
    const OfsEpoch e = parser.ParseRow(rows[k], static_cast<int>(k) + 2);
    const int fixes_before = s.stats().fixes_used;
    while (next_fix < run.camera.size() && run.camera[next_fix].t <= e.t) {
      s.AddFix(run.camera[next_fix++]);
    }
    const TrajectoryPoint p = s.AddEpoch(e);
    const bool fix = s.stats().fixes_used > fixes_before;
    const std::string line = io::FormatTrajectoryRow(p, true, true);
    std::fwrite(line.data(), 1, line.size(), sink);
    std::fputc('\n', sink);
    std::fflush(sink);
    out.latency_s.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
    if (keep_trajectories) out.published.points.push_back(p);
    if (s.SolveDue()) {
      const double cpu0 = ThreadCpuS();
      const graph::SolveReport r = s.Solve();
      if (fix) out.fix_solve_cpu_s.push_back(ThreadCpuS() - cpu0);
      out.marg_s += r.marginalize_time_s;
      out.ceres_s += r.solve_time_s;
      out.cov_s += r.covariance_time_s;
      ++out.n_solves;
      out.iterations += r.iterations;
      (fix ? out.fix_solve_s : out.rate_solve_s)
          .push_back(r.marginalize_time_s + r.solve_time_s + r.covariance_time_s);
    }
    for (const TrajectoryPoint& q : s.TakeFinal()) {
      if (keep_trajectories) out.final.points.push_back(q);
    }
    if (k % (rows.size() / 10 + 1) == 0) {
      out.rss_kb.push_back(RssKb());
      out.rss_t.push_back(e.t - run.ofs.epochs.front().t);
    }
  }
  out.symbolic_reuses = s.stats().symbolic_reuses;
  s.Finish();
  for (const TrajectoryPoint& q : s.TakeFinal()) out.final.points.push_back(q);
  out.wall_s = std::chrono::duration<double>(Clock::now() - wall0).count();
  out.rss_kb.push_back(RssKb());
  std::fclose(sink);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  double duration = 600.0, window = 10.0, solve_rate = 1.0;
  int seeds = 5;
  double camera_rate = 0.0;  // 0: the scenario's default (0.2 Hz)
  bool latency_mode = true;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--duration")) duration = std::atof(argv[i + 1]);
    if (!std::strcmp(argv[i], "--seeds")) seeds = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--camera-rate")) camera_rate = std::atof(argv[i + 1]);
    if (!std::strcmp(argv[i], "--no-latency")) latency_mode = std::atoi(argv[i + 1]) == 0;
    if (!std::strcmp(argv[i], "--window")) window = std::atof(argv[i + 1]);
    if (!std::strcmp(argv[i], "--solve-rate")) solve_rate = std::atof(argv[i + 1]);
  }
  graph::SlidingWindowOptions options;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--motion-xy")) options.batch.motion_sigma_xy = std::atof(argv[i + 1]);
    if (!std::strcmp(argv[i], "--motion-yaw")) options.batch.motion_sigma_yaw = std::atof(argv[i + 1]);
    if (!std::strcmp(argv[i], "--scale-prior")) options.batch.bias_prior_sigma_scale = std::atof(argv[i + 1]);
    if (!std::strcmp(argv[i], "--iterations")) options.max_iterations_per_solve = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--threads")) options.batch.num_threads = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--solver")) {
      options.solver = std::strcmp(argv[i + 1], "ceres") == 0 ? graph::WindowSolver::kCeres
                                                               : graph::WindowSolver::kSparseLm;
    }
    if (!std::strcmp(argv[i], "--no-covariance")) options.covariance = std::atoi(argv[i + 1]) == 0;
    if (!std::strcmp(argv[i], "--set")) {  // any smoother option, as `ofsfuse online --set`
      try {
        graph::ApplySmootherSettings({argv[i + 1]}, "--set", &options.batch);
      } catch (const InputError& e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 2;
      }
    }
  }
  options.window_s = window;
  options.solve_rate_hz = solve_rate;

  if (latency_mode) {
    sim::SimConfig config;
    config.scenario = sim::Scenario::kPhase2;
    config.duration_s = duration;
    config.seed = 1;
    if (camera_rate > 0.0) config.camera_rate_hz = camera_rate;  // e.g. 30: a fix per frame
    const sim::SimRun run = sim::Simulate(config);
    const OnlineRun r = Replay(run, options, false);
    const double data_s = run.ofs.epochs.back().t - run.ofs.epochs.front().t;
    std::printf("latency: phase2 seed 1, %.0f s at 100 Hz (%zu epochs, %zu fixes), window %.1f "
                "s, solve rate %.2f Hz\n",
                data_s, run.ofs.epochs.size(), run.camera.size(), window, solve_rate);
    std::printf("  publish latency (parsed -> written) ms: p50 %.4f  p99 %.4f  max %.4f\n",
                1e3 * Pct(r.latency_s, 0.5), 1e3 * Pct(r.latency_s, 0.99),
                1e3 * Pct(r.latency_s, 1.0));
    std::printf("  solve on a fix ms (%zu): p50 %.2f  p99 %.2f  max %.2f\n", r.fix_solve_s.size(),
                1e3 * Pct(r.fix_solve_s, 0.5), 1e3 * Pct(r.fix_solve_s, 0.99),
                1e3 * Pct(r.fix_solve_s, 1.0));
    std::printf("  solve on a fix, thread CPU ms: p50 %.2f  p99 %.2f  max %.2f\n",
                1e3 * Pct(r.fix_solve_cpu_s, 0.5), 1e3 * Pct(r.fix_solve_cpu_s, 0.99),
                1e3 * Pct(r.fix_solve_cpu_s, 1.0));
    std::printf("  periodic solve ms (%zu): p50 %.2f  p99 %.2f  max %.2f\n",
                r.rate_solve_s.size(), 1e3 * Pct(r.rate_solve_s, 0.5),
                1e3 * Pct(r.rate_solve_s, 0.99), 1e3 * Pct(r.rate_solve_s, 1.0));
    std::printf("  replay: %.2f s wall for %.0f s of data = %.1fx real time; epochs out %zu/%zu\n",
                r.wall_s, data_s, data_s / r.wall_s, r.latency_s.size(), run.ofs.epochs.size());
    std::printf("  solve parts ms (mean): marginalize %.2f  solve %.2f  covariance %.2f;"
                " iterations per solve %.2f\n",
                1e3 * r.marg_s / r.n_solves, 1e3 * r.ceres_s / r.n_solves,
                1e3 * r.cov_s / r.n_solves, static_cast<double>(r.iterations) / r.n_solves);
    std::printf("  symbolic analysis kept from the previous solve: %d of %d solves\n",
                r.symbolic_reuses, r.n_solves);
    std::printf("  RSS kB along the run (data s: kB):");
    for (size_t j = 0; j < r.rss_kb.size(); ++j) {
      std::printf(" %.0f:%ld", j < r.rss_t.size() ? r.rss_t[j] : data_s, r.rss_kb[j]);
    }
    std::printf("\n");
  }

  std::printf("accuracy: phase2 120 s, fixes at %.2f Hz, ATE RMSE mm from the first fix (final = "
              "lagged, published = real time; thesis_kf at the same rate, kf_0.2Hz at 0.2 Hz)\n",
              camera_rate > 0.0 ? camera_rate : 0.2);
  std::printf("  seed  final  published  batch  thesis_kf  kf_0.2Hz  final/batch  published/batch"
              "  published/kf_0.2Hz\n");
  for (int seed = 1; seed <= seeds; ++seed) {
    sim::SimConfig config;
    config.scenario = sim::Scenario::kPhase2;
    config.duration_s = 120.0;
    config.seed = static_cast<std::uint64_t>(seed);
    const sim::SimRun run0 = sim::Simulate(config);  // the thesis' 0.2 Hz
    config.camera_rate_hz = camera_rate;
    const sim::SimRun run = camera_rate > 0.0 ? sim::Simulate(config) : run0;
    const OnlineRun r = Replay(run, options, true);
    const graph::BatchSmootherResult batch =
        graph::BatchSmoother(options.batch).Solve(run.rig, run.ofs, run.camera);
    const Trajectory kf = baseline::RunThesisKf(run.rig, run.ofs, run.camera);
    const double t0 = run.camera.front().t;
    const double a = Rmse(r.final, run.truth, t0), b = Rmse(r.published, run.truth, t0);
    const double c = Rmse(batch.trajectory, run.truth, t0), d = Rmse(kf, run.truth, t0);
    const Trajectory kf0 = baseline::RunThesisKf(run0.rig, run0.ofs, run0.camera);
    const double e = Rmse(kf0, run0.truth, run0.camera.front().t);
    std::printf("  %4d  %5.2f  %9.2f  %5.2f  %9.2f  %8.2f  %11.2f  %15.2f  %18.2f\n", seed, 1e3 * a,
                1e3 * b, 1e3 * c, 1e3 * d, 1e3 * e, a / c, b / c, b / e);
    std::fflush(stdout);
  }
  return 0;
}
