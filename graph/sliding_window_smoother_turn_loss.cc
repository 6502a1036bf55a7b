// The sliding-window smoother's start (graph/sliding_window_smoother.h): the turn-loss hold
// while the start is unconfirmed (UpdateTurnLossHold), and the marginalization prior moved with
// a late first fix's alignment (MovePrior).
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

void SlidingWindowSmoother::MovePrior(const SE2d& C) {
  const FactorGraph::Factor& f = graph_.factor(prior_factor_);
  solver::LinearPrior p =
      static_cast<const solver::LinearPriorCostFunction*>(f.cost.get())->prior();
  const std::vector<StateId> states(f.states.begin(), f.states.end());
  // r = r0 + L (x - x_bar), x = C^-1 x': the position part of x - x_bar is R^T (x' - C x_bar).
  const Eigen::Matrix2d Rt = C.rotation().transpose();
  int col = 0;
  for (size_t b = 0; b < p.x_bar.size(); ++b) {
    const int size = static_cast<int>(p.x_bar[b].size());
    if (p.charts[b] == solver::Chart::kSe2) {
      Eigen::VectorXd& x = p.x_bar[b];
      const SE2d moved = C * SE2d(x(0), x(1), x(2));
      x << moved.x(), moved.y(), moved.yaw();
      p.L.middleCols(col, 2) = p.L.middleCols(col, 2) * Rt;
    }
    col += size;
  }
  graph_.RemoveFactor(prior_factor_);
  prior_factor_ = graph_.AddFactor(FactorKind::kMarginalPrior,
                                   std::make_unique<solver::LinearPriorCostFunction>(std::move(p)),
                                   nullptr, states);
}

}  // namespace ofsfuse::graph
