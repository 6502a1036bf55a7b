#include "graph/graph_builder.h"

#include <ceres/loss_function.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "core/error.h"
#include "factors/bias_prior_factor.h"
#include "factors/bias_random_walk_factor.h"
#include "factors/camera_pose_factor.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/motion_smoothness_factor.h"
#include "factors/ofs_count_factor.h"
#include "factors/ofs_quantised_count_factor.h"
#include "factors/pose_gap_factor.h"
#include "factors/pose_prior_factor.h"
#include "factors/rig_ofs_count_factor.h"
#include "factors/sqrt_information.h"
#include "factors/time_offset_camera_pose_factor.h"
#include "factors/time_offset_prior_factor.h"

namespace ofsfuse::graph {

double CountSigma(const BatchSmootherOptions& o, const Rig& rig) {
  return o.count_sigma > 0.0 ? o.count_sigma : rig.count_sigma;
}

int64_t BiasNodeIndex(double t, double t_first, double bias_dt_s) {
  if (bias_dt_s <= 0.0) return 0;
  const double j = std::floor((t - t_first) / bias_dt_s + 1e-9);
  // Beyond 2^62 slots (t / bias_dt_s absurd): the last slot; the options' validation keeps it far.
  return j <= 0.0 ? 0 : j >= 4.6e18 ? int64_t{1} << 62 : static_cast<int64_t>(j);
}

double BiasNodeTime(int64_t j, double t_first, double bias_dt_s) {
  return t_first + (bias_dt_s > 0.0 ? j * bias_dt_s : 0.0);
}

PosePrior FirstPosePrior(const BatchSmootherOptions& o, const Eigen::Vector3d& guess) {
  PosePrior p;
  if (o.initial_pose_GB) {
    p.mean = *o.initial_pose_GB;
    p.sigma << o.initial_pose_sigma_xy, o.initial_pose_sigma_xy, o.initial_pose_sigma_yaw;
  } else {
    p.mean = guess;
    p.sigma << o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw;
  }
  return p;
}

Eigen::Vector3d IntervalVelocity(const SE2d& a, const SE2d& b, double dt) {
  return a.Between(b).Log() / dt;
}

Eigen::Vector3d EpochVelocity(const Eigen::Vector3d* before, const Eigen::Vector3d* after) {
  if (before != nullptr && after != nullptr) return 0.5 * (*before + *after);
  if (before != nullptr) return *before;
  if (after != nullptr) return *after;
  return Eigen::Vector3d::Zero();
}

BiasSample BiasSampleOf(const FactorGraph& g, const BiasNodeIds& node, int i, double t) {
  BiasSample s;
  s.t = t;
  s.sensor = i;
  if (!node.b.empty()) {
    s.has_additive = true;
    s.b = Eigen::Map<const Eigen::Vector2d>(g.value(node.b[i]));
  }
  if (!node.s.empty()) {
    s.has_scale = true;
    s.s = Eigen::Map<const Eigen::Vector2d>(g.value(node.s[i]));
  }
  return s;
}

GraphBuilder::GraphBuilder(const Rig& rig, const BatchSmootherOptions& options,
                           const std::string& who)
    : rig_(rig), o_(options), rules_(ReadingRulesOf(options)) {
  count_sigma_ = CountSigma(o_, rig_);
  if (!(count_sigma_ > 0.0) || !std::isfinite(count_sigma_)) {
    throw InputError(who + " option count_sigma (rig noise.count_sigma) must be positive, got " +
                     std::to_string(count_sigma_));
  }
  ofs_loss_ = MakeLoss(o_.ofs_loss, o_.ofs_loss_scale);
  // The white part of a reading's noise: all of it (white), or what the quantiser leaves.
  const double sigma = quantised() ? o_.count_sigma_white : count_sigma_;
  if (quantised() && (!(sigma > 0.0) || !std::isfinite(sigma))) {
    throw InputError(who + " option count_sigma_white must be positive, got " +
                     std::to_string(sigma));
  }
  auto table = std::make_shared<factors::OfsModelTable>();
  for (const OfsSensor& sensor : rig_.sensors) {
    const Eigen::Matrix<double, 2, 3> C = factors::OfsCountFactor::CountsPerTwist(sensor);
    for (ReadingUse use : {ReadingUse::kUsed, ReadingUse::kLowSqualDownweighted}) {
      table->push_back(factors::OfsCountModel{
          C, Eigen::Matrix2d::Identity() / (sigma * SigmaFactor(use, rules_))});
    }
  }
  ofs_table_ = table;
  for (size_t i = 0; i < rig_.sensors.size(); ++i) {
    auto& m = ofs_models_.emplace_back();
    for (int u = 0; u < 2; ++u) m[u] = {ofs_table_, &(*ofs_table_)[2 * i + u]};  // aliasing
  }
  camera_loss_ = MakeLoss(o_.camera_loss, o_.camera_loss_scale);
}

bool GraphBuilder::Admit(const OfsReading& r, int i, double dt, const int* squal_level,
                         ReadingTally* tally, ReadingUse* use) const {
  *use = ClassifyReading(r, rules_, rig_.sensors[i], rig_.limits, dt,
                         squal_level != nullptr ? squal_level[i] : -1);
  switch (*use) {
    case ReadingUse::kEmpty:
      ++tally->empty;
      return false;
    case ReadingUse::kAcrossGap:
      ++tally->across_gap;
      return false;
    case ReadingUse::kOutOfRange:
      ++tally->out_of_range;
      return false;
    case ReadingUse::kSaturated:
      ++tally->saturated;
      return false;
    case ReadingUse::kLowSqualDropped:
      ++tally->squal;
      return false;
    case ReadingUse::kLowSqualDownweighted:
      ++tally->squal;
      break;
    case ReadingUse::kUsed:
      break;
  }
  ++tally->used;
  return true;
}

void GraphBuilder::AppendBias(const BiasNodeIds* node, int i, StateId* states, int* n) {
  if (node == nullptr) return;
  if (!node->b.empty()) states[(*n)++] = node->b[i];
  if (!node->s.empty()) states[(*n)++] = node->s[i];
  if (!node->k.empty()) states[(*n)++] = node->k[i];
}

StateId GraphBuilder::AddRemainder(FactorGraph* g, int i, double t) const {
  const double zero[2] = {0.0, 0.0};
  const StateId u = g->AddState(StateKind::kCountRemainder, zero, t, i);
  g->AddFactor(FactorKind::kRemainderPrior,
               std::unique_ptr<ceres::CostFunction>(
                   factors::BiasPriorFactor::Create(factors::kRemainderSigma, 2)),
               nullptr, {u}, i);
  return u;
}

void GraphBuilder::AddReadings(FactorGraph* g, const OfsEpoch& e, double dt, StateId a, StateId b,
                               const BiasNodeIds* node, ReadingTally* tally,
                               RemainderChain* chain, const int* squal_level) const {
  const int n_sensors = static_cast<int>(e.readings.size());
  if (quantised()) {
    if (chain == nullptr) throw std::logic_error("GraphBuilder: count_noise quantised, no chain");
    chain->last.resize(n_sensors, -1);
  }
  const double t_a = g->state(a).t, t_b = g->state(b).t;
  for (int i = 0; i < n_sensors; ++i) {
    const OfsReading& r = e.readings[i];
    ReadingUse use;
    if (!Admit(r, i, dt, squal_level, tally, &use)) {
      if (quantised()) chain->last[i] = -1;  // the chain ends: the next remainder is unknown
      continue;
    }
    StateId states[7] = {a, b, -1, -1, -1, -1, -1};
    int n = 2;
    AppendBias(node, i, states, &n);
    const auto& model = ofs_models_[i][use == ReadingUse::kUsed ? 0 : 1];
    if (quantised()) {
      if (chain->last[i] < 0) {
        chain->last[i] = AddRemainder(g, i, t_a);
        chain->created.push_back({chain->last[i], true});
      }
      const StateId u_b = AddRemainder(g, i, t_b);
      chain->created.push_back({u_b, false});
      states[n++] = chain->last[i];
      states[n++] = u_b;
      chain->last[i] = u_b;
      g->AddFactor(FactorKind::kOfs,
                   std::make_unique<factors::OfsQuantisedCountCostFunction>(
                       o_.bias_model, model, Eigen::Vector2d(r.dx, r.dy), dt),
                   ofs_loss_.get(), states, n, i);
      continue;
    }
    g->AddFactor(FactorKind::kOfs,
                 std::unique_ptr<ceres::CostFunction>(factors::OfsCountFactor::Create(
                     o_.bias_model, model, Eigen::Vector2d(r.dx, r.dy), dt)),
                 ofs_loss_.get(), states, n, i);
  }
}

void GraphBuilder::AddEpochReadings(FactorGraph* g, const OfsEpoch& e, double dt, StateId a,
                                    StateId b, const BiasNodeIds* node, ReadingTally* tally,
                                    RemainderChain* chain, const int* squal_level) const {
  if (quantised()) {
    AddReadings(g, e, dt, a, b, node, tally, chain, squal_level);
    return;
  }
  constexpr int kMax = factors::OfsEpochCost::kMaxReadings;
  factors::OfsEpochCost::Reading used[kMax];
  StateId states[2 + 3 * kMax] = {a, b};
  int n_used = 0, n_states = 2;
  auto flush = [&] {
    if (n_used == 0) return;
    g->AddFactor(FactorKind::kOfsEpoch,
                 std::unique_ptr<ceres::CostFunction>(factors::CreateOfsEpochFactor(
                     o_.bias_model, ofs_table_, used, n_used, dt)),
                 ofs_loss_.get(), states, n_states, used[0].sensor);
    n_used = 0;
    n_states = 2;
  };
  for (int i = 0; i < static_cast<int>(e.readings.size()); ++i) {
    const OfsReading& r = e.readings[i];
    ReadingUse use;
    if (!Admit(r, i, dt, squal_level, tally, &use)) continue;
    used[n_used++] = {i, 2 * i + (use == ReadingUse::kUsed ? 0 : 1), Eigen::Vector2d(r.dx, r.dy)};
    AppendBias(node, i, states, &n_states);
    if (n_used == kMax) flush();
  }
  flush();
}

void GraphBuilder::AddRigReadings(FactorGraph* g, const OfsEpoch& e, double dt, StateId a,
                                  StateId b, const BiasNodeIds* node,
                                  const std::vector<StateId>& rig, ReadingTally* tally,
                                  const int* squal_level) const {
  if (quantised()) {
    throw InputError("self-calibration: option count_noise quantised is not supported (the rig "
                     "count factors have no remainder states; use white)");
  }
  for (int i = 0; i < static_cast<int>(e.readings.size()); ++i) {
    const OfsReading& r = e.readings[i];
    ReadingUse use;
    if (!Admit(r, i, dt, squal_level, tally, &use)) continue;
    StateId states[6] = {a, b, -1, -1, -1, -1};
    int n = 2;
    AppendBias(node, i, states, &n);
    states[n++] = rig[i];
    g->AddFactor(FactorKind::kOfs,
                 std::unique_ptr<ceres::CostFunction>(factors::RigOfsCountFactor::Create(
                     o_.bias_model, Eigen::Vector2d(r.dx, r.dy), rig_.sensors[i].handedness, dt,
                     ofs_models_[i][use == ReadingUse::kUsed ? 0 : 1]->sqrt_info)),
                 ofs_loss_.get(), states, n, i);
  }
}

FactorId GraphBuilder::AddMotion(FactorGraph* g, StateId a, StateId b, StateId c, double dt_ab,
                                 double dt_bc, int used_ab, int used_bc) const {
  if (!(o_.motion_sigma_xy > 0.0) || IsGap(dt_ab) || IsGap(dt_bc)) return -1;
  const bool sparse = std::min(used_ab, used_bc) < 2;
  return g->AddFactor(FactorKind::kMotion,
                      std::unique_ptr<ceres::CostFunction>(factors::MotionSmoothnessFactor::Create(
                          dt_ab, dt_bc, sparse ? o_.motion_sigma_sparse_xy : o_.motion_sigma_xy,
                          sparse ? o_.motion_sigma_sparse_yaw : o_.motion_sigma_yaw)),
                      nullptr, {a, b, c});
}

FactorId GraphBuilder::AddGap(FactorGraph* g, StateId a, StateId b) const {
  return g->AddFactor(FactorKind::kGap,
                      std::unique_ptr<ceres::CostFunction>(
                          factors::PoseGapFactor::Create(o_.gap_sigma_xy, o_.gap_sigma_yaw)),
                      nullptr, {a, b});
}

FactorId GraphBuilder::AddPosePrior(FactorGraph* g, StateId pose, const PosePrior& prior) const {
  return g->AddFactor(FactorKind::kPosePrior,
                      std::unique_ptr<ceres::CostFunction>(factors::PosePriorFactor::Create(
                          prior.mean, factors::SqrtInformationFromSigmas<3>(prior.sigma))),
                      nullptr, {pose});
}

double ReadingDistance(const OfsReading& r, const OfsSensor& sensor, const ReadingRules& rules,
                       const PlausibilityLimits& limits, double dt, int squal_level) {
  if (!IsUsed(ClassifyReading(r, rules, sensor, limits, dt, squal_level))) return 0.0;
  return std::hypot(r.dx, r.dy) * sensor.scale_m_per_count;
}

double ScaleRandomWalkVariance(const BatchSmootherOptions& o, double dt, double travelled_m) {
  const double q_t = o.bias_rw_sigma_scale, q_d = o.bias_rw_sigma_scale_per_m;
  return q_t * q_t * dt + q_d * q_d * travelled_m;
}

BiasNodeIds GraphBuilder::AddBiasNode(FactorGraph* g, double t, const BiasNodeIds* prev,
                                      double rw_dt_s,
                                      const std::vector<double>* travelled_m) const {
  BiasNodeIds node;
  const int n = static_cast<int>(rig_.sensors.size());
  const double rw_dt = rw_dt_s > 0.0 ? rw_dt_s : o_.bias_dt_s > 0.0 ? o_.bias_dt_s : 1.0;
  auto chain = [&](StateKind kind, const std::vector<StateId>* from, double prior_sigma,
                   double rw_sigma_t, std::vector<StateId>* out) {
    for (int i = 0; i < n; ++i) {
      // The factor's sigma per sqrt(rw_dt), the distance term folded in (scale only).
      const double rw_sigma =
          kind == StateKind::kBiasScale
              ? std::sqrt(ScaleRandomWalkVariance(o_, rw_dt, travelled_m ? (*travelled_m)[i] : 0.0) /
                          rw_dt)
              : rw_sigma_t;
      const double zero[2] = {0.0, 0.0};
      const int size = StateSize(kind);
      const StateId id = g->AddState(kind, from ? g->value((*from)[i]) : zero, t, i);
      out->push_back(id);
      if (from == nullptr) {
        g->AddFactor(FactorKind::kBiasPrior,
                     std::unique_ptr<ceres::CostFunction>(
                         factors::BiasPriorFactor::Create(prior_sigma, size)),
                     nullptr, {id}, i);
      } else {
        g->AddFactor(FactorKind::kBiasRandomWalk,
                     std::unique_ptr<ceres::CostFunction>(
                         factors::BiasRandomWalkFactor::Create(rw_sigma, rw_dt, size)),
                     nullptr, {(*from)[i], id}, i);
      }
    }
  };
  // Per sensor: all additive states of the node, then all scale states, then the turn losses.
  if (HasAdditive(o_.bias_model)) {
    chain(StateKind::kBiasAdditive, prev ? &prev->b : nullptr, o_.bias_prior_sigma_additive,
          o_.bias_rw_sigma_additive, &node.b);
  }
  if (HasScale(o_.bias_model)) {
    chain(StateKind::kBiasScale, prev ? &prev->s : nullptr, o_.bias_prior_sigma_scale,
          o_.bias_rw_sigma_scale, &node.s);
  }
  if (HasTurnLoss(o_.bias_model)) {
    chain(StateKind::kBiasTurnLoss, prev ? &prev->k : nullptr, o_.bias_prior_sigma_turn_loss,
          o_.bias_rw_sigma_turn_loss, &node.k);
  }
  return node;
}

namespace {

Eigen::Matrix3d FixSqrtInformation(const Rig& rig, const CameraFix& fix,
                                   const std::string& fix_name) {
  try {
    return factors::SqrtInformation<3>(CameraFixCovariance(rig, fix));
  } catch (const std::invalid_argument&) {
    throw InputError(fix_name + ": covariance not positive definite");
  }
}

}  // namespace

FactorId GraphBuilder::AddFixWithOffset(FactorGraph* g, const CameraFix& fix, double t_a,
                                        double t_b, StateId a, StateId b, StateId td, int tag,
                                        const std::string& fix_name) const {
  const Eigen::Matrix3d sqrt_info = FixSqrtInformation(rig_, fix, fix_name);
  const Eigen::Vector3d z(fix.T_GB.x(), fix.T_GB.y(), fix.T_GB.yaw());
  return g->AddFactor(FactorKind::kCamera,
                      std::unique_ptr<ceres::CostFunction>(
                          factors::TimeOffsetCameraPoseFactor::Create(z, fix.t - t_a, t_b - t_a,
                                                                      sqrt_info)),
                      camera_loss_.get(), {a, b, td}, tag);
}

StateId GraphBuilder::AddTimeOffset(FactorGraph* g) const {
  const double zero = 0.0;
  const StateId td = g->AddState(StateKind::kTimeOffset, &zero);
  g->AddFactor(FactorKind::kTimeOffsetPrior,
               std::unique_ptr<ceres::CostFunction>(
                   factors::TimeOffsetPriorFactor::Create(o_.time_offset_sigma_s)),
               nullptr, {td});
  return td;
}

FactorId GraphBuilder::AddFix(FactorGraph* g, const CameraFix& fix, const FixPlacement& where,
                              StateId a, StateId b, int tag, const std::string& fix_name) const {
  const Eigen::Matrix3d sqrt_info = FixSqrtInformation(rig_, fix, fix_name);
  const Eigen::Vector3d z(fix.T_GB.x(), fix.T_GB.y(), fix.T_GB.yaw());
  if (!where.interpolated) {
    return g->AddFactor(
        FactorKind::kCamera,
        std::unique_ptr<ceres::CostFunction>(factors::CameraPoseFactor::Create(z, sqrt_info)),
        camera_loss_.get(), {a}, tag);
  }
  return g->AddFactor(FactorKind::kCamera,
                      std::unique_ptr<ceres::CostFunction>(
                          factors::InterpolatedCameraPoseFactor::Create(z, where.s, sqrt_info)),
                      camera_loss_.get(), {a, b}, tag);
}

}  // namespace ofsfuse::graph
