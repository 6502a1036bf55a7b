// The camera clock offset td with no offset in the data (issue 14 item 4's target: "with no
// offset the estimate is within 2 sd of 0 on 20 seeds"), in the batch and in the window, and
// what the td state costs where there is nothing to find (docs/model_study.md "td by default?").
//
//   bench_time_offset_seeds [--seeds N] [--no-window] [--phase phase1|phase2|both]
//
// Part 1, per seed 1..N: sim::Simulate phase 2, 120 s, fixes at 1 Hz, camera_time_offset_s 0;
// the batch smoother with estimate_time_offset (z = td / sd) and the sliding-window smoother
// (the stream as `ofsfuse online` replays a file; its final estimates) with it. Prints one line
// per seed and the number of seeds beyond 2 sd, against the binomial bound: for a consistent sd
// P(|z| > 2) = 0.0455, so over 20 seeds P(3 or more beyond) = 5.9 % and P(4 or more) = 1.0 %:
// at most 3 of 20 is the 1 % test.
// Part 2, the accuracy suites (phase 1: fixes at step ends; phase 2: 0.2 Hz), seeds 1..N, zero
// offset: the batch's position / yaw RMSE against the truth with and without the td state
// (reference only: the choice itself follows the held-out score, bench_model_study
// --config td:estimate_time_offset=true). Progress on stderr, the tables on stdout.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "graph/sliding_window_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

sim::SimRun OneHzPhase2(std::uint64_t seed) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = seed;
  c.duration_s = 120.0;
  c.camera_rate_hz = 1.0;
  return sim::Simulate(c);
}

graph::OnlineStats RunWindow(const sim::SimRun& run) {
  graph::SlidingWindowOptions o;
  o.batch.estimate_time_offset = true;
  graph::SlidingWindowSmoother s(run.rig, o);
  size_t next = 0;
  for (const OfsEpoch& e : run.ofs.epochs) {
    s.AddEpoch(e);
    while (next < run.camera.size() && run.camera[next].t <= e.t) s.AddFix(run.camera[next++]);
    if (s.SolveDue()) s.Solve();
    s.TakeFinal();
  }
  while (next < run.camera.size()) s.AddFix(run.camera[next++]);
  s.Finish();
  s.TakeFinal();
  return s.stats();
}

int Main(int argc, char** argv) {
  int seeds = 20;
  bool window = true;
  std::string phase = "both";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--seeds" && i + 1 < argc) {
      seeds = std::atoi(argv[++i]);
    } else if (a == "--no-window") {
      window = false;
    } else if (a == "--phase" && i + 1 < argc) {
      phase = argv[++i];
    } else {
      std::fprintf(stderr,
                   "usage: bench_time_offset_seeds [--seeds N] [--no-window] "
                   "[--phase phase1|phase2|both|none]\n");
      return 2;
    }
  }
  if (seeds < 1) return 2;
  std::printf("| seed | batch td ms | sd ms | z | window td ms | sd ms | z |\n|---|---|---|---|---|---|---|\n");
  int beyond_batch = 0, beyond_window = 0;
  for (int seed = 1; seed <= seeds; ++seed) {
    const sim::SimRun run = OneHzPhase2(static_cast<std::uint64_t>(seed));
    graph::BatchSmootherOptions bo;
    bo.estimate_time_offset = true;
    const graph::BatchSmootherResult b = graph::BatchSmoother(bo).Solve(run.rig, run.ofs, run.camera);
    const double zb = b.time_offset_s / b.time_offset_sd_s;
    if (std::abs(zb) > 2.0) ++beyond_batch;
    double tw = NAN, sw = NAN, zw = NAN;
    if (window) {
      const graph::OnlineStats st = RunWindow(run);
      tw = st.time_offset_s;
      sw = st.time_offset_sd_s;
      zw = tw / sw;
      if (std::abs(zw) > 2.0) ++beyond_window;
    }
    std::printf("| %d | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f |\n", seed, 1e3 * b.time_offset_s,
                1e3 * b.time_offset_sd_s, zb, 1e3 * tw, 1e3 * sw, zw);
    std::fflush(stdout);
    std::fprintf(stderr, "time_offset_seeds: seed %d done\n", seed);
  }
  std::printf("\nbeyond 2 sd: batch %d of %d, window %d of %d (1 %% binomial bound for 20: <= 3)\n\n",
              beyond_batch, seeds, window ? beyond_window : -1, seeds);
  std::vector<std::string> phases;
  if (phase == "phase1" || phase == "both") phases.push_back("phase1");
  if (phase == "phase2" || phase == "both") phases.push_back("phase2");
  for (const std::string& ph : phases) {
    double p0 = 0, p1 = 0, y0 = 0, y1 = 0, worst = 0;
    int worse = 0;
    for (int seed = 1; seed <= seeds; ++seed) {
      sim::SimConfig c;
      c.scenario = sim::ParseScenario(ph);
      c.seed = static_cast<std::uint64_t>(seed);
      const sim::SimRun run = sim::Simulate(c);
      graph::BatchSmootherOptions off, on;
      on.estimate_time_offset = true;
      const eval::Metrics m0 =
          eval::Evaluate(run.truth, graph::BatchSmoother(off).Solve(run.rig, run.ofs, run.camera).trajectory);
      const eval::Metrics m1 =
          eval::Evaluate(run.truth, graph::BatchSmoother(on).Solve(run.rig, run.ofs, run.camera).trajectory);
      p0 += 1e3 * m0.rmse_pos_m / seeds;
      p1 += 1e3 * m1.rmse_pos_m / seeds;
      y0 += m0.rmse_yaw_deg / seeds;
      y1 += m1.rmse_yaw_deg / seeds;
      worst = std::max(worst, m1.rmse_pos_m / m0.rmse_pos_m);
      if (m1.rmse_pos_m > m0.rmse_pos_m) ++worse;
      std::fprintf(stderr, "time_offset_seeds: %s seed %d: %.3f -> %.3f mm\n", ph.c_str(), seed,
                   1e3 * m0.rmse_pos_m, 1e3 * m1.rmse_pos_m);
    }
    std::printf("%s, %d seeds, zero offset: pos RMSE %.3f mm without td, %.3f with (worst seed "
                "%.3fx, worse on %d); yaw %.4f / %.4f deg\n",
                ph.c_str(), seeds, p0, p1, worst, worse, y0, y1);
    std::fflush(stdout);
  }
  return 0;
}

}  // namespace
}  // namespace ofsfuse

int main(int argc, char** argv) { return ofsfuse::Main(argc, argv); }
