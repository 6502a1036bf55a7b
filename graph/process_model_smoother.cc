#include "graph/process_model_smoother.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <memory>
#include <string>

#include "core/error.h"
#include "core/reading_use.h"
#include "core/se2.h"
#include "core/twist_propagation.h"
#include "factors/bias_prior_factor.h"
#include "factors/bias_random_walk_factor.h"
#include "factors/camera_pose_factor.h"
#include "factors/sqrt_information.h"
#include "factors/twist_count_factor.h"
#include "factors/twist_pose_factor.h"
#include "factors/twist_prior_factor.h"
#include "factors/twist_random_walk_factor.h"
#include "graph/factor_graph.h"
#include "graph/solver/sparse_lm.h"

namespace ofsfuse::graph {
namespace {

// The states of one output epoch.
struct EpochStates {
  StateId pose = -1, twist = -1;
  std::vector<StateId> b, s;  // per sensor; -1 when the model has no such field
};

// Builds the graph (states in elimination order: per epoch the twist, the biases, the fix poses
// inside its interval, its pose), the factors of baseline/ekf.h's model.
class Builder {
 public:
  Builder(const Rig& rig, const OfsLog& ofs, const std::vector<CameraFix>& fixes,
          const baseline::EkfOptions& o)
      : rig_(rig), ofs_(ofs), fixes_(fixes), o_(o), g_(/*adjacency=*/false) {
    for (const OfsSensor& s : rig.sensors) {
      Eigen::Matrix<double, 2, 3> C;
      for (int j = 0; j < 3; ++j) C.col(j) = PredictCounts<double>(s, Eigen::Vector3d::Unit(j));
      C_.push_back(C);
    }
    Eigen::MatrixXd A(2 * C_.size(), 3);
    for (size_t i = 0; i < C_.size(); ++i) A.middleRows<2>(2 * i) = C_[i];
    pinv_all_ = A.completeOrthogonalDecomposition().pseudoInverse();
    count_sigma_ = o.count_sigma > 0.0 ? o.count_sigma : rig.count_sigma;
    rules_.drop_saturated = o.drop_saturated;
    rules_.squal_min = o.min_squal;
    rules_.squal_drop = true;
    rules_.squal_relative = o.squal_relative;
    rules_.squal_level_readings = o.squal_level_readings;
    squal_levels_ = SqualLevels(ofs_.epochs, rig.sensors.size(), rules_);
  }

  void Build(int e0, ProcessModelSummary* sum);
  FactorGraph& graph() { return g_; }
  const std::vector<EpochStates>& epochs() const { return ep_; }
  const std::vector<StateId>& order() const { return order_; }

 private:
  StateId NewState(StateKind kind, const double* x, double t, int sensor = -1) {
    const StateId id = g_.AddState(kind, x, t, sensor);
    order_.push_back(id);
    return id;
  }
  Eigen::Matrix3d FixSqrtInfo(const CameraFix& f) const {
    if (f.has_cov) return factors::SqrtInformation<3>(f.cov);
    return factors::SqrtInformationFromSigmas<3>(
        Eigen::Vector3d(rig_.camera_sigma_x, rig_.camera_sigma_y, rig_.camera_sigma_yaw));
  }
  void AddCamera(const CameraFix& f, StateId pose, ProcessModelSummary* sum) {
    g_.AddFactor(FactorKind::kCamera,
                 std::unique_ptr<ceres::CostFunction>(factors::CameraPoseFactor::Create(
                     Eigen::Vector3d(f.T_GB.x(), f.T_GB.y(), f.T_GB.yaw()), FixSqrtInfo(f))),
                 nullptr, {pose});
    ++sum->fixes_used;
  }
  // Twist and bias states of epoch k, their priors (first) or random walks, its count factors;
  // returns the least-squares twist of its counts (the initial value) in *v0.
  void AddTwistAndCounts(int k, bool first, EpochStates* es, ProcessModelSummary* sum);
  // The pose chain from (prev, t_prev) through the fixes in (t_prev, t_k] to pose_k.
  void AddPoseChain(int k, StateId prev, double t_prev, EpochStates* es, ProcessModelSummary* sum);

  const Rig& rig_;
  const OfsLog& ofs_;
  const std::vector<CameraFix>& fixes_;
  const baseline::EkfOptions& o_;
  FactorGraph g_;
  std::vector<Eigen::Matrix<double, 2, 3>> C_;
  Eigen::MatrixXd pinv_all_;
  double count_sigma_ = 0.5;
  ReadingRules rules_;
  std::vector<int> squal_levels_;  // the relative SQUAL rule's levels (core/reading_use.h)
  std::vector<EpochStates> ep_;
  std::vector<StateId> order_;
  size_t next_fix_ = 1;
};

void Builder::AddTwistAndCounts(int k, bool first, EpochStates* es, ProcessModelSummary* sum) {
  const int n = static_cast<int>(rig_.sensors.size());
  const double dt = ofs_.epochs[k].t - ofs_.epochs[k - (k > 0 ? 1 : 0)].t;
  // Readings of the epoch (the EKF's rules) and the least-squares twist of all sensors'
  // counts (the initial value; biases 0; the previous twist when a sensor is missing).
  std::vector<int> used;
  Eigen::VectorXd z(2 * n);
  for (int i = 0; i < n && k > 0; ++i) {
    const OfsReading& r = ofs_.epochs[k].readings[i];
    const ReadingUse use = ClassifyReading(r, rules_, rig_.sensors[i], rig_.limits, dt,
                                           SqualLevelAt(squal_levels_, k, i, n));
    if (!IsUsed(use)) continue;
    used.push_back(i);
    z.segment<2>(2 * i) << r.dx, r.dy;
  }
  Eigen::Vector3d v0 =
      first ? Eigen::Vector3d::Zero() : Eigen::Vector3d(g_.value(ep_.back().twist));
  if (static_cast<int>(used.size()) == n && dt > 0.0) v0 = pinv_all_ * z / dt;
  es->twist = NewState(StateKind::kTwist, v0.data(), ofs_.epochs[k].t);
  const double zero[3] = {0.0, 0.0, 0.0};
  const bool additive = HasAdditive(o_.bias_model), scale = HasScale(o_.bias_model);
  es->b.assign(n, -1);
  es->s.assign(n, -1);
  for (int i = 0; i < n; ++i) {
    auto field = [&](StateKind kind, double sigma0, double rw, const std::vector<StateId>& prev,
                     StateId* id) {
      if (!first && rw <= 0.0) {
        *id = prev[i];  // a constant bias: one state
        return;
      }
      *id = NewState(kind, first ? zero : g_.value(prev[i]), ofs_.epochs[k].t, i);
      if (first) {
        g_.AddFactor(FactorKind::kBiasPrior,
                     std::unique_ptr<ceres::CostFunction>(factors::BiasPriorFactor::Create(sigma0)),
                     nullptr, {*id});
      } else {
        g_.AddFactor(
            FactorKind::kBiasRandomWalk,
            std::unique_ptr<ceres::CostFunction>(factors::BiasRandomWalkFactor::Create(rw, dt)),
            nullptr, {prev[i], *id});
      }
    };
    if (additive) {
      field(StateKind::kBiasAdditive, o_.bias_additive_sigma0, o_.bias_additive_rw,
            first ? es->b : ep_.back().b, &es->b[i]);
    }
    if (scale) {
      field(StateKind::kBiasScale, o_.bias_scale_sigma0, o_.bias_scale_rw,
            first ? es->s : ep_.back().s, &es->s[i]);
    }
  }
  if (first) {
    g_.AddFactor(FactorKind::kTwistPrior,
                 std::make_unique<factors::TwistPriorFactor>(o_.initial_twist_sigma_xy,
                                                             o_.initial_twist_sigma_yaw),
                 nullptr, {es->twist});
  } else {
    g_.AddFactor(FactorKind::kTwistRandomWalk,
                 std::make_unique<factors::TwistRandomWalkFactor>(o_.twist_rate_sigma_xy,
                                                                  o_.twist_rate_sigma_yaw, dt),
                 nullptr, {ep_.back().twist, es->twist});
  }
  for (int i : used) {
    std::vector<StateId> ids = {es->twist};
    if (additive) ids.push_back(es->b[i]);
    if (scale) ids.push_back(es->s[i]);
    g_.AddFactor(FactorKind::kOfs,
                 std::make_unique<factors::TwistCountFactor>(
                     o_.bias_model, C_[i], Eigen::Vector2d(z.segment<2>(2 * i)), dt, count_sigma_),
                 nullptr, ids, i);
    ++sum->readings_used;
  }
}

void Builder::AddPoseChain(int k, StateId prev, double t_prev, EpochStates* es,
                           ProcessModelSummary* sum) {
  const double t_k = ofs_.epochs[k].t;
  const Eigen::Vector3d v(g_.value(es->twist));
  auto link = [&](StateId a, StateId b, double tau) {
    g_.AddFactor(
        FactorKind::kTwistPose,
        std::make_unique<factors::TwistPoseFactor>(tau, o_.pose_sigma_xy, o_.pose_sigma_yaw),
        nullptr, {a, es->twist, b});
  };
  auto propagated = [&](StateId from, double tau) {
    return PropagatePose(Eigen::Vector3d(g_.value(from)), v, tau).pose;
  };
  for (; next_fix_ < fixes_.size() && fixes_[next_fix_].t <= t_k; ++next_fix_) {
    const CameraFix& f = fixes_[next_fix_];
    const double tau = f.t - t_prev;
    if (tau <= 0.0) {  // at the previous pose's time
      AddCamera(f, prev, sum);
      continue;
    }
    if (f.t == t_k) break;  // on the epoch: goes onto pose_k below
    const Eigen::Vector3d x = propagated(prev, tau);
    const StateId cur = NewState(StateKind::kPose, x.data(), f.t);
    link(prev, cur, tau);
    AddCamera(f, cur, sum);
    prev = cur;
    t_prev = f.t;
  }
  const double tau = t_k - t_prev;
  if (tau > 0.0) {
    const Eigen::Vector3d x = propagated(prev, tau);
    es->pose = NewState(StateKind::kPose, x.data(), t_k);
    link(prev, es->pose, tau);
  } else {
    es->pose = prev;
  }
  for (; next_fix_ < fixes_.size() && fixes_[next_fix_].t <= t_k; ++next_fix_) {
    AddCamera(fixes_[next_fix_], es->pose, sum);
  }
}

void Builder::Build(int e0, ProcessModelSummary* sum) {
  const int K = static_cast<int>(ofs_.epochs.size());
  const CameraFix& f0 = fixes_[0];
  // The interval ending at e0 holds the first fix: its counts (when e0 > 0) give its twist.
  for (int k = e0; k < K; ++k) {
    if (k > e0 && ofs_.epochs[k].t - ofs_.epochs[k - 1].t > rig_.limits.max_gap_s) {
      throw InputError("process-model smoother: the OFS interval ending at t=" +
                       std::to_string(ofs_.epochs[k].t) +
                       " is a time gap (longer than limits.max_gap_s); not modelled");
    }
    EpochStates es;
    AddTwistAndCounts(k, k == e0, &es, sum);
    StateId prev;
    double t_prev;
    if (k == e0) {
      const double x0[3] = {f0.T_GB.x(), f0.T_GB.y(), f0.T_GB.yaw()};
      prev = NewState(StateKind::kPose, x0, f0.t);
      AddCamera(f0, prev, sum);
      t_prev = f0.t;
    } else {
      prev = ep_.back().pose;
      t_prev = ofs_.epochs[k - 1].t;
    }
    AddPoseChain(k, prev, t_prev, &es, sum);
    ep_.push_back(std::move(es));
  }
}

void CheckInputs(const Rig& rig, const OfsLog& ofs, const baseline::EkfOptions& o) {
  const int n = static_cast<int>(rig.sensors.size());
  if (n == 0) throw InputError("process-model smoother: the rig has no sensors");
  if (ofs.num_sensors != n) {
    throw InputError("process-model smoother: the OFS log has " + std::to_string(ofs.num_sensors) +
                     " sensors, the rig " + std::to_string(n));
  }
  if (ofs.epochs.empty()) throw InputError("process-model smoother: the OFS log has no epochs");
  for (const OfsEpoch& e : ofs.epochs) {
    if (static_cast<int>(e.readings.size()) != n) {
      throw InputError("process-model smoother: an OFS epoch at t=" + std::to_string(e.t) +
                       " does not have one reading per sensor");
    }
  }
  if (o.bias_model == BiasModel::kLostCount) {
    throw InputError("process-model smoother: bias_model lostcount is not the EKF's model");
  }
  auto pos = [](double v, const char* name) {
    if (!(v > 0.0) || !std::isfinite(v)) {
      throw InputError(std::string("process-model smoother: option ") + name +
                       " must be finite and > 0");
    }
  };
  pos(o.twist_rate_sigma_xy, "twist_rate_sigma_xy");
  pos(o.twist_rate_sigma_yaw, "twist_rate_sigma_yaw");
  pos(o.initial_twist_sigma_xy, "initial_twist_sigma_xy");
  pos(o.initial_twist_sigma_yaw, "initial_twist_sigma_yaw");
  pos(o.bias_additive_sigma0, "bias_additive_sigma0");
  pos(o.bias_scale_sigma0, "bias_scale_sigma0");
  pos(o.pose_sigma_xy, "pose_sigma_xy");
  pos(o.pose_sigma_yaw, "pose_sigma_yaw");
  pos(o.bias_output_dt, "bias_output_dt");
  if (!(o.count_sigma > 0.0) && !(rig.count_sigma > 0.0)) {
    throw InputError("process-model smoother: count_sigma must be > 0");
  }
}

BiasSample MakeBias(const FactorGraph& g, const EpochStates& es, int i, double t,
                    const std::vector<Eigen::MatrixXd>* cov, const std::vector<int>& block_of) {
  BiasSample b;
  b.t = t;
  b.sensor = i;
  b.has_sd = cov != nullptr;
  auto sd = [&](StateId id, int a) {
    return cov ? std::sqrt(std::max(0.0, (*cov)[block_of[id]](a, a))) : 0.0;
  };
  if (es.b[i] >= 0) {
    b.has_additive = true;
    b.b = Eigen::Vector2d(g.value(es.b[i])[0], g.value(es.b[i])[1]);
    b.sd(0) = sd(es.b[i], 0);
    b.sd(1) = sd(es.b[i], 1);
  }
  if (es.s[i] >= 0) {
    b.has_scale = true;
    b.s = Eigen::Vector2d(g.value(es.s[i])[0], g.value(es.s[i])[1]);
    b.sd(2) = sd(es.s[i], 0);
    b.sd(3) = sd(es.s[i], 1);
  }
  return b;
}

}  // namespace

ProcessModelResult RunProcessModelSmoother(const Rig& rig, const OfsLog& ofs,
                                           const std::vector<CameraFix>& fixes_in,
                                           const baseline::EkfOptions& options, bool covariance) {
  CheckInputs(rig, ofs, options);
  const std::vector<OfsEpoch>& epochs = ofs.epochs;
  const int K = static_cast<int>(epochs.size());
  std::vector<CameraFix> fixes;
  for (const CameraFix& f : fixes_in) {
    if (f.t >= epochs.front().t && f.t <= epochs.back().t) fixes.push_back(f);
  }
  std::stable_sort(fixes.begin(), fixes.end(),
                   [](const CameraFix& a, const CameraFix& b) { return a.t < b.t; });
  if (fixes.empty()) {
    throw InputError("process-model smoother: no camera fix within the OFS log's time span");
  }
  int e0 = 0;
  while (e0 < K && epochs[e0].t < fixes[0].t) ++e0;

  ProcessModelResult result;
  ProcessModelSummary& sum = result.summary;
  Builder builder(rig, ofs, fixes, options);
  builder.Build(e0, &sum);
  FactorGraph& g = builder.graph();
  sum.epochs_out = K - e0;
  sum.states = g.num_live_states();
  sum.factors = g.num_live_factors();

  solver::Problem problem = g.ToProblem(builder.order(), g.LiveFactors());
  solver::SparseLm lm(problem);
  solver::SparseLmOptions lo;
  lo.function_tolerance = 1e-12;
  lo.parameter_tolerance = 1e-12;
  lo.check_rank = false;
  const solver::SparseLmSummary ls = lm.Solve(lo);
  sum.iterations = ls.iterations;
  sum.final_cost = ls.final_cost;
  sum.converged = ls.converged;
  if (!ls.usable) throw InputError("process-model smoother: the solve failed: " + ls.message);

  std::vector<Eigen::MatrixXd> cov;
  if (covariance) sum.covariance_ok = lm.Marginals(&cov, /*relinearize=*/false);
  const bool have_cov = covariance && sum.covariance_ok;
  std::vector<int> block_of(g.next_state_id(), -1);
  for (size_t b = 0; b < builder.order().size(); ++b) block_of[builder.order()[b]] = b;

  Trajectory& out = result.smoothed;
  out.has_cov = have_cov;
  out.has_vel = true;
  double next_bias_t = epochs[std::min(e0, K - 1)].t;
  for (int k = e0; k < K; ++k) {
    const EpochStates& es = builder.epochs()[k - e0];
    TrajectoryPoint p;
    p.t = epochs[k].t;
    const double* x = g.value(es.pose);
    p.T_GB = SE2d(x[0], x[1], x[2]);
    if (have_cov) p.cov = cov[block_of[es.pose]];
    p.vel_B = Eigen::Vector3d(g.value(es.twist));
    out.points.push_back(p);
    if (HasAdditive(options.bias_model) || HasScale(options.bias_model)) {
      if (epochs[k].t >= next_bias_t || k == K - 1) {
        for (int i = 0; i < static_cast<int>(rig.sensors.size()); ++i) {
          result.bias.push_back(
              MakeBias(g, es, i, epochs[k].t, have_cov ? &cov : nullptr, block_of));
        }
        while (next_bias_t <= epochs[k].t) next_bias_t += options.bias_output_dt;
      }
    }
  }
  return result;
}

}  // namespace ofsfuse::graph
