// Faults applied to simulated data (issue 8, docs/reliability.md "Fault injection"): what goes
// wrong on the testbed, done to a SimRun after the simulator made it, so that every estimator
// sees the same faulty input and the truth stays the fault-free one.
//
//   kDropSensors         the listed sensors give no reading (empty field) in [t_start, t_end)
//   kSqualZero           the listed sensors see no surface in [t_start, t_end): SQUAL 0 and
//                        zero counts (the chip reports no motion; the motion is lost)
//   kSaturation          the listed sensors' x delta is at the 8-bit register limit (+127 or
//                        -128, the sign of the true motion) in [t_start, t_end): the true value
//                        is unknown (ADNS-3080 deltas are 8-bit per read)
//   kCameraOutliers      round(fraction x fixes) fixes, picked at random (seed), are moved by
//                        5-20 cm in a random direction and 5-20 deg (the simulator's gross
//                        outliers: a mis-detected tag, a wrong PnP branch); their covariance
//                        is not changed
//   kCameraOutage        no fixes in [t_start, t_end)
//   kDuplicateTimestamps `count` random OFS epochs are repeated (the same row twice: a serial
//                        retransmission)
//   kBackwardsTimestamps `count` random pairs of adjacent OFS epochs swap places (rows out of
//                        order: the later one's t goes backwards)
//   kCameraClockOffset   every fix is stamped offset_s late (t + offset_s): the camera clock
//                        runs offset_s behind the OFS clock's truth
//   kTimeGap             every OFS epoch, fix and truth point at t >= t_start moves offset_s
//                        later (the logger paused; the robot did not move meanwhile). The one
//                        fault that changes run->truth: its times follow.
//   kAbsurdCount         the listed sensors' dx at the first epoch at or after t_start is
//                        `count` (30000: no signed byte; an SPI glitch)
//   kBadFirstFix         the first fix is moved offset_s metres along x (a wrong first PnP)
//   kOutlierBeforeOutage no fixes in [t_start, t_end), and the last fix before t_start is
//                        moved offset_s metres along x (marked an outlier): the outside stress
//                        run of issue 14 (83 mm, then a 20 s outage), where a gate that judged
//                        the fix after the outage against a track the outlier had pulled
//                        rejected it too
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "sim/simulator.h"

namespace ofsfuse::sim {

enum class FaultKind {
  kNone,
  kDropSensors,
  kSqualZero,
  kSaturation,
  kCameraOutliers,
  kCameraOutage,
  kDuplicateTimestamps,
  kBackwardsTimestamps,
  kCameraClockOffset,
  kTimeGap,
  kAbsurdCount,
  kBadFirstFix,
  kOutlierBeforeOutage,
};

struct Fault {
  std::string name;  // row name of the fault table, e.g. "drop 1 sensor 10 s"
  FaultKind kind = FaultKind::kNone;
  std::vector<int> sensors;           // kDropSensors, kSqualZero, kSaturation
  double t_start = 0.0, t_end = 0.0;  // s, OFS clock: the faulty interval
  double fraction = 0.0;              // kCameraOutliers
  int count = 0;                      // kDuplicateTimestamps, kBackwardsTimestamps
  double offset_s = 0.0;              // kCameraClockOffset
  std::uint64_t seed = 1;             // which fixes / epochs
};

Fault MakeFault(std::string name, FaultKind kind, std::vector<int> sensors = {},
                double t_start = 0.0, double t_end = 0.0);

// What ApplyFault changed, for the tests' bounds and the fault table.
struct FaultEffect {
  int readings_changed = 0;  // sensor readings emptied, zeroed or saturated
  int epochs_added = 0;      // duplicated rows
  int epochs_moved = 0;      // rows now out of order (one per swapped pair)
  int fixes_removed = 0;
  int fixes_changed = 0;             // outliers made or re-stamped fixes
  std::vector<bool> fix_is_outlier;  // per fix of the faulty run (includes the simulator's own)
};

// Applies the fault to run->ofs and run->camera (run->camera_truth and camera_outlier follow
// the fixes; truth is not changed). Throws InputError for a sensor index outside the rig, an
// empty interval, a fraction outside [0, 1] or a negative count.
FaultEffect ApplyFault(const Fault& fault, SimRun* run);

// The faults of issue 8 item 3, placed inside a run of duration_s (>= 60 s) seconds:
//   drop 1 sensor 10 s, drop 2 sensors 10 s, drop all 3 sensors 10 s, SQUAL zero 10 s (sensor
//   0), saturation 2 s (sensor 0), 5 % and 20 % camera outliers, camera outage 30 s, 20
//   duplicated timestamps, 20 backwards timestamps, camera clock offset 50 ms.
// The intervals start at 40 % of the run (mid-motion, after the estimators have settled).
std::vector<Fault> StandardFaults(double duration_s);

// The hostile-input faults of issue 17 (docs/reliability.md "Hostile inputs"), placed as above:
//   time gap 1000 s, absurd count 30000 (sensor 0), bad first fix 1 m; and issue 14's outlier
//   fix next to an outage (83 mm, then 20 s without fixes).
std::vector<Fault> HostileFaults(double duration_s);

}  // namespace ofsfuse::sim
