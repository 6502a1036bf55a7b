// The count factors of one epoch interval in one cost function: up to kMaxReadings readings
// (one per sensor) over the interval between poses T_k, T_k+1, each with its own bias states.
// Reading g's two residuals are exactly OfsCountCostFunction's (factors/ofs_count_factor.h,
// the same function computes them: same bits), rows 2g, 2g + 1. It is a GroupedCostFunction
// (factors/grouped_cost_function.h): each reading is a group of its own, so the solvers apply
// the robust loss per reading and add each reading's J^T J over its own blocks -- the same
// problem, summed in the same order, as one OfsCountCostFunction per reading. What it saves on
// the 1-hour log (1.08 M readings in 360 k epochs): two of three cost-function objects, store
// factors and problem terms, and the relative twist is computed once per epoch.
// Parameter blocks: pose_k (3), pose_k1 (3), then per reading its bias blocks in the layout's
// order (none; b or s; b then s; s then k).
#pragma once

#include <Eigen/Core>
#include <array>
#include <memory>
#include <stdexcept>
#include <vector>

#include "core/bias_model.h"
#include "factors/grouped_cost_function.h"
#include "factors/ofs_count_factor.h"
#include "factors/relative_twist.h"

namespace ofsfuse::factors {

// What the epoch factors of one builder share: C and S per sensor and per sigma (index: the
// builder's, 2 sensor + (downweighted ? 1 : 0)).
using OfsModelTable = std::vector<OfsCountModel>;

// The data of an epoch factor and its groups (independent of the bias layout).
class OfsEpochCost : public GroupedCostFunction {
 public:
  static constexpr int kMaxReadings = 3;
  struct Reading {
    int sensor = 0;  // the rig's index
    int model = 0;   // index into the table
    Eigen::Vector2d counts = Eigen::Vector2d::Zero();
  };

  int num_groups() const override { return n_; }
  Group group(int g) const override {
    const unsigned bias = (1u << bias_blocks_) - 1u;
    return {2 * g, 2, 3u | (bias << (2 + g * bias_blocks_))};
  }
  int num_readings() const { return n_; }
  int sensor(int g) const { return sensor_[g]; }

 protected:
  OfsEpochCost(BiasModel model, std::shared_ptr<const OfsModelTable> table,
               const Reading* readings, int n, double dt_s)
      : has_b_(HasAdditive(model)), has_s_(HasScale(model)), n_(n), dt_s_(dt_s),
        table_(std::move(table)) {
    if (n < 1 || n > kMaxReadings) throw std::logic_error("OfsEpochCost: 1-3 readings");
    bias_blocks_ = model == BiasModel::kNone ? 0
                   : model == BiasModel::kAdditive || model == BiasModel::kScale ? 1
                                                                                  : 2;
    const int bias_size = model == BiasModel::kLostCount ? 1 : 2;  // size of the second block
    set_num_residuals(2 * n);
    std::vector<int32_t>* sizes = mutable_parameter_block_sizes();
    sizes->reserve(2 + n * bias_blocks_);
    sizes->push_back(3);
    sizes->push_back(3);
    for (int g = 0; g < n; ++g) {
      if (bias_blocks_ >= 1) sizes->push_back(2);
      if (bias_blocks_ == 2) sizes->push_back(bias_size);
      sensor_[g] = static_cast<unsigned char>(readings[g].sensor);
      model_[g] = static_cast<unsigned char>(readings[g].model);
      counts_[g] = readings[g].counts;
    }
  }

  bool has_b_, has_s_;
  int n_;
  int bias_blocks_ = 0;  // bias blocks per reading
  double dt_s_;
  std::shared_ptr<const OfsModelTable> table_;
  std::array<Eigen::Vector2d, kMaxReadings> counts_;
  std::array<unsigned char, kMaxReadings> sensor_{}, model_{};
};

template <OfsLayout L>
class OfsEpochCostFunction final : public OfsEpochCost {
 public:
  OfsEpochCostFunction(BiasModel model, std::shared_ptr<const OfsModelTable> table,
                       const Reading* readings, int n, double dt_s)
      : OfsEpochCost(model, std::move(table), readings, n, dt_s) {}

  bool EvaluateGroup(int g, double const* const* parameters, double* residuals,
                     double** jacobians) const override {
    constexpr int kNb = L == OfsLayout::kNoBias ? 0 : L == OfsLayout::kOneBias ? 1 : 2;
    auto jac = [jacobians](int i) { return jacobians != nullptr ? jacobians[i] : nullptr; };
    const bool want_j = jac(0) != nullptr || jac(1) != nullptr;
    Eigen::Vector3d xi;
    Eigen::Matrix3d J_a, J_b;
    CachedRelativeTwist(parameters[0], parameters[1], &xi, want_j ? &J_a : nullptr,
                        want_j ? &J_b : nullptr);
    const int p = 2 + g * kNb;
    EvaluateReading(g, parameters, xi, J_a, J_b, residuals, jac(0), jac(1),
                    kNb >= 1 ? jac(p) : nullptr, kNb == 2 ? jac(p + 1) : nullptr);
    return true;
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    constexpr bool kTurn = L == OfsLayout::kScaleTurnLoss;
    constexpr int kNb = L == OfsLayout::kNoBias ? 0 : L == OfsLayout::kOneBias ? 1 : 2;
    const bool want_j = jacobians != nullptr && (jacobians[0] != nullptr || jacobians[1] != nullptr);
    Eigen::Vector3d xi;
    Eigen::Matrix3d J_a, J_b;
    CachedRelativeTwist(parameters[0], parameters[1], &xi, want_j ? &J_a : nullptr,
                        want_j ? &J_b : nullptr);
    auto jac = [jacobians](int i) { return jacobians != nullptr ? jacobians[i] : nullptr; };
    const int rows = 2 * n_;
    for (int g = 0; g < n_; ++g) {
      const int p = 2 + g * kNb;  // this reading's first bias block
      // A bias block's Jacobian: zero outside this reading's rows, its two rows at 2g.
      auto rows_of = [&](int block, int size) -> double* {
        double* J = jac(block);
        if (J == nullptr) return nullptr;
        std::fill(J, J + rows * size, 0.0);
        return J + 2 * g * size;
      };
      double* j1 = kNb >= 1 ? rows_of(p, 2) : nullptr;
      double* j2 = kNb == 2 ? rows_of(p + 1, kTurn ? 1 : 2) : nullptr;
      EvaluateReading(g, parameters, xi, J_a, J_b, residuals + 2 * g,
                      jac(0) != nullptr ? jac(0) + 6 * g : nullptr,
                      jac(1) != nullptr ? jac(1) + 6 * g : nullptr, j1, j2);
    }
    return true;
  }

 private:
  // Reading g's two rows: residuals r, pose Jacobians ja, jb (2 x 3), the Jacobians of its first
  // and second bias block (2 rows each); any output null when not wanted.
  void EvaluateReading(int g, double const* const* parameters, const Eigen::Vector3d& xi,
                       const Eigen::Matrix3d& J_a, const Eigen::Matrix3d& J_b, double* r,
                       double* ja, double* jb, double* j1, double* j2) const {
    constexpr bool kTurn = L == OfsLayout::kScaleTurnLoss;
    constexpr int kNb = L == OfsLayout::kNoBias ? 0 : L == OfsLayout::kOneBias ? 1 : 2;
    const int p = 2 + g * kNb;
    const double* b = nullptr;
    const double* s = nullptr;
    const double* k = nullptr;
    double* jbb = nullptr;
    double* jbs = nullptr;
    double* jbk = nullptr;
    if constexpr (L == OfsLayout::kOneBias) {
      (has_b_ ? b : s) = parameters[p];
      (has_b_ ? jbb : jbs) = j1;
    } else if constexpr (L == OfsLayout::kAdditiveScale) {
      b = parameters[p];
      jbb = j1;
      s = parameters[p + 1];
      jbs = j2;
    } else if constexpr (L == OfsLayout::kScaleTurnLoss) {
      s = parameters[p];
      jbs = j1;
      k = parameters[p + 1];
      jbk = j2;
    }
    EvaluateOfsReading<kTurn>((*table_)[model_[g]], counts_[g], dt_s_, xi, J_a, J_b, b, s, k, r,
                              ja, jb, jbb, jbs, jbk);
  }
};

// The epoch factor of `n` readings (1..kMaxReadings) for the bias model.
inline OfsEpochCost* CreateOfsEpochFactor(BiasModel model,
                                          const std::shared_ptr<const OfsModelTable>& table,
                                          const OfsEpochCost::Reading* readings, int n,
                                          double dt_s) {
  switch (model) {
    case BiasModel::kNone:
      return new OfsEpochCostFunction<OfsLayout::kNoBias>(model, table, readings, n, dt_s);
    case BiasModel::kAdditive:
    case BiasModel::kScale:
      return new OfsEpochCostFunction<OfsLayout::kOneBias>(model, table, readings, n, dt_s);
    case BiasModel::kAdditiveScale:
      return new OfsEpochCostFunction<OfsLayout::kAdditiveScale>(model, table, readings, n, dt_s);
    case BiasModel::kLostCount:
      return new OfsEpochCostFunction<OfsLayout::kScaleTurnLoss>(model, table, readings, n, dt_s);
  }
  return nullptr;
}

}  // namespace ofsfuse::factors
