// sim/fault_injection.h: each fault changes what it says and nothing else.
#include "sim/fault_injection.h"

#include <cmath>
#include <functional>

#include <gtest/gtest.h>

#include "core/error.h"

namespace ofsfuse::sim {
namespace {

SimRun MakeRun() {
  SimConfig c;
  c.seed = 3;
  c.duration_s = 60.0;
  c.camera_rate_hz = 1.0;
  return Simulate(c);
}

int CountIf(const OfsLog& log, const std::function<bool(const OfsReading&)>& pred) {
  int n = 0;
  for (const OfsEpoch& e : log.epochs)
    for (const OfsReading& r : e.readings) n += pred(r) ? 1 : 0;
  return n;
}

TEST(FaultInjection, DropSensorsEmptiesExactlyTheIntervalOfTheListedSensors) {
  const SimRun clean = MakeRun();
  SimRun run = clean;
  const FaultEffect eff = ApplyFault(MakeFault("d", FaultKind::kDropSensors, {0, 2}, 20.0, 30.0), &run);
  int expected = 0;  // 100 Hz x 10 s x 2 sensors, less the simulator's own dropouts
  for (const OfsEpoch& e : clean.ofs.epochs)
    if (e.t >= 20.0 && e.t < 30.0) expected += e.readings[0].valid + e.readings[2].valid;
  EXPECT_GT(expected, 1900);
  EXPECT_EQ(eff.readings_changed, expected);
  for (size_t k = 0; k < run.ofs.epochs.size(); ++k) {
    const double t = run.ofs.epochs[k].t;
    const bool in = t >= 20.0 && t < 30.0;
    EXPECT_EQ(run.ofs.epochs[k].readings[0].valid, !in && clean.ofs.epochs[k].readings[0].valid);
    EXPECT_EQ(run.ofs.epochs[k].readings[1].valid, clean.ofs.epochs[k].readings[1].valid);
    EXPECT_EQ(run.ofs.epochs[k].readings[2].valid, !in && clean.ofs.epochs[k].readings[2].valid);
  }
  EXPECT_EQ(run.camera.size(), clean.camera.size());
}

TEST(FaultInjection, SqualZeroAndSaturation) {
  SimRun run = MakeRun();
  const FaultEffect z = ApplyFault(MakeFault("z", FaultKind::kSqualZero, {1}, 10.0, 12.0), &run);
  EXPECT_NEAR(z.readings_changed, 200, 1);  // 100 Hz x 2 s
  EXPECT_EQ(CountIf(run.ofs, [](const OfsReading& r) { return r.valid && r.squal == 0; }),
            z.readings_changed);
  const int sat_before =
      CountIf(run.ofs, [](const OfsReading& r) { return r.dx >= 127.0 || r.dx <= -128.0; });
  const FaultEffect s = ApplyFault(MakeFault("s", FaultKind::kSaturation, {0}, 40.0, 41.0), &run);
  EXPECT_GE(s.readings_changed, 90);  // 100 Hz x 1 s, less the simulator's dropouts
  EXPECT_LE(s.readings_changed, 101);
  EXPECT_EQ(CountIf(run.ofs, [](const OfsReading& r) { return r.dx == 127.0 || r.dx == -128.0; }),
            sat_before + s.readings_changed);
}

TEST(FaultInjection, CameraOutliersMoveTheRequestedFractionByFiveToTwentyCm) {
  const SimRun clean = MakeRun();
  SimRun run = clean;
  Fault f = MakeFault("o", FaultKind::kCameraOutliers);
  f.fraction = 0.2;
  const FaultEffect eff = ApplyFault(f, &run);
  const int n = static_cast<int>(clean.camera.size());
  EXPECT_EQ(eff.fixes_changed, static_cast<int>(std::lround(0.2 * n)));
  int moved = 0;
  for (int j = 0; j < n; ++j) {
    const double d = (run.camera[j].T_GB.translation() - clean.camera[j].T_GB.translation()).norm();
    EXPECT_EQ(run.camera[j].t, clean.camera[j].t);
    if (!run.camera_outlier[j]) {
      EXPECT_EQ(d, 0.0);
      continue;
    }
    ++moved;
    EXPECT_GE(d, 0.05 - 1e-12);
    EXPECT_LE(d, 0.20 + 1e-12);
    const double dyaw = std::abs(WrapAngle(run.camera[j].T_GB.yaw() - clean.camera[j].T_GB.yaw()));
    EXPECT_GE(dyaw, 5.0 * kPi / 180.0 - 1e-12);
    EXPECT_LE(dyaw, 20.0 * kPi / 180.0 + 1e-12);
  }
  EXPECT_EQ(moved, eff.fixes_changed);
}

TEST(FaultInjection, OutageClockOffsetAndTimestamps) {
  const SimRun clean = MakeRun();
  SimRun run = clean;
  const FaultEffect out = ApplyFault(MakeFault("o", FaultKind::kCameraOutage, {}, 20.0, 50.0), &run);
  EXPECT_EQ(out.fixes_removed, 30);  // 1 Hz, fix j at j + u dt, u in (0.05, 0.95)
  EXPECT_EQ(run.camera.size() + 30, clean.camera.size());
  for (const CameraFix& fix : run.camera) EXPECT_FALSE(fix.t >= 20.0 && fix.t < 50.0);
  EXPECT_EQ(run.camera_outlier.size(), run.camera.size());

  run = clean;
  Fault off = MakeFault("c", FaultKind::kCameraClockOffset);
  off.offset_s = 0.05;
  ApplyFault(off, &run);
  for (size_t j = 0; j < run.camera.size(); ++j)
    EXPECT_DOUBLE_EQ(run.camera[j].t, clean.camera[j].t + 0.05);

  run = clean;
  Fault dup = MakeFault("d", FaultKind::kDuplicateTimestamps);
  dup.count = 20;
  EXPECT_EQ(ApplyFault(dup, &run).epochs_added, 20);
  ASSERT_EQ(run.ofs.epochs.size(), clean.ofs.epochs.size() + 20);
  int same = 0;
  for (size_t k = 1; k < run.ofs.epochs.size(); ++k)
    same += run.ofs.epochs[k].t == run.ofs.epochs[k - 1].t ? 1 : 0;
  EXPECT_EQ(same, 20);

  run = clean;
  Fault back = MakeFault("b", FaultKind::kBackwardsTimestamps);
  back.count = 20;
  EXPECT_EQ(ApplyFault(back, &run).epochs_moved, 20);
  ASSERT_EQ(run.ofs.epochs.size(), clean.ofs.epochs.size());
  int backwards = 0;
  for (size_t k = 1; k < run.ofs.epochs.size(); ++k)
    backwards += run.ofs.epochs[k].t < run.ofs.epochs[k - 1].t ? 1 : 0;
  EXPECT_EQ(backwards, 20);
}

TEST(FaultInjection, StandardFaultsAreTheIssuesElevenAndBadFaultsAreInputErrors) {
  const std::vector<Fault> v = StandardFaults(120.0);
  EXPECT_EQ(v.size(), 11u);
  for (const Fault& f : v) EXPECT_FALSE(f.name.empty());
  SimRun run = MakeRun();
  EXPECT_THROW(ApplyFault(MakeFault("x", FaultKind::kDropSensors, {3}, 1.0, 2.0), &run), InputError);
  EXPECT_THROW(ApplyFault(MakeFault("x", FaultKind::kDropSensors, {0}, 2.0, 2.0), &run), InputError);
  Fault bad = MakeFault("x", FaultKind::kCameraOutliers);
  bad.fraction = 1.5;
  EXPECT_THROW(ApplyFault(bad, &run), InputError);
  EXPECT_THROW(StandardFaults(10.0), InputError);
}

TEST(FaultInjection, HostileFaultsDoWhatTheySay) {
  const std::vector<Fault> v = HostileFaults(60.0);
  ASSERT_EQ(v.size(), 4u);
  const SimRun clean = MakeRun();
  {  // time gap: epochs, fixes and truth from t0 on move 1000 s later together
    SimRun run = clean;
    ApplyFault(v[0], &run);
    const double t0 = v[0].t_start;
    for (size_t k = 0; k < run.ofs.epochs.size(); ++k) {
      const double t = clean.ofs.epochs[k].t;
      ASSERT_EQ(run.ofs.epochs[k].t, t >= t0 ? t + 1000.0 : t);
      ASSERT_EQ(run.truth.points[k].t, run.ofs.epochs[k].t);
    }
    for (size_t j = 0; j < run.camera.size(); ++j) {
      const double t = clean.camera[j].t;
      ASSERT_EQ(run.camera[j].t, t >= t0 ? t + 1000.0 : t);
    }
  }
  {  // absurd count: one reading of sensor 0 is 30000
    SimRun run = clean;
    const FaultEffect eff = ApplyFault(v[1], &run);
    EXPECT_EQ(eff.readings_changed, 1);
    EXPECT_EQ(CountIf(run.ofs, [](const OfsReading& r) { return r.dx == 30000.0; }), 1);
  }
  {  // bad first fix: 1 m along x, marked as an outlier
    SimRun run = clean;
    ApplyFault(v[2], &run);
    EXPECT_DOUBLE_EQ(run.camera[0].T_GB.x(), clean.camera[0].T_GB.x() + 1.0);
    EXPECT_TRUE(run.camera_outlier[0]);
    EXPECT_EQ(run.camera[1].T_GB.x(), clean.camera[1].T_GB.x());
  }
  {  // outlier before an outage: the last fix before t0 83 mm along x, none in [t0, t0 + 20)
    SimRun run = clean;
    const FaultEffect eff = ApplyFault(v[3], &run);
    const double t0 = v[3].t_start;
    EXPECT_EQ(v[3].t_end, t0 + 20.0);
    EXPECT_EQ(eff.fixes_changed, 1);
    int removed = 0, last = -1;
    for (size_t j = 0; j < clean.camera.size(); ++j) {
      const double t = clean.camera[j].t;
      if (t >= t0 && t < t0 + 20.0) ++removed;
      if (t < t0) last = static_cast<int>(j);
    }
    ASSERT_GT(removed, 0);
    ASSERT_GE(last, 1);
    EXPECT_EQ(eff.fixes_removed, removed);
    ASSERT_EQ(run.camera.size(), clean.camera.size() - removed);
    for (const CameraFix& fix : run.camera) EXPECT_FALSE(fix.t >= t0 && fix.t < t0 + 20.0);
    EXPECT_DOUBLE_EQ(run.camera[last].T_GB.x(), clean.camera[last].T_GB.x() + 0.083);
    EXPECT_TRUE(run.camera_outlier[last]);
    EXPECT_EQ(run.camera[last - 1].T_GB.x(), clean.camera[last - 1].T_GB.x());
    EXPECT_EQ(run.camera[last + 1].T_GB.x(), clean.camera[last + removed + 1].T_GB.x());
  }
}

}  // namespace
}  // namespace ofsfuse::sim
