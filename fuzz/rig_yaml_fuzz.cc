// io::ParseRigYaml on arbitrary text. An accepted rig must satisfy the format's constraints and
// survive the writer: WriteRigYaml -> ReadRigYaml gives the same rig bit for bit, names included
// (the file goes through a scratch file in $TMPDIR, removed at exit).
#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "fuzz/fuzz_util.h"
#include "fuzz/tmp_file.h"
#include "io/files.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  const std::string text = fuzz::ToText(data, size);
  Rig rig;
  try {
    rig = io::ParseRigYaml(text, "rig.yaml");
  } catch (const InputError&) {
    return 0;
  }
  FUZZ_CHECK(!rig.sensors.empty());
  for (const OfsSensor& s : rig.sensors) {
    FUZZ_CHECK(s.p_B.allFinite() && std::isfinite(s.mount_angle_rad));
    // The physical ranges (io/files.h ParseRigYaml): 1e-9 .. 0.1 m per count, within 10 m.
    FUZZ_CHECK(s.scale_m_per_count >= 1e-9 && s.scale_m_per_count <= 0.1);
    FUZZ_CHECK(std::abs(s.p_B.x()) <= 10.0 && std::abs(s.p_B.y()) <= 10.0);
    FUZZ_CHECK(s.handedness == 1 || s.handedness == -1);
    FUZZ_CHECK(s.max_count > 0.0 && std::isfinite(s.max_count));  // the plausibility limits
  }
  FUZZ_CHECK(rig.limits.max_speed_m_s > 0.0 && std::isfinite(rig.limits.max_speed_m_s));
  FUZZ_CHECK(rig.limits.max_gap_s > 0.0 && std::isfinite(rig.limits.max_gap_s));
  FUZZ_CHECK(rig.count_sigma >= 1e-6 && rig.count_sigma <= 1e6);
  FUZZ_CHECK(rig.camera_sigma_x <= 1000.0 && rig.camera_sigma_y <= 1000.0 &&
             rig.camera_sigma_yaw <= 100.0);
  FUZZ_CHECK(rig.count_sigma > 0.0 && rig.camera_sigma_x > 0.0 && rig.camera_sigma_y > 0.0 &&
             rig.camera_sigma_yaw > 0.0);
  static const struct Cleanup {
    ~Cleanup() { std::remove(fuzz::ScratchPath("rig").c_str()); }
  } cleanup;
  const std::string& path = fuzz::ScratchPath("rig");
  io::WriteRigYaml(path, rig);
  Rig again;
  try {
    again = io::ReadRigYaml(path);
  } catch (const InputError& e) {
    std::fprintf(stderr, "the written rig does not read back: %s\n", e.what());
    FUZZ_CHECK(false);
  }
  FUZZ_CHECK(again.sensors.size() == rig.sensors.size());
  for (size_t i = 0; i < rig.sensors.size(); ++i) {
    const OfsSensor& a = rig.sensors[i];
    const OfsSensor& b = again.sensors[i];
    FUZZ_CHECK(a.name == b.name);
    FUZZ_CHECK(fuzz::Same(a.p_B.x(), b.p_B.x()) && fuzz::Same(a.p_B.y(), b.p_B.y()));
    FUZZ_CHECK(fuzz::Same(a.mount_angle_rad, b.mount_angle_rad));
    FUZZ_CHECK(fuzz::Same(a.scale_m_per_count, b.scale_m_per_count));
    FUZZ_CHECK(a.handedness == b.handedness);
  }
  FUZZ_CHECK(fuzz::Same(again.count_sigma, rig.count_sigma));
  FUZZ_CHECK(fuzz::Same(again.camera_sigma_x, rig.camera_sigma_x));
  FUZZ_CHECK(fuzz::Same(again.camera_sigma_y, rig.camera_sigma_y));
  FUZZ_CHECK(fuzz::Same(again.camera_sigma_yaw, rig.camera_sigma_yaw));
  return 0;
}
