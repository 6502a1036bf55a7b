#include "core/reading_use.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <vector>

namespace ofsfuse {
namespace {

OfsReading R(double dx, double dy) {
  OfsReading r;
  r.valid = true;
  r.dx = dx;
  r.dy = dy;
  return r;
}

// The plausibility classes (issue 17) come before saturation and SQUAL and apply whatever the
// estimator's rules; clean readings keep their old class.
TEST(ReadingUse, PlausibilityClassesComeFirstAndLeaveCleanReadingsAlone) {
  const OfsSensor s;  // 0.5 mm/count, max_count 128 (ADNS-3080)
  const PlausibilityLimits l;  // 10 m/s, 5 s gap
  const ReadingRules keep_saturated{false, 0, false, 10.0};
  const ReadingRules rules;  // drop_saturated
  const double dt = 0.01;
  EXPECT_EQ(ClassifyReading(R(3, -2), rules, s, l, dt), ReadingUse::kUsed);
  EXPECT_EQ(ClassifyReading(R(127, 0), rules, s, l, dt), ReadingUse::kSaturated);
  EXPECT_EQ(ClassifyReading(R(-128, 0), keep_saturated, s, l, dt), ReadingUse::kUsed);
  // Beyond one signed byte per row: out of range, with or without the saturation rule.
  EXPECT_EQ(ClassifyReading(R(30000, 0), rules, s, l, dt), ReadingUse::kOutOfRange);
  EXPECT_EQ(ClassifyReading(R(0, -129), keep_saturated, s, l, dt), ReadingUse::kOutOfRange);
  // A speed beyond 10 m/s: 100 counts in 1 ms is 50 m/s.
  EXPECT_EQ(ClassifyReading(R(100, 0), keep_saturated, s, l, 0.001), ReadingUse::kOutOfRange);
  EXPECT_EQ(ClassifyReading(R(100, 0), keep_saturated, s, l, 0.01), ReadingUse::kUsed);  // 5 m/s
  // Unknown interval (dt <= 0): no speed check.
  EXPECT_EQ(ClassifyReading(R(100, 0), keep_saturated, s, l, 0.0), ReadingUse::kUsed);
  // A time gap: left out, whatever the counts.
  EXPECT_EQ(ClassifyReading(R(3, 0), rules, s, l, 5.01), ReadingUse::kAcrossGap);
  EXPECT_EQ(ClassifyReading(R(3, 0), rules, s, l, 5.0), ReadingUse::kUsed);
  // An empty field stays empty.
  EXPECT_EQ(ClassifyReading(OfsReading(), rules, s, l, 1000.0), ReadingUse::kEmpty);
  // A rig whose microcontroller sums 4 reads per row.
  OfsSensor four = s;
  four.max_count = 512;
  EXPECT_EQ(ClassifyReading(R(300, 0), keep_saturated, four, l, 0.1), ReadingUse::kUsed);
  EXPECT_FALSE(IsPlausible(R(600, 0), four, l, 0.1));
  EXPECT_TRUE(IsPlausible(R(300, 0), four, l, 0.1));
}

OfsEpoch EpochWithSqual(const std::vector<int>& squal) {
  OfsEpoch e;
  for (int q : squal) {
    OfsReading r = R(1, 1);
    r.squal = q;
    e.readings.push_back(r);
  }
  return e;
}

// The tracker's level is the lower median of the sensor's previous n SQUAL values (brute force
// over a random sequence with runs and jumps), -1 until ceil(n/2) are seen; empty readings and
// squal -1 do not enter it.
TEST(SqualLevelTracker, IsTheLowerMedianOfThePreviousReadings) {
  for (int n : {1, 2, 7, 100}) {
    std::mt19937 rng(n);
    SqualLevelTracker tracker(n);
    std::vector<int> seen;
    int base = 50;
    for (int k = 0; k < 3000; ++k) {
      if (k % 400 == 399) base = static_cast<int>(rng() % 200);
      std::vector<int> window(seen.end() - std::min<size_t>(seen.size(), n), seen.end());
      int want = -1;
      if (2 * static_cast<int>(window.size()) >= n) {
        std::sort(window.begin(), window.end());
        want = window[(window.size() - 1) / 2];
      }
      ASSERT_EQ(tracker.Level(0), want) << "n " << n << " k " << k;
      const int q = std::clamp(base + static_cast<int>(rng() % 21) - 10, 0, 300);
      OfsEpoch e = EpochWithSqual({q, -1});
      if (k % 13 == 0) e.readings[0].valid = false;  // an empty field: not a SQUAL value
      tracker.Observe(e);
      if (e.readings[0].valid) seen.push_back(std::min(q, 255));
      EXPECT_EQ(tracker.Level(1), -1);  // SQUAL absent: never a level
    }
  }
}

// The relative rule drops a burst below the fraction of the level, nothing on a flat or absent
// SQUAL, and follows a lasting change of level within half the span (never drops a sensor for
// good). The batch's table equals the tracker run epoch by epoch.
TEST(ReadingUse, RelativeSqualRuleDropsBurstsOnlyAndNeverEverything) {
  const OfsSensor s;
  const PlausibilityLimits l;
  ReadingRules rules;
  rules.squal_relative = 0.5;
  rules.squal_level_readings = 100;
  rules.squal_drop = true;
  std::vector<OfsEpoch> epochs;
  // Sensor 0: 50 with a 15-reading burst at 5 (k 300..314), then a lasting level of 20 from
  // k 600. Sensor 1: flat 40. Sensor 2: no SQUAL column (-1).
  for (int k = 0; k < 1000; ++k) {
    const int q0 = (k >= 300 && k < 315) ? 5 : (k >= 600 ? 20 : 50);
    epochs.push_back(EpochWithSqual({q0, 40, -1}));
  }
  const std::vector<int> levels = SqualLevels(epochs, 3, rules);
  ASSERT_EQ(levels.size(), 3000u);
  SqualLevelTracker tracker(rules.squal_level_readings);
  int dropped_burst = 0, dropped_other = 0, dropped_after_change = 0;
  for (int k = 0; k < 1000; ++k) {
    for (int i = 0; i < 3; ++i) {
      ASSERT_EQ(SqualLevelAt(levels, k, i, 3), tracker.Level(i));
      const ReadingUse u =
          ClassifyReading(epochs[k].readings[i], rules, s, l, 0.01, tracker.Level(i));
      const bool dropped = u == ReadingUse::kLowSqualDropped;
      if (i == 0 && k >= 300 && k < 315) {
        dropped_burst += dropped;
      } else if (i == 0 && k >= 600) {
        dropped_after_change += dropped;
      } else {
        dropped_other += dropped;
      }
    }
    tracker.Observe(epochs[k]);
  }
  EXPECT_EQ(dropped_burst, 15);  // 5 < 0.5 x 50
  EXPECT_EQ(dropped_other, 0);   // flat, absent, and the 50s around the burst
  // 20 < 25 until the median of the last 100 reaches 20: after 50 readings of the new level.
  EXPECT_EQ(dropped_after_change, 50);
  // Off (fraction 0) or with no level known: nothing.
  ReadingRules off = rules;
  off.squal_relative = 0.0;
  EXPECT_TRUE(SqualLevels(epochs, 3, off).empty());
  EXPECT_EQ(ClassifyReading(epochs[300].readings[0], off, s, l, 0.01, 50), ReadingUse::kUsed);
  EXPECT_EQ(ClassifyReading(epochs[300].readings[0], rules, s, l, 0.01, -1), ReadingUse::kUsed);
  // Down-weighting instead of dropping, per the rules.
  rules.squal_drop = false;
  EXPECT_EQ(ClassifyReading(epochs[300].readings[0], rules, s, l, 0.01, 50),
            ReadingUse::kLowSqualDownweighted);
}

}  // namespace
}  // namespace ofsfuse
