// Which OFS readings an estimator uses, and how (the one rule the smoothers, the window's
// propagator and the EKF share; DESIGN.md "Files": empty fields, saturation, SQUAL).
#pragma once

#include <algorithm>
#include <cmath>

#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse {

struct ReadingRules {
  // Readings at the 8-bit register limits are dropped (IsSaturated).
  bool drop_saturated = true;
  // Readings with 0 <= squal < squal_min are low quality; 0 disables the check.
  int squal_min = 0;
  // Low quality: dropped (true) or used with the count sigma times squal_sigma_factor.
  bool squal_drop = false;
  double squal_sigma_factor = 10.0;
};

enum class ReadingUse {
  kEmpty,                 // no reading (empty field): nothing to use
  kAcrossGap,             // dropped: the interval is longer than limits.max_gap_s (a time gap)
  kOutOfRange,            // dropped: |count| beyond the sensor's max_count, or a speed beyond
                          // limits.max_speed_m_s (cannot come from the sensor)
  kSaturated,             // dropped: the motion was at least the register limit, not that
  kLowSqualDropped,       // dropped for low SQUAL
  kLowSqualDownweighted,  // used with the sigma inflated by squal_sigma_factor
  kUsed,
};

// Sensor s's reading over an interval of dt seconds (dt <= 0: unknown, no speed check). The plausibility classes (gap, out of
// range) come first and apply to every estimator whatever its rules; then saturation, SQUAL.
inline ReadingUse ClassifyReading(const OfsReading& r, const ReadingRules& rules,
                                  const OfsSensor& s, const PlausibilityLimits& limits,
                                  double dt) {
  if (!r.valid) return ReadingUse::kEmpty;
  if (dt > limits.max_gap_s) return ReadingUse::kAcrossGap;
  const double m = std::max(std::abs(r.dx), std::abs(r.dy));
  if (m > s.max_count ||
      (dt > 0.0 && std::hypot(r.dx, r.dy) * s.scale_m_per_count > limits.max_speed_m_s * dt)) {
    return ReadingUse::kOutOfRange;
  }
  if (rules.drop_saturated && IsSaturated(r)) return ReadingUse::kSaturated;
  if (rules.squal_min > 0 && r.squal >= 0 && r.squal < rules.squal_min) {
    return rules.squal_drop ? ReadingUse::kLowSqualDropped : ReadingUse::kLowSqualDownweighted;
  }
  return ReadingUse::kUsed;
}

// Whether a reading of sensor i over dt is plausible (not a gap, not out of range): the check
// of the estimators that use no other rule (the thesis KF).
inline bool IsPlausible(const OfsReading& r, const OfsSensor& s, const PlausibilityLimits& l,
                        double dt) {
  const ReadingUse u = ClassifyReading(r, ReadingRules{false, 0, false, 1.0}, s, l, dt);
  return u != ReadingUse::kAcrossGap && u != ReadingUse::kOutOfRange;
}

inline bool IsUsed(ReadingUse u) {
  return u == ReadingUse::kUsed || u == ReadingUse::kLowSqualDownweighted;
}

// Factor by which the count sigma of a reading is multiplied (1 for a normal reading).
inline double SigmaFactor(ReadingUse u, const ReadingRules& rules) {
  return u == ReadingUse::kLowSqualDownweighted ? rules.squal_sigma_factor : 1.0;
}

}  // namespace ofsfuse
