// The OFS bias models of DESIGN.md "Bias models", shared by the factors, the smoothers and the EKF.
#pragma once

#include <string>

#include "core/error.h"

namespace ofsfuse {

enum class BiasModel {
  kNone,           // counts = PredictCounts(xi) + n
  kAdditive,       // + b dt, b in counts/s (2-vector per sensor per bias node)
  kScale,          // (1 + s) . PredictCounts(xi), s dimensionless per axis
  kAdditiveScale,  // (1 + s) . PredictCounts(xi) + b dt
  kLostCount,      // (1 + s - k a(theta) / dt) . PredictCounts(xi): the scale error plus a lost
                   // fraction k per rad/s of yaw rate (k in s/rad, one per sensor per node;
                   // a(theta) a smooth |theta|, factors/ofs_count_factor.h)
};

inline bool HasAdditive(BiasModel m) {
  return m == BiasModel::kAdditive || m == BiasModel::kAdditiveScale;
}
inline bool HasScale(BiasModel m) {
  return m == BiasModel::kScale || m == BiasModel::kAdditiveScale || m == BiasModel::kLostCount;
}
inline bool HasTurnLoss(BiasModel m) { return m == BiasModel::kLostCount; }

// "none" | "additive" | "scale" | "additive+scale" | "lostcount"; InputError otherwise.
inline BiasModel ParseBiasModel(const std::string& s) {
  if (s == "none") return BiasModel::kNone;
  if (s == "additive") return BiasModel::kAdditive;
  if (s == "scale") return BiasModel::kScale;
  if (s == "additive+scale") return BiasModel::kAdditiveScale;
  if (s == "lostcount") return BiasModel::kLostCount;
  throw InputError("unknown bias model '" + s +
                   "' (expected none|additive|scale|additive+scale|lostcount)");
}

inline std::string ToString(BiasModel m) {
  switch (m) {
    case BiasModel::kNone: return "none";
    case BiasModel::kAdditive: return "additive";
    case BiasModel::kScale: return "scale";
    case BiasModel::kAdditiveScale: return "additive+scale";
    case BiasModel::kLostCount: return "lostcount";
  }
  return "none";
}

}  // namespace ofsfuse
