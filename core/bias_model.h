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
};

inline bool HasAdditive(BiasModel m) {
  return m == BiasModel::kAdditive || m == BiasModel::kAdditiveScale;
}
inline bool HasScale(BiasModel m) { return m == BiasModel::kScale || m == BiasModel::kAdditiveScale; }

// "none" | "additive" | "scale" | "additive+scale"; InputError otherwise.
inline BiasModel ParseBiasModel(const std::string& s) {
  if (s == "none") return BiasModel::kNone;
  if (s == "additive") return BiasModel::kAdditive;
  if (s == "scale") return BiasModel::kScale;
  if (s == "additive+scale") return BiasModel::kAdditiveScale;
  throw InputError("unknown bias model '" + s + "' (expected none|additive|scale|additive+scale)");
}

inline std::string ToString(BiasModel m) {
  switch (m) {
    case BiasModel::kNone: return "none";
    case BiasModel::kAdditive: return "additive";
    case BiasModel::kScale: return "scale";
    case BiasModel::kAdditiveScale: return "additive+scale";
  }
  return "none";
}

}  // namespace ofsfuse
