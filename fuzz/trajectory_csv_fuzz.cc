// io::ParseTrajectoryCsv on arbitrary text. An accepted trajectory must survive the writer:
// TrajectoryCsvHeader + FormatTrajectoryRow -> ParseTrajectoryCsv gives the same points bit for
// bit.
#include "core/error.h"
#include "fuzz/pose_fuzz_util.h"
#include "io/files.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  Trajectory traj;
  try {
    traj = io::ParseTrajectoryCsv(text, "traj.csv");
  } catch (const InputError&) {
    return 0;
  }
  FUZZ_CHECK(!traj.points.empty());
  std::string out = io::TrajectoryCsvHeader(traj.has_cov, traj.has_vel) + "\n";
  for (size_t k = 0; k < traj.points.size(); ++k) {
    if (k > 0) FUZZ_CHECK(traj.points[k].t > traj.points[k - 1].t);
    out += io::FormatTrajectoryRow(traj.points[k], traj.has_cov, traj.has_vel) + "\n";
  }
  const Trajectory again = io::ParseTrajectoryCsv(out, "again.csv");
  FUZZ_CHECK(again.has_cov == traj.has_cov && again.has_vel == traj.has_vel);
  FUZZ_CHECK(again.points.size() == traj.points.size());
  for (size_t k = 0; k < traj.points.size(); ++k) {
    FUZZ_CHECK(fuzz::SamePoint(again.points[k], traj.points[k]));
  }
  return 0;
}
