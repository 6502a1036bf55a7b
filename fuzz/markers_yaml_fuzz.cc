// frontend::ParseMarkersYaml on arbitrary text. An accepted map must satisfy the format's
// constraints and survive the writer: FormatMarkersYaml -> ParseMarkersYaml gives the same map
// bit for bit ("ParseMarkersYaml reads it back exactly", markers.h). Several robots (`robots`):
// names valid (io::IsValidRobotName) and unique, every robot with a body tag, every body tag
// under a listed robot and every ground tag under none; one robot: no tag names a robot.
#include <algorithm>
#include <cmath>
#include <set>

#include "core/error.h"
#include "frontend/markers.h"
#include "fuzz/fuzz_util.h"
#include "io/robots.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace ofsfuse;
  using frontend::Marker;
  const std::string text = fuzz::ToText(data, size);
  frontend::MarkerMap map;
  try {
    map = frontend::ParseMarkersYaml(text, "markers.yaml");
  } catch (const InputError&) {
    return 0;
  }
  FUZZ_CHECK(!map.tags.empty());
  std::set<int> ids;
  for (const Marker& m : map.tags) {
    FUZZ_CHECK(m.id >= 0 && ids.insert(m.id).second);
    FUZZ_CHECK(m.size_m > 0.0 && std::isfinite(m.size_m));
    FUZZ_CHECK(m.position.allFinite() && std::isfinite(m.yaw_rad));
    FUZZ_CHECK(map.Find(m.id) == &m);
    if (map.robots.empty()) {
      FUZZ_CHECK(m.robot.empty());
    } else {
      const bool listed =
          std::find(map.robots.begin(), map.robots.end(), m.robot) != map.robots.end();
      FUZZ_CHECK(m.frame == frontend::MarkerFrame::kBody ? listed : m.robot.empty());
    }
  }
  std::set<std::string> robots;
  for (const std::string& r : map.robots) {
    FUZZ_CHECK(io::IsValidRobotName(r) && robots.insert(r).second);
    FUZZ_CHECK(std::any_of(map.tags.begin(), map.tags.end(),
                           [&](const Marker& m) { return m.robot == r; }));
  }
  const std::string out = frontend::FormatMarkersYaml(map);
  frontend::MarkerMap again;
  try {
    again = frontend::ParseMarkersYaml(out, "again.yaml");
  } catch (const InputError& e) {
    std::fprintf(stderr, "the written map does not read back: %s\n", e.what());
    FUZZ_CHECK(false);
  }
  FUZZ_CHECK(again.family == map.family && again.tags.size() == map.tags.size());
  FUZZ_CHECK(again.robots == map.robots);
  for (size_t k = 0; k < map.tags.size(); ++k) {
    const Marker& a = map.tags[k];
    const Marker& b = again.tags[k];
    FUZZ_CHECK(a.id == b.id && a.frame == b.frame && fuzz::Same(a.size_m, b.size_m));
    FUZZ_CHECK(a.robot == b.robot);
    for (int i = 0; i < 3; ++i) FUZZ_CHECK(fuzz::Same(a.position(i), b.position(i)));
    FUZZ_CHECK(fuzz::Same(a.yaw_rad, b.yaw_rad));
  }
  return 0;
}
