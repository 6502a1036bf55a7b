#include "core/reading_use.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace ofsfuse
