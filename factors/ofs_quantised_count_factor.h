// Odometry factor of one OFS reading with the chip's quantiser modelled (count_noise quantised):
// the reading's error is the change of the chip's carried sub-count remainder, plus a small
// white part. The remainders before and after the reading are states of their own.
#pragma once

#include <ceres/cost_function.h>
#include <Eigen/Core>
#include <memory>
#include <stdexcept>
#include <vector>

#include "core/bias_model.h"
#include "factors/ofs_count_factor.h"

namespace ofsfuse::factors {

// Standard deviation of a remainder uniform on [-1/2, 1/2) counts: sqrt(1/12).
inline constexpr double kRemainderSigma = 0.28867513459481287;

// The quantiser (DESIGN.md "Noise:", sim/simulator.cc): the chip adds the true motion c_k of
// interval k to an accumulator holding the remainder u_k-1 of the last reading, reports the
// accumulator rounded to the nearest count and keeps the rest,
//   z_k = round(u_k-1 + c_k),   u_k = u_k-1 + c_k - z_k,   |u_k| <= 1/2,
// so z_k = c_k + u_k-1 - u_k: the error of a reading is the change of the remainder, and the
// error summed over a stretch of readings telescopes to u_a - u_b, bounded by one count whatever
// the length (the white model's variance grows with the number of readings instead). With u a
// state per sensor per epoch (prior u ~ N(0, 1/12 I), the uniform's variance, each remainder
// its own state: factors/bias_prior_factor.h with sigma kRemainderSigma) and a white part w_k
// of sigma_w per axis (what the quantiser does not explain: motion inside a reading, the loss
// model's misfit), the exact Gaussian model of the readings is
//   r = S_w (z - pred - u_a + u_b),   S_w = sqrt information of w (counts^-1),
// pred as OfsCountFactor (factors/ofs_count_factor.h: bias states, zero-order hold). Marginalising
// the u's gives the readings the covariance sigma_w^2 I + D D^T / 12 (D the difference operator:
// 2/12 on the diagonal, -1/12 between neighbours, correlation -1/2), whose inverse is dense; the
// states keep it banded. Parameter blocks: the OfsCountFactor blocks of the bias model (pose_k,
// pose_k1, then b and/or s, then k), then u_a (2, counts), u_b (2, counts).
// Jacobians: those of OfsCountCostFunction for its blocks (same code, analytic), dr/du_a = -S_w,
// dr/du_b = +S_w.
class OfsQuantisedCountCostFunction final : public ceres::CostFunction {
 public:
  // shared: C and S_w of the sensor (S_w = I / (sigma_w * the reading's sigma factor)).
  OfsQuantisedCountCostFunction(BiasModel model, const std::shared_ptr<const OfsCountModel>& shared,
                                const Eigen::Vector2d& counts, double dt_s)
      : inner_(OfsCountFactor::Create(model, shared, counts, dt_s)), shared_(shared) {
    if (inner_ == nullptr) throw std::logic_error("OfsQuantisedCountCostFunction: bias model");
    set_num_residuals(2);
    std::vector<int32_t>* sizes = mutable_parameter_block_sizes();
    *sizes = inner_->parameter_block_sizes();
    n_inner_ = static_cast<int>(sizes->size());
    sizes->push_back(2);
    sizes->push_back(2);
  }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    if (!inner_->Evaluate(parameters, residuals, jacobians)) return false;
    const Eigen::Map<const Eigen::Vector2d> u_a(parameters[n_inner_]);
    const Eigen::Map<const Eigen::Vector2d> u_b(parameters[n_inner_ + 1]);
    const Eigen::Matrix2d& S = shared_->sqrt_info;
    Eigen::Map<Eigen::Vector2d> r(residuals);
    r += S * (u_b - u_a);
    if (jacobians != nullptr) {
      using RowMat22 = Eigen::Matrix<double, 2, 2, Eigen::RowMajor>;
      if (jacobians[n_inner_] != nullptr) Eigen::Map<RowMat22>{jacobians[n_inner_]} = -S;
      if (jacobians[n_inner_ + 1] != nullptr) Eigen::Map<RowMat22>{jacobians[n_inner_ + 1]} = S;
    }
    return true;
  }

  // Blocks before u_a (those of OfsCountFactor for the bias model).
  int num_count_blocks() const { return n_inner_; }

 private:
  std::unique_ptr<ceres::CostFunction> inner_;  // OfsCountCostFunction: z - pred, whitened
  std::shared_ptr<const OfsCountModel> shared_;
  int n_inner_ = 2;
};

}  // namespace ofsfuse::factors
