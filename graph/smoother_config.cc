#include "graph/smoother_config.h"

#include <yaml-cpp/yaml.h>

#include <sstream>

#include "core/error.h"

namespace ofsfuse::graph {
namespace {

std::string Where(const std::string& name, const YAML::Mark& m) {
  return name + ":" + std::to_string(m.line + 1) + ":" + std::to_string(m.column + 1) + ": ";
}

template <typename T>
T As(const YAML::Node& n, const std::string& name, const std::string& key, const char* expected) {
  if (!n.IsScalar()) throw InputError(Where(name, n.Mark()) + key + ": expected " + expected);
  try {
    return n.as<T>();
  } catch (const YAML::Exception&) {
    throw InputError(Where(name, n.Mark()) + key + ": expected " + expected + ", got '" +
                     n.Scalar() + "'");
  }
}

}  // namespace

void ApplySmootherYaml(const std::string& text, const std::string& name, BatchSmootherOptions* o) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw InputError(Where(name, e.mark) + e.msg);
  }
  if (root.IsNull()) return;  // empty file: defaults
  if (!root.IsMap()) throw InputError(Where(name, root.Mark()) + "expected a mapping of options");

  // Every key is a field of the options registry (graph/smoother_options.h).
  using T = OptionField::Type;
  for (auto it = root.begin(); it != root.end(); ++it) {
    const std::string key = it->first.Scalar();
    const OptionField* f = FindSmootherOption(key);
    if (f == nullptr) throw InputError(Where(name, it->first.Mark()) + "unknown key '" + key + "'");
    const YAML::Node n = it->second;
    switch (f->type) {
      case T::kDouble:
        o->*f->d = As<double>(n, name, key, "a number");
        break;
      case T::kInt:
        o->*f->i = As<int>(n, name, key, "an integer");
        break;
      case T::kBool:
        o->*f->b = As<bool>(n, name, key, "true or false");
        break;
      case T::kChoice: {
        const std::string v = As<std::string>(n, name, key, "a string");
        try {
          f->set_text(o, v);
        } catch (const InputError& e) {
          throw InputError(Where(name, n.Mark()) + key + ": " + e.what());
        }
        break;
      }
      case T::kPose: {
        if (!n.IsSequence() || n.size() != 3) {
          throw InputError(Where(name, n.Mark()) + key + ": expected [x, y, yaw]");
        }
        Eigen::Vector3d p;
        for (int i = 0; i < 3; ++i) p(i) = As<double>(n[i], name, key, "a number");
        o->initial_pose_GB = p;
        break;
      }
    }
  }
}

void ApplySmootherSettings(const std::vector<std::string>& key_values, const std::string& where,
                           BatchSmootherOptions* options) {
  for (const std::string& kv : key_values) {
    const size_t eq = kv.find('=');
    if (eq == std::string::npos || eq == 0) {
      throw InputError(where + ": expected KEY=VALUE, got '" + kv + "'");
    }
    SetOptionFromText(kv.substr(0, eq), kv.substr(eq + 1), where, options);
  }
}

std::string SmootherOptionsTable() {
  const BatchSmootherOptions defaults;
  std::ostringstream s;
  s << "# option default unit: meaning (smoother.yaml keys, --set KEY=VALUE)\n";
  for (const OptionField& f : SmootherOptionFields()) {
    std::string value = OptionText(f, defaults);
    if (f.type == OptionField::Type::kDouble) {
      std::ostringstream v;
      v << defaults.*f.d;  // 6 digits: for reading, not round trips
      value = v.str();
    }
    if (value.empty()) value = "unset";
    s << f.name << " " << value << " " << (f.unit.empty() ? "-" : f.unit) << ": " << f.doc;
    if (!f.choices.empty()) {
      s << " (";
      for (size_t c = 0; c < f.choices.size(); ++c) s << (c ? "|" : "") << f.choices[c];
      s << ")";
    }
    s << "\n";
  }
  return s.str();
}

}  // namespace ofsfuse::graph
