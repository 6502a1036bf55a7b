// io::ParseOfsCsv on arbitrary text. An accepted log must (a) be accepted again when the sensor
// count is imposed (expected_sensors = N) and rejected for N + 1, and (b) survive the writer:
// OfsCsvHeader + FormatOfsRow -> ParseOfsCsv gives the same epochs bit for bit. (c) The
// plausibility layer (core/reading_use.h) on every reading with the default sensor and limits:
// a reading it lets through is within the register range and the speed limit, one it calls
// out of range is beyond one of them, one over a longer interval than max_gap_s is a gap.
#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "core/reading_use.h"
#include "fuzz/fuzz_util.h"
#include "io/files.h"

namespace {

bool SameLog(const ofsfuse::OfsLog& a, const ofsfuse::OfsLog& b) {
  using ofsfuse::fuzz::Same;
  if (a.num_sensors != b.num_sensors || a.epochs.size() != b.epochs.size()) return false;
  for (size_t k = 0; k < a.epochs.size(); ++k) {
    const auto& ea = a.epochs[k];
    const auto& eb = b.epochs[k];
    if (!Same(ea.t, eb.t) || ea.readings.size() != eb.readings.size()) return false;
    for (size_t i = 0; i < ea.readings.size(); ++i) {
      const auto& ra = ea.readings[i];
      const auto& rb = eb.readings[i];
      if (ra.valid != rb.valid || ra.squal != rb.squal) return false;
      // An integer count is written as an integer: "-0" comes back as 0.
      if (ra.valid && (ra.dx != rb.dx || ra.dy != rb.dy)) return false;
    }
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  OfsLog log;
  try {
    log = io::ParseOfsCsv(text, "fuzz.csv");
  } catch (const InputError&) {
    return 0;
  }
  FUZZ_CHECK(log.num_sensors >= 1 && !log.epochs.empty());
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    FUZZ_CHECK(static_cast<int>(log.epochs[k].readings.size()) == log.num_sensors);
    if (k > 0) FUZZ_CHECK(log.epochs[k].t > log.epochs[k - 1].t);
  }
  const OfsSensor sensor;
  const PlausibilityLimits limits;
  const ReadingRules rules;
  for (size_t k = 1; k < log.epochs.size(); ++k) {
    const double dt = log.epochs[k].t - log.epochs[k - 1].t;
    for (const OfsReading& r : log.epochs[k].readings) {
      const ReadingUse u = ClassifyReading(r, rules, sensor, limits, dt);
      if (!r.valid) {
        FUZZ_CHECK(u == ReadingUse::kEmpty);
        continue;
      }
      const double m = std::max(std::abs(r.dx), std::abs(r.dy));
      const bool too_fast =
          std::hypot(r.dx, r.dy) * sensor.scale_m_per_count > limits.max_speed_m_s * dt;
      if (dt > limits.max_gap_s) {
        FUZZ_CHECK(u == ReadingUse::kAcrossGap);
      } else if (m > sensor.max_count || too_fast) {
        FUZZ_CHECK(u == ReadingUse::kOutOfRange);
      } else {
        FUZZ_CHECK(u != ReadingUse::kOutOfRange && u != ReadingUse::kAcrossGap);
      }
    }
  }
  FUZZ_CHECK(io::ParseOfsCsv(text, "fuzz.csv", log.num_sensors).epochs.size() ==
             log.epochs.size());
  bool rejected = false;
  try {
    io::ParseOfsCsv(text, "fuzz.csv", log.num_sensors + 1);
  } catch (const InputError&) {
    rejected = true;
  }
  FUZZ_CHECK(rejected);

  std::string out = io::OfsCsvHeader(log.num_sensors, log.has_squal) + "\n";
  for (const OfsEpoch& e : log.epochs) out += io::FormatOfsRow(e, log.has_squal) + "\n";
  const OfsLog again = io::ParseOfsCsv(out, "again.csv", log.num_sensors);
  FUZZ_CHECK(again.has_squal == log.has_squal);
  FUZZ_CHECK(SameLog(log, again));
  return 0;
}
