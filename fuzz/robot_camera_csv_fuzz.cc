// io::ParseRobotCameraCsv (multi-robot camera.csv, io/robots.h) on arbitrary text. An accepted
// file must hold what the plausibility layer promises (valid robot names, per-robot times
// strictly increasing, positions on a table: |x|, |y| <= kMaxFixCoordinateM, covariances
// positive definite) and survive the writer: RobotCameraCsvText -> ParseRobotCameraCsv gives
// the same rows bit for bit. With a run's robots (r0, r1; run folders pass their rig_<robot>.yaml
// names) the same text is accepted exactly when every row is one of them, with the same rows.
#include <Eigen/Cholesky>
#include <algorithm>
#include <map>

#include "core/error.h"
#include "core/rig.h"
#include "fuzz/pose_fuzz_util.h"
#include "io/robots.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  std::vector<io::RobotFix> rows;
  try {
    rows = io::ParseRobotCameraCsv(text, "camera.csv");
  } catch (const InputError&) {
    return 0;
  }
  std::map<std::string, double> last_t;
  bool all_cov = !rows.empty();
  for (const io::RobotFix& r : rows) {
    FUZZ_CHECK(io::IsValidRobotName(r.robot));
    auto it = last_t.find(r.robot);
    if (it != last_t.end()) FUZZ_CHECK(r.fix.t > it->second);
    last_t[r.robot] = r.fix.t;
    FUZZ_CHECK(std::isfinite(r.fix.t));
    FUZZ_CHECK(std::abs(r.fix.T_GB.x()) <= kMaxFixCoordinateM);
    FUZZ_CHECK(std::abs(r.fix.T_GB.y()) <= kMaxFixCoordinateM);
    if (r.fix.has_cov) {
      FUZZ_CHECK(Eigen::LLT<Cov3>(r.fix.cov).info() == Eigen::Success);
    }
    all_cov = all_cov && r.fix.has_cov;
  }
  const std::vector<std::string> run_robots = {"r0", "r1"};
  const bool all_listed = std::all_of(rows.begin(), rows.end(), [&](const io::RobotFix& r) {
    return r.robot == "r0" || r.robot == "r1";
  });
  try {
    const std::vector<io::RobotFix> listed = io::ParseRobotCameraCsv(text, "camera.csv", run_robots);
    FUZZ_CHECK(all_listed && listed.size() == rows.size());
    for (size_t k = 0; k < rows.size(); ++k) {
      FUZZ_CHECK(listed[k].robot == rows[k].robot);
      FUZZ_CHECK(fuzz::Same(listed[k].fix.t, rows[k].fix.t));
    }
  } catch (const InputError&) {
    FUZZ_CHECK(!all_listed);
  }
  const std::string out = io::RobotCameraCsvText("again.csv", rows);
  const std::vector<io::RobotFix> again = io::ParseRobotCameraCsv(out, "again.csv");
  FUZZ_CHECK(again.size() == rows.size());
  for (size_t k = 0; k < rows.size(); ++k) {
    FUZZ_CHECK(again[k].robot == rows[k].robot);
    FUZZ_CHECK(fuzz::Same(again[k].fix.t, rows[k].fix.t));
    FUZZ_CHECK(fuzz::SamePose(again[k].fix.T_GB, rows[k].fix.T_GB));
    FUZZ_CHECK(again[k].fix.has_cov == all_cov);
    if (all_cov) FUZZ_CHECK(fuzz::SameCov(again[k].fix.cov, rows[k].fix.cov));
  }
  return 0;
}
