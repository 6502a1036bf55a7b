// io::PoseCsvParser fed one line at a time, as the live mode does with camera rows (one UDP
// datagram per row). The first input byte picks camera rows (allow_velocity = false) or
// trajectory rows, and a stream without a header line (CameraCsvHeader / TrajectoryCsvHeader
// with or without covariance and velocity) or a first line that is the header. A rejected row
// must leave the parser as it was: the row after it is parsed both by the parser and by a copy
// taken before the rejected row, and the two must agree.
#include <optional>

#include "core/error.h"
#include "fuzz/pose_fuzz_util.h"
#include "io/files.h"

namespace {

using ofsfuse::TrajectoryPoint;
using ofsfuse::io::PoseCsvParser;

struct RowResult {
  bool ok = false;
  TrajectoryPoint point;
};

RowResult Parse(PoseCsvParser* parser, std::string_view line, int line_no) {
  RowResult r;
  try {
    r.point = parser->ParseRow(line, line_no);
    r.ok = true;
  } catch (const ofsfuse::InputError&) {
  }
  return r;
}

bool SameResult(const RowResult& a, const RowResult& b) {
  return a.ok == b.ok && (!a.ok || ofsfuse::fuzz::SamePoint(a.point, b.point));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  const std::string text = fuzz::ToText(data + 1, size - 1);
  const std::vector<std::string_view> lines = fuzz::SplitLines(text);
  const bool allow_velocity = (mode & 1) != 0;
  const bool live = (mode & 0x80) != 0;
  const bool has_cov = (mode & 2) != 0;
  const bool has_vel = allow_velocity && (mode & 4) != 0;
  PoseCsvParser parser(allow_velocity ? "traj.csv" : "camera.csv", allow_velocity);
  size_t first_row = 0;
  try {
    if (live) {
      parser.ParseHeader(allow_velocity ? io::TrajectoryCsvHeader(has_cov, has_vel)
                                        : io::CameraCsvHeader(has_cov),
                         0);
      FUZZ_CHECK(parser.has_cov() == has_cov && parser.has_vel() == has_vel);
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
  FUZZ_CHECK(parser.has_header());
  if (!allow_velocity) FUZZ_CHECK(!parser.has_vel());
  std::optional<PoseCsvParser> before_rejected;
  for (size_t k = first_row; k < lines.size(); ++k) {
    const int line_no = static_cast<int>(k) + 1;
    const PoseCsvParser before = parser;
    const RowResult r = Parse(&parser, lines[k], line_no);
    if (before_rejected) {
      PoseCsvParser copy = *before_rejected;
      FUZZ_CHECK(SameResult(r, Parse(&copy, lines[k], line_no)));
    }
    if (r.ok) {
      if (!parser.has_cov()) FUZZ_CHECK(r.point.cov.isZero(0.0));
      if (!parser.has_vel()) FUZZ_CHECK(r.point.vel_B.isZero(0.0));
      before_rejected.reset();
    } else {
      before_rejected = before;
    }
  }
  return 0;
}
