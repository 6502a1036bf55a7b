#include "graph/smoother_config.h"

#include <functional>
#include <map>

#include <yaml-cpp/yaml.h>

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

void ApplySmootherYaml(const std::string& text, const std::string& name,
                       BatchSmootherOptions* o) {
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::ParserException& e) {
    throw InputError(Where(name, e.mark) + e.msg);
  }
  if (root.IsNull()) return;  // empty file: defaults
  if (!root.IsMap()) throw InputError(Where(name, root.Mark()) + "expected a mapping of options");

  using Setter = std::function<void(const YAML::Node&, const std::string&)>;
  auto dbl = [&](double* f) {
    return Setter([f, &name](const YAML::Node& n, const std::string& k) {
      *f = As<double>(n, name, k, "a number");
    });
  };
  auto integer = [&](int* f) {
    return Setter([f, &name](const YAML::Node& n, const std::string& k) {
      *f = As<int>(n, name, k, "an integer");
    });
  };
  auto boolean = [&](bool* f) {
    return Setter([f, &name](const YAML::Node& n, const std::string& k) {
      *f = As<bool>(n, name, k, "true or false");
    });
  };
  // Parse errors of enum values get the value's position.
  auto enum_of = [&](auto parse) {
    return Setter([parse, &name](const YAML::Node& n, const std::string& k) {
      const std::string v = As<std::string>(n, name, k, "a string");
      try {
        parse(v);
      } catch (const InputError& e) {
        throw InputError(Where(name, n.Mark()) + k + ": " + e.what());
      }
    });
  };
  const std::map<std::string, Setter> setters = {
      {"bias_model", enum_of([o](const std::string& v) { o->bias_model = ParseBiasModel(v); })},
      {"bias_dt_s", dbl(&o->bias_dt_s)},
      {"bias_rw_sigma_additive", dbl(&o->bias_rw_sigma_additive)},
      {"bias_rw_sigma_scale", dbl(&o->bias_rw_sigma_scale)},
      {"bias_prior_sigma_additive", dbl(&o->bias_prior_sigma_additive)},
      {"bias_prior_sigma_scale", dbl(&o->bias_prior_sigma_scale)},
      {"count_sigma", dbl(&o->count_sigma)},
      {"squal_min", integer(&o->squal_min)},
      {"squal_action", enum_of([o](const std::string& v) { o->squal_action = ParseSqualAction(v); })},
      {"squal_sigma_factor", dbl(&o->squal_sigma_factor)},
      {"drop_saturated", boolean(&o->drop_saturated)},
      {"ofs_loss", enum_of([o](const std::string& v) { o->ofs_loss = ParseLossType(v); })},
      {"ofs_loss_scale", dbl(&o->ofs_loss_scale)},
      {"camera_loss", enum_of([o](const std::string& v) { o->camera_loss = ParseLossType(v); })},
      {"camera_loss_scale", dbl(&o->camera_loss_scale)},
      {"camera_gate_sigma", dbl(&o->camera_gate_sigma)},
      {"camera_chi2_warn", dbl(&o->camera_chi2_warn)},
      {"camera_offset_warn_sigma", dbl(&o->camera_offset_warn_sigma)},
      {"motion_sigma_xy", dbl(&o->motion_sigma_xy)},
      {"motion_sigma_yaw", dbl(&o->motion_sigma_yaw)},
      {"prior_sigma_xy", dbl(&o->prior_sigma_xy)},
      {"prior_sigma_yaw", dbl(&o->prior_sigma_yaw)},
      {"initial_pose",
       Setter([o, &name](const YAML::Node& n, const std::string& k) {
         if (!n.IsSequence() || n.size() != 3) {
           throw InputError(Where(name, n.Mark()) + k + ": expected [x, y, yaw]");
         }
         Eigen::Vector3d p;
         for (int i = 0; i < 3; ++i) p(i) = As<double>(n[i], name, k, "a number");
         o->initial_pose_GB = p;
       })},
      {"initial_pose_sigma_xy", dbl(&o->initial_pose_sigma_xy)},
      {"initial_pose_sigma_yaw", dbl(&o->initial_pose_sigma_yaw)},
      {"solver", enum_of([o](const std::string& v) { o->solver = ParseSolverType(v); })},
      {"max_iterations", integer(&o->max_iterations)},
      {"function_tolerance", dbl(&o->function_tolerance)},
      {"num_threads", integer(&o->num_threads)},
      {"covariance", boolean(&o->covariance)},
      {"covariance_use_ceres", boolean(&o->covariance_use_ceres)},
  };
  for (auto it = root.begin(); it != root.end(); ++it) {
    const std::string key = it->first.Scalar();
    const auto s = setters.find(key);
    if (s == setters.end()) {
      throw InputError(Where(name, it->first.Mark()) + "unknown key '" + key + "'");
    }
    s->second(it->second, key);
  }
}

}  // namespace ofsfuse::graph
