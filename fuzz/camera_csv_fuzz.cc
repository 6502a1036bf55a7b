// io::ParseCameraCsv on arbitrary text. An accepted file must survive the writer:
// CameraCsvHeader + FormatCameraRow -> ParseCameraCsv gives the same fixes bit for bit (yaw is
// wrapped to (-pi, pi] on reading, so a wrapped yaw must wrap to itself). The plausibility
// layer: an accepted fix lies on a table (|x|, |y| <= kMaxFixCoordinateM, core/rig.h).
#include "core/error.h"
#include "core/rig.h"
#include "fuzz/pose_fuzz_util.h"
#include "io/files.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  std::vector<CameraFix> fixes;
  try {
    fixes = io::ParseCameraCsv(text, "camera.csv");
  } catch (const InputError&) {
    return 0;
  }
  const bool has_cov = !fixes.empty() && fixes[0].has_cov;
  std::string out = io::CameraCsvHeader(has_cov) + "\n";
  for (size_t k = 0; k < fixes.size(); ++k) {
    FUZZ_CHECK(fixes[k].has_cov == has_cov);
    if (k > 0) FUZZ_CHECK(fixes[k].t > fixes[k - 1].t);
    FUZZ_CHECK(std::abs(fixes[k].T_GB.x()) <= kMaxFixCoordinateM);
    FUZZ_CHECK(std::abs(fixes[k].T_GB.y()) <= kMaxFixCoordinateM);
    out += io::FormatCameraRow(fixes[k], has_cov) + "\n";
  }
  const std::vector<CameraFix> again = io::ParseCameraCsv(out, "again.csv");
  FUZZ_CHECK(again.size() == fixes.size());
  for (size_t k = 0; k < fixes.size(); ++k) {
    FUZZ_CHECK(fuzz::Same(again[k].t, fixes[k].t));
    FUZZ_CHECK(fuzz::SamePose(again[k].T_GB, fixes[k].T_GB));
    FUZZ_CHECK(again[k].has_cov == has_cov);
    if (has_cov) FUZZ_CHECK(fuzz::SameCov(again[k].cov, fixes[k].cov));
  }
  return 0;
}
