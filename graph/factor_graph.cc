#include "graph/factor_graph.h"

#include <algorithm>
#include <stdexcept>

namespace ofsfuse::graph {

int StateSize(StateKind kind) {
  switch (kind) {
    case StateKind::kPose:
    case StateKind::kTwist:
    case StateKind::kCameraCorrection:
      return 3;
    case StateKind::kTimeOffset:
    case StateKind::kBiasTurnLoss:
      return 1;
    case StateKind::kRig:
      return 4;
    case StateKind::kBiasAdditive:
    case StateKind::kBiasScale:
    case StateKind::kCountRemainder:
      return 2;
  }
  return 2;
}

solver::Chart StateChart(StateKind kind) {
  return kind == StateKind::kPose ? solver::Chart::kSe2 : solver::Chart::kEuclidean;
}

const char* ToString(StateKind kind) {
  switch (kind) {
    case StateKind::kPose:
      return "pose";
    case StateKind::kBiasAdditive:
      return "bias_additive";
    case StateKind::kBiasScale:
      return "bias_scale";
    case StateKind::kTimeOffset:
      return "time_offset";
    case StateKind::kBiasTurnLoss:
      return "bias_turn_loss";
    case StateKind::kTwist:
      return "twist";
    case StateKind::kCameraCorrection:
      return "camera_correction";
    case StateKind::kRig:
      return "rig";
    case StateKind::kCountRemainder:
      return "count_remainder";
  }
  return "?";
}

const char* ToString(FactorKind kind) {
  switch (kind) {
    case FactorKind::kOfs:
      return "ofs";
    case FactorKind::kOfsEpoch:
      return "ofs_epoch";
    case FactorKind::kCamera:
      return "camera";
    case FactorKind::kMotion:
      return "motion";
    case FactorKind::kPosePrior:
      return "pose_prior";
    case FactorKind::kBiasPrior:
      return "bias_prior";
    case FactorKind::kBiasRandomWalk:
      return "bias_rw";
    case FactorKind::kMarginalPrior:
      return "marginal_prior";
    case FactorKind::kTimeOffsetPrior:
      return "time_offset_prior";
    case FactorKind::kGap:
      return "gap";
    case FactorKind::kTwistPose:
      return "twist_pose";
    case FactorKind::kTwistRandomWalk:
      return "twist_rw";
    case FactorKind::kTwistPrior:
      return "twist_prior";
    case FactorKind::kCameraCorrectionPrior:
      return "camera_correction_prior";
    case FactorKind::kRigPrior:
      return "rig_prior";
    case FactorKind::kRemainderPrior:
      return "remainder_prior";
  }
  return "?";
}

void FactorGraph::Throw(const std::string& what) { throw std::logic_error("FactorGraph: " + what); }

StateId FactorGraph::AddState(StateKind kind, const double* x, double t, int sensor) {
  State& s = states_.emplace_back();
  s.kind = kind;
  std::copy(x, x + StateSize(kind), s.x.begin());
  s.t = t;
  s.sensor = sensor;
  ++live_states_;
  return next_state_id() - 1;
}

void FactorGraph::RemoveState(StateId id) {
  State& s = mutable_state(id);
  if (!s.alive) return;
  if (!s.factors.empty()) Throw("state " + std::to_string(id) + " removed with live factors");
  s.alive = false;
  --live_states_;
  ReleaseFront();
}

FactorId FactorGraph::AddFactor(FactorKind kind, std::unique_ptr<ceres::CostFunction> cost,
                                const ceres::LossFunction* loss, const StateId* states,
                                int n_states, int tag) {
  const FactorId id = next_factor_id();
  const auto& sizes = cost->parameter_block_sizes();
  if (static_cast<int>(sizes.size()) != n_states) {
    Throw("factor block count differs from its states");
  }
  for (int i = 0; i < n_states; ++i) {
    State& s = mutable_state(states[i]);
    if (!s.alive) Throw("factor on removed state " + std::to_string(states[i]));
    if (sizes[i] != StateSize(s.kind)) Throw("factor block size differs from its state's");
    if (adjacency_) s.factors.push_back(id);  // ids increase: the list stays sorted
  }
  Factor& f = factors_.emplace_back();
  f.kind = kind;
  f.cost = std::move(cost);
  f.loss = loss;
  f.states = StateList(states, n_states);
  f.tag = tag;
  ++live_factors_;
  return id;
}

void FactorGraph::RemoveFactor(FactorId id) {
  Factor& f = factors_[Index(id, first_factor_, factors_)];
  if (!f.alive) return;
  f.alive = false;
  --live_factors_;
  for (StateId s : f.states) {
    if (!adjacency_) break;
    auto& v = mutable_state(s).factors;
    const auto it = std::lower_bound(v.begin(), v.end(), id);
    if (it != v.end() && *it == id) v.erase(it);
  }
  ReleaseFront();
}

void FactorGraph::RestoreFactor(FactorId id) {
  Factor& f = factors_[Index(id, first_factor_, factors_)];
  if (f.alive) return;
  for (StateId s : f.states) {
    if (!state(s).alive) Throw("restoring a factor on a removed state");
  }
  f.alive = true;
  ++live_factors_;
  for (StateId s : f.states) {
    if (!adjacency_) break;
    auto& v = mutable_state(s).factors;
    v.insert(std::lower_bound(v.begin(), v.end(), id), id);
  }
}

void FactorGraph::ReleaseFront() {
  if (!adjacency_) return;  // the batch store keeps every factor (its statistics read gated ones)
  while (!factors_.empty() && !factors_.front().alive) {
    factors_.pop_front();
    ++first_factor_;
  }
  while (!states_.empty() && !states_.front().alive) {
    states_.pop_front();
    ++first_state_;
  }
}

std::vector<StateId> FactorGraph::LiveStates() const {
  std::vector<StateId> out;
  out.reserve(live_states_);
  for (size_t i = 0; i < states_.size(); ++i) {
    if (states_[i].alive) out.push_back(first_state_ + static_cast<int>(i));
  }
  return out;
}

std::vector<FactorId> FactorGraph::LiveFactors() const {
  std::vector<FactorId> out;
  out.reserve(live_factors_);
  for (size_t i = 0; i < factors_.size(); ++i) {
    if (factors_[i].alive) out.push_back(first_factor_ + static_cast<int>(i));
  }
  return out;
}

solver::Problem FactorGraph::ToProblem(const std::vector<StateId>& order,
                                       const std::vector<FactorId>& factors) {
  solver::Problem p;
  p.Reserve(order.size(), factors.size());
  block_of_.assign(states_.size(), -1);
  for (StateId id : order) {
    const size_t i = Index(id, first_state_, states_);
    State& s = states_[i];
    if (!s.alive) Throw("ToProblem: removed state " + std::to_string(id));
    if (block_of_[i] >= 0) Throw("ToProblem: state " + std::to_string(id) + " listed twice");
    block_of_[i] = p.AddBlock(s.x.data(), StateSize(s.kind), StateChart(s.kind));
  }
  std::vector<int> blocks;
  for (FactorId id : factors) {
    const Factor& f = factor(id);
    if (!f.alive) Throw("ToProblem: removed factor " + std::to_string(id));
    blocks.clear();
    for (StateId s : f.states) {
      const int b = block_of_[Index(s, first_state_, states_)];
      if (b < 0) Throw("ToProblem: factor " + std::to_string(id) + " reads a state not listed");
      blocks.push_back(b);
    }
    if (f.kind == FactorKind::kOfsEpoch) {  // the loss per reading (GroupedCostFunction)
      p.AddGroupedTerm(static_cast<const solver::GroupedCostFunction*>(f.cost.get()), f.loss,
                       blocks.data(), static_cast<int>(blocks.size()));
    } else {
      p.AddTerm(f.cost.get(), f.loss, blocks);
    }
  }
  return p;
}

}  // namespace ofsfuse::graph
