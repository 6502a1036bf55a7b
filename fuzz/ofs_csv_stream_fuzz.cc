// io::OfsCsvParser fed one line at a time, as the live mode does: the first input byte picks a
// live stream without a header line (the rig's default columns, 1..4 sensors, with or without
// squal) or a file whose first line is the header. A rejected row must leave the parser as it
// was ("a live stream may report and go on"): after every InputError the next row is parsed both
// by the parser and by a copy taken before the rejected row, and the two must agree.
#include <optional>

#include "core/error.h"
#include "fuzz/fuzz_util.h"
#include "io/files.h"

namespace {

using ofsfuse::OfsEpoch;
using ofsfuse::io::OfsCsvParser;

// The outcome of one ParseRow call: the epoch, or rejected (InputError).
struct RowResult {
  bool ok = false;
  OfsEpoch epoch;
};

RowResult Parse(OfsCsvParser* parser, std::string_view line, int line_no) {
  RowResult r;
  try {
    r.epoch = parser->ParseRow(line, line_no);
    r.ok = true;
  } catch (const ofsfuse::InputError&) {
  }
  return r;
}

bool SameResult(const RowResult& a, const RowResult& b) {
  using ofsfuse::fuzz::Same;
  if (a.ok != b.ok) return false;
  if (!a.ok) return true;
  if (!Same(a.epoch.t, b.epoch.t) || a.epoch.readings.size() != b.epoch.readings.size()) {
    return false;
  }
  for (size_t i = 0; i < a.epoch.readings.size(); ++i) {
    const auto& ra = a.epoch.readings[i];
    const auto& rb = b.epoch.readings[i];
    if (ra.valid != rb.valid || ra.squal != rb.squal || !Same(ra.dx, rb.dx) ||
        !Same(ra.dy, rb.dy)) {
      return false;
    }
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  const std::string text = fuzz::ToText(data + 1, size - 1);
  const std::vector<std::string_view> lines = fuzz::SplitLines(text);
  const bool live = (mode & 0x80) != 0;
  const int num_sensors = 1 + (mode & 3);
  const bool has_squal = (mode & 4) != 0;
  OfsCsvParser parser("fuzz.csv", live || (mode & 8) ? num_sensors : -1);
  size_t first_row = 0;
  try {
    if (live) {
      parser.ParseHeader(io::OfsCsvHeader(num_sensors, has_squal), 0);
      FUZZ_CHECK(parser.num_sensors() == num_sensors && parser.has_squal() == has_squal);
    } else {
      if (lines.empty()) return 0;
      parser.ParseHeader(lines[0], 1);
      first_row = 1;
    }
  } catch (const InputError&) {
    FUZZ_CHECK(!live);
    FUZZ_CHECK(!parser.has_header());
    return 0;
  }
  FUZZ_CHECK(parser.has_header() && parser.num_sensors() >= 1);
  // The parser as it was before the last rejected row, while the rows after it are checked.
  std::optional<OfsCsvParser> before_rejected;
  for (size_t k = first_row; k < lines.size(); ++k) {
    const int line_no = static_cast<int>(k) + 1;
    const OfsCsvParser before = parser;
    const RowResult r = Parse(&parser, lines[k], line_no);
    if (before_rejected) {
      OfsCsvParser copy = *before_rejected;
      FUZZ_CHECK(SameResult(r, Parse(&copy, lines[k], line_no)));
    }
    if (r.ok) {
      FUZZ_CHECK(static_cast<int>(r.epoch.readings.size()) == parser.num_sensors());
      before_rejected.reset();
    } else {
      before_rejected = before;
    }
  }
  return 0;
}
