#include "graph/smoother_options.h"

#include <cmath>

#include <ceres/loss_function.h>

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
    case LossType::kNone: return "none";
    case LossType::kHuber: return "huber";
    case LossType::kCauchy: return "cauchy";
  }
  return "none";
}

SqualAction ParseSqualAction(const std::string& s) {
  if (s == "drop") return SqualAction::kDrop;
  if (s == "downweight") return SqualAction::kDownweight;
  throw InputError("unknown squal action '" + s + "' (expected drop|downweight)");
}

std::string ToString(SqualAction a) { return a == SqualAction::kDrop ? "drop" : "downweight"; }

namespace {

void CheckPositive(double v, const std::string& who, const char* name) {
  if (!(v > 0.0) || !std::isfinite(v)) {
    throw InputError(who + " option " + name + " must be positive, got " + std::to_string(v));
  }
}

}  // namespace

std::unique_ptr<ceres::LossFunction> MakeLoss(LossType type, double scale) {
  switch (type) {
    case LossType::kNone: return nullptr;
    case LossType::kHuber: return std::make_unique<ceres::HuberLoss>(scale);
    case LossType::kCauchy: return std::make_unique<ceres::CauchyLoss>(scale);
  }
  return nullptr;
}

void ValidateOptions(const BatchSmootherOptions& o, const std::string& who) {
  CheckPositive(o.bias_rw_sigma_additive, who, "bias_rw_sigma_additive");
  CheckPositive(o.bias_rw_sigma_scale, who, "bias_rw_sigma_scale");
  CheckPositive(o.bias_prior_sigma_additive, who, "bias_prior_sigma_additive");
  CheckPositive(o.bias_prior_sigma_scale, who, "bias_prior_sigma_scale");
  CheckPositive(o.squal_sigma_factor, who, "squal_sigma_factor");
  CheckPositive(o.ofs_loss_scale, who, "ofs_loss_scale");
  CheckPositive(o.camera_loss_scale, who, "camera_loss_scale");
  CheckPositive(o.prior_sigma_xy, who, "prior_sigma_xy");
  CheckPositive(o.prior_sigma_yaw, who, "prior_sigma_yaw");
  CheckPositive(o.initial_pose_sigma_xy, who, "initial_pose_sigma_xy");
  CheckPositive(o.initial_pose_sigma_yaw, who, "initial_pose_sigma_yaw");
  if (o.max_iterations < 0) throw InputError(who + " option max_iterations must be >= 0");
  if (o.num_threads < 1) throw InputError(who + " option num_threads must be >= 1");
  if ((o.motion_sigma_xy > 0.0) != (o.motion_sigma_yaw > 0.0)) {
    throw InputError(who + " options motion_sigma_xy and motion_sigma_yaw: both > 0 or both <= 0");
  }
  if (!std::isfinite(o.bias_dt_s)) throw InputError(who + " option bias_dt_s must be finite");
}

ReadingRules ReadingRulesOf(const BatchSmootherOptions& o) {
  ReadingRules r;
  r.drop_saturated = o.drop_saturated;
  r.squal_min = o.squal_min;
  r.squal_drop = o.squal_action == SqualAction::kDrop;
  r.squal_sigma_factor = o.squal_sigma_factor;
  return r;
}

}  // namespace ofsfuse::graph
