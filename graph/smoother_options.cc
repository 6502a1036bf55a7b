#include "graph/smoother_options.h"

#include <ceres/loss_function.h>

#include <cmath>
#include <sstream>
#include <stdexcept>

#include "core/error.h"

namespace ofsfuse::graph {

SolverType ParseSolverType(const std::string& s) {
  if (s == "sparse-lm") return SolverType::kSparseLm;
  if (s == "ceres") return SolverType::kCeres;
  throw InputError("unknown solver '" + s + "' (expected sparse-lm|ceres)");
}

std::string ToString(SolverType t) { return t == SolverType::kCeres ? "ceres" : "sparse-lm"; }

LossType ParseLossType(const std::string& s) {
  if (s == "none") return LossType::kNone;
  if (s == "huber") return LossType::kHuber;
  if (s == "cauchy") return LossType::kCauchy;
  throw InputError("unknown loss '" + s + "' (expected huber|cauchy|none)");
}

std::string ToString(LossType t) {
  switch (t) {
    case LossType::kNone:
      return "none";
    case LossType::kHuber:
      return "huber";
    case LossType::kCauchy:
      return "cauchy";
  }
  return "none";
}

SqualAction ParseSqualAction(const std::string& s) {
  if (s == "drop") return SqualAction::kDrop;
  if (s == "downweight") return SqualAction::kDownweight;
  throw InputError("unknown squal action '" + s + "' (expected drop|downweight)");
}

std::string ToString(SqualAction a) { return a == SqualAction::kDrop ? "drop" : "downweight"; }

CountNoise ParseCountNoise(const std::string& s) {
  if (s == "white") return CountNoise::kWhite;
  if (s == "quantised") return CountNoise::kQuantised;
  throw InputError("unknown count noise '" + s + "' (expected white|quantised)");
}

std::string ToString(CountNoise c) { return c == CountNoise::kWhite ? "white" : "quantised"; }

namespace {

using Field = OptionField;
using T = OptionField::Type;
using C = OptionField::Check;
using O = BatchSmootherOptions;

Field Make(const char* name, const char* unit, const char* doc, T type, C check = C::kNone) {
  Field f;
  f.name = name;
  f.unit = unit;
  f.doc = doc;
  f.type = type;
  f.check = check;
  return f;
}

Field Dbl(const char* name, double O::*m, const char* unit, C check, const char* doc) {
  Field f = Make(name, unit, doc, T::kDouble, check);
  f.d = m;
  return f;
}
Field Int(const char* name, int O::*m, C check, const char* doc) {
  Field f = Make(name, "", doc, T::kInt, check);
  f.i = m;
  return f;
}
Field In(Field f, double lo, double hi) {
  f.lo = lo;
  f.hi = hi;
  return f;
}
Field Bool(const char* name, bool O::*m, const char* doc) {
  Field f = Make(name, "", doc, T::kBool);
  f.b = m;
  return f;
}
template <class E>
Field Choice(const char* name, E O::*m, std::vector<std::string> choices,
             E (*parse)(const std::string&), const char* doc) {
  Field f = Make(name, "", doc, T::kChoice);
  f.choices = std::move(choices);
  f.get_text = [m](const O& o) { return ToString(o.*m); };
  f.set_text = [m, parse](O* o, const std::string& v) { o->*m = parse(v); };
  return f;
}

Field InitialPose() {
  Field f =
      Make("initial_pose", "m, m, rad", "pose of the first epoch, x,y,yaw (unset: none)", T::kPose);
  f.get_text = [](const O& o) {
    if (!o.initial_pose_GB) return std::string();
    std::ostringstream s;
    s.precision(17);
    s << (*o.initial_pose_GB)(0) << "," << (*o.initial_pose_GB)(1) << ","
      << (*o.initial_pose_GB)(2);
    return s.str();
  };
  f.set_text = [](O* o, const std::string& v) {
    std::istringstream in(v);
    Eigen::Vector3d p;
    char c1 = 0, c2 = 0;
    if (!(in >> p(0) >> c1 >> p(1) >> c2 >> p(2)) || c1 != ',' || c2 != ',' ||
        in.peek() != std::char_traits<char>::eof() || !p.allFinite()) {
      throw InputError("expected x,y,yaw (three finite numbers), got '" + v + "'");
    }
    o->initial_pose_GB = p;
  };
  return f;
}

std::vector<Field> MakeFields() {
  return {
      Choice("bias_model", &O::bias_model,
             {"none", "additive", "scale", "additive+scale", "lostcount"},
             &ParseBiasModel, "bias states of each sensor"),
      Dbl("bias_dt_s", &O::bias_dt_s, "s", C::kFinite, "time between bias nodes; <= 0: one node"),
      Dbl("bias_rw_sigma_additive", &O::bias_rw_sigma_additive, "counts/s/sqrt(s)", C::kPositive,
          "random walk of the additive bias"),
      Dbl("bias_rw_sigma_scale", &O::bias_rw_sigma_scale, "1/sqrt(s)", C::kPositive,
          "random walk of the scale error"),
      Dbl("bias_rw_sigma_scale_per_m", &O::bias_rw_sigma_scale_per_m, "1/sqrt(m)",
          C::kNonNegative, "random walk of the scale error per distance travelled; 0: off"),
      Dbl("bias_prior_sigma_additive", &O::bias_prior_sigma_additive, "counts/s", C::kPositive,
          "prior sigma of the first additive bias node"),
      Dbl("bias_prior_sigma_scale", &O::bias_prior_sigma_scale, "", C::kPositive,
          "prior sigma of the first scale node"),
      Dbl("bias_prior_sigma_turn_loss", &O::bias_prior_sigma_turn_loss, "s/rad", C::kPositive,
          "lostcount: prior sigma of the first turn-loss node"),
      Dbl("bias_rw_sigma_turn_loss", &O::bias_rw_sigma_turn_loss, "s/rad/sqrt(s)", C::kPositive,
          "lostcount: random walk of the turn loss"),
      Dbl("count_sigma", &O::count_sigma, "counts", C::kFinite,
          "count noise per axis per reading; <= 0: the rig's"),
      Choice("count_noise", &O::count_noise, {"white", "quantised"}, &ParseCountNoise,
             "count noise model: white per reading, or the quantiser's carried remainder"),
      Dbl("count_sigma_white", &O::count_sigma_white, "counts", C::kPositive,
          "count_noise quantised: white part per axis per reading"),
      In(Int("squal_min", &O::squal_min, C::kNone,
             "readings with squal below are low quality; 0: off"),
         0, 256),
      In(Dbl("squal_relative", &O::squal_relative, "", C::kNonNegative,
             "readings with squal below this fraction of the sensor's recent median are low "
             "quality; 0: off"),
         0.0, 1.0),
      In(Int("squal_level_readings", &O::squal_level_readings, C::kPositive,
             "readings in the trailing median of squal_relative"),
         2, 100000),
      Choice("squal_action", &O::squal_action, {"drop", "downweight"}, &ParseSqualAction,
             "what a low-quality reading gets"),
      Dbl("squal_sigma_factor", &O::squal_sigma_factor, "", C::kPositive,
          "count sigma factor of a down-weighted reading"),
      Bool("drop_saturated", &O::drop_saturated, "drop readings at the 8-bit register limits"),
      Choice("ofs_loss", &O::ofs_loss, {"none", "huber", "cauchy"}, &ParseLossType,
             "robust loss of the OFS factors"),
      Dbl("ofs_loss_scale", &O::ofs_loss_scale, "sigma", C::kPositive, "knee of the OFS loss"),
      Choice("camera_loss", &O::camera_loss, {"none", "huber", "cauchy"}, &ParseLossType,
             "robust loss of the camera factors"),
      Dbl("camera_loss_scale", &O::camera_loss_scale, "sigma", C::kPositive,
          "knee of the camera loss"),
      Dbl("camera_gate_sigma", &O::camera_gate_sigma, "sigma", C::kFinite,
          "camera gate (worst first, re-admitted when they fit); <= 0: off"),
      Dbl("camera_chi2_warn", &O::camera_chi2_warn, "", C::kFinite,
          "warn when the fixes' chi2/dof exceeds this"),
      Dbl("camera_offset_warn_sigma", &O::camera_offset_warn_sigma, "sigma", C::kFinite,
          "warn when the camera clock lag exceeds this many sds"),
      Bool("estimate_time_offset", &O::estimate_time_offset,
           "estimate the camera clock offset td (fix stamped t taken at t + td)"),
      Dbl("time_offset_sigma_s", &O::time_offset_sigma_s, "s", C::kPositive,
          "prior sigma of the camera clock offset"),
      Dbl("motion_sigma_xy", &O::motion_sigma_xy, "m/s/sqrt(s)", C::kFinite,
          "constant-twist random walk, translation; <= 0: off"),
      Dbl("motion_sigma_yaw", &O::motion_sigma_yaw, "rad/s/sqrt(s)", C::kFinite,
          "constant-twist random walk, yaw; <= 0: off"),
      Dbl("motion_sigma_sparse_xy", &O::motion_sigma_sparse_xy, "m/s/sqrt(s)", C::kPositive,
          "constant-twist random walk where < 2 sensors report, translation"),
      Dbl("motion_sigma_sparse_yaw", &O::motion_sigma_sparse_yaw, "rad/s/sqrt(s)", C::kPositive,
          "constant-twist random walk where < 2 sensors report, yaw"),
      Dbl("gap_sigma_xy", &O::gap_sigma_xy, "m", C::kPositive,
          "weak relative-pose sigma across a time gap (rig limits.max_gap_s), x and y"),
      Dbl("gap_sigma_yaw", &O::gap_sigma_yaw, "rad", C::kPositive,
          "weak relative-pose sigma across a time gap, yaw"),
      InitialPose(),
      Dbl("prior_sigma_xy", &O::prior_sigma_xy, "m", C::kPositive,
          "weak first-pose prior, x and y"),
      Dbl("prior_sigma_yaw", &O::prior_sigma_yaw, "rad", C::kPositive,
          "weak first-pose prior, yaw"),
      Dbl("initial_pose_sigma_xy", &O::initial_pose_sigma_xy, "m", C::kPositive,
          "sigma of initial_pose, x and y"),
      Dbl("initial_pose_sigma_yaw", &O::initial_pose_sigma_yaw, "rad", C::kPositive,
          "sigma of initial_pose, yaw"),
      Choice("solver", &O::solver, {"sparse-lm", "ceres"}, &ParseSolverType,
             "sparse-lm (default) or the Ceres reference"),
      In(Int("max_iterations", &O::max_iterations, C::kNonNegative,
             "Levenberg-Marquardt iteration cap"),
         0, 100000),
      In(Dbl("function_tolerance", &O::function_tolerance, "", C::kPositive,
             "relative cost decrease at which the solver stops"),
         0.0, 1.0),
      In(Int("num_threads", &O::num_threads, C::kPositive,
             "threads of Ceres and ceres::Covariance"),
         1, 256),
      Bool("covariance", &O::covariance, "marginal covariance of every pose and bias node"),
      Bool("covariance_use_ceres", &O::covariance_use_ceres,
           "ceres::Covariance instead of the sparse inverse (cross-check)"),
  };
}

std::string Number(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

}  // namespace

const std::vector<OptionField>& SmootherOptionFields() {
  static const std::vector<OptionField> fields = MakeFields();
  return fields;
}

const OptionField* FindSmootherOption(const std::string& name) {
  for (const OptionField& f : SmootherOptionFields()) {
    if (f.name == name) return &f;
  }
  return nullptr;
}

std::string OptionText(const OptionField& f, const BatchSmootherOptions& o) {
  switch (f.type) {
    case T::kDouble:
      return Number(o.*f.d);
    case T::kInt:
      return std::to_string(o.*f.i);
    case T::kBool:
      return o.*f.b ? "true" : "false";
    case T::kChoice:
    case T::kPose:
      return f.get_text(o);
  }
  return "";
}

void SetOptionFromText(const std::string& key, const std::string& value, const std::string& where,
                       BatchSmootherOptions* o) {
  const OptionField* f = FindSmootherOption(key);
  if (f == nullptr) throw InputError(where + ": unknown option '" + key + "'");
  const std::string bad = where + ": " + key + ": ";
  try {
    size_t used = 0;
    switch (f->type) {
      case T::kDouble: {
        const double v = std::stod(value, &used);
        if (used != value.size()) throw std::invalid_argument("trailing text");
        o->*f->d = v;
        return;
      }
      case T::kInt: {
        const int v = std::stoi(value, &used);
        if (used != value.size()) throw std::invalid_argument("trailing text");
        o->*f->i = v;
        return;
      }
      case T::kBool:
        if (value != "true" && value != "false") throw std::invalid_argument("not a bool");
        o->*f->b = value == "true";
        return;
      case T::kChoice:
      case T::kPose:
        f->set_text(o, value);
        return;
    }
  } catch (const InputError& e) {
    throw InputError(bad + e.what());
  } catch (const std::exception&) {
    const char* expected = f->type == T::kDouble ? "a number"
                           : f->type == T::kInt  ? "an integer"
                                                 : "true or false";
    throw InputError(bad + "expected " + expected + ", got '" + value + "'");
  }
}

std::unique_ptr<ceres::LossFunction> MakeLoss(LossType type, double scale) {
  switch (type) {
    case LossType::kNone:
      return nullptr;
    case LossType::kHuber:
      return std::make_unique<ceres::HuberLoss>(scale);
    case LossType::kCauchy:
      return std::make_unique<ceres::CauchyLoss>(scale);
  }
  return nullptr;
}

void ValidateOptions(const BatchSmootherOptions& o, const std::string& who) {
  for (const OptionField& f : SmootherOptionFields()) {
    if (f.check == C::kNone) continue;
    const double v = f.type == T::kDouble ? o.*f.d : f.type == T::kInt ? o.*f.i : 0.0;
    const bool ok = f.check == C::kPositive      ? v > 0.0 && std::isfinite(v)
                    : f.check == C::kNonNegative ? v >= 0.0 && std::isfinite(v)
                                                 : std::isfinite(v);
    if (!ok) {
      const char* what = f.check == C::kPositive      ? "positive"
                         : f.check == C::kNonNegative ? ">= 0"
                                                      : "finite";
      throw InputError(who + " option " + f.name + " must be " + what + ", got " +
                       OptionText(f, o));
    }
  }
  for (const OptionField& f : SmootherOptionFields()) {
    if (f.type != T::kDouble && f.type != T::kInt) continue;
    const double v = f.type == T::kDouble ? o.*f.d : o.*f.i;
    if (!(v >= f.lo && v <= f.hi)) {
      throw InputError(who + " option " + f.name + " must be in [" + Number(f.lo) + ", " +
                       Number(f.hi) + "], got " + OptionText(f, o));
    }
  }
  if ((o.motion_sigma_xy > 0.0) != (o.motion_sigma_yaw > 0.0)) {
    throw InputError(who + " options motion_sigma_xy and motion_sigma_yaw: both > 0 or both <= 0");
  }
}

ReadingRules ReadingRulesOf(const BatchSmootherOptions& o) {
  ReadingRules r;
  r.drop_saturated = o.drop_saturated;
  r.squal_min = o.squal_min;
  r.squal_drop = o.squal_action == SqualAction::kDrop;
  r.squal_sigma_factor = o.squal_sigma_factor;
  r.squal_relative = o.squal_relative;
  r.squal_level_readings = o.squal_level_readings;
  return r;
}

}  // namespace ofsfuse::graph
