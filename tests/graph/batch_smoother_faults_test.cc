// Fault injection at estimator level (issue 8 item 3, docs/reliability.md "Fault injection"):
// every fault of sim::StandardFaults on a simulated phase2 run (60 s, lost counts, camera 1 Hz,
// seed 1) through the batch smoother, against the fault-free run. Per fault: the solve finishes
// with a usable solution, the error stays within a bound, and the smoother's result reports the
// problem (counters, warnings). The EKF and the thesis KF must finish too, each within a bound
// per fault (kBaselineBounds; the full table: scripts/fault_table.sh).
//
// Bounds (reference: the fault-free smoother, RMSE r0 ~ 1.3 mm, max ~ 3.6 mm on this seed):
//  - faults that only remove redundant or wrong data (one sensor of three, SQUAL-0 or saturated
//    readings dropped, duplicated rows, outliers gated) leave the twist observed by >= 2 sensors
//    and the fixes: RMSE <= 1.5 r0 (one sensor of three: the count noise of the twist grows by
//    sqrt(3/2) for 10 of 60 s, i.e. < +10 % of RMSE; the rest +-5 %); 5 % outliers <= 1.2 r0
//    (the target: +20 %).
//  - faults that leave the twist unobserved for 10 s (two or three sensors dropped): between fixes
//    1 s apart the motion model carries the pose; the robot moves up to ~0.1 m/s, the
//    constant-twist prior misses the acceleration over 1 s by a few cm at most: max <= 60 mm,
//    RMSE <= 6 mm (measured 25 / 39 mm max, 3.7 / 3.8 mm RMSE).
//  - 30 s without fixes: dead reckoning with the estimated scale bias; the simulator's lost
//    counts drift a few cm per 30 s (sim/simulator.h, tuned to the thesis' drift): max <= 100 mm
//    (measured 54 mm), RMSE <= 40 mm (23 mm).
//  - camera clock offset 50 ms: every fix is off by v * 50 ms (3.5 mm at 0.07 m/s, 0.9 deg at
//    0.3 rad/s), larger than the camera sigmas (2.5 / 1.0 mm, 0.35 deg): RMSE <= 3 r0 (2.1 r0).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "eval/metrics.h"
#include "graph/batch_smoother.h"
#include "sim/fault_injection.h"
#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

constexpr double kDuration = 60.0;

const sim::SimRun& Clean() {
  static const sim::SimRun run = [] {
    sim::SimConfig c;
    c.seed = 1;
    c.duration_s = kDuration;
    c.camera_rate_hz = 1.0;
    return sim::Simulate(c);
  }();
  return run;
}

BatchSmootherOptions Options() {
  BatchSmootherOptions o;
  o.squal_min = 1;  // SQUAL 0: no surface
  o.squal_action = SqualAction::kDrop;
  return o;
}

struct Case {
  sim::SimRun run;
  sim::FaultEffect effect;
  BatchSmootherResult result;
  eval::Metrics m;
};

Case RunFault(const std::string& name) {
  Case c;
  c.run = Clean();
  if (name != "none") {
    const std::vector<sim::Fault> faults = sim::StandardFaults(kDuration);
    const auto it = std::find_if(faults.begin(), faults.end(),
                                 [&](const sim::Fault& f) { return f.name == name; });
    EXPECT_NE(it, faults.end()) << name;
    if (it != faults.end()) c.effect = sim::ApplyFault(*it, &c.run);
  }
  c.result = BatchSmoother(Options()).Solve(c.run.rig, c.run.ofs, c.run.camera);
  c.m = eval::Evaluate(Clean().truth, c.result.trajectory);
  std::printf("%-28s rmse %.2f mm max %.1f mm yaw %.3f deg; gated %d, lag %.1f +- %.1f ms\n",
              name.c_str(), 1e3 * c.m.rmse_pos_m, 1e3 * c.m.max_pos_m, c.m.rmse_yaw_deg,
              c.result.camera_gated, 1e3 * c.result.camera_time_offset_s,
              1e3 * c.result.camera_time_offset_sd_s);
  EXPECT_TRUE(c.result.solver.usable) << name;
  EXPECT_EQ(c.m.coverage, 1.0) << name;
  return c;
}

double R0() {
  static const double r0 = RunFault("none").m.rmse_pos_m;
  return r0;
}

bool HasWarning(const BatchSmootherResult& r, const std::string& fragment) {
  for (const std::string& w : r.warnings)
    if (w.find(fragment) != std::string::npos) return true;
  return false;
}

TEST(BatchSmootherFaults, NoFaultReportsNothing) {
  const Case c = RunFault("none");
  EXPECT_LT(c.m.rmse_pos_m, 2.5e-3);  // the camera's x sigma: the OFS make it better
  EXPECT_EQ(c.result.camera_gated, 0);
  EXPECT_EQ(c.result.epochs_no_reading, 0);
  EXPECT_LT(std::abs(c.result.camera_time_offset_s), 4.0 * c.result.camera_time_offset_sd_s);
  EXPECT_TRUE(c.result.warnings.empty());
}

TEST(BatchSmootherFaults, SensorsDropped) {
  const Case one = RunFault("drop 1 sensor 10 s");
  EXPECT_LE(one.m.rmse_pos_m, 1.5 * R0());
  EXPECT_GE(one.result.readings_empty, one.effect.readings_changed);
  EXPECT_EQ(one.result.epochs_no_reading, 0);
  const Case two = RunFault("drop 2 sensors 10 s");
  EXPECT_LE(two.m.rmse_pos_m, 6e-3);
  EXPECT_LE(two.m.max_pos_m, 60e-3);
  EXPECT_GE(two.result.readings_empty, two.effect.readings_changed);
  const Case all = RunFault("drop all 3 sensors 10 s");
  EXPECT_LE(all.m.rmse_pos_m, 6e-3);
  EXPECT_LE(all.m.max_pos_m, 60e-3);
  EXPECT_NEAR(all.result.epochs_no_reading, 1000, 1);  // 10 s at 100 Hz
  EXPECT_TRUE(HasWarning(all.result, "without any usable reading"));
}

TEST(BatchSmootherFaults, SqualZeroAndSaturatedReadingsAreDroppedAndCounted) {
  const Case z = RunFault("SQUAL zero 10 s");
  EXPECT_LE(z.m.rmse_pos_m, 1.5 * R0());
  EXPECT_EQ(z.result.readings_squal, z.effect.readings_changed);
  const Case s = RunFault("saturation 2 s");
  EXPECT_LE(s.m.rmse_pos_m, 1.5 * R0());  // was 112 mm / 180 deg: the guess used them
  EXPECT_EQ(s.result.readings_saturated, s.effect.readings_changed);
}

TEST(BatchSmootherFaults, CameraOutliersAreGatedAndNamed) {
  for (const char* name : {"camera outliers 5 %", "camera outliers 20 %"}) {
    const Case c = RunFault(name);
    std::vector<int> made;
    for (size_t j = 0; j < c.effect.fix_is_outlier.size(); ++j)
      if (c.effect.fix_is_outlier[j]) made.push_back(static_cast<int>(j));
    ASSERT_FALSE(made.empty());
    // Every outlier gated (5-20 cm is 20-80 sigma); at most 2 good fixes with them.
    for (int j : made)
      EXPECT_TRUE(std::count(c.result.camera_gated_fixes.begin(),
                             c.result.camera_gated_fixes.end(), j))
          << name << ": fix " << j;
    EXPECT_LE(c.result.camera_gated, static_cast<int>(made.size()) + 2) << name;
    EXPECT_TRUE(HasWarning(c.result, "left out (outliers)"));
    EXPECT_LE(c.m.rmse_pos_m, (std::string(name).find("5 %") != std::string::npos ? 1.2 : 1.5) *
                                  R0())
        << name;
  }
}

TEST(BatchSmootherFaults, CameraOutageIsBridgedAndReported) {
  const Case c = RunFault("camera outage 30 s");
  EXPECT_LE(c.m.rmse_pos_m, 40e-3);
  EXPECT_LE(c.m.max_pos_m, 100e-3);
  EXPECT_NEAR(c.result.max_fix_gap_s, 31.0, 0.01);  // 30 fixes removed: 31 s between two
  EXPECT_TRUE(HasWarning(c.result, "no camera fix for"));
}

TEST(BatchSmootherFaults, DuplicatedAndBackwardsRowsAreLeftOutAndCounted) {
  const Case d = RunFault("duplicated timestamps x20");
  EXPECT_EQ(d.result.epochs_out_of_order, 20);
  EXPECT_EQ(d.result.trajectory.points.size(), Clean().truth.points.size());
  EXPECT_LE(d.m.rmse_pos_m, 1.05 * R0());  // a repeated row carries nothing new
  const Case b = RunFault("backwards timestamps x20");
  EXPECT_EQ(b.result.epochs_out_of_order, 20);
  EXPECT_LE(b.m.rmse_pos_m, 1.5 * R0());  // 20 rows of 10 ms lost
  EXPECT_TRUE(HasWarning(b.result, "not after the previous one"));
}

// Reported only weakly: after the solve the trajectory has followed the late fixes, and the lag
// estimated from the residuals is 8 +- 3 ms of the 50 (fault-free: -1 +- 3 ms), below the
// warning's 4 sigma. Asserted: the error bound and a positive lag estimate beyond 2 sd.
TEST(BatchSmootherFaults, CameraClockOffsetIsBoundedAndShowsAsALag) {
  const Case c = RunFault("camera clock offset 50 ms");
  EXPECT_LE(c.m.rmse_pos_m, 3.0 * R0());
  EXPECT_GT(c.result.camera_time_offset_s, 2.0 * c.result.camera_time_offset_sd_s);
  EXPECT_LT(c.result.camera_time_offset_s, 0.05 + 3.0 * c.result.camera_time_offset_sd_s);
}

// The other estimators on the same faults: each finishes without an exception and keeps its
// error within a bound per fault. Bounds ~2x the value measured on this seed (EKF + RTS with the
// defaults, gating SQUAL 0 and saturated readings; thesis KF + reset as published, which uses
// every reading and every fix), measured RMSE / max in the comment of each row.
struct BaselineBound {
  const char* fault;
  double ekf_rmse_m, ekf_max_m;  // < 0: not asserted here (see the test below the table)
  double kf_rmse_m, kf_max_m;
};
constexpr BaselineBound kBaselineBounds[] = {
    // fault                       EKF rmse, max     KF rmse, max   measured EKF | KF (mm)
    {"drop 1 sensor 10 s",         3e-3, 13e-3,      6.5e-3, 27e-3},   // 1.39/6.4 | 3.21/13.2
    {"drop 2 sensors 10 s",        -1, -1,           15e-3, 120e-3},   // diverges | 7.60/60.0
    {"drop all 3 sensors 10 s",    14.5e-3, 140e-3,  27e-3, 160e-3},   // 7.14/69.5 | 13.2/80.0
    {"SQUAL zero 10 s",            2.7e-3, 7e-3,     13e-3, 65e-3},    // 1.31/3.3 | 6.30/32.4
    {"saturation 2 s",             2.6e-3, 7e-3,     131e-3, 1070e-3}, // 1.28/3.3 | 65.6/535
    {"camera outliers 5 %",        2.7e-3, 7.5e-3,   62e-3, 310e-3},   // 1.35/3.7 | 31.1/154
    {"camera outliers 20 %",       30e-3, 226e-3,    110e-3, 400e-3},  // 14.6/113 | 54.2/196
    {"camera outage 30 s",         29e-3, 68e-3,     37e-3, 75e-3},    // 14.3/34.0 | 18.3/37.3
    {"duplicated timestamps x20",  2.7e-3, 7.5e-3,   6e-3, 26e-3},     // 1.32/3.7 | 3.01/13.0
    {"backwards timestamps x20",   2.8e-3, 9e-3,     6.1e-3, 26e-3},   // 1.38/4.4 | 3.04/13.0
    {"camera clock offset 50 ms",  5.5e-3, 12e-3,    10.5e-3, 36e-3},  // 2.72/5.8 | 5.26/17.9
};

baseline::EkfOptions FaultEkfOptions() {
  baseline::EkfOptions eo;
  eo.min_squal = 1;
  eo.drop_saturated = true;
  eo.rts = true;
  return eo;
}

TEST(BatchSmootherFaults, EkfAndThesisKfStayWithinABoundOnEveryFault) {
  const std::vector<sim::Fault> faults = sim::StandardFaults(kDuration);
  ASSERT_EQ(faults.size(), std::size(kBaselineBounds));
  for (const BaselineBound& bound : kBaselineBounds) {
    const auto it = std::find_if(faults.begin(), faults.end(),
                                 [&](const sim::Fault& f) { return f.name == bound.fault; });
    ASSERT_NE(it, faults.end()) << bound.fault;
    sim::SimRun run = Clean();
    sim::ApplyFault(*it, &run);
    eval::Metrics e, k;
    ASSERT_NO_THROW(e = eval::Evaluate(Clean().truth, baseline::RunEkf(run.rig, run.ofs, run.camera,
                                                                       FaultEkfOptions())
                                                          .best()))
        << bound.fault;
    ASSERT_NO_THROW(k = eval::Evaluate(Clean().truth,
                                       baseline::RunThesisKf(run.rig, run.ofs, run.camera)))
        << bound.fault;
    std::printf("%-26s ekf rmse %.2f mm max %.1f mm yaw %.3f deg | kf rmse %.2f mm max %.1f mm "
                "yaw %.3f deg\n",
                bound.fault, 1e3 * e.rmse_pos_m, 1e3 * e.max_pos_m, e.rmse_yaw_deg,
                1e3 * k.rmse_pos_m, 1e3 * k.max_pos_m, k.rmse_yaw_deg);
    EXPECT_GT(e.coverage, 0.999) << bound.fault;  // the epochs before the first fix: none out
    if (bound.ekf_rmse_m > 0) {
      EXPECT_LE(e.rmse_pos_m, bound.ekf_rmse_m) << bound.fault;
      EXPECT_LE(e.max_pos_m, bound.ekf_max_m) << bound.fault;
    }
    EXPECT_LE(k.rmse_pos_m, bound.kf_rmse_m) << bound.fault;
    EXPECT_LE(k.max_pos_m, bound.kf_max_m) << bound.fault;
  }
}

// Found by the fault matrix: with two of three sensors dropped for 10 s the EKF (+RTS) diverged
// (RMSE 1.3e6 m, max 1.1e7 m, yaw RMSE 77 deg): one sensor gives 2 equations for the 3-DoF
// twist, the unseen direction's twist variance grew without bound and the propagation's
// linearisation broke. Fixed by the twist variance ceiling (EkfOptions::twist_sigma_max_*).
// Asserted: the bound the smoother meets on the same fault (top of this file; RMSE <= 6 mm,
// max <= 60 mm), and the smoother no worse than the EKF there (issue 14: no fault row where it
// loses; measured with the default options: EKF+RTS 2.29 mm, smoother 1.66 mm).
TEST(BatchSmootherFaults, EkfSurvivesTwoSensorsDropped) {
  sim::SimRun run = Clean();
  const std::vector<sim::Fault> faults = sim::StandardFaults(kDuration);
  const auto it = std::find_if(faults.begin(), faults.end(),
                               [](const sim::Fault& f) { return f.name == "drop 2 sensors 10 s"; });
  ASSERT_NE(it, faults.end());
  sim::ApplyFault(*it, &run);
  const eval::Metrics m = eval::Evaluate(
      Clean().truth, baseline::RunEkf(run.rig, run.ofs, run.camera, FaultEkfOptions()).best());
  std::printf("EKF, two sensors dropped: RMSE %.3g m, max %.3g m\n", m.rmse_pos_m, m.max_pos_m);
  EXPECT_LE(m.rmse_pos_m, 6e-3);
  EXPECT_LE(m.max_pos_m, 60e-3);
  const Case smoother = RunFault(it->name);
  EXPECT_LE(smoother.m.rmse_pos_m, m.rmse_pos_m);
}

}  // namespace
}  // namespace ofsfuse::graph

namespace ofsfuse::graph {
namespace {

// Issue 14's stress run as a fault (sim::HostileFaults "outlier 83 mm before a 20 s outage": the
// last fix before a 20 s outage moved 83 mm). A gate must never reject a fix because a
// neighbouring outlier pulled the solution: each estimator with a gate must leave out exactly
// the outlier, and its result must then be the one it gives on the same run with that fix
// simply absent (the same good fixes: the same MAP for the smoother, the same filter for the
// EKF, whose gate leaves the state untouched). Tolerance for the smoother: its LM stops at a
// relative cost change of 1e-6, so two starts end up to ~1 % apart in RMSE (measured on the
// 120 s run of the fault table: 3.03 against 3.04 mm); the EKF repeats to the digit (1e-9).
// The outlier-free run itself is the 20 s outage, inside the 30 s outage's bound (top of file).
// Measured on this 60 s run: smoother 8.179 mm with the outlier, 8.181 without; EKF+RTS 10.990
// both (1 fix gated, no restart).
TEST(BatchSmootherFaults, OutlierNextToAnOutageKeepsEveryGoodFix) {
  const std::vector<sim::Fault> hostile = sim::HostileFaults(kDuration);
  const auto it = std::find_if(hostile.begin(), hostile.end(), [](const sim::Fault& f) {
    return f.kind == sim::FaultKind::kOutlierBeforeOutage;
  });
  ASSERT_NE(it, hostile.end());
  sim::SimRun run = Clean();
  const sim::FaultEffect eff = sim::ApplyFault(*it, &run);
  ASSERT_EQ(eff.fixes_changed, 1);
  int outlier = -1;
  for (size_t j = 0; j < run.camera.size(); ++j) {
    if (run.camera_outlier[j]) outlier = static_cast<int>(j);
  }
  ASSERT_GE(outlier, 0);
  // The same run without the outlier fix: the good fixes only.
  std::vector<CameraFix> good = run.camera;
  good.erase(good.begin() + outlier);

  const BatchSmootherResult with = BatchSmoother(Options()).Solve(run.rig, run.ofs, run.camera);
  const BatchSmootherResult without = BatchSmoother(Options()).Solve(run.rig, run.ofs, good);
  const eval::Metrics mw = eval::Evaluate(Clean().truth, with.trajectory);
  const eval::Metrics mo = eval::Evaluate(Clean().truth, without.trajectory);
  const baseline::EkfResult ew = baseline::RunEkf(run.rig, run.ofs, run.camera, FaultEkfOptions());
  const baseline::EkfResult eo = baseline::RunEkf(run.rig, run.ofs, good, FaultEkfOptions());
  const eval::Metrics ekf_w = eval::Evaluate(Clean().truth, ew.best());
  const eval::Metrics ekf_o = eval::Evaluate(Clean().truth, eo.best());
  std::printf("outlier + outage: smoother %.3f mm (without the outlier %.3f), EKF+RTS %.3f (%.3f)\n",
              1e3 * mw.rmse_pos_m, 1e3 * mo.rmse_pos_m, 1e3 * ekf_w.rmse_pos_m,
              1e3 * ekf_o.rmse_pos_m);
  ASSERT_TRUE(with.solver.usable);
  EXPECT_EQ(with.camera_gated_fixes, std::vector<int>{outlier});
  EXPECT_EQ(without.camera_gated, 0);
  EXPECT_NEAR(mw.rmse_pos_m, mo.rmse_pos_m, 0.01 * mo.rmse_pos_m);
  EXPECT_LE(mo.rmse_pos_m, 40e-3);
  EXPECT_LE(mo.max_pos_m, 100e-3);
  EXPECT_EQ(ew.summary.fixes_gated, 1);
  EXPECT_EQ(ew.summary.reinitialisations, 0);
  ASSERT_EQ(ew.fixes.size(), run.camera.size());
  EXPECT_EQ(ew.fixes[outlier].use, baseline::EkfFixRecord::Use::kGated);
  EXPECT_NEAR(ekf_w.rmse_pos_m, ekf_o.rmse_pos_m, 1e-9);
}

}  // namespace
}  // namespace ofsfuse::graph
