#include "graph/epoch_propagator.h"

#include <Eigen/Dense>
#include <array>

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
      use_s_(HasScale(options.bias_model)) {
  per_sensor_ = 2 * (use_b_ ? 1 : 0) + 2 * (use_s_ ? 1 : 0);
  for (const OfsSensor& s : rig.sensors) C_.push_back(factors::OfsCountFactor::CountsPerTwist(s));
}

PropagationState EpochPropagator::Initial(double t, const Eigen::Vector3d& mean,
                                          const Eigen::Vector3d& sigma) const {
  PropagationState st;
  st.t = t;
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
  for (int i = 0; i < static_cast<int>(e.readings.size()) && i < n_sensors_; ++i) {
    const OfsReading& r = e.readings[i];
    const ReadingUse use = ClassifyReading(r, rules_, sensors_[i], limits_, dt);
    if (!IsUsed(use)) continue;
    const double sigma = count_sigma_ * SigmaFactor(use, rules_);
    const double w = 1.0 / (sigma * sigma);
    Eigen::Matrix<double, 2, 3> A = C_[i];
    Eigen::Vector2d z(r.dx, r.dy);
    const int k = i * per_sensor_;
    if (use_b_) z -= st->bias.segment<2>(k) * dt;
    if (use_s_) {
      const int ks = k + (use_b_ ? 2 : 0);
      A.row(0) *= 1.0 + st->bias(ks);
      A.row(1) *= 1.0 + st->bias(ks + 1);
    }
    N += w * A.transpose() * A;
    v += w * A.transpose() * z;
    push({i, w, A});
  }
  auto used_at = [&](int j) -> const Used& { return j < 16 ? used_buf[j] : used_heap[j - 16]; };
  Eigen::Matrix3d Q;
  Eigen::Vector3d xi;
  Eigen::MatrixXd B;  // d xi / d bias, 3 x nb
  bool ls = false;
  if (used >= 2) {
    const Eigen::LDLT<Eigen::Matrix3d> ldlt(N);
    if (ldlt.info() == Eigen::Success && ldlt.isPositive() && ldlt.vectorD().minCoeff() > 1e-12) {
      Q = ldlt.solve(Eigen::Matrix3d::Identity());
      xi = ldlt.solve(v);
      ls = true;
      if (track_bias) {
        B = Eigen::MatrixXd::Zero(3, nb);
        for (int j = 0; j < used; ++j) {
          const Used& u = used_at(j);
          const Eigen::Matrix<double, 3, 2> K = Q * u.A.transpose() * u.w;
          int k = u.i * per_sensor_;
          if (use_b_) {
            B.middleCols<2>(k) = -dt * K;
            k += 2;
          }
          if (use_s_) B.middleCols<2>(k) = -K * (C_[u.i] * xi).asDiagonal();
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
            o_, dt, ReadingDistance(e.readings[i], sensors_[i], rules_, limits_, dt));
      }
    }
  }
  st->t = e.t;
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
