// The graph store the smoothers build on (batch and window, and through the batch the drift
// studies and the self-calibration): typed states with stable integer ids and explicit kinds, factors that name the ids
// they touch, adjacency for marginalization. Ids are handed out in increasing order and never
// reused; every loop the solvers run (blocks, terms, sums) goes by id, so a run repeats bit for
// bit on any allocator and any build. Values live in the store (a state's storage never moves).
// Removal only marks: a removed factor keeps its cost function (the smoothers still evaluate
// gated fixes for their statistics); with adjacency (the window), storage at the front is
// released once everything before it is removed (the window's steady state); without (the
// batch) nothing is released, so every id stays readable.
#pragma once

#include <ceres/cost_function.h>
#include <ceres/loss_function.h>

#include <algorithm>
#include <array>
#include <deque>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

#include "graph/solver/problem.h"

namespace ofsfuse::graph {

enum class StateKind {
  kPose,          // [x, y, yaw] of T_GB, SE(2) chart
  kBiasAdditive,  // b of one sensor at one bias node, counts/s (2)
  kBiasScale,     // s of one sensor at one bias node, dimensionless (2)
  kTimeOffset,    // td, the camera clock's offset: a fix stamped t was taken at t + td, s (1)
  kBiasTurnLoss,  // k of one sensor at one bias node: motion lost per rad/s of yaw rate, s/rad (1)
  kTwist,         // v = (vx, vy, wz) of T_GB, the constant body twist rate of one OFS interval,
                  // m/s and rad/s (3; graph/process_model_smoother.h, the EKF's model)
  kCameraCorrection,  // one camera frame's shared correction (dx, dy, dyaw), m, m, rad (3;
                      // several robots: factors/shared_camera_fix_factor.h)
  kRig,  // one sensor's rig parameters [px, py, beta, k]: position in B (m), mount angle (rad),
         // scale (m per count) (4; self-calibration: factors/rig_ofs_count_factor.h)
  kCountRemainder,    // one sensor's carried sub-count remainder after a reading, counts (2;
                      // count_noise quantised: factors/ofs_quantised_count_factor.h)
};
// The widest state (kRig): the store's inline value storage.
constexpr int kMaxStateSize = 4;
int StateSize(StateKind kind);
solver::Chart StateChart(StateKind kind);
const char* ToString(StateKind kind);

enum class FactorKind {
  kOfs,        // one sensor's counts over one epoch interval
  kCamera,     // one camera fix (at an epoch or interpolated)
  kMotion,     // constant-twist smoothness over three epochs
  kPosePrior,  // the first-pose prior
  kBiasPrior,  // zero-mean prior on a first bias node
  kBiasRandomWalk,
  kMarginalPrior,  // the window's marginalization prior
  kTimeOffsetPrior,  // zero-mean prior on the camera time offset
  kGap,            // weak relative pose across a time gap (factors/pose_gap_factor.h)
  // The EKF's process model (graph/process_model_smoother.h):
  kTwistPose,         // pose propagated by an interval's twist rate (factors/twist_pose_factor.h)
  kTwistRandomWalk,   // twist rate random walk between intervals
  kTwistPrior,        // zero-mean prior on the first twist rate
  kCameraCorrectionPrior,  // zero-mean prior on a frame's shared camera correction
  // The used readings of one epoch interval, up to three, in one factor
  // (factors/ofs_epoch_factor.h, a solver::GroupedCostFunction: the loss per reading; the
  // batch's). tag: the first reading's sensor; each reading's sensor from the cost function.
  kOfsEpoch,
  kRigPrior,  // a sensor's rig state against the rough rig (factors/rig_prior_factor.h)
  // The prior N(0, 1/12) of a carried remainder (count_noise quantised; the remainders'
  // readings are kOfs factors, factors/ofs_quantised_count_factor.h).
  kRemainderPrior,
};
const char* ToString(FactorKind kind);

using StateId = int;
using FactorId = int;

// The states of one factor: up to four inline (every factor of the model), more on the heap
// (the window's marginalization prior). No allocation per factor on the 1-hour log.
class StateList {
 public:
  StateList() = default;
  StateList(const StateId* ids, int n) {
    n_ = n;
    if (n > kInline) heap_.reset(new StateId[n]);
    std::copy(ids, ids + n, n <= kInline ? inline_.data() : heap_.get());
  }
  StateList(const StateList& o) : StateList(o.begin(), o.n_) {}
  StateList(StateList&&) noexcept = default;
  StateList& operator=(const StateList& o) {
    if (this != &o) *this = StateList(o);
    return *this;
  }
  StateList& operator=(StateList&&) noexcept = default;
  const StateId* begin() const { return n_ <= kInline ? inline_.data() : heap_.get(); }
  const StateId* end() const { return begin() + n_; }
  size_t size() const { return static_cast<size_t>(n_); }
  StateId operator[](size_t i) const { return begin()[i]; }

 private:
  static constexpr int kInline = 4;
  std::array<StateId, kInline> inline_{};
  std::unique_ptr<StateId[]> heap_;  // a pointer, not a vector: 16 B less per factor
  int n_ = 0;
};

class FactorGraph {
 public:
  // adjacency: keep each state's list of factors (FactorsOf, what marginalization needs). The
  // batch smoother, which never marginalizes, turns it off.
  explicit FactorGraph(bool adjacency = true) : adjacency_(adjacency) {}

  struct State {
    StateKind kind = StateKind::kPose;
    std::array<double, kMaxStateSize> x{};  // the first StateSize(kind) used
    double t = 0.0;   // epoch time (poses) or node time (biases), s
    int sensor = -1;  // biases and rig states: the sensor's index in the rig
    bool alive = true;
    std::vector<FactorId> factors;  // live factors touching it, increasing (with adjacency)
  };
  struct Factor {
    FactorKind kind = FactorKind::kOfs;
    std::unique_ptr<ceres::CostFunction> cost;
    const ceres::LossFunction* loss = nullptr;  // not owned; null: squared loss
    StateList states;                           // in the cost function's parameter order
    int tag = -1;  // the caller's reference: camera factors, the fix's index; OFS, the sensor
    bool alive = true;
  };

  StateId AddState(StateKind kind, const double* x, double t = 0.0, int sensor = -1);
  // Its live factors must have been removed first (std::logic_error otherwise).
  void RemoveState(StateId id);
  FactorId AddFactor(FactorKind kind, std::unique_ptr<ceres::CostFunction> cost,
                     const ceres::LossFunction* loss, const StateId* states, int n_states,
                     int tag = -1);
  FactorId AddFactor(FactorKind kind, std::unique_ptr<ceres::CostFunction> cost,
                     const ceres::LossFunction* loss, std::initializer_list<StateId> states,
                     int tag = -1) {
    return AddFactor(kind, std::move(cost), loss, states.begin(), static_cast<int>(states.size()),
                     tag);
  }
  FactorId AddFactor(FactorKind kind, std::unique_ptr<ceres::CostFunction> cost,
                     const ceres::LossFunction* loss, const std::vector<StateId>& states,
                     int tag = -1) {
    return AddFactor(kind, std::move(cost), loss, states.data(), static_cast<int>(states.size()),
                     tag);
  }
  void RemoveFactor(FactorId id);
  // A removed factor back in (the camera gate re-admitting a fix).
  void RestoreFactor(FactorId id);

  const State& state(StateId id) const { return states_[Index(id, first_state_, states_)]; }
  double* value(StateId id) { return states_[Index(id, first_state_, states_)].x.data(); }
  const double* value(StateId id) const { return state(id).x.data(); }
  const Factor& factor(FactorId id) const { return factors_[Index(id, first_factor_, factors_)]; }
  bool alive(FactorId id) const { return factor(id).alive; }

  // Live ids in increasing order.
  std::vector<StateId> LiveStates() const;
  std::vector<FactorId> LiveFactors() const;
  int num_live_states() const { return live_states_; }
  int num_live_factors() const { return live_factors_; }
  StateId next_state_id() const { return first_state_ + static_cast<int>(states_.size()); }
  FactorId next_factor_id() const { return first_factor_ + static_cast<int>(factors_.size()); }

  // The solver's view: `order` lists the states to solve, in elimination order; the factors
  // given (live, each touching only states in `order`) become the terms in the order given.
  // Values are shared with the store (the solver writes the solution into it).
  solver::Problem ToProblem(const std::vector<StateId>& order,
                            const std::vector<FactorId>& factors);

 private:
  template <class Deque>
  static size_t Index(int id, int first, const Deque& d) {
    const long i = static_cast<long>(id) - first;
    if (i < 0 || i >= static_cast<long>(d.size())) Throw("id " + std::to_string(id) + " unknown");
    return static_cast<size_t>(i);
  }
  [[noreturn]] static void Throw(const std::string& what);
  State& mutable_state(StateId id) { return states_[Index(id, first_state_, states_)]; }
  void ReleaseFront();

  bool adjacency_ = true;
  std::deque<State> states_;
  std::deque<Factor> factors_;
  StateId first_state_ = 0;
  FactorId first_factor_ = 0;
  int live_states_ = 0, live_factors_ = 0;
  std::vector<int> block_of_;  // ToProblem scratch: state index -> block, -1
};

}  // namespace ofsfuse::graph
