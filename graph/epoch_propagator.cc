#include "graph/epoch_propagator.h"

#include <Eigen/Dense>
#include <array>
#include <cmath>

#include "factors/ofs_count_factor.h"
#include "graph/graph_builder.h"

namespace ofsfuse::graph {

EpochPropagator::EpochPropagator(const Rig& rig, const BatchSmootherOptions& options)
    : o_(options),
      rules_(ReadingRulesOf(options)),
      sensors_(rig.sensors),
      limits_(rig.limits),
      count_sigma_(CountSigma(options, rig)),
      n_sensors_(static_cast<int>(rig.sensors.size())),
      use_b_(HasAdditive(options.bias_model)),
      use_s_(HasScale(options.bias_model)),
      use_k_(HasTurnLoss(options.bias_model)) {
  per_sensor_ = 2 * (use_b_ ? 1 : 0) + 2 * (use_s_ ? 1 : 0) + (use_k_ ? 1 : 0);
  quantised_ = options.count_noise == CountNoise::kQuantised;
  sw2_ = options.count_sigma_white * options.count_sigma_white;
  for (const OfsSensor& s : rig.sensors) C_.push_back(factors::OfsCountFactor::CountsPerTwist(s));
}

PropagationState EpochPropagator::Initial(double t, const Eigen::Vector3d& mean,
                                          const Eigen::Vector3d& sigma,
                                          const OfsEpoch* first) const {
  PropagationState st;
  st.t = t;
  st.squal = SqualLevelTracker(rules_.squal_level_readings);
  if (first != nullptr && UsesSqualLevel(rules_)) st.squal.Observe(*first);
  st.T_GB = SE2d(mean(0), mean(1), mean(2));
  st.cov = sigma.cwiseAbs2().asDiagonal();
  const int nb = bias_size();
  st.bias = Eigen::VectorXd::Zero(nb);
  st.cov_bias = Eigen::MatrixXd::Zero(nb, nb);
  for (int i = 0; i < n_sensors_; ++i) {
    int k = i * per_sensor_;
    if (use_b_) {
      st.cov_bias.diagonal().segment(k, 2).setConstant(o_.bias_prior_sigma_additive *
                                                       o_.bias_prior_sigma_additive);
      k += 2;
    }
    if (use_s_) {
      st.cov_bias.diagonal().segment(k, 2).setConstant(o_.bias_prior_sigma_scale *
                                                       o_.bias_prior_sigma_scale);
      k += 2;
    }
    if (use_k_) {
      st.cov_bias(k, k) = o_.bias_prior_sigma_turn_loss * o_.bias_prior_sigma_turn_loss;
    }
  }
  st.cov_pose_bias = Eigen::MatrixXd::Zero(3, nb);
  return st;
}

TrajectoryPoint EpochPropagator::Propagate(const OfsEpoch& e, PropagationState* st) const {
  const double dt = e.t - st->t;
  const int nb = bias_size();
  const bool track_bias = nb > 0 && st->cov_bias.rows() == nb && st->cov_pose_bias.cols() == nb;
  Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  struct Used {
    int i;
    double w;
    Eigen::Matrix<double, 2, 3> A;
  };
  std::array<Used, 16> used_buf;
  std::vector<Used> used_heap;
  int used = 0;
  auto push = [&](const Used& u) {
    if (used < 16) {
      used_buf[used] = u;
    } else {
      used_heap.push_back(u);
    }
    ++used;
  };
  // The turn loss's factor of the counts at the interval's rotation theta: k a(theta) / dt.
  auto turn_loss = [&](double theta) { return factors::TurnLossRate(theta, dt); };
  // The normal equations of the readings with the bias at rotation theta.
  auto accumulate = [&](double theta) {
    N.setZero();
    v.setZero();
    used = 0;
    used_heap.clear();
    const double a = use_k_ ? turn_loss(theta) : 0.0;
    for (int i = 0; i < static_cast<int>(e.readings.size()) && i < n_sensors_; ++i) {
      const OfsReading& r = e.readings[i];
      const ReadingUse use =
          ClassifyReading(r, rules_, sensors_[i], limits_, dt, st->squal.Level(i));
      if (!IsUsed(use)) continue;
      const double f = SigmaFactor(use, rules_);
      const double w = quantised_ ? 1.0 / (sw2_ * f * f + 2.0 / 12.0)
                                  : 1.0 / (count_sigma_ * f * count_sigma_ * f);
      Eigen::Matrix<double, 2, 3> A = C_[i];
      Eigen::Vector2d z(r.dx, r.dy);
      int k = i * per_sensor_;
      if (use_b_) {
        z -= st->bias.segment<2>(k) * dt;
        k += 2;
      }
      if (use_s_) {
        const double loss = use_k_ ? st->bias(k + 2) * a : 0.0;
        A.row(0) *= 1.0 + st->bias(k) - loss;
        A.row(1) *= 1.0 + st->bias(k + 1) - loss;
      }
      N += w * A.transpose() * A;
      v += w * A.transpose() * z;
      push({i, w, A});
    }
  };
  accumulate(st->vel_B(2) * dt);
  auto used_at = [&](int j) -> const Used& { return j < 16 ? used_buf[j] : used_heap[j - 16]; };
  Eigen::Matrix3d Q;
  Eigen::Vector3d xi;
  Eigen::MatrixXd B;  // d xi / d bias, 3 x nb
  Eigen::MatrixXd Kq;  // quantised: d xi / d remainder per sensor (0 for a sensor not used)
  bool ls = false;
  if (used >= 2) {
    Eigen::LDLT<Eigen::Matrix3d> ldlt(N);
    auto solvable = [&] {
      return ldlt.info() == Eigen::Success && ldlt.isPositive() &&
             ldlt.vectorD().minCoeff() > 1e-12;
    };
    ls = solvable();
    if (ls) xi = ldlt.solve(v);
    // The loss at the solution's rotation: fixed-point passes, each contracting the rotation's
    // error by ~k |w| (< 0.1 here), until it no longer moves.
    for (int pass = 0; ls && use_k_ && pass < 8; ++pass) {
      const double theta = xi(2);
      accumulate(theta);
      ldlt.compute(N);
      ls = used >= 2 && solvable();
      if (ls) xi = ldlt.solve(v);
      if (ls && std::abs(xi(2) - theta) <= 1e-14 + 1e-12 * std::abs(theta)) break;
    }
    if (ls && use_k_) {
      // The twist's sensitivity includes the loss's own dependence on theta:
      //   d pred_i / d xi = A_i - k_i a'(theta) / dt (C_i xi) e3^T.
      const double da = factors::TurnLossRateDerivative(xi(2), dt);
      N.setZero();
      for (int j = 0; j < used; ++j) {
        Used& u = j < 16 ? used_buf[j] : used_heap[j - 16];
        const int kk = u.i * per_sensor_ + (use_b_ ? 2 : 0) + 2;
        u.A.col(2) -= st->bias(kk) * da * (C_[u.i] * xi);
        N += u.w * u.A.transpose() * u.A;
      }
      ldlt.compute(N);
      ls = solvable();
    }
    if (ls) {
      Q = ldlt.solve(Eigen::Matrix3d::Identity());
      if (quantised_) {
        Kq.setZero(3, 2 * n_sensors_);
        for (int j = 0; j < used; ++j) {
          const Used& u = used_at(j);
          Kq.middleCols<2>(2 * u.i) = Q * u.A.transpose() * u.w;
        }
      }
      if (track_bias) {
        const double a = use_k_ ? turn_loss(xi(2)) : 0.0;
        B = Eigen::MatrixXd::Zero(3, nb);
        for (int j = 0; j < used; ++j) {
          const Used& u = used_at(j);
          const Eigen::Matrix<double, 3, 2> K = Q * u.A.transpose() * u.w;
          const Eigen::Vector2d c = C_[u.i] * xi;
          int k = u.i * per_sensor_;
          if (use_b_) {
            B.middleCols<2>(k) = -dt * K;
            k += 2;
          }
          if (use_s_) {
            B.middleCols<2>(k) = -K * c.asDiagonal();
            k += 2;
          }
          if (use_k_) B.col(k) = K * c * a;
        }
      }
    }
  }
  if (!ls) {
    const double q_xy = o_.motion_sigma_xy > 0.0 ? o_.motion_sigma_xy : 1.0;
    const double q_yaw = o_.motion_sigma_yaw > 0.0 ? o_.motion_sigma_yaw : 2.0;
    // Velocity random walk over dt: displacement variance q^2 dt^3 / 3.
    Q = Eigen::Vector3d(q_xy * q_xy, q_xy * q_xy, q_yaw * q_yaw).asDiagonal() * (dt * dt * dt / 3);
    xi = st->vel_B * dt;
  }
  if (dt > limits_.max_gap_s) {
    // Across a time gap nothing is known of the motion (its readings are left out): the pose
    // holds with the smoothers' gap factor's sigmas (factors/pose_gap_factor.h), rather than
    // the last velocity extrapolated over the gap.
    xi.setZero();
    Q = Eigen::Vector3d(o_.gap_sigma_xy * o_.gap_sigma_xy, o_.gap_sigma_xy * o_.gap_sigma_xy,
                        o_.gap_sigma_yaw * o_.gap_sigma_yaw)
            .asDiagonal();
    B.resize(0, 0);
    Kq.resize(0, 0);
  }
  const SE2d T_prev = st->T_GB;
  const SE2d step = SE2d::Exp(xi);
  // Covariance of additive (x, y, yaw) errors in G through T_k = T_k-1 Exp(xi):
  //   F = d x_k / d x_k-1 = [I  J R t_rel; 0 1],  G = d x_k / d xi ~ blockdiag(R V(theta), 1)
  const Eigen::Vector2d t_rel_G = T_prev.rotation() * step.translation();
  Eigen::Matrix3d F = Eigen::Matrix3d::Identity();
  F(0, 2) = -t_rel_G.y();
  F(1, 2) = t_rel_G.x();
  Eigen::Matrix3d G = Eigen::Matrix3d::Identity();
  G.topLeftCorner<2, 2>() = T_prev.rotation() * LeftJacobianSE2(xi(2));
  Eigen::Matrix3d P = F * st->cov * F.transpose() + G * Q * G.transpose();
  if (quantised_) {
    // The carried remainders' share (see the header); the new ones' cross-covariance.
    const bool have = st->cov_pose_remainder.rows() == 3 &&
                      st->cov_pose_remainder.cols() == 2 * n_sensors_;
    if (!have) st->cov_pose_remainder = Eigen::MatrixXd::Zero(3, 2 * n_sensors_);
    if (Kq.size() > 0) {
      const Eigen::MatrixXd GK = G * Kq;
      const Eigen::Matrix3d cross = F * st->cov_pose_remainder * GK.transpose();
      P += cross + cross.transpose();
      st->cov_pose_remainder = -GK / 12.0;
    } else {
      st->cov_pose_remainder.setZero();  // no reading used: every chain ends
    }
  }
  if (track_bias) {
    if (B.size() > 0) {
      const Eigen::MatrixXd GB = G * B;
      const Eigen::MatrixXd FPpb = F * st->cov_pose_bias;
      const Eigen::MatrixXd GBPbb = GB * st->cov_bias;
      const Eigen::Matrix3d cross = FPpb * GB.transpose();
      P += cross + cross.transpose() + GBPbb * GB.transpose();
      st->cov_pose_bias = FPpb + GBPbb;
    } else {
      st->cov_pose_bias = F * st->cov_pose_bias;
    }
    for (int i = 0; i < n_sensors_; ++i) {
      int k = i * per_sensor_;
      if (use_b_) {
        st->cov_bias.diagonal().segment(k, 2).array() +=
            o_.bias_rw_sigma_additive * o_.bias_rw_sigma_additive * dt;
        k += 2;
      }
      if (use_s_) {
        st->cov_bias.diagonal().segment(k, 2).array() += ScaleRandomWalkVariance(
            o_, dt,
            ReadingDistance(e.readings[i], sensors_[i], rules_, limits_, dt, st->squal.Level(i)));
        k += 2;
      }
      if (use_k_) st->cov_bias(k, k) += o_.bias_rw_sigma_turn_loss * o_.bias_rw_sigma_turn_loss * dt;
    }
  }
  st->t = e.t;
  if (UsesSqualLevel(rules_)) st->squal.Observe(e);
  st->T_GB = T_prev * step;
  st->cov = 0.5 * (P + P.transpose());
  st->vel_B = xi / dt;
  TrajectoryPoint p;
  p.t = e.t;
  p.T_GB = st->T_GB;
  p.cov = st->cov;
  p.vel_B = st->vel_B;
  return p;
}

}  // namespace ofsfuse::graph
