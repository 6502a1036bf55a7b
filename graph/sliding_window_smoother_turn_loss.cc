// The turn-loss hold of the sliding-window smoother (graph/sliding_window_smoother.h
// UpdateTurnLossHold).
#include <algorithm>
#include <memory>

#include "factors/bias_prior_factor.h"
#include "graph/sliding_window_smoother.h"

namespace ofsfuse::graph {

void SlidingWindowSmoother::UpdateTurnLossHold() {
  constexpr double kHoldSigma = 1e-6;  // s/rad: k stays at 0 to far below its effect (the batch's)
  const bool hold = HasTurnLoss(options_.batch.bias_model) && prior_factor_ < 0 &&
                    stats_.marginalized_epochs == 0 &&
                    (!aligned_ || provisional_fix_factor_ >= 0);
  if (!hold) {
    ReleaseTurnLoss();
    return;
  }
  for (const auto& [j, node] : nodes_) {
    for (size_t i = 0; i < node.k.size(); ++i) {
      if (std::find(k_held_.begin(), k_held_.end(), node.k[i]) != k_held_.end()) continue;
      graph_.value(node.k[i])[0] = 0.0;
      k_held_.push_back(node.k[i]);
      k_holds_.push_back(graph_.AddFactor(
          FactorKind::kBiasPrior,
          std::unique_ptr<ceres::CostFunction>(factors::BiasPriorFactor::Create(kHoldSigma, 1)),
          nullptr, {node.k[i]}, static_cast<int>(i)));
    }
  }
}

void SlidingWindowSmoother::ReleaseTurnLoss() {
  for (FactorId f : k_holds_) graph_.RemoveFactor(f);
  k_holds_.clear();
  k_held_.clear();
}

}  // namespace ofsfuse::graph
