// rig.yaml (DESIGN.md "Files") through yaml-cpp. Every key is checked against the format, so a
// typo ("scal:") is an error at its line and column instead of a silently used default.
#include <yaml-cpp/yaml.h>

#include <cctype>
#include <cmath>
#include <set>
#include <stdexcept>

#include "core/error.h"
#include "io/csv.h"
#include "io/files.h"

namespace ofsfuse::io {
namespace {

// The physical ranges of rig.yaml's numbers (issue 17: well formed but absurd is refused at its
// line, exit 2). Wide: 100x beyond any optical-flow rig or lab camera, so no real rig is refused.
struct RigRange {
  double lo, hi;
  const char* unit;
  const char* why;
};
// ADNS-3080 with a lens: 5e-4 m per count (thesis tab. 5.1); bare chip at 1600 cpi: 1.6e-5.
constexpr RigRange kScaleRange = {1e-9, 0.1, "m per count", "an optical-flow sensor's scale"};
// Sensor position in B: the robot is ~0.5 m across (r_i ~ 0.26 m).
constexpr double kMaxSensorOffsetM = 10.0;
constexpr RigRange kCountSigmaRange = {1e-6, 1e6, "counts", "noise per axis per reading"};
constexpr RigRange kCameraSigmaRange = {1e-9, 1000.0, "m", "a camera fix's sd on the table"};
constexpr RigRange kCameraYawSigmaRange = {1e-9, 100.0, "rad", "a camera fix's yaw sd"};

class RigParser {
 public:
  RigParser(const std::string& text, const std::string& name) : text_(text), name_(name) {}

  Rig Parse() {
    YAML::Node root;
    try {
      root = YAML::Load(text_);
    } catch (const YAML::ParserException& e) {
      const int line = e.mark.line >= 0 ? e.mark.line + 1 : 1;
      const int column = e.mark.column >= 0 ? e.mark.column + 1 : 1;
      csv::Fail(name_, line, column, "expected valid YAML (" + e.msg + ")", SourceLine(line));
    }
    if (!root.IsMap()) {
      Fail(root, "expected a map with keys sensors, noise, camera", Text(root));
    }
    Rig rig;
    bool have_sensors = false;
    ForEachKey(root, "", {"sensors", "noise", "camera", "limits"},
               [&](const std::string& key, const YAML::Node& value) {
                 if (key == "sensors") {
                   ParseSensors(value, &rig);
                   have_sensors = true;
                 } else if (key == "limits") {
                   if (value.IsNull()) return;
                   ForEachKey(value, "limits", {"max_speed_m_s", "max_gap_s"},
                              [&](const std::string& k, const YAML::Node& v) {
                                (k == "max_speed_m_s" ? rig.limits.max_speed_m_s
                                                      : rig.limits.max_gap_s) =
                                    Positive(v, "limits." + k, k == "max_gap_s" ? "s" : "m/s");
                              });
                 } else if (key == "noise") {
                   if (value.IsNull()) return;
                   ForEachKey(value, "noise", {"count_sigma"},
                              [&](const std::string&, const YAML::Node& v) {
                                rig.count_sigma = InRange(v, "noise.count_sigma", kCountSigmaRange);
                              });
                 } else {
                   if (value.IsNull()) return;
                   ParseCamera(value, &rig);
                 }
               });
    if (!have_sensors) {
      FailNoGot(root, "missing key 'sensors' (one entry per OFS, in ofs.csv column order)");
    }
    return rig;
  }

 private:
  // The 1-based line of the source, for the "got" part of a syntax error.
  std::string SourceLine(int line) const {
    size_t pos = 0;
    for (int l = 1; l < line && pos != std::string::npos; ++l) {
      pos = text_.find('\n', pos);
      if (pos != std::string::npos) ++pos;
    }
    if (pos == std::string::npos || pos >= text_.size()) return "";
    size_t end = text_.find('\n', pos);
    if (end == std::string::npos) end = text_.size();
    return std::string(csv::StripCr(std::string_view(text_).substr(pos, end - pos)));
  }

  static std::string Text(const YAML::Node& n) {
    if (n.IsScalar()) return n.Scalar();
    if (n.IsNull()) return "";
    if (n.IsSequence()) return "a sequence";
    if (n.IsMap()) return "a map";
    return "";
  }

  static std::pair<int, int> Where(const YAML::Node& n) {
    const YAML::Mark m = n.Mark();
    return {m.line >= 0 ? m.line + 1 : 1, m.column >= 0 ? m.column + 1 : 1};
  }

  [[noreturn]] void Fail(const YAML::Node& at, const std::string& what,
                         const std::string& got) const {
    const auto [line, column] = Where(at);
    csv::Fail(name_, line, column, what, got);
  }

  [[noreturn]] void FailNoGot(const YAML::Node& at, const std::string& what) const {
    const auto [line, column] = Where(at);
    throw InputError(name_ + ":" + std::to_string(line) + ":" + std::to_string(column) + ": " +
                     what);
  }

  // Calls f(key, value) for every entry of a map, rejecting unknown and repeated keys.
  template <typename F>
  void ForEachKey(const YAML::Node& map, const std::string& where,
                  const std::vector<std::string>& allowed, F f) const {
    const std::string ctx = where.empty() ? "" : where + ": ";
    if (!map.IsMap()) Fail(map, ctx + "expected a map", Text(map));
    std::string list;
    for (const std::string& a : allowed) list += (list.empty() ? "" : ", ") + a;
    std::set<std::string> seen;
    for (auto it = map.begin(); it != map.end(); ++it) {
      const YAML::Node key = it->first;  // a copy: it-> returns a temporary proxy
      const YAML::Node value = it->second;
      if (!key.IsScalar()) Fail(key, ctx + "expected a key name", Text(key));
      const std::string& k = key.Scalar();
      bool known = false;
      for (const std::string& a : allowed) known = known || a == k;
      if (!known) Fail(key, ctx + "unknown key; expected one of " + list, k);
      if (!seen.insert(k).second) Fail(key, ctx + "expected each key once, repeated key", k);
      f(k, value);
    }
  }

  double Number(const YAML::Node& n, const std::string& what) const {
    double v = 0.0;
    if (!n.IsScalar() || !csv::ToDouble(n.Scalar(), &v)) {
      Fail(n, what + ": expected a finite number", Text(n));
    }
    return v;
  }

  double Positive(const YAML::Node& n, const std::string& what, const std::string& unit) const {
    const double v = Number(n, what);
    if (!(v > 0.0)) Fail(n, what + ": expected a positive number (" + unit + ")", Text(n));
    return v;
  }

  // A positive number within a physical range (kRigRanges): beyond it the value is a slip of
  // units or garbage, never a rig (a scale of 1e200 m per count crashed calibrate-ofs).
  double InRange(const YAML::Node& n, const std::string& what, const RigRange& r) const {
    const double v = Positive(n, what, r.unit);
    if (v < r.lo || v > r.hi) {
      Fail(n,
           what + ": expected " + csv::FormatDouble(r.lo) + " .. " + csv::FormatDouble(r.hi) +
               " " + r.unit + " (" + r.why + ")",
           Text(n));
    }
    return v;
  }

  void ParseSensors(const YAML::Node& seq, Rig* rig) const {
    if (!seq.IsSequence() || seq.size() == 0) {
      Fail(seq, "sensors: expected a sequence of one entry per OFS", Text(seq));
    }
    for (size_t i = 0; i < seq.size(); ++i) {
      const YAML::Node s = seq[i];
      const std::string ctx = "sensors[" + std::to_string(i) + "]";
      OfsSensor sensor;
      sensor.name = "ofs" + std::to_string(i);
      bool have_position = false, have_scale = false;
      ForEachKey(s, ctx, {"name", "position", "mount_angle", "scale", "handedness", "max_count"},
                 [&](const std::string& key, const YAML::Node& v) {
                   const std::string what = ctx + "." + key;
                   if (key == "name") {
                     if (!v.IsScalar()) Fail(v, what + ": expected a name", Text(v));
                     sensor.name = v.Scalar();
                     for (const OfsSensor& other : rig->sensors) {
                       if (other.name == sensor.name) {
                         Fail(v, what + ": expected a name no other sensor has (duplicate)",
                              Text(v));
                       }
                     }
                   } else if (key == "max_count") {
                     sensor.max_count = Positive(v, what, "counts per row");
                   } else if (key == "position") {
                     if (!v.IsSequence() || v.size() != 2) {
                       Fail(v, what + ": expected [x, y] in metres", Text(v));
                     }
                     sensor.p_B =
                         Eigen::Vector2d(Number(v[0], what + "[0]"), Number(v[1], what + "[1]"));
                     for (int c = 0; c < 2; ++c) {
                       if (std::abs(sensor.p_B(c)) > kMaxSensorOffsetM) {
                         Fail(v[c],
                              what + "[" + std::to_string(c) +
                                  "]: expected a position on the robot, |x|, |y| <= " +
                                  csv::FormatDouble(kMaxSensorOffsetM) + " m",
                              Text(v[c]));
                       }
                     }
                     have_position = true;
                   } else if (key == "mount_angle") {
                     sensor.mount_angle_rad = Number(v, what + " (rad)");
                   } else if (key == "scale") {
                     sensor.scale_m_per_count = InRange(v, what, kScaleRange);
                     have_scale = true;
                   } else {
                     const std::string h = v.IsScalar() ? v.Scalar() : "";
                     if (h == "right") {
                       sensor.handedness = +1;
                     } else if (h == "left") {
                       sensor.handedness = -1;
                     } else {
                       Fail(v, what + ": expected right or left", Text(v));
                     }
                   }
                 });
      if (!have_position) FailNoGot(s, ctx + ": missing key 'position' ([x, y] in metres)");
      if (!have_scale) FailNoGot(s, ctx + ": missing key 'scale' (m per count)");
      rig->sensors.push_back(sensor);
    }
  }

  void ParseCamera(const YAML::Node& cam, Rig* rig) const {
    // sigma_xy sets both axes; sigma_x / sigma_y override it whatever the key order.
    double sxy = -1.0, sx = -1.0, sy = -1.0;
    ForEachKey(cam, "camera", {"sigma_xy", "sigma_x", "sigma_y", "sigma_yaw"},
               [&](const std::string& key, const YAML::Node& v) {
                 if (key == "sigma_yaw") {
                   rig->camera_sigma_yaw = InRange(v, "camera.sigma_yaw", kCameraYawSigmaRange);
                 } else {
                   const double s = InRange(v, "camera." + key, kCameraSigmaRange);
                   (key == "sigma_xy" ? sxy : key == "sigma_x" ? sx : sy) = s;
                 }
               });
    if (sxy > 0) rig->camera_sigma_x = rig->camera_sigma_y = sxy;
    if (sx > 0) rig->camera_sigma_x = sx;
    if (sy > 0) rig->camera_sigma_y = sy;
  }

  const std::string& text_;
  const std::string& name_;
};

// A number that every YAML reader takes as a float: PyYAML (YAML 1.1) wants a '.' before an
// exponent ("1e-05" would be a string there), so "1e-05" is written "1.0e-05".
std::string YamlNumber(double v) {
  std::string s = csv::FormatDouble(v);
  const size_t e = s.find('e');
  if (e != std::string::npos && s.find('.') == std::string::npos) s.insert(e, ".0");
  return s;
}

std::string YamlName(const std::string& name) {
  bool plain = !name.empty() && std::isalpha(static_cast<unsigned char>(name[0]));
  for (char c : name) {
    plain =
        plain && (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.');
  }
  static const std::set<std::string> kSpecial = {"true", "false", "yes", "no", "on",
                                                 "off",  "null",  "y",   "n"};
  std::string lower;
  for (char c : name) lower += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (plain && !kSpecial.count(lower)) return name;
  std::string q = "\"";
  for (char c : name) {
    if (c == '"' || c == '\\') {
      q += '\\';
      q += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      static const char* kHex = "0123456789abcdef";
      q += "\\x";
      q += kHex[(c >> 4) & 0xf];
      q += kHex[c & 0xf];
    } else {
      q += c;
    }
  }
  return q + "\"";
}

}  // namespace

Rig ParseRigYaml(const std::string& text, const std::string& name) {
  return RigParser(text, name).Parse();
}

Rig ReadRigYaml(const std::string& path) { return ParseRigYaml(ReadFile(path), path); }

std::string RigYamlText(const std::string& path, const Rig& rig) {
  auto check = [&](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("WriteRigYaml: " + path + ": " + what);
  };
  check(!rig.sensors.empty(), "no sensors");
  std::string out =
      "# ofsfuse rig (shared/DESIGN.md, \"Files\"): sensor i is columns dx<i>,dy<i> of ofs.csv\n";
  out += "sensors:\n";
  for (const OfsSensor& s : rig.sensors) {
    check(s.p_B.allFinite() && std::isfinite(s.mount_angle_rad), "non-finite sensor pose");
    check(s.p_B.cwiseAbs().maxCoeff() <= kMaxSensorOffsetM, "sensor position beyond 10 m");
    check(s.scale_m_per_count >= kScaleRange.lo && s.scale_m_per_count <= kScaleRange.hi,
          "scale must be in 1e-9 .. 0.1 m per count");
    check(s.handedness == 1 || s.handedness == -1, "handedness must be +1 or -1");
    out += "  - name: " + YamlName(s.name) + "\n";
    out +=
        "    position: [" + YamlNumber(s.p_B.x()) + ", " + YamlNumber(s.p_B.y()) + "]  # m, in B\n";
    out += "    mount_angle: " + YamlNumber(s.mount_angle_rad) +
           "  # rad, x_S from x_B counter-clockwise\n";
    out += "    scale: " + YamlNumber(s.scale_m_per_count) + "  # m per count\n";
    out += std::string("    handedness: ") + (s.handedness > 0 ? "right" : "left") +
           "  # right | left\n";
    if (s.max_count != OfsSensor().max_count) {
      out += "    max_count: " + YamlNumber(s.max_count) + "  # counts per row, per axis\n";
    }
  }
  check(rig.count_sigma > 0 && rig.camera_sigma_x > 0 && rig.camera_sigma_y > 0 &&
            rig.camera_sigma_yaw > 0 && std::isfinite(rig.count_sigma) &&
            std::isfinite(rig.camera_sigma_x) && std::isfinite(rig.camera_sigma_y) &&
            std::isfinite(rig.camera_sigma_yaw),
        "sigmas must be positive");
  out += "noise:\n";
  out += "  count_sigma: " + YamlNumber(rig.count_sigma) + "  # counts, per axis per reading\n";
  out += "camera:  # used when camera.csv has no covariance\n";
  if (rig.camera_sigma_x == rig.camera_sigma_y) {
    out += "  sigma_xy: " + YamlNumber(rig.camera_sigma_x) + "  # m\n";
  } else {
    out += "  sigma_x: " + YamlNumber(rig.camera_sigma_x) + "  # m\n";
    out += "  sigma_y: " + YamlNumber(rig.camera_sigma_y) + "  # m\n";
  }
  out += "  sigma_yaw: " + YamlNumber(rig.camera_sigma_yaw) + "  # rad\n";
  const PlausibilityLimits defaults;
  if (rig.limits.max_speed_m_s != defaults.max_speed_m_s ||
      rig.limits.max_gap_s != defaults.max_gap_s) {
    out += "limits:  # physical plausibility (docs/reliability.md)\n";
    out += "  max_speed_m_s: " + YamlNumber(rig.limits.max_speed_m_s) + "\n";
    out += "  max_gap_s: " + YamlNumber(rig.limits.max_gap_s) + "\n";
  }
  return out;
}

void WriteRigYaml(const std::string& path, const Rig& rig) {
  WriteFileAtomic(path, RigYamlText(path, rig));
}

}  // namespace ofsfuse::io
