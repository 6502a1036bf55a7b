// Which OFS readings an estimator uses, and how (the one rule the smoothers, the window's
// propagator and the EKF share; DESIGN.md "Files": empty fields, saturation, SQUAL).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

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
  // The relative rule: a reading whose squal is below squal_relative times its sensor's recent
  // level (SqualLevelTracker: the median SQUAL of the sensor's previous squal_level_readings
  // readings) is low quality too. 0 disables it. It does nothing while the level is unknown
  // (fewer than half the readings seen, SQUAL absent) or 0, and nothing on a flat SQUAL
  // (squal_relative <= 1); a burst longer than half the span moves the level down with it, so it
  // never drops a sensor for good.
  double squal_relative = 0.0;
  int squal_level_readings = 100;
};

// The causal SQUAL level of each sensor: the (lower) median of the SQUAL of its last n valid
// readings with squal >= 0, the reading being classified excluded. Every estimator feeds it the
// log's epochs in order (Observe after classifying an epoch), so the batch, the window, its
// propagator and the EKF see the same level at every epoch, and live mode can run it. O(1) per
// reading (a 256-bin histogram with a moving median).
class SqualLevelTracker {
 public:
  explicit SqualLevelTracker(int n = 100) : n_(std::max(1, n)) {}
  // The level of sensor i before the next Observe; -1 while unknown (fewer than ceil(n/2)
  // SQUAL values seen).
  int Level(size_t i) const {
    if (i >= sensors_.size() || 2 * sensors_[i].count < n_) return -1;
    return sensors_[i].median;
  }
  template <typename Epoch>
  void Observe(const Epoch& e) {
    if (sensors_.size() < e.readings.size()) sensors_.resize(e.readings.size());
    for (size_t i = 0; i < e.readings.size(); ++i) {
      const auto& r = e.readings[i];
      if (r.valid && r.squal >= 0) Add(&sensors_[i], std::min(r.squal, 255));
    }
  }

 private:
  struct Sensor {
    std::array<int, 256> hist{};
    std::vector<int> ring;  // the last n values, oldest at head
    size_t head = 0;
    int count = 0;
    int median = 0, below = 0;  // below: values < median
  };
  void Add(Sensor* s, int v) {
    if (static_cast<int>(s->ring.size()) < n_) {
      s->ring.push_back(v);
    } else {
      const int old = s->ring[s->head];
      s->ring[s->head] = v;
      s->head = (s->head + 1) % s->ring.size();
      --s->hist[old];
      --s->count;
      if (old < s->median) --s->below;
    }
    ++s->hist[v];
    ++s->count;
    if (v < s->median) ++s->below;
    // The lower median m: below(m) < need <= below(m) + hist[m], need = (count + 1) / 2.
    const int need = (s->count + 1) / 2;
    while (s->below >= need) s->below -= s->hist[--s->median];
    while (s->below + s->hist[s->median] < need) s->below += s->hist[s->median++];
  }
  int n_;
  std::vector<Sensor> sensors_;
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

// Sensor s's reading over an interval of dt seconds (dt <= 0: unknown, no speed check). The
// plausibility classes (gap, out of range) come first and apply to every estimator whatever its
// rules; then saturation, SQUAL (absolute, squal_min; relative to squal_level, the sensor's
// SqualLevelTracker::Level, -1 unknown).
inline ReadingUse ClassifyReading(const OfsReading& r, const ReadingRules& rules,
                                  const OfsSensor& s, const PlausibilityLimits& limits,
                                  double dt, int squal_level = -1) {
  if (!r.valid) return ReadingUse::kEmpty;
  if (dt > limits.max_gap_s) return ReadingUse::kAcrossGap;
  const double m = std::max(std::abs(r.dx), std::abs(r.dy));
  if (m > s.max_count ||
      (dt > 0.0 && std::hypot(r.dx, r.dy) * s.scale_m_per_count > limits.max_speed_m_s * dt)) {
    return ReadingUse::kOutOfRange;
  }
  if (rules.drop_saturated && IsSaturated(r)) return ReadingUse::kSaturated;
  const bool low_absolute = rules.squal_min > 0 && r.squal < rules.squal_min;
  const bool low_relative = rules.squal_relative > 0.0 && squal_level > 0 &&
                            r.squal < rules.squal_relative * squal_level;
  if (r.squal >= 0 && (low_absolute || low_relative)) {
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

// Whether the rules need the sensors' SQUAL levels (a SqualLevelTracker).
inline bool UsesSqualLevel(const ReadingRules& rules) { return rules.squal_relative > 0.0; }

// The level of every sensor at every epoch of `epochs` (flat, [k * num_sensors + i], what
// SqualLevelTracker gives before epoch k) when the rules use it; empty otherwise (every level
// -1). The batch's table; the window and the EKF run the tracker as the epochs come.
template <typename Epoch>
std::vector<int> SqualLevels(const std::vector<Epoch>& epochs, size_t num_sensors,
                             const ReadingRules& rules) {
  std::vector<int> out;
  if (!UsesSqualLevel(rules)) return out;
  out.assign(epochs.size() * num_sensors, -1);
  SqualLevelTracker tracker(rules.squal_level_readings);
  for (size_t k = 0; k < epochs.size(); ++k) {
    for (size_t i = 0; i < num_sensors; ++i) out[k * num_sensors + i] = tracker.Level(i);
    tracker.Observe(epochs[k]);
  }
  return out;
}
inline int SqualLevelAt(const std::vector<int>& levels, size_t k, size_t i, size_t num_sensors) {
  return levels.empty() ? -1 : levels[k * num_sensors + i];
}

inline bool IsUsed(ReadingUse u) {
  return u == ReadingUse::kUsed || u == ReadingUse::kLowSqualDownweighted;
}

// Factor by which the count sigma of a reading is multiplied (1 for a normal reading).
inline double SigmaFactor(ReadingUse u, const ReadingRules& rules) {
  return u == ReadingUse::kLowSqualDownweighted ? rules.squal_sigma_factor : 1.0;
}

}  // namespace ofsfuse
