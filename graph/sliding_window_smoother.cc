#include "graph/sliding_window_smoother.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <stdexcept>

#include <ceres/ceres.h>
#include <Eigen/Dense>

#include "core/error.h"
#include "factors/bias_prior_factor.h"
#include "factors/bias_random_walk_factor.h"
#include "factors/camera_pose_factor.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/motion_smoothness_factor.h"
#include "factors/ofs_count_factor.h"
#include "factors/pose_prior_factor.h"
#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"
#include "graph/marginal_covariance.h"

namespace ofsfuse::graph {

namespace {

enum FactorType { kOfs, kCamera, kMotion, kPosePrior, kBiasPrior, kBiasRw, kMargPrior };

// A fix this close to an epoch is on it (the batch smoother's snap tolerance).
constexpr double kSnapTolS = 1e-9;

std::unique_ptr<ceres::LossFunction> MakeLoss(LossType type, double scale) {
  switch (type) {
    case LossType::kNone: return nullptr;
    case LossType::kHuber: return std::make_unique<ceres::HuberLoss>(scale);
    case LossType::kCauchy: return std::make_unique<ceres::CauchyLoss>(scale);
  }
  return nullptr;
}

void CheckPositive(double v, const char* name) {
  if (!(v > 0.0) || !std::isfinite(v)) {
    throw InputError(std::string("online smoother option ") + name + " must be positive, got " +
                     std::to_string(v));
  }
}

Eigen::Matrix3d FixCovariance(const Rig& rig, const CameraFix& f) {
  if (f.has_cov) return f.cov;
  return Eigen::Vector3d(rig.camera_sigma_x * rig.camera_sigma_x,
                         rig.camera_sigma_y * rig.camera_sigma_y,
                         rig.camera_sigma_yaw * rig.camera_sigma_yaw)
      .asDiagonal();
}

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

}  // namespace

struct SlidingWindowSmoother::Epoch {
  double t = 0.0;
  std::array<double, 3> pose{};
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  bool has_cov = false;
  Eigen::Vector3d vel_B = Eigen::Vector3d::Zero();  // published: the interval ending here
  SE2d T() const { return SE2d::FromArray(pose.data()); }
};

struct SlidingWindowSmoother::BiasNode {
  // Per sensor; sized once, so the parameter-block pointers stay valid.
  std::vector<std::array<double, 2>> b, s;
};

struct SlidingWindowSmoother::Factor {
  std::unique_ptr<ceres::CostFunction> cost;
  const ceres::LossFunction* loss = nullptr;
  std::vector<double*> blocks;
  int type = kOfs;
  bool alive = true;
};

SlidingWindowSmoother::SlidingWindowSmoother(const Rig& rig, SlidingWindowOptions options)
    : rig_(rig), options_(std::move(options)) {
  const BatchSmootherOptions& o = options_.batch;
  if (rig_.sensors.empty()) throw InputError("rig has no sensors");
  CheckPositive(options_.window_s, "window_s");
  CheckPositive(o.bias_rw_sigma_additive, "bias_rw_sigma_additive");
  CheckPositive(o.bias_rw_sigma_scale, "bias_rw_sigma_scale");
  CheckPositive(o.bias_prior_sigma_additive, "bias_prior_sigma_additive");
  CheckPositive(o.bias_prior_sigma_scale, "bias_prior_sigma_scale");
  CheckPositive(o.squal_sigma_factor, "squal_sigma_factor");
  CheckPositive(o.prior_sigma_xy, "prior_sigma_xy");
  CheckPositive(o.prior_sigma_yaw, "prior_sigma_yaw");
  CheckPositive(o.initial_pose_sigma_xy, "initial_pose_sigma_xy");
  CheckPositive(o.initial_pose_sigma_yaw, "initial_pose_sigma_yaw");
  if (options_.max_iterations_per_solve < 0 || o.max_iterations < 0) {
    throw InputError("online smoother: iteration caps must be >= 0");
  }
  if (o.num_threads < 1) throw InputError("online smoother option num_threads must be >= 1");
  if ((o.motion_sigma_xy > 0.0) != (o.motion_sigma_yaw > 0.0)) {
    throw InputError("online smoother options motion_sigma_xy and motion_sigma_yaw: both > 0 or "
                     "both <= 0");
  }
  count_sigma_ = o.count_sigma > 0.0 ? o.count_sigma : rig_.count_sigma;
  CheckPositive(count_sigma_, "count_sigma (rig noise.count_sigma)");
  for (const OfsSensor& s : rig_.sensors) {
    Eigen::Matrix<double, 2, 3> C;
    for (int j = 0; j < 3; ++j) C.col(j) = PredictCounts<double>(s, Eigen::Vector3d::Unit(j));
    C_.push_back(C);
  }
  ofs_loss_ = MakeLoss(o.ofs_loss, o.ofs_loss_scale);
  camera_loss_ = MakeLoss(o.camera_loss, o.camera_loss_scale);
  aligned_ = o.initial_pose_GB.has_value();
}

SlidingWindowSmoother::~SlidingWindowSmoother() = default;

int SlidingWindowSmoother::NodeIndex(double t) const {
  const double dt = options_.batch.bias_dt_s;
  if (dt <= 0.0) return 0;
  // Zero-order hold, as the batch smoother: the node at or before t.
  return std::max(0, static_cast<int>(std::floor((t - t_first_) / dt + 1e-9)));
}

void SlidingWindowSmoother::AddFactor(std::unique_ptr<ceres::CostFunction> cost,
                                      const ceres::LossFunction* loss,
                                      std::vector<double*> blocks, int type) {
  auto f = std::make_unique<Factor>();
  f->cost = std::move(cost);
  f->loss = loss;
  f->blocks = std::move(blocks);
  f->type = type;
  for (double* b : f->blocks) adjacency_[b].push_back(f.get());
  if (type == kMargPrior) prior_factor_ = f.get();
  if (type == kPosePrior) pose_prior_factor_ = f.get();
  factors_.push_back(std::move(f));
}

void SlidingWindowSmoother::KillFactor(Factor* f) {
  if (!f->alive) return;
  f->alive = false;
  for (double* b : f->blocks) {
    auto it = adjacency_.find(b);
    if (it == adjacency_.end()) continue;
    auto& v = it->second;
    v.erase(std::remove(v.begin(), v.end(), f), v.end());
  }
  if (f == prior_factor_) prior_factor_ = nullptr;
  if (f == pose_prior_factor_) pose_prior_factor_ = nullptr;
}

SlidingWindowSmoother::BiasNode& SlidingWindowSmoother::NodeFor(double t) {
  const BatchSmootherOptions& o = options_.batch;
  const bool use_b = HasAdditive(o.bias_model), use_s = HasScale(o.bias_model);
  const int n = static_cast<int>(rig_.sensors.size());
  const int j = NodeIndex(t);
  auto make = [&](const BiasNode* from) {
    BiasNode node;
    node.b.assign(use_b ? n : 0, {0.0, 0.0});
    node.s.assign(use_s ? n : 0, {0.0, 0.0});
    if (from != nullptr) {
      node.b = from->b;
      node.s = from->s;
    }
    return node;
  };
  if (nodes_.empty()) {
    // Only for the first epoch: node 0 with the zero-mean priors of the batch smoother.
    BiasNode& node = nodes_[j] = make(nullptr);
    for (int i = 0; i < n; ++i) {
      if (use_b) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasPriorFactor::Create(o.bias_prior_sigma_additive)),
                  nullptr, {node.b[i].data()}, kBiasPrior);
      }
      if (use_s) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasPriorFactor::Create(o.bias_prior_sigma_scale)),
                  nullptr, {node.s[i].data()}, kBiasPrior);
      }
    }
    return node;
  }
  const double rw_dt = o.bias_dt_s > 0.0 ? o.bias_dt_s : 1.0;
  while (nodes_.rbegin()->first < j) {
    const int last = nodes_.rbegin()->first;
    BiasNode& prev = nodes_.rbegin()->second;
    BiasNode& next = nodes_[last + 1] = make(&prev);  // the random walk's mean: carry forward
    for (int i = 0; i < n; ++i) {
      if (use_b) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasRandomWalkFactor::Create(o.bias_rw_sigma_additive, rw_dt)),
                  nullptr, {prev.b[i].data(), next.b[i].data()}, kBiasRw);
      }
      if (use_s) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasRandomWalkFactor::Create(o.bias_rw_sigma_scale, rw_dt)),
                  nullptr, {prev.s[i].data(), next.s[i].data()}, kBiasRw);
      }
    }
  }
  return nodes_.rbegin()->second;
}

// Least-squares twist of epoch e's usable readings with the bias removed:
//   z_i - b_i dt = diag(1 + s_i) C_i xi + n_i   =>   xi = N^-1 sum A_i^T W_i (z_i - b_i dt),
//   N = sum A_i^T W_i A_i, Q = N^-1 (its covariance). Fewer than two readings: the previous body
// velocity, with the motion factor's random-walk density as its uncertainty.
Eigen::Vector3d SlidingWindowSmoother::PropagationTwist(const OfsEpoch& e, double dt,
                                                        Eigen::Matrix3d* Q) const {
  const BatchSmootherOptions& o = options_.batch;
  static const BiasNode kNoBias;
  const BiasNode& node = nodes_.empty() ? kNoBias : nodes_.rbegin()->second;
  Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  int used = 0;
  for (size_t i = 0; i < e.readings.size(); ++i) {
    const OfsReading& r = e.readings[i];
    if (!r.valid) continue;
    if (o.drop_saturated && (r.dx <= -128.0 || r.dx >= 127.0 || r.dy <= -128.0 || r.dy >= 127.0)) {
      continue;
    }
    double w = 1.0 / (count_sigma_ * count_sigma_);
    if (o.squal_min > 0 && r.squal >= 0 && r.squal < o.squal_min) {
      if (o.squal_action == SqualAction::kDrop) continue;
      w /= o.squal_sigma_factor * o.squal_sigma_factor;
    }
    Eigen::Matrix<double, 2, 3> A = C_[i];
    Eigen::Vector2d z(r.dx, r.dy);
    if (!node.s.empty()) {
      A.row(0) *= 1.0 + node.s[i][0];
      A.row(1) *= 1.0 + node.s[i][1];
    }
    if (!node.b.empty()) z -= Eigen::Vector2d(node.b[i][0], node.b[i][1]) * dt;
    N += w * A.transpose() * A;
    v += w * A.transpose() * z;
    ++used;
  }
  if (used >= 2) {
    const Eigen::LDLT<Eigen::Matrix3d> ldlt(N);
    if (ldlt.info() == Eigen::Success && ldlt.isPositive() && ldlt.vectorD().minCoeff() > 1e-12) {
      *Q = ldlt.solve(Eigen::Matrix3d::Identity());
      return ldlt.solve(v);
    }
  }
  const double q_xy = o.motion_sigma_xy > 0.0 ? o.motion_sigma_xy : 1.0;
  const double q_yaw = o.motion_sigma_yaw > 0.0 ? o.motion_sigma_yaw : 2.0;
  // Velocity random walk over dt: displacement variance q^2 dt^3 / 3.
  *Q = Eigen::Vector3d(q_xy * q_xy, q_xy * q_xy, q_yaw * q_yaw).asDiagonal() * (dt * dt * dt / 3);
  return last_vel_ * dt;
}

TrajectoryPoint SlidingWindowSmoother::AddEpoch(const OfsEpoch& e) {
  const BatchSmootherOptions& o = options_.batch;
  const int n_sensors = static_cast<int>(rig_.sensors.size());
  if (finished_) throw std::logic_error("SlidingWindowSmoother::AddEpoch after Finish");
  if (static_cast<int>(e.readings.size()) != n_sensors) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) + " has " +
                     std::to_string(e.readings.size()) + " sensors, the rig " +
                     std::to_string(n_sensors));
  }
  if (!std::isfinite(e.t) || (!epochs_.empty() && !(e.t > epochs_.back().t))) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) +
                     " is not after the previous epoch (time jump backwards)");
  }
  ++stats_.epochs;
  if (epochs_.empty()) {
    t_first_ = last_solve_t_ = e.t;
    Epoch& first = epochs_.emplace_back();
    first.t = e.t;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    Eigen::Vector3d sigma(o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw);
    if (o.initial_pose_GB) {
      mean = *o.initial_pose_GB;
      sigma << o.initial_pose_sigma_xy, o.initial_pose_sigma_xy, o.initial_pose_sigma_yaw;
    }
    SE2d(mean(0), mean(1), mean(2)).ToArray(first.pose.data());
    first.cov = sigma.cwiseAbs2().asDiagonal();
    first.has_cov = true;
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::PosePriorFactor::Create(
                  mean, factors::SqrtInformationFromSigmas<3>(sigma))),
              nullptr, {first.pose.data()}, kPosePrior);
    if (o.bias_model != BiasModel::kNone) NodeFor(e.t);
    // The first row's counts cover an unknown interval: ignored, as in the batch smoother.
  } else {
    const Epoch& prev = epochs_.back();
    const double dt = e.t - prev.t;
    BiasNode* node = o.bias_model != BiasModel::kNone ? &NodeFor(e.t) : nullptr;
    Eigen::Matrix3d Q;
    const Eigen::Vector3d xi = PropagationTwist(e, dt, &Q);
    const SE2d T_prev = prev.T();
    const SE2d step = SE2d::Exp(xi);
    // Covariance of additive (x, y, yaw) errors in G through T_k = T_k-1 Exp(xi):
    //   F = d x_k / d x_k-1 = [I  J R t_rel; 0 1],  G = d x_k / d xi ~ blockdiag(R V(theta), 1)
    const Eigen::Vector2d t_rel_G = T_prev.rotation() * step.translation();
    Eigen::Matrix3d F = Eigen::Matrix3d::Identity();
    F(0, 2) = -t_rel_G.y();
    F(1, 2) = t_rel_G.x();
    Eigen::Matrix3d G = Eigen::Matrix3d::Identity();
    G.topLeftCorner<2, 2>() = T_prev.rotation() * LeftJacobianSE2(xi(2));
    Epoch& cur = epochs_.emplace_back();
    cur.t = e.t;
    (T_prev * step).ToArray(cur.pose.data());
    cur.cov = F * prev.cov * F.transpose() + G * Q * G.transpose();
    cur.has_cov = true;
    cur.vel_B = xi / dt;
    last_vel_ = cur.vel_B;
    const Epoch& p = epochs_[epochs_.size() - 2];

    const Eigen::Matrix2d sqrt_info_nominal = Eigen::Matrix2d::Identity() / count_sigma_;
    for (int i = 0; i < n_sensors; ++i) {
      const OfsReading& r = e.readings[i];
      if (!r.valid) {
        ++stats_.readings_empty;
        continue;
      }
      if (o.drop_saturated &&
          (r.dx <= -128.0 || r.dx >= 127.0 || r.dy <= -128.0 || r.dy >= 127.0)) {
        ++stats_.readings_saturated;
        continue;
      }
      Eigen::Matrix2d sqrt_info = sqrt_info_nominal;
      if (o.squal_min > 0 && r.squal >= 0 && r.squal < o.squal_min) {
        ++stats_.readings_squal;
        if (o.squal_action == SqualAction::kDrop) continue;
        sqrt_info /= o.squal_sigma_factor;
      }
      ++stats_.readings_used;
      std::vector<double*> blocks{const_cast<double*>(p.pose.data()), cur.pose.data()};
      if (node != nullptr && !node->b.empty()) blocks.push_back(node->b[i].data());
      if (node != nullptr && !node->s.empty()) blocks.push_back(node->s[i].data());
      AddFactor(std::unique_ptr<ceres::CostFunction>(factors::OfsCountFactor::Create(
                    o.bias_model, rig_.sensors[i], Eigen::Vector2d(r.dx, r.dy), dt, sqrt_info)),
                ofs_loss_.get(), std::move(blocks), kOfs);
    }
    if (o.motion_sigma_xy > 0.0 && epochs_.size() >= 3) {
      Epoch& a = epochs_[epochs_.size() - 3];
      Epoch& b = epochs_[epochs_.size() - 2];
      AddFactor(std::unique_ptr<ceres::CostFunction>(factors::MotionSmoothnessFactor::Create(
                    b.t - a.t, cur.t - b.t, o.motion_sigma_xy, o.motion_sigma_yaw)),
                nullptr, {a.pose.data(), b.pose.data(), cur.pose.data()}, kMotion);
    }
  }
  // Fixes that were waiting for the OFS stream to reach them.
  if (!pending_fixes_.empty()) {
    std::vector<CameraFix> waiting;
    waiting.swap(pending_fixes_);
    stats_.fixes_pending = 0;
    for (const CameraFix& f : waiting) AddFix(f);
  }
  return Newest();
}

bool SlidingWindowSmoother::InsertFix(const CameraFix& fix) {
  const int n = static_cast<int>(epochs_.size());
  if (fix.t < epochs_.front().t - kSnapTolS) return false;
  Eigen::Matrix3d sqrt_info;
  try {
    sqrt_info = factors::SqrtInformation<3>(FixCovariance(rig_, fix));
  } catch (const std::invalid_argument&) {
    throw InputError("camera fix at t=" + std::to_string(fix.t) +
                     ": covariance not positive definite");
  }
  const Eigen::Vector3d z(fix.T_GB.x(), fix.T_GB.y(), fix.T_GB.yaw());
  // Interval [t_k, t_k+1] containing fix.t.
  int k = 0;
  {
    int lo = 0, hi = n;  // first epoch with t > fix.t
    while (lo < hi) {
      const int mid = (lo + hi) / 2;
      if (epochs_[mid].t > fix.t) {
        hi = mid;
      } else {
        lo = mid + 1;
      }
    }
    k = std::clamp(lo - 1, 0, std::max(0, n - 2));
  }
  if (n == 1 || std::abs(fix.t - epochs_[k].t) <= kSnapTolS) {
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::CameraPoseFactor::Create(z, sqrt_info)),
              camera_loss_.get(), {epochs_[k].pose.data()}, kCamera);
  } else if (std::abs(fix.t - epochs_[k + 1].t) <= kSnapTolS) {
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::CameraPoseFactor::Create(z, sqrt_info)),
              camera_loss_.get(), {epochs_[k + 1].pose.data()}, kCamera);
  } else {
    const double s = (fix.t - epochs_[k].t) / (epochs_[k + 1].t - epochs_[k].t);
    AddFactor(std::unique_ptr<ceres::CostFunction>(
                  factors::InterpolatedCameraPoseFactor::Create(z, s, sqrt_info)),
              camera_loss_.get(), {epochs_[k].pose.data(), epochs_[k + 1].pose.data()}, kCamera);
  }
  return true;
}

// Before the first fix the poses are dead reckoning from the first-pose prior's mean; the first
// fix moves the whole window rigidly onto it (C T_est(t_fix) = T_fix) and re-centres the weak
// first-pose prior on the moved first pose, as the batch smoother's initial guess does.
void SlidingWindowSmoother::AlignToFirstFix(const CameraFix& fix) {
  aligned_ = true;
  if (prior_factor_ != nullptr) return;  // the window already left the start: solves decide
  const int n = static_cast<int>(epochs_.size());
  SE2d T_est = epochs_.front().T();
  if (n > 1) {
    int k = 0;
    while (k + 2 < n && epochs_[k + 1].t <= fix.t) ++k;
    const double s = std::clamp((fix.t - epochs_[k].t) / (epochs_[k + 1].t - epochs_[k].t), 0.0,
                                1.0);
    T_est = Interpolate(epochs_[k].T(), epochs_[k + 1].T(), s);
  }
  const SE2d C = fix.T_GB * T_est.Inverse();
  for (Epoch& e : epochs_) (C * e.T()).ToArray(e.pose.data());
  if (pose_prior_factor_ != nullptr) {
    Factor* old = pose_prior_factor_;
    double* block = old->blocks[0];
    KillFactor(old);
    const BatchSmootherOptions& o = options_.batch;
    const Eigen::Vector3d sigma(o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw);
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::PosePriorFactor::Create(
                  Eigen::Vector3d(block[0], block[1], block[2]),
                  factors::SqrtInformationFromSigmas<3>(sigma))),
              nullptr, {block}, kPosePrior);
  }
}

FixStatus SlidingWindowSmoother::AddFix(const CameraFix& fix) {
  if (finished_ || !std::isfinite(fix.t)) {
    ++stats_.fixes_rejected_outside;
    return FixStatus::kRejectedOld;
  }
  if (epochs_.empty() || fix.t > epochs_.back().t + kSnapTolS) {
    pending_fixes_.push_back(fix);
    stats_.fixes_pending = static_cast<int>(pending_fixes_.size());
    return FixStatus::kPending;
  }
  if (!InsertFix(fix)) {
    if (fix.t < t_first_ - kSnapTolS) {
      ++stats_.fixes_rejected_outside;
    } else {
      ++stats_.fixes_rejected_old;
    }
    return FixStatus::kRejectedOld;
  }
  ++stats_.fixes_used;
  if (!aligned_) AlignToFirstFix(fix);
  fix_since_solve_ = true;
  return FixStatus::kAccepted;
}

bool SlidingWindowSmoother::SolveDue() const {
  if (finished_ || epochs_.size() < 2) return false;
  if (options_.solve_on_fix && fix_since_solve_) return true;
  return options_.solve_rate_hz > 0.0 &&
         epochs_.back().t - last_solve_t_ >= 1.0 / options_.solve_rate_hz - 1e-9;
}

void SlidingWindowSmoother::EmitFinal(const Epoch& e, const Epoch* next) {
  TrajectoryPoint p;
  p.t = e.t;
  p.T_GB = e.T();
  if (e.has_cov && options_.covariance) p.cov = e.cov;
  // Velocity as the batch smoother defines it: the mean of the two intervals an epoch joins.
  if (next != nullptr) {
    const Eigen::Vector3d cur = e.T().Between(next->T()).Log() / (next->t - e.t);
    p.vel_B = have_final_vel_ ? Eigen::Vector3d(0.5 * (last_final_interval_vel_ + cur)) : cur;
    last_final_interval_vel_ = cur;
    have_final_vel_ = true;
  } else {
    p.vel_B = last_final_interval_vel_;
  }
  final_.push_back(p);
}

std::vector<BlockInfo> SlidingWindowSmoother::AllBlocks() const {
  std::vector<BlockInfo> blocks;
  for (const Epoch& e : epochs_) {
    blocks.push_back({const_cast<double*>(e.pose.data()), 3, BlockKind::kPose});
  }
  for (const auto& [j, node] : nodes_) {
    for (const auto* v : {&node.b, &node.s}) {
      for (const auto& u : *v) blocks.push_back({const_cast<double*>(u.data()), 2, BlockKind::kVector});
    }
  }
  return blocks;
}

// One epoch at a time (sequential elimination keeps each Schur complement ~20 states): the
// oldest pose, and every bias node older than the node of the new oldest epoch's reading.
void SlidingWindowSmoother::MarginalizeFront() {
  bool any = false;
  while (epochs_.size() > 3 && epochs_.front().t < epochs_.back().t - options_.window_s) {
    any = true;
    Epoch& e0 = epochs_[0];
    const int keep_node = NodeIndex(epochs_[1].t);
    std::set<const double*> marg{e0.pose.data()};
    std::vector<int> marg_nodes;
    for (auto& [j, node] : nodes_) {
      if (j >= keep_node) break;
      marg_nodes.push_back(j);
      for (auto* v : {&node.b, &node.s}) {
        for (auto& u : *v) marg.insert(u.data());
      }
    }
    std::vector<Factor*> involved;
    std::set<Factor*> seen;
    for (const double* b : marg) {
      auto it = adjacency_.find(b);
      if (it == adjacency_.end()) continue;
      for (Factor* f : it->second) {
        if (f->alive && seen.insert(f).second) involved.push_back(f);
      }
    }
    std::vector<FactorToMarginalize> to_marg;
    std::vector<BlockInfo> table;
    std::set<const double*> in_table;
    for (Factor* f : involved) {
      to_marg.push_back({f->cost.get(), f->loss, f->blocks});
      const auto& sizes = f->cost->parameter_block_sizes();
      for (size_t b = 0; b < f->blocks.size(); ++b) {
        if (in_table.insert(f->blocks[b]).second) {
          // Poses are the only 3-blocks, bias nodes the only 2-blocks.
          table.push_back({f->blocks[b], sizes[b], sizes[b] == 3 ? BlockKind::kPose
                                                                 : BlockKind::kVector});
        }
      }
    }
    std::vector<std::pair<const double*, Eigen::VectorXd>> x_bar_override;
    if (prior_factor_ != nullptr && seen.count(prior_factor_)) {
      const LinearPrior& old =
          static_cast<const LinearPriorCostFunction*>(prior_factor_->cost.get())->prior();
      for (size_t b = 0; b < old.blocks.size(); ++b) {
        x_bar_override.emplace_back(old.blocks[b].data, old.x_bar[b]);
      }
    }
    EmitFinal(e0, &epochs_[1]);
    LinearPrior prior =
        Marginalize(to_marg, table, marg, x_bar_override, options_.marginalization);
    for (Factor* f : involved) KillFactor(f);
    stats_.prior_rows = static_cast<int>(prior.r0.size());
    stats_.prior_dropped_eigenvalues = prior.dropped_eigenvalues;
    if (!prior.empty()) {
      std::vector<double*> blocks;
      for (const BlockInfo& b : prior.blocks) blocks.push_back(b.data);
      AddFactor(std::make_unique<LinearPriorCostFunction>(std::move(prior)), nullptr,
                std::move(blocks), kMargPrior);
    }
    for (const double* b : marg) adjacency_.erase(b);
    for (int j : marg_nodes) nodes_.erase(j);
    epochs_.pop_front();
    ++stats_.marginalized_epochs;
  }
  if (any) {
    factors_.erase(std::remove_if(factors_.begin(), factors_.end(),
                                  [](const std::unique_ptr<Factor>& f) { return !f->alive; }),
                   factors_.end());
  }
}

SolveReport SlidingWindowSmoother::SolveWindow(int max_iterations, bool covariance) {
  const BatchSmootherOptions& o = options_.batch;
  SolveReport report;
  const auto t_start = std::chrono::steady_clock::now();
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.enable_fast_removal = false;
  ceres::Problem problem(problem_options);
  factors::Se2Manifold se2_manifold;
  const std::vector<BlockInfo> blocks = AllBlocks();
  for (const BlockInfo& b : blocks) {
    problem.AddParameterBlock(b.data, b.size,
                              b.kind == BlockKind::kPose ? &se2_manifold : nullptr);
  }
  for (const auto& f : factors_) {
    if (!f->alive) continue;
    problem.AddResidualBlock(f->cost.get(), const_cast<ceres::LossFunction*>(f->loss),
                             f->blocks);
  }
  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  solver_options.sparse_linear_algebra_library_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                            : ceres::EIGEN_SPARSE;
  solver_options.max_num_iterations = max_iterations;
  solver_options.function_tolerance = o.function_tolerance;
  solver_options.num_threads = o.num_threads;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  if (max_iterations > 0) ceres::Solve(solver_options, &problem, &summary);
  report.iterations = std::max(0, static_cast<int>(summary.iterations.size()) - 1);
  report.usable = max_iterations == 0 || summary.IsSolutionUsable();
  report.window_epochs = static_cast<int>(epochs_.size());
  report.solve_time_s = Seconds(t_start);

  if (covariance) {
    const auto t_cov = std::chrono::steady_clock::now();
    std::vector<double*> ptrs;
    std::vector<int> sizes;
    for (const BlockInfo& b : blocks) {
      ptrs.push_back(b.data);
      sizes.push_back(b.size);
    }
    std::vector<Eigen::MatrixXd> cov;
    if (MarginalCovariances(problem, ptrs, sizes, o.num_threads, &cov)) {
      for (size_t i = 0; i < epochs_.size(); ++i) {
        epochs_[i].cov = 0.5 * (cov[i] + cov[i].transpose());
        epochs_[i].has_cov = true;
      }
    }
    report.covariance_time_s = Seconds(t_cov);
  }
  if (epochs_.size() >= 2) {
    Epoch& a = epochs_[epochs_.size() - 2];
    Epoch& b = epochs_.back();
    b.vel_B = a.T().Between(b.T()).Log() / (b.t - a.t);
    last_vel_ = b.vel_B;
  }
  ++stats_.solves;
  return report;
}

SolveReport SlidingWindowSmoother::Solve() {
  const auto t_start = std::chrono::steady_clock::now();
  const int before = stats_.marginalized_epochs;
  MarginalizeFront();
  const double t_marg = Seconds(t_start);
  SolveReport r = SolveWindow(options_.max_iterations_per_solve,
                              options_.covariance &&
                                  (fix_since_solve_ || !options_.covariance_on_fixes_only));
  r.marginalize_time_s = t_marg;
  r.marginalized_epochs = stats_.marginalized_epochs - before;
  fix_since_solve_ = false;
  if (!epochs_.empty()) last_solve_t_ = epochs_.back().t;
  return r;
}

SolveReport SlidingWindowSmoother::Finish() {
  SolveReport r;
  if (finished_) return r;
  stats_.fixes_rejected_outside += static_cast<int>(pending_fixes_.size());
  pending_fixes_.clear();
  stats_.fixes_pending = 0;
  finished_ = true;
  if (epochs_.empty()) return r;
  r = SolveWindow(options_.batch.max_iterations, options_.covariance);
  for (size_t i = 0; i < epochs_.size(); ++i) {
    EmitFinal(epochs_[i], i + 1 < epochs_.size() ? &epochs_[i + 1] : nullptr);
  }
  return r;
}

std::vector<TrajectoryPoint> SlidingWindowSmoother::TakeFinal() {
  std::vector<TrajectoryPoint> out;
  out.swap(final_);
  return out;
}

TrajectoryPoint SlidingWindowSmoother::Newest() const {
  TrajectoryPoint p;
  if (epochs_.empty()) return p;
  const Epoch& e = epochs_.back();
  p.t = e.t;
  p.T_GB = e.T();
  p.cov = e.cov;
  p.vel_B = e.vel_B;
  return p;
}

Trajectory SlidingWindowSmoother::Window() const {
  Trajectory traj;
  traj.has_cov = true;
  traj.has_vel = true;
  for (const Epoch& e : epochs_) {
    TrajectoryPoint p;
    p.t = e.t;
    p.T_GB = e.T();
    p.cov = e.cov;
    p.vel_B = e.vel_B;
    traj.points.push_back(p);
  }
  return traj;
}

std::vector<BiasSample> SlidingWindowSmoother::WindowBias() const {
  std::vector<BiasSample> out;
  const double dt = options_.batch.bias_dt_s;
  for (const auto& [j, node] : nodes_) {
    for (size_t i = 0; i < rig_.sensors.size(); ++i) {
      BiasSample s;
      s.t = t_first_ + (dt > 0.0 ? j * dt : 0.0);
      s.sensor = static_cast<int>(i);
      if (!node.b.empty()) {
        s.has_additive = true;
        s.b << node.b[i][0], node.b[i][1];
      }
      if (!node.s.empty()) {
        s.has_scale = true;
        s.s << node.s[i][0], node.s[i][1];
      }
      out.push_back(s);
    }
  }
  return out;
}

}  // namespace ofsfuse::graph
