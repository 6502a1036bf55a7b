// The camera clock offset td as a state of the batch smoother (issue 14 item 4), on the
// simulator's independent data: sim/ draws each fix from the true continuous motion at t + td
// and stamps it t, so the smoother's interpolation must find td from the motion alone.
#include <cmath>
#include <cstdio>

#include <gtest/gtest.h>

#include "eval/metrics.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/time_offset_camera_pose_factor.h"
#include "graph/batch_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

// With td = 0 and the stamp inside the interval the factor is the interpolated camera factor;
// with td it is that factor at the shifted fraction (here s = 0.3 + 0.02 / 0.01 = 2.3: the
// same twist extrapolated).
TEST(TimeOffsetFactor, IsTheInterpolatedFactorAtTheShiftedTime) {
  const double a[3] = {0.1, -0.2, 0.3}, b[3] = {0.103, -0.198, 0.31};
  const Eigen::Vector3d z(0.1012, -0.1993, 0.304);
  const Eigen::Matrix3d S = Eigen::Vector3d(400.0, 1000.0, 160.0).asDiagonal();
  const double dt = 0.01;
  for (double td : {0.0, 0.02, -0.002}) {
    std::unique_ptr<ceres::CostFunction> with(
        factors::TimeOffsetCameraPoseFactor::Create(z, 0.3 * dt, dt, S));
    std::unique_ptr<ceres::CostFunction> plain(
        factors::InterpolatedCameraPoseFactor::Create(z, 0.3 + td / dt, S));
    const double* pw[3] = {a, b, &td};
    const double* pp[2] = {a, b};
    double rw[3], rp[3];
    ASSERT_TRUE(with->Evaluate(pw, rw, nullptr));
    ASSERT_TRUE(plain->Evaluate(pp, rp, nullptr));
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(rw[i], rp[i], 1e-12) << "td " << td << " r" << i;
  }
}

struct Smoothed {
  BatchSmootherResult res;
  double rmse_mm = 0.0;
};

Smoothed Smooth(const sim::SimRun& sim, bool estimate) {
  BatchSmootherOptions o;
  o.estimate_time_offset = estimate;
  Smoothed r;
  r.res = BatchSmoother(o).Solve(sim.rig, sim.ofs, sim.camera);
  r.rmse_mm = 1e3 * eval::Evaluate(sim.truth, r.res.trajectory).rmse_pos_m;
  return r;
}

sim::SimConfig OneHzPhase2(std::uint64_t seed, double td) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = seed;
  c.duration_s = 120.0;
  c.camera_rate_hz = 1.0;
  c.camera_time_offset_s = td;
  return c;
}

// A 50 ms late stamp (td = -50 ms) on a 120 s phase-2 run with 1 Hz fixes. Bounds: the estimate
// within 3 of its own sds of the truth (a consistent estimate misses that in 0.3 % of runs; the
// issue's 3 ms is below the sd the data allow here: measured -46.2 +- 4.3 ms on seed 1,
// -51.1 +- 4.3 on seed 2); the position RMSE within +10 % of the same seed's run without an
// offset (measured 1.55 vs 1.62 and 1.55 vs 1.49 mm), and ignoring the offset must cost (2.93
// and 3.14 mm), else the data would not test td at all.
TEST(TimeOffset, FiftyMillisecondsRecoveredAndTheErrorBackToTheRunWithout) {
  for (std::uint64_t seed : {1, 2}) {
    const Smoothed shifted = Smooth(sim::Simulate(OneHzPhase2(seed, -0.05)), true);
    const Smoothed clean = Smooth(sim::Simulate(OneHzPhase2(seed, 0.0)), false);
    const Smoothed ignored = Smooth(sim::Simulate(OneHzPhase2(seed, -0.05)), false);
    ASSERT_TRUE(shifted.res.time_offset_estimated);
    const double err = shifted.res.time_offset_s + 0.05;
    std::printf("seed %d: td %.2f +- %.2f ms; RMSE %.2f mm (no offset %.2f, offset ignored %.2f)\n",
                static_cast<int>(seed), 1e3 * shifted.res.time_offset_s,
                1e3 * shifted.res.time_offset_sd_s, shifted.rmse_mm, clean.rmse_mm,
                ignored.rmse_mm);
    EXPECT_LT(std::abs(err), 3.0 * shifted.res.time_offset_sd_s) << "seed " << seed;
    EXPECT_LT(shifted.rmse_mm, 1.10 * clean.rmse_mm) << "seed " << seed;
    // Not estimating it must cost: else the test says nothing about td.
    EXPECT_GT(ignored.rmse_mm, 1.2 * shifted.rmse_mm) << "seed " << seed;
  }
}

// No offset: the estimate is noise around 0 (issue 14's target: 20 seeds). For a consistent sd
// P(|z| > 2) = 0.0455, so over 20 seeds 3 or more beyond 2 sd has probability 5.9 % and 4 or
// more 1.0 %: at most 3 (the 1 % test). Measured: 2 (seed 5 z 2.64, seed 19 z -2.59; sd
// 3.5-4.3 ms; bench_time_offset_seeds prints the table, the window's too: 2 of 20). The RMSE
// on no seed more than 20 % above the run without the state (measured worst +12.9 %, seed 19;
// where td took up part of the lost-count drift: why the state is off by default,
// docs/model_study.md "td by default?").
TEST(TimeOffset, ZeroOffsetEstimatedAsNoise) {
  int beyond = 0;
  for (std::uint64_t seed = 1; seed <= 20; ++seed) {
    const sim::SimRun sim = sim::Simulate(OneHzPhase2(seed, 0.0));
    const Smoothed with = Smooth(sim, true), without = Smooth(sim, false);
    const double z = with.res.time_offset_s / with.res.time_offset_sd_s;
    std::printf("seed %d: td %.2f +- %.2f ms (z %.2f); RMSE %.3f vs %.3f mm\n",
                static_cast<int>(seed), 1e3 * with.res.time_offset_s,
                1e3 * with.res.time_offset_sd_s, z, with.rmse_mm, without.rmse_mm);
    if (std::abs(z) > 2.0) ++beyond;
    EXPECT_LT(with.rmse_mm, 1.20 * without.rmse_mm) << "seed " << seed;
  }
  EXPECT_LE(beyond, 3);
}

// A robot at rest at every fix cannot show td: the estimate stays at the prior with a warning.
TEST(TimeOffset, UnobservableAtRestIsReported) {
  sim::SimConfig c = OneHzPhase2(1, 0.0);
  sim::SimRun sim = sim::Simulate(c);
  // Freeze the motion: zero counts, every fix the first one (a robot that never moved).
  for (OfsEpoch& e : sim.ofs.epochs) {
    for (OfsReading& r : e.readings) r.dx = r.dy = 0.0;
  }
  for (CameraFix& f : sim.camera) f.T_GB = sim.camera.front().T_GB;
  BatchSmootherOptions o;
  o.estimate_time_offset = true;
  const BatchSmootherResult res = BatchSmoother(o).Solve(sim.rig, sim.ofs, sim.camera);
  ASSERT_TRUE(res.time_offset_estimated);
  EXPECT_GT(res.time_offset_sd_s, 0.9 * o.time_offset_sigma_s);
  bool warned = false;
  for (const std::string& w : res.warnings) {
    warned = warned || w.find("barely observable") != std::string::npos;
  }
  EXPECT_TRUE(warned);
}

}  // namespace
}  // namespace ofsfuse::graph
