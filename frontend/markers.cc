#include "frontend/markers.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>

#include <yaml-cpp/yaml.h>

#include "core/error.h"
#include "frontend/apriltag_detector.h"
#include "frontend/internal.h"
#include "io/csv.h"
#include "io/robots.h"

namespace ofsfuse::frontend {
namespace {

[[noreturn]] void Fail(const std::string& name, const YAML::Mark& mark, const std::string& what) {
  // yaml-cpp marks are 0-based; a node without a position (mark.line < 0) reports the file only.
  if (mark.line < 0) throw InputError(name + ": " + what);
  throw InputError(name + ":" + std::to_string(mark.line + 1) + ":" +
                   std::to_string(mark.column + 1) + ": " + what);
}

std::string Scalar(const YAML::Node& n) { return n.IsScalar() ? n.Scalar() : std::string(); }

double ToDouble(const std::string& name, const YAML::Node& n, const std::string& what) {
  const std::string s = Scalar(n);
  double v = 0.0;
  const char* b = s.data();
  const char* e = s.data() + s.size();
  if (!s.empty() && *b == '+') ++b;
  const auto r = std::from_chars(b, e, v);
  if (s.empty() || r.ec != std::errc() || r.ptr != e || !std::isfinite(v))
    Fail(name, n.Mark(), what + ": expected a finite number, got " + io::csv::Echo(s));
  return v;
}

int ToId(const std::string& name, const YAML::Node& n) {
  const std::string s = Scalar(n);
  long long v = -1;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size() || v < 0 || v > 1 << 30)
    Fail(name, n.Mark(), "'id': expected a non-negative integer, got " + io::csv::Echo(s));
  return static_cast<int>(v);
}

Marker ParseTag(const std::string& name, const YAML::Node& node) {
  if (!node.IsMap()) Fail(name, node.Mark(), "a tag must be a map with id, size, frame, pose");
  static const std::set<std::string> kKeys = {"id", "size", "frame", "pose"};
  std::set<std::string> seen;
  for (const auto& kv : node) {
    const std::string key = Scalar(kv.first);
    if (!kKeys.count(key))
      Fail(name, kv.first.Mark(),
           "unknown key '" + key + "' in a tag (expected id, size, frame, pose)");
    if (!seen.insert(key).second) Fail(name, kv.first.Mark(), "duplicate key '" + key + "'");
  }
  for (const char* key : {"id", "size", "frame", "pose"})
    if (!node[key]) Fail(name, node.Mark(), std::string("tag is missing '") + key + "'");
  Marker m;
  m.id = ToId(name, node["id"]);
  m.size_m = ToDouble(name, node["size"], "'size'");
  if (!(m.size_m > 0.0))
    Fail(name, node["size"].Mark(), "'size': expected > 0 m, got " + Scalar(node["size"]));
  const std::string frame = Scalar(node["frame"]);
  if (frame == "body") {
    m.frame = MarkerFrame::kBody;
  } else if (frame == "ground") {
    m.frame = MarkerFrame::kGround;
  } else {
    Fail(name, node["frame"].Mark(), "'frame': expected body or ground, got " + io::csv::Echo(frame));
  }
  const YAML::Node pose = node["pose"];
  if (!pose.IsSequence() || pose.size() != 4)
    Fail(name, pose.Mark(), "'pose': expected [x, y, z, yaw] (4 numbers: m, m, m, rad)");
  for (int k = 0; k < 3; ++k) m.position[k] = ToDouble(name, pose[k], "'pose'");
  m.yaw_rad = ToDouble(name, pose[3], "'pose' yaw");
  return m;
}

}  // namespace

const Marker* MarkerMap::Find(int id) const {
  for (const Marker& m : tags)
    if (m.id == id) return &m;
  return nullptr;
}

std::array<Eigen::Vector3d, 4> MarkerCorners(const Marker& marker) {
  const double h = 0.5 * marker.size_m;
  const double c = std::cos(marker.yaw_rad), s = std::sin(marker.yaw_rad);
  const double local[4][2] = {{-h, -h}, {h, -h}, {h, h}, {-h, h}};
  std::array<Eigen::Vector3d, 4> out;
  for (int k = 0; k < 4; ++k)
    out[k] = marker.position + Eigen::Vector3d(c * local[k][0] - s * local[k][1],
                                               s * local[k][0] + c * local[k][1], 0.0);
  return out;
}

MarkerMap ParseMarkersYaml(const std::string& text, const std::string& name) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    Fail(name, e.mark, "YAML syntax error: " + e.msg);
  }
  if (!root.IsMap()) Fail(name, root.Mark(), "expected a map with 'family' and 'tags'");
  std::set<std::string> top_seen;
  for (const auto& kv : root) {
    const std::string key = Scalar(kv.first);
    if (key != "family" && key != "tags" && key != "robots")
      Fail(name, kv.first.Mark(), "unknown key '" + key + "' (expected family, tags, robots)");
    if (!top_seen.insert(key).second) Fail(name, kv.first.Mark(), "duplicate key '" + key + "'");
  }
  MarkerMap map;
  if (root["family"]) {
    map.family = Scalar(root["family"]);
    bool known = false;
    for (const std::string& f : SupportedTagFamilies()) known = known || f == map.family;
    if (!known) Fail(name, root["family"].Mark(), "unknown tag family '" + map.family + "'");
  }
  const YAML::Node tags = root["tags"];
  if (!tags) Fail(name, root.Mark(), "missing 'tags'");
  if (!tags.IsSequence() || tags.size() == 0)
    Fail(name, tags.Mark(), "'tags': expected a non-empty list of tags");
  std::map<int, int> first_line;
  // An id the family does not have can never be detected: a typo, not a marker.
  const int num_codes = AprilTagFamily(map.family).num_codes();
  const YAML::Node robots = root["robots"];
  auto add = [&](const YAML::Node& t, const std::string& robot) {
    Marker m = ParseTag(name, t);
    if (m.id >= num_codes) {
      Fail(name, t["id"].Mark(),
           "'id': expected an id of family " + map.family + " (0.." +
               std::to_string(num_codes - 1) + "), got " + std::to_string(m.id));
    }
    const auto [it, inserted] = first_line.emplace(m.id, t["id"].Mark().line + 1);
    if (!inserted)
      Fail(name, t["id"].Mark(),
           "duplicate tag id " + std::to_string(m.id) + " (first at line " +
               std::to_string(it->second) + ")");
    if (robots && robot.empty() && m.frame == MarkerFrame::kBody) {
      Fail(name, t["frame"].Mark(),
           "a body tag at the top level of a map with 'robots': put it under its robot");
    }
    if (!robot.empty() && m.frame != MarkerFrame::kBody) {
      Fail(name, t["frame"].Mark(), "robot " + robot + ": expected body tags only, got ground");
    }
    m.robot = robot;
    map.tags.push_back(m);
  };
  for (const YAML::Node& t : tags) add(t, "");
  if (robots) {
    if (!robots.IsMap() || robots.size() == 0)
      Fail(name, robots.Mark(), "'robots': expected a map of robot names to {tags: [...]}");
    for (const auto& kv : robots) {
      const std::string robot = Scalar(kv.first);
      if (!io::IsValidRobotName(robot)) {
        Fail(name, kv.first.Mark(),
             "robot name " + io::csv::Echo(robot) + ": expected 1-32 characters of A-Z a-z 0-9 _ -");
      }
      for (const std::string& r : map.robots) {
        if (r == robot) Fail(name, kv.first.Mark(), "duplicate robot '" + robot + "'");
      }
      const YAML::Node body = kv.second;
      if (!body.IsMap()) Fail(name, body.Mark(), "robot " + robot + ": expected {tags: [...]}");
      for (const auto& k2 : body) {
        if (Scalar(k2.first) != "tags") {
          Fail(name, k2.first.Mark(),
               "unknown key '" + Scalar(k2.first) + "' in robot " + robot + " (expected tags)");
        }
      }
      const YAML::Node rt = body["tags"];
      if (!rt || !rt.IsSequence() || rt.size() == 0)
        Fail(name, body.Mark(), "robot " + robot + ": expected a non-empty list 'tags'");
      map.robots.push_back(robot);
      for (const YAML::Node& t : rt) add(t, robot);
    }
  }
  return map;
}

MarkerMap ReadMarkersYaml(const std::string& path) {
  return ParseMarkersYaml(internal::ReadWholeFile(path), path);
}

std::string FormatMarkersYaml(const MarkerMap& markers) {
  auto num = [](double v) {
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    return std::string(buf, r.ptr);
  };
  auto tag = [&](const Marker& m, const std::string& indent) {
    std::string t = indent + "- id: " + std::to_string(m.id) + "\n";
    t += indent + "  size: " + num(m.size_m) + "\n";
    t += indent + "  frame: " + (m.frame == MarkerFrame::kBody ? "body" : "ground") + "\n";
    t += indent + "  pose: [" + num(m.position.x()) + ", " + num(m.position.y()) + ", " +
         num(m.position.z()) + ", " + num(m.yaw_rad) + "]\n";
    return t;
  };
  std::string out = "family: " + markers.family + "\ntags:\n";
  for (const Marker& m : markers.tags) {
    if (m.robot.empty()) out += tag(m, "  ");
  }
  if (!markers.robots.empty()) {
    out += "robots:\n";
    for (const std::string& r : markers.robots) {
      out += "  " + r + ":\n    tags:\n";
      for (const Marker& m : markers.tags) {
        if (m.robot == r) out += tag(m, "      ");
      }
    }
  }
  return out;
}

void WriteMarkersYaml(const std::string& path, const MarkerMap& markers) {
  internal::WriteFileAtomic(path, FormatMarkersYaml(markers));
}

}  // namespace ofsfuse::frontend
