// The camera time offset td of the sliding-window smoother (graph/sliding_window_smoother.h,
// class comment): its fixes' placement, their re-placement after a solve, and the state's
// re-creation at the newest id.
#include <algorithm>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "factors/time_offset_prior_factor.h"
#include "graph/sliding_window_smoother.h"

namespace ofsfuse::graph {

FixPlacement SlidingWindowSmoother::OffsetPlacement(double t_fix) const {
  return PlaceFixInInterval(
      static_cast<int>(epochs_.size()), [this](int i) { return epochs_[i].t; },
      t_fix + graph_.value(td_)[0]);
}

// After a solve: a fix whose t + td now falls in another interval of the window gets its factor
// there (graph/batch_steps.h ReplaceOffsetFixes); marginalized or rejected ones are forgotten.
void SlidingWindowSmoother::ReplaceOffsetFixes() {
  std::vector<OffsetFix> kept;
  for (OffsetFix& of : offset_fixes_) {
    if (!graph_.alive(of.factor)) continue;
    const FixPlacement w = OffsetPlacement(of.fix.t);
    if (graph_.factor(of.factor).states[0] != epochs_[w.k].pose) {
      const FactorId moved = builder_.AddFixWithOffset(
          &graph_, of.fix, epochs_[w.k].t, epochs_[w.k + 1].t, epochs_[w.k].pose,
          epochs_[w.k + 1].pose, td_, of.tag, "camera fix at t=" + std::to_string(of.fix.t));
      graph_.RemoveFactor(of.factor);
      if (provisional_fix_factor_ == of.factor) provisional_fix_factor_ = moved;
      if (last_fix_factor_ == of.factor) last_fix_factor_ = moved;
      of.factor = moved;
    }
    kept.push_back(of);
  }
  offset_fixes_.swap(kept);
}

// td at the newest id: a new state with td's value, every live factor on td made anew on it
// (its prior, the marginalization prior, the camera factors), the old state removed. The same
// information: only the ids change, so the store can release its front.
void SlidingWindowSmoother::RehomeTimeOffset() {
  const StateId td2 = graph_.AddState(StateKind::kTimeOffset, graph_.value(td_));
  const std::vector<FactorId> on_td = graph_.state(td_).factors;
  for (FactorId f : on_td) {
    const FactorGraph::Factor& old = graph_.factor(f);
    std::vector<StateId> states(old.states.begin(), old.states.end());
    std::replace(states.begin(), states.end(), td_, td2);
    FactorId made = -1;
    if (f == td_prior_) {
      made = td_prior_ = graph_.AddFactor(
          FactorKind::kTimeOffsetPrior,
          std::unique_ptr<ceres::CostFunction>(
              factors::TimeOffsetPriorFactor::Create(options_.batch.time_offset_sigma_s)),
          nullptr, states);
    } else if (f == prior_factor_) {
      solver::LinearPrior copy =
          static_cast<const solver::LinearPriorCostFunction*>(old.cost.get())->prior();
      made = prior_factor_ = graph_.AddFactor(
          FactorKind::kMarginalPrior,
          std::make_unique<solver::LinearPriorCostFunction>(std::move(copy)), nullptr, states);
    } else {
      for (OffsetFix& of : offset_fixes_) {
        if (of.factor != f) continue;
        made = builder_.AddFixWithOffset(&graph_, of.fix, graph_.state(states[0]).t,
                                         graph_.state(states[1]).t, states[0], states[1], td2,
                                         of.tag, "camera fix at t=" + std::to_string(of.fix.t));
        if (provisional_fix_factor_ == f) provisional_fix_factor_ = made;
        if (last_fix_factor_ == f) last_fix_factor_ = made;
        of.factor = made;
      }
      if (made < 0) throw std::logic_error("SlidingWindowSmoother: unknown factor on td");
    }
    graph_.RemoveFactor(f);
  }
  graph_.RemoveState(td_);
  td_ = td2;
}

}  // namespace ofsfuse::graph
