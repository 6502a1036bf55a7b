// Which OFS readings an estimator uses, and how (the one rule the smoothers, the window's
// propagator and the EKF share; DESIGN.md "Files": empty fields, saturation, SQUAL).
#pragma once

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
  kSaturated,             // dropped: the motion was at least the register limit, not that
  kLowSqualDropped,       // dropped for low SQUAL
  kLowSqualDownweighted,  // used with the sigma inflated by squal_sigma_factor
  kUsed,
};

inline ReadingUse ClassifyReading(const OfsReading& r, const ReadingRules& rules) {
  if (!r.valid) return ReadingUse::kEmpty;
  if (rules.drop_saturated && IsSaturated(r)) return ReadingUse::kSaturated;
  if (rules.squal_min > 0 && r.squal >= 0 && r.squal < rules.squal_min) {
    return rules.squal_drop ? ReadingUse::kLowSqualDropped : ReadingUse::kLowSqualDownweighted;
  }
  return ReadingUse::kUsed;
}

inline bool IsUsed(ReadingUse u) {
  return u == ReadingUse::kUsed || u == ReadingUse::kLowSqualDownweighted;
}

// Factor by which the count sigma of a reading is multiplied (1 for a normal reading).
inline double SigmaFactor(ReadingUse u, const ReadingRules& rules) {
  return u == ReadingUse::kLowSqualDownweighted ? rules.squal_sigma_factor : 1.0;
}

}  // namespace ofsfuse
