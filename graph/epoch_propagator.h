// Dead reckoning between the window's solves: what `ofsfuse online` publishes for each epoch
// before the next solve reaches it (graph/sliding_window_smoother.h, pipeline/online_estimator.h).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "core/reading_use.h"
#include "core/rig.h"
#include "core/se2.h"
#include "core/types.h"
#include "graph/smoother_options.h"

namespace ofsfuse::graph {

// The newest estimate and what propagating it needs. The bias vector stacks, per sensor, b_i
// (2, when the model has it), s_i (2, when the model has it), then the turn loss k_i (1,
// kLostCount); its covariance and its cross-covariance with the pose come from the last solve's
// marginals.
struct PropagationState {
  double t = 0.0;
  SE2d T_GB;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();  // of the pose (additive x, y, yaw in G)
  Eigen::Vector3d vel_B = Eigen::Vector3d::Zero();
  Eigen::VectorXd bias;
  Eigen::MatrixXd cov_bias;       // bias x bias
  Eigen::MatrixXd cov_pose_bias;  // 3 x bias
  // count_noise quantised: the cross-covariance of the pose with each sensor's carried remainder
  // u_i (3 x 2 per sensor; the remainders' own covariance is I/12, each a fresh state of its
  // reading). Empty or zero: uncorrelated (the first epoch, after a solve).
  Eigen::MatrixXd cov_pose_remainder;
  // The sensors' SQUAL levels (the relative SQUAL rule, core/reading_use.h) after the epochs
  // propagated so far: the level the next epoch's readings are classified with. Untouched when
  // the rule is off.
  SqualLevelTracker squal;
};

// Dead reckoning of one OFS epoch with the current bias estimate: what is published between
// solves, and where the window's new poses start. The count model is the factors' own
// (factors/ofs_count_factor.h): the twist is the least-squares one of the epoch's usable
// readings with the bias removed,
//   z_i - b_i dt = diag(1 + s_i - k_i a(theta) / dt) C_i xi + n_i
//     =>  xi = N^-1 sum A_i^T W_i (z_i - b_i dt),   N = sum A_i^T W_i A_i,  Q = N^-1,
// a(theta) the factor's smooth |theta| of the interval's rotation theta = xi(2): bilinear, so
// solved twice, first with theta of the previous body yaw rate, then with the first solution's;
// fewer than two readings: the previous body velocity with the motion factor's random walk.
// T_k = T_k-1 Exp(xi); the pose covariance goes through F = d x_k / d x_k-1, G = d x_k / d xi
// and carries the bias uncertainty: the bias error db moves the twist by B db,
// B = d xi / d bias = -N^-1 A_i^T W_i [dt I | diag(C_i xi) | -a(theta)/dt C_i xi], so with
// x = (pose, bias)
//   P_pp' = F P_pp F^T + G Q G^T + F P_pb (GB)^T + GB P_bp F^T + GB P_bb (GB)^T
// count_noise quantised (issue 19): a reading's error is u_before - u_after + w
// (factors/ofs_quantised_count_factor.h), so the twist error is sum_i K_i (u_i - u_i' + w_i),
// K_i = N^-1 A_i^T W_i with W_i = ((sigma_w f)^2 + 2/12)^-1 I (the marginal, so Q = N^-1 still
// holds the three terms' variances), u_i the carried remainder, u_i' the new one; then
//   P_pp' += F P_pu (G K)^T + G K P_up F^T,   P_pu_i' = -G K_i / 12,
// the cross term that makes the summed quantisation errors telescope instead of growing like
// the white model's random walk (published NEES 1.35, too conservative, before it).
//   P_pb' = F P_pb + GB P_bb,   P_bb' = P_bb + sigma_rw^2 dt I   (the bias random walk).
// Without the bias term the published covariance is overconfident between fixes by the bias
// share of the drift. (Until 2026-12-24 k was not carried: under rotation every propagated
// step was short by k |w|, ~10 % at 0.4 rad/s.)
class EpochPropagator {
 public:
  EpochPropagator(const Rig& rig, const BatchSmootherOptions& options);
  // Advances *state to e.t (after state->t) and returns the published point.
  TrajectoryPoint Propagate(const OfsEpoch& e, PropagationState* state) const;
  // Length of PropagationState::bias for this rig and bias model.
  int bias_size() const { return n_sensors_ * per_sensor_; }
  // The first epoch's state: the first-pose prior and the zero-mean bias priors. first: that
  // epoch (its SQUAL enters the levels, as the batch's; null: none).
  PropagationState Initial(double t, const Eigen::Vector3d& mean, const Eigen::Vector3d& sigma,
                           const OfsEpoch* first = nullptr) const;
  const ReadingRules& rules() const { return rules_; }

 private:
  BatchSmootherOptions o_;
  ReadingRules rules_;
  std::vector<OfsSensor> sensors_;
  PlausibilityLimits limits_;
  double count_sigma_ = 0.5;
  int n_sensors_ = 0, per_sensor_ = 0;
  bool use_b_ = false, use_s_ = false, use_k_ = false;
  bool quantised_ = false;  // count_noise quantised
  double sw2_ = 0.0;        // count_sigma_white^2
  std::vector<Eigen::Matrix<double, 2, 3>> C_;  // counts per unit twist, per sensor
};

}  // namespace ofsfuse::graph
