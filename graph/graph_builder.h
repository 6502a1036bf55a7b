// The one builder of the smoothers' graphs (batch and window): every rule of the
// model lives here once -- which reading becomes a count factor and with which sigma, which
// bias node a reading uses, where a fix falls between epochs, the first-pose prior, the bias
// priors and random walks, the motion factor, the velocity an epoch reports. The batch smoother
// builds the whole log with it; the window appends epochs and fixes to its store with it.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "core/reading_use.h"
#include "core/rig.h"
#include "core/se2.h"
#include "core/types.h"
#include "factors/ofs_count_factor.h"
#include "factors/ofs_epoch_factor.h"
#include "graph/factor_graph.h"
#include "graph/smoother_options.h"

namespace ofsfuse::graph {

// A fix this close to an epoch is on it (clock resolution of the logs).
constexpr double kSnapTolS = 1e-9;

// Count noise sigma per axis per reading: the options' when positive, else the rig's.
double CountSigma(const BatchSmootherOptions& o, const Rig& rig);

// Index of the bias node a reading ending at t uses: zero-order hold, the node at or before t
// (node j starts at t_first + j bias_dt_s; the small epsilon keeps an epoch that lands on a node
// time on that node). bias_dt_s <= 0: one node, 0.
// 64 bits: a 1e6 s log with bias_dt_s 1e-6 has 1e12 node slots. Nodes exist only where an
// epoch reads them (no chain of empty nodes across a time gap: memory bounded by the data).
int64_t BiasNodeIndex(double t, double t_first, double bias_dt_s);
// Time of node j.
double BiasNodeTime(int64_t j, double t_first, double bias_dt_s);

// Where a fix at t falls among n epochs with increasing times time_at(0..n-1), t inside
// [time_at(0) - kSnapTolS, time_at(n-1) + kSnapTolS]: on epoch k (within kSnapTolS of it, or
// n == 1), or interpolated at fraction s of the interval [k, k+1].
struct FixPlacement {
  int k = 0;
  bool interpolated = false;
  double s = 0.0;
};
template <class TimeAt>
FixPlacement PlaceFix(int n, const TimeAt& time_at, double t) {
  FixPlacement p;
  if (n <= 1) return p;
  int lo = 0, hi = n;  // first epoch with time > t
  while (lo < hi) {
    const int mid = (lo + hi) / 2;
    if (time_at(mid) > t) {
      hi = mid;
    } else {
      lo = mid + 1;
    }
  }
  const int k = std::clamp(lo - 1, 0, n - 2);
  const double t0 = time_at(k), t1 = time_at(k + 1);
  if (std::abs(t - t0) <= kSnapTolS) {
    p.k = k;
  } else if (std::abs(t - t1) <= kSnapTolS) {
    p.k = k + 1;
  } else {
    p.k = k;
    p.interpolated = true;
    p.s = std::clamp((t - t0) / (t1 - t0), 0.0, 1.0);
  }
  return p;
}

// The interval [k, k+1] a fix at t falls in, for a factor that needs one (the camera time
// offset's: its placement moves with td): PlaceFix, an on-epoch placement turned into the
// interval it starts (s = 0) or, at the last epoch, ends (s = 1). n >= 2.
template <class TimeAt>
FixPlacement PlaceFixInInterval(int n, const TimeAt& time_at, double t) {
  FixPlacement p = PlaceFix(n, time_at, t);
  if (!p.interpolated) {
    p.interpolated = true;
    p.s = p.k + 1 < n ? 0.0 : 1.0;
    if (p.k + 1 >= n) p.k = n - 2;
  }
  return p;
}

// The first-pose prior: with options.initial_pose_GB that pose and its tight sigmas; without,
// `guess` (the start the estimator aligned) with the weak sigmas.
struct PosePrior {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Vector3d sigma = Eigen::Vector3d::Ones();
};
PosePrior FirstPosePrior(const BatchSmootherOptions& o, const Eigen::Vector3d& guess);

// The distance a reading of `sensor` over dt says it moved, m, when ClassifyReading uses it;
// else 0.
double ReadingDistance(const OfsReading& r, const OfsSensor& sensor, const ReadingRules& rules,
                       const PlausibilityLimits& limits, double dt, int squal_level = -1);
// Variance of the scale error's random walk over dt seconds in which the sensor travelled
// travelled_m metres: bias_rw_sigma_scale^2 dt + bias_rw_sigma_scale_per_m^2 travelled_m (lost
// counts happen in motion). The bias nodes' random walk and the propagator's growth.
double ScaleRandomWalkVariance(const BatchSmootherOptions& o, double dt, double travelled_m);

// Body twist per second of the constant-twist interval between two poses dt apart.
Eigen::Vector3d IntervalVelocity(const SE2d& a, const SE2d& b, double dt);
// The body velocity an epoch reports: the mean of the two intervals it joins, the one there is
// at the ends of the log (null: no interval on that side; zero when neither).
Eigen::Vector3d EpochVelocity(const Eigen::Vector3d* before, const Eigen::Vector3d* after);

// Bias states of one node: per sensor, additive and/or scale, and the turn loss (kLostCount);
// empty when the model has none.
struct BiasNodeIds {
  std::vector<StateId> b, s, k;
};

// The bias sample (bias.csv row, no sd) of sensor i at a node of time t.
BiasSample BiasSampleOf(const FactorGraph& g, const BiasNodeIds& node, int i, double t);

// What happened to the readings given to AddReadings.
struct ReadingTally {
  int used = 0, empty = 0, squal = 0, saturated = 0;
  int across_gap = 0;    // interval longer than rig.limits.max_gap_s
  int out_of_range = 0;  // beyond the sensor's max_count or rig.limits.max_speed_m_s
};

// count_noise quantised: per sensor, the state of the chip's remainder after its last used
// reading (-1: no chain, the next reading's remainder before is a new state; a dropped reading
// ends the chain), and the remainder states AddReadings created, with the epoch each belongs to
// (the caller's elimination order and, in the window, its marginalization).
struct RemainderChain {
  std::vector<StateId> last;  // per sensor; sized by AddReadings
  struct Created {
    StateId id;
    bool at_start;  // at the interval's first pose (a chain's first remainder), else its last
  };
  std::vector<Created> created;  // appended; the caller clears it
};

class GraphBuilder {
 public:
  // Throws InputError for a count sigma (options or rig) that is not positive; `who` starts
  // the message.
  GraphBuilder(const Rig& rig, const BatchSmootherOptions& options, const std::string& who);

  const BatchSmootherOptions& options() const { return o_; }
  const Rig& rig() const { return rig_; }
  const ReadingRules& rules() const { return rules_; }
  double count_sigma() const { return count_sigma_; }
  const ceres::LossFunction* ofs_loss() const { return ofs_loss_.get(); }
  const ceres::LossFunction* camera_loss() const { return camera_loss_.get(); }

  // Count factors of epoch e's readings over the interval (t_a, t_a + dt] between poses a and
  // b, with the bias states of `node` (null for BiasModel::kNone). count_noise quantised: the
  // factors of factors/ofs_quantised_count_factor.h on `chain`'s remainders (a new remainder
  // state per used reading, with its prior; chain required: std::logic_error without); white:
  // factors/ofs_count_factor.h, chain unused. squal_level: per sensor, its SQUAL level at e
  // (core/reading_use.h SqualLevelTracker, the relative SQUAL rule); null: unknown.
  void AddReadings(FactorGraph* g, const OfsEpoch& e, double dt, StateId a, StateId b,
                   const BiasNodeIds* node, ReadingTally* tally,
                   RemainderChain* chain = nullptr, const int* squal_level = nullptr) const;
  bool quantised() const { return o_.count_noise == CountNoise::kQuantised; }
  // The same readings (same rules, same tally) as epoch factors (factors/ofs_epoch_factor.h):
  // one FactorKind::kOfsEpoch factor for up to three used readings, the robust loss applied per
  // reading by the solvers. The same problem, summed in the same order, as AddReadings' factors
  // (the batch's: a third of the factors on the 1-hour log). count_noise quantised: AddReadings
  // with `chain` (one factor per reading: each has remainder states of its own).
  void AddEpochReadings(FactorGraph* g, const OfsEpoch& e, double dt, StateId a, StateId b,
                        const BiasNodeIds* node, ReadingTally* tally,
                        RemainderChain* chain = nullptr, const int* squal_level = nullptr) const;
  // Self-calibration (calib/self_calibration.h): the same readings (same rules, tally, sigma
  // and loss as AddReadings) as count factors that also read their sensor's rig state rig[i]
  // (StateKind::kRig; factors/rig_ofs_count_factor.h, the handedness of rig()'s sensor i).
  void AddRigReadings(FactorGraph* g, const OfsEpoch& e, double dt, StateId a, StateId b,
                      const BiasNodeIds* node, const std::vector<StateId>& rig,
                      ReadingTally* tally, const int* squal_level = nullptr) const;
  // The constant-twist factor over poses a, b, c (dt_ab, dt_bc); -1 when disabled or when
  // either interval is a time gap (longer than the rig's limits.max_gap_s: AddGap instead).
  // used_ab, used_bc: the sensor readings used on each interval (ReadingTally::used of its
  // epoch): below two on either, the sparse sigmas (BatchSmootherOptions::motion_sigma_sparse_*).
  FactorId AddMotion(FactorGraph* g, StateId a, StateId b, StateId c, double dt_ab, double dt_bc,
                     int used_ab, int used_bc) const;
  // Whether an interval of dt is a time gap.
  bool IsGap(double dt) const { return dt > rig_.limits.max_gap_s; }
  // The weak "somewhere near" factor between the poses either side of a gap
  // (factors/pose_gap_factor.h; options gap_sigma_xy, gap_sigma_yaw).
  FactorId AddGap(FactorGraph* g, StateId a, StateId b) const;
  FactorId AddPosePrior(FactorGraph* g, StateId pose, const PosePrior& prior) const;
  // Node at time t: the first one (prev null) starts at zero with the zero-mean priors; a next
  // one starts at prev's values (the random walk's mean) tied to it by the random walks.
  // rw_dt_s: time since prev for its random walk (<= 0: bias_dt_s, or 1 s for one node); a node
  // after empty slots (a time gap) is tied to prev over the whole span, which is what the chain
  // of empty nodes would marginalize to. travelled_m: per sensor, the distance its used
  // readings moved over that span (the scale random walk per distance,
  // ScaleRandomWalkVariance); null: none.
  BiasNodeIds AddBiasNode(FactorGraph* g, double t, const BiasNodeIds* prev, double rw_dt_s = 0.0,
                          const std::vector<double>* travelled_m = nullptr) const;
  // The distance reading r of sensor i over dt moved, m, when the graph uses it; else 0 (what
  // travelled_m sums).
  double ReadingDistance(const OfsReading& r, int i, double dt, int squal_level = -1) const {
    return graph::ReadingDistance(r, rig_.sensors[i], rules_, rig_.limits, dt, squal_level);
  }
  // Camera factor of `fix` on pose a (placement on an epoch) or between a and b (interpolated).
  // tag: the caller's reference. Throws InputError naming `fix_name` when its covariance is not
  // positive definite.
  FactorId AddFix(FactorGraph* g, const CameraFix& fix, const FixPlacement& where, StateId a,
                  StateId b, int tag, const std::string& fix_name) const;
  // Camera factor of `fix` at t_fix + td on the interval between poses a (time t_a) and b
  // (t_b), td the time-offset state (factors/time_offset_camera_pose_factor.h).
  FactorId AddFixWithOffset(FactorGraph* g, const CameraFix& fix, double t_a, double t_b,
                            StateId a, StateId b, StateId td, int tag,
                            const std::string& fix_name) const;
  // The camera time offset td (value 0) with its zero-mean prior (options.time_offset_sigma_s).
  StateId AddTimeOffset(FactorGraph* g) const;

 private:
  const Rig& rig_;
  BatchSmootherOptions o_;
  ReadingRules rules_;
  double count_sigma_ = 0.5;
  std::unique_ptr<ceres::LossFunction> ofs_loss_, camera_loss_;
  // Per sensor, C and S of its count factors: [0] kUsed, [1] kLowSqualDownweighted (one
  // shared object per sensor and sigma instead of a copy in every reading's cost function).
  // count_noise quantised: S is that of the white part, count_sigma_white.
  std::vector<std::array<std::shared_ptr<const factors::OfsCountModel>, 2>> ofs_models_;
  // The same models in one table (entry 2 i + u), what the epoch factors index; ofs_models_
  // point into it.
  std::shared_ptr<const factors::OfsModelTable> ofs_table_;
  // count_noise quantised: a remainder state of sensor i at time t with its prior N(0, 1/12).
  StateId AddRemainder(FactorGraph* g, int i, double t) const;
  // ClassifyReading of sensor i's reading, counted in the tally; whether it is used.
  bool Admit(const OfsReading& r, int i, double dt, const int* squal_level, ReadingTally* tally,
             ReadingUse* use) const;
  // The states of sensor i's reading's bias (appended to *states).
  static void AppendBias(const BiasNodeIds* node, int i, StateId* states, int* n);
};

}  // namespace ofsfuse::graph
