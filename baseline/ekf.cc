#include "baseline/ekf.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "core/error.h"
#include "core/reading_use.h"
#include "core/se2.h"

namespace ofsfuse::baseline {

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

// Where each field lives in the state vector.
struct Layout {
  int num_sensors = 0;
  bool additive = false, scale = false;
  int per_sensor = 0;
  int n = 6;
  Layout(int sensors, BiasModel m)
      : num_sensors(sensors),
        additive(m == BiasModel::kAdditive || m == BiasModel::kAdditiveScale),
        scale(m == BiasModel::kScale || m == BiasModel::kAdditiveScale),
        per_sensor((additive ? 2 : 0) + (scale ? 2 : 0)),
        n(6 + sensors * per_sensor) {}
  int b(int i) const { return 6 + i * per_sensor; }
  int s(int i) const { return 6 + i * per_sensor + (additive ? 2 : 0); }
};

// a [-] b on the state: plain difference with the yaw wrapped.
VectorXd BoxMinus(const VectorXd& a, const VectorXd& b) {
  VectorXd d = a - b;
  d(2) = WrapAngle(d(2));
  return d;
}

void Symmetrise(MatrixXd& P) { P = 0.5 * (P + P.transpose()).eval(); }

class Filter {
 public:
  Filter(const Rig& rig, const EkfOptions& o)
      : o_(o), L_(static_cast<int>(rig.sensors.size()), o.bias_model) {
    for (const OfsSensor& s : rig.sensors) {
      // PredictCounts is linear in xi: its columns are the counts of the unit twists.
      Eigen::Matrix<double, 2, 3> C;
      for (int j = 0; j < 3; ++j) C.col(j) = PredictCounts<double>(s, Eigen::Vector3d::Unit(j));
      C_.push_back(C);
    }
    count_var_ =
        o.count_sigma > 0.0 ? o.count_sigma * o.count_sigma : rig.count_sigma * rig.count_sigma;
  }

  const Layout& layout() const { return L_; }

  // Initial state at a fix: pose = fix, twist and biases 0 with their initial sigmas.
  void Init(const Eigen::Vector3d& pose, const Eigen::Matrix3d& cov, VectorXd& x,
            MatrixXd& P) const {
    x = VectorXd::Zero(L_.n);
    x.head<3>() = pose;
    P = MatrixXd::Zero(L_.n, L_.n);
    P.topLeftCorner<3, 3>() = cov;
    P(3, 3) = P(4, 4) = o_.initial_twist_sigma_xy * o_.initial_twist_sigma_xy;
    P(5, 5) = o_.initial_twist_sigma_yaw * o_.initial_twist_sigma_yaw;
    for (int i = 0; i < L_.num_sensors; ++i) {
      if (L_.additive) {
        P.block<2, 2>(L_.b(i), L_.b(i)) =
            Eigen::Matrix2d::Identity() * o_.bias_additive_sigma0 * o_.bias_additive_sigma0;
      }
      if (L_.scale) {
        P.block<2, 2>(L_.s(i), L_.s(i)) =
            Eigen::Matrix2d::Identity() * o_.bias_scale_sigma0 * o_.bias_scale_sigma0;
      }
    }
  }

  // Pose propagation by tau with the state's twist rate. top (3 x 6) receives the non-identity
  // rows of the transition Jacobian F (columns pose, twist rate).
  void PropagatePoseState(double tau, VectorXd& x, MatrixXd& P,
                          Eigen::Matrix<double, 3, 6>* top = nullptr) const {
    const PosePropagation pp = PropagatePose(x.head<3>(), x.segment<3>(3), tau);
    x.head<3>() = pp.pose;
    Eigen::Matrix<double, 3, 6> A;
    A << pp.J_pose, pp.J_twist_rate;
    if (top) *top = A;
    // P' = F P F^T with F = I except its first 3 rows [A 0]: rows, then columns.
    const MatrixXd rows = A * P.topRows<6>();
    P.topRows<3>() = rows;
    const MatrixXd cols = P.leftCols<6>() * A.transpose();
    P.leftCols<3>() = cols;
    P(0, 0) += o_.pose_sigma_xy * o_.pose_sigma_xy * tau;
    P(1, 1) += o_.pose_sigma_xy * o_.pose_sigma_xy * tau;
    P(2, 2) += o_.pose_sigma_yaw * o_.pose_sigma_yaw * tau;
    Symmetrise(P);
  }

  // Across a time gap: the twist is unknown (mean 0 with its initial sigmas, so the pose holds
  // rather than moving by the last twist times the gap), the pose anywhere within
  // gap_pose_sigma_xy / pi (the next fix decides, its gate passes), the biases random-walk
  // over the gap up to their initial sigmas. Cross terms of the twist dropped.
  void EnterGap(double dt, VectorXd& x, MatrixXd& P) const {
    x.segment<3>(3).setZero();
    P.middleRows<3>(3).setZero();
    P.middleCols<3>(3).setZero();
    P(3, 3) = P(4, 4) = o_.initial_twist_sigma_xy * o_.initial_twist_sigma_xy;
    P(5, 5) = o_.initial_twist_sigma_yaw * o_.initial_twist_sigma_yaw;
    P(0, 0) += o_.gap_pose_sigma_xy * o_.gap_pose_sigma_xy;
    P(1, 1) += o_.gap_pose_sigma_xy * o_.gap_pose_sigma_xy;
    P(2, 2) += kPi * kPi;
    for (int i = 0; i < L_.num_sensors; ++i) {
      for (int a = 0; a < 2; ++a) {
        if (L_.additive) {
          double& v = P(L_.b(i) + a, L_.b(i) + a);
          v = std::max(v, std::min(v + o_.bias_additive_rw * o_.bias_additive_rw * dt,
                                   o_.bias_additive_sigma0 * o_.bias_additive_sigma0));
        }
        if (L_.scale) {
          double& v = P(L_.s(i) + a, L_.s(i) + a);
          v = std::max(v, std::min(v + o_.bias_scale_rw * o_.bias_scale_rw * dt,
                                   o_.bias_scale_sigma0 * o_.bias_scale_sigma0));
        }
      }
    }
  }

  // Random walk of the twist rate and the biases over dt (F = I).
  void AddTwistBiasNoise(double dt, MatrixXd& P) const {
    if (dt <= 0.0) return;
    // The twist's random walk, its variance capped (EkfOptions::twist_sigma_max_*).
    auto grow = [&P, dt](int i, double q, double max_sd) {
      double add = q * q * dt;
      if (max_sd > 0.0) add = std::clamp(max_sd * max_sd - P(i, i), 0.0, add);
      P(i, i) += add;
    };
    grow(3, o_.twist_rate_sigma_xy, o_.twist_sigma_max_xy);
    grow(4, o_.twist_rate_sigma_xy, o_.twist_sigma_max_xy);
    grow(5, o_.twist_rate_sigma_yaw, o_.twist_sigma_max_yaw);
    for (int i = 0; i < L_.num_sensors; ++i) {
      for (int a = 0; a < 2; ++a) {
        if (L_.additive)
          P(L_.b(i) + a, L_.b(i) + a) += o_.bias_additive_rw * o_.bias_additive_rw * dt;
        if (L_.scale) P(L_.s(i) + a, L_.s(i) + a) += o_.bias_scale_rw * o_.bias_scale_rw * dt;
      }
    }
  }

  // Predicted counts of sensor i over dt at state x, and their Jacobian into rows row, row + 1
  // of H (the columns of the twist and of sensor i's biases; the others untouched).
  void Predict(int i, const VectorXd& x, double dt, Eigen::Vector2d* h, MatrixXd* H,
               int row) const {
    const Eigen::Vector2d c = C_[i] * x.segment<3>(3) * dt;
    Eigen::Vector2d gain = Eigen::Vector2d::Ones();
    if (L_.scale) gain += x.segment<2>(L_.s(i));
    *h = gain.cwiseProduct(c);
    H->block<2, 3>(row, 3) = gain.asDiagonal() * C_[i] * dt;
    if (L_.additive) {
      *h += x.segment<2>(L_.b(i)) * dt;
      H->block<2, 2>(row, L_.b(i)) = Eigen::Matrix2d::Identity() * dt;
    }
    if (L_.scale) H->block<2, 2>(row, L_.s(i)) = c.asDiagonal();
  }

  // Iterated EKF update with the counts of the sensors in `sensors` over an interval dt, from
  // (x0, P0) into (x, P). H, e: the count Jacobian at the final iterate and the post-fit
  // residual of the linearised model (z - h - H (x - xi)), both m x .. for the readings in order.
  void Iekf(const std::vector<int>& sensors, const std::vector<Eigen::Vector2d>& z, double dt,
            const VectorXd& x0, const MatrixXd& P0, VectorXd& x, MatrixXd& P, MatrixXd* H_out,
            VectorXd* e_out) const {
    const int m = 2 * static_cast<int>(sensors.size());
    if (m == 0) {
      x = x0;
      P = P0;
      return;
    }
    const int iterations = L_.scale ? std::max(1, o_.count_iterations) : 1;
    VectorXd xi = x0;
    MatrixXd H(m, L_.n), K;
    VectorXd h(m), zz(m), r(m);
    for (int j = 0; j < m / 2; ++j) zz.segment<2>(2 * j) = z[j];
    for (int it = 0; it < iterations; ++it) {
      H.setZero();
      for (int j = 0; j < m / 2; ++j) {
        Eigen::Vector2d hj;
        Predict(sensors[j], xi, dt, &hj, &H, 2 * j);
        h.segment<2>(2 * j) = hj;
      }
      // Gauss-Newton step of the IEKF: r = z - h(xi) - H (x0 - xi); counts do not see the pose.
      r = zz - h - H * (x0 - xi);
      const MatrixXd PHt = P0 * H.transpose();
      MatrixXd S = H * PHt;
      S.diagonal().array() += count_var_;
      K = S.ldlt().solve(PHt.transpose()).transpose();
      const VectorXd x_new = x0 + K * r;
      const double step = (x_new - xi).norm();
      xi = x_new;
      if (step < 1e-12) break;
    }
    x = xi;
    x(2) = WrapAngle(x(2));
    // Joseph form: P = (I - K H) P (I - K H)^T + K R K^T.
    MatrixXd IKH = -K * H;
    IKH.diagonal().array() += 1.0;
    P = (IKH * P0 * IKH.transpose() + count_var_ * K * K.transpose()).eval();
    Symmetrise(P);
    if (H_out) *H_out = H;
    if (e_out) *e_out = r - H * (xi - x0);
  }

  // The count update of one interval, with the count gate (EkfOptions::count_gate_chi2): the
  // reading least consistent with the others (the largest deleted-residual chi2, 2 dof: its
  // innovation against the update from the other readings) is removed while above the gate and
  // the rest re-solved; a removed reading that fits the re-solved state is re-admitted.
  // gated[j]: reading j left out. force[j]: never gate reading j (its sensor was gated for
  // count_gate_max_s: the state, not the reading, may be what is wrong).
  void CountUpdate(const std::vector<int>& sensors, const std::vector<Eigen::Vector2d>& z,
                   double dt, const std::vector<char>& force, VectorXd& x, MatrixXd& P,
                   std::vector<char>* gated) const {
    const int n_read = static_cast<int>(sensors.size());
    gated->assign(n_read, 0);
    if (n_read == 0) return;
    const VectorXd x0 = x;
    const MatrixXd P0 = P;
    std::vector<int> keep_s;
    std::vector<Eigen::Vector2d> keep_z;
    auto solve = [&](MatrixXd* H, VectorXd* e) {
      keep_s.clear();
      keep_z.clear();
      for (int j = 0; j < n_read; ++j) {
        if ((*gated)[j]) continue;
        keep_s.push_back(sensors[j]);
        keep_z.push_back(z[j]);
      }
      Iekf(keep_s, keep_z, dt, x0, P0, x, P, H, e);
    };
    MatrixXd H;
    VectorXd e;
    solve(&H, &e);
    if (!(o_.count_gate_chi2 > 0.0) || n_read < 2) return;
    // Deleted-residual chi2 of kept reading j (row block q): e_q^T (R - H_q P H_q^T)^-1 e_q,
    // equal to its innovation chi2 against the update from the other readings.
    auto deleted_chi2 = [&](int q) {
      const Eigen::Matrix<double, 2, Eigen::Dynamic> Hq = H.middleRows<2>(2 * q);
      Eigen::Matrix2d C = -Hq * P * Hq.transpose();
      C.diagonal().array() += count_var_;
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(C);
      // The other readings do not predict this one (a direction only it sees): not testable.
      if (es.eigenvalues().minCoeff() < 1e-6 * count_var_) return 0.0;
      const Eigen::Vector2d eq = e.segment<2>(2 * q);
      return eq.dot(C.ldlt().solve(eq));
    };
    bool removed_any = false;
    for (;;) {
      int worst = -1, worst_q = -1, q = 0, kept = 0;
      double worst_chi2 = o_.count_gate_chi2;
      for (int j = 0; j < n_read; ++j) {
        if ((*gated)[j]) continue;
        ++kept;
        const double c2 = force[j] ? 0.0 : deleted_chi2(q);
        if (c2 > worst_chi2) {
          worst_chi2 = c2;
          worst = j;
          worst_q = q;
        }
        ++q;
      }
      if (worst < 0 || kept < 2 || worst_q < 0) break;
      (*gated)[worst] = 1;
      removed_any = true;
      solve(&H, &e);
    }
    if (!removed_any) return;
    // Re-admit a removed reading whose innovation against the re-solved state fits the gate.
    bool readmitted = false;
    for (int j = 0; j < n_read; ++j) {
      if (!(*gated)[j]) continue;
      MatrixXd Hj = MatrixXd::Zero(2, L_.n);
      Eigen::Vector2d hj;
      Predict(sensors[j], x, dt, &hj, &Hj, 0);
      const Eigen::Vector2d nu = z[j] - hj;
      Eigen::Matrix2d S = Hj * P * Hj.transpose();
      S.diagonal().array() += count_var_;
      if (nu.dot(S.ldlt().solve(nu)) <= o_.count_gate_chi2) {
        (*gated)[j] = 0;
        readmitted = true;
      }
    }
    if (readmitted) solve(nullptr, nullptr);
  }

  // Camera update; returns false (state untouched) when gated. nis: squared Mahalanobis
  // distance of the innovation.
  bool CameraUpdate(const CameraFix& fix, const Eigen::Matrix3d& R, VectorXd& x, MatrixXd& P,
                    double* nis) const {
    Eigen::Vector3d nu(fix.T_GB.x() - x(0), fix.T_GB.y() - x(1), WrapAngle(fix.T_GB.yaw() - x(2)));
    const Eigen::Matrix3d S = P.topLeftCorner<3, 3>() + R;
    const Eigen::LDLT<Eigen::Matrix3d> S_ldlt(S);
    *nis = nu.dot(S_ldlt.solve(nu));
    if (o_.gate_chi2 > 0.0 && *nis > o_.gate_chi2) return false;
    const MatrixXd K = S_ldlt.solve(P.topRows<3>()).transpose();  // P H^T S^-1, H = [I 0]
    x += K * nu;
    x(2) = WrapAngle(x(2));
    MatrixXd IKH = MatrixXd::Identity(L_.n, L_.n);
    IKH.leftCols<3>() -= K;
    P = (IKH * P * IKH.transpose() + K * R * K.transpose()).eval();
    Symmetrise(P);
    return true;
  }

 private:
  EkfOptions o_;
  Layout L_;
  std::vector<Eigen::Matrix<double, 2, 3>> C_;
  double count_var_ = 0.25;
};

// A stored RTS node: the posterior after a measurement (or the terminal state), and the
// transition that led to it from the previous node: pose propagation by prop_tau, then the
// twist/bias random walk over vb_dt. epoch_before >= 0: the state right after the pose
// propagation is that output epoch.
struct Node {
  double prop_tau = 0.0;
  double vb_dt = 0.0;
  int epoch_before = -1;
  VectorXd x;
  MatrixXd P;
};

TrajectoryPoint MakePoint(double t, const VectorXd& x, const MatrixXd& P) {
  TrajectoryPoint p;
  p.t = t;
  p.T_GB = SE2d(x(0), x(1), x(2));
  p.cov = P.topLeftCorner<3, 3>();
  p.cov = 0.5 * (p.cov + p.cov.transpose()).eval();
  p.vel_B = x.segment<3>(3);
  return p;
}

void AppendBias(const Layout& L, double t, const VectorXd& x, const MatrixXd& P,
                std::vector<BiasSample>& out) {
  if (L.per_sensor == 0) return;
  for (int i = 0; i < L.num_sensors; ++i) {
    BiasSample b;
    b.t = t;
    b.sensor = i;
    b.has_sd = true;
    if (L.additive) {
      b.has_additive = true;
      b.b = x.segment<2>(L.b(i));
      b.sd(0) = std::sqrt(std::max(0.0, P(L.b(i), L.b(i))));
      b.sd(1) = std::sqrt(std::max(0.0, P(L.b(i) + 1, L.b(i) + 1)));
    }
    if (L.scale) {
      b.has_scale = true;
      b.s = x.segment<2>(L.s(i));
      b.sd(2) = std::sqrt(std::max(0.0, P(L.s(i), L.s(i))));
      b.sd(3) = std::sqrt(std::max(0.0, P(L.s(i) + 1, L.s(i) + 1)));
    }
    out.push_back(b);
  }
}

void CheckOptions(const EkfOptions& o) {
  auto nonneg = [](double v, const char* name) {
    if (!(v >= 0.0) || !std::isfinite(v)) {
      throw InputError(std::string("ekf option ") + name + " must be finite and >= 0");
    }
  };
  auto pos = [](double v, const char* name) {
    if (!(v > 0.0) || !std::isfinite(v)) {
      throw InputError(std::string("ekf option ") + name + " must be finite and > 0");
    }
  };
  nonneg(o.twist_rate_sigma_xy, "twist_rate_sigma_xy");
  nonneg(o.twist_rate_sigma_yaw, "twist_rate_sigma_yaw");
  pos(o.initial_twist_sigma_xy, "initial_twist_sigma_xy");
  pos(o.initial_twist_sigma_yaw, "initial_twist_sigma_yaw");
  pos(o.bias_additive_sigma0, "bias_additive_sigma0");
  nonneg(o.bias_additive_rw, "bias_additive_rw");
  pos(o.bias_scale_sigma0, "bias_scale_sigma0");
  nonneg(o.bias_scale_rw, "bias_scale_rw");
  nonneg(o.pose_sigma_xy, "pose_sigma_xy");
  nonneg(o.pose_sigma_yaw, "pose_sigma_yaw");
  nonneg(o.count_gate_max_s, "count_gate_max_s");
  if (std::isnan(o.count_gate_chi2)) throw InputError("ekf option count_gate_chi2 must not be NaN");
  pos(o.bias_output_dt, "bias_output_dt");
  if (!std::isfinite(o.count_sigma)) throw InputError("ekf option count_sigma must be finite");
  if (o.bias_model == BiasModel::kLostCount) {
    throw InputError("ekf option bias_model: lostcount is the smoothers' (the EKF's models are "
                     "none, additive, scale, additive+scale)");
  }
  if (o.count_iterations < 1) throw InputError("ekf option count_iterations must be >= 1");
  if (o.reinit_after_gated < 0) throw InputError("ekf option reinit_after_gated must be >= 0");
}

}  // namespace

EkfResult RunEkf(const Rig& rig, const OfsLog& ofs, const std::vector<CameraFix>& fixes_in,
                 const EkfOptions& options) {
  CheckOptions(options);
  const int num_sensors = static_cast<int>(rig.sensors.size());
  if (num_sensors == 0) throw InputError("ekf: the rig has no sensors");
  if (ofs.num_sensors != num_sensors) {
    throw InputError("ekf: the OFS log has " + std::to_string(ofs.num_sensors) +
                     " sensors, the rig " + std::to_string(num_sensors));
  }
  if (options.count_sigma <= 0.0 && !(rig.count_sigma > 0.0)) {
    throw InputError("ekf: count_sigma must be > 0");
  }
  const std::vector<OfsEpoch>& epochs = ofs.epochs;
  const int K = static_cast<int>(epochs.size());
  if (K == 0) throw InputError("ekf: the OFS log has no epochs");
  for (const OfsEpoch& e : epochs) {
    if (static_cast<int>(e.readings.size()) != num_sensors) {
      throw InputError("ekf: an OFS epoch at t=" + std::to_string(e.t) +
                       " does not have one reading per sensor");
    }
  }

  EkfResult result;
  EkfSummary& sum = result.summary;
  sum.epochs_in = K;
  sum.fixes_in = static_cast<int>(fixes_in.size());

  // Fixes in time order, inside [t_0, t_last].
  std::vector<CameraFix> fixes;
  for (const CameraFix& f : fixes_in) {
    if (f.t < epochs.front().t || f.t > epochs.back().t) {
      ++sum.fixes_outside;
    } else {
      fixes.push_back(f);
    }
  }
  std::stable_sort(fixes.begin(), fixes.end(),
                   [](const CameraFix& a, const CameraFix& b) { return a.t < b.t; });
  if (fixes.empty()) {
    throw InputError(
        "ekf: no camera fix within the OFS log's time span; the EKF starts at the "
        "first fix");
  }
  const Eigen::Matrix3d default_R = Eigen::Vector3d(rig.camera_sigma_x * rig.camera_sigma_x,
                                                    rig.camera_sigma_y * rig.camera_sigma_y,
                                                    rig.camera_sigma_yaw * rig.camera_sigma_yaw)
                                        .asDiagonal();
  auto fix_cov = [&](const CameraFix& f) -> Eigen::Matrix3d {
    return f.has_cov ? Eigen::Matrix3d(0.5 * (f.cov + f.cov.transpose())) : default_R;
  };

  const Filter filter(rig, options);
  const Layout& L = filter.layout();

  // First epoch at or after the first fix.
  int e0 = 0;
  while (e0 < K && epochs[e0].t < fixes[0].t) ++e0;
  sum.epochs_skipped = e0;
  sum.epochs_out = K - e0;

  VectorXd x;
  MatrixXd P;
  filter.Init(Eigen::Vector3d(fixes[0].T_GB.x(), fixes[0].T_GB.y(), fixes[0].T_GB.yaw()),
              fix_cov(fixes[0]), x, P);
  ++sum.fixes_used;
  result.fixes.push_back({fixes[0].t, std::nan(""), EkfFixRecord::Use::kInit});
  double t_pose = fixes[0].t;
  double tau_since_node = 0.0;
  std::vector<Node> nodes;
  auto store_node = [&](double vb_dt, int epoch_before) {
    if (!options.rts) {
      tau_since_node = 0.0;
      return;
    }
    Node nd;
    nd.prop_tau = tau_since_node;
    nd.vb_dt = vb_dt;
    nd.epoch_before = epoch_before;
    nd.x = x;
    nd.P = P;
    nodes.push_back(std::move(nd));
    tau_since_node = 0.0;
  };
  store_node(0.0, -1);

  auto propagate_to = [&](double t) {
    const double tau = t - t_pose;
    if (tau > 0.0) filter.PropagatePoseState(tau, x, P);
    tau_since_node += std::max(0.0, tau);
    t_pose = std::max(t_pose, t);
  };

  // Count update of epoch k (its interval (t_{k-1}, t_k]).
  std::vector<int> used;
  std::vector<Eigen::Vector2d> z;
  std::vector<char> force, gated;
  // Per sensor: the start of its current run of gated readings (infinity: its last was used).
  std::vector<double> gated_since(num_sensors, std::numeric_limits<double>::infinity());
  ReadingRules rules;  // the EKF drops low-SQUAL readings (min_squal) instead of down-weighting
  rules.drop_saturated = options.drop_saturated;
  rules.squal_min = options.min_squal;
  rules.squal_drop = true;
  rules.squal_relative = options.squal_relative;
  rules.squal_level_readings = options.squal_level_readings;
  // The levels every estimator sees before epoch k: the tracker has observed epochs 0..k-1.
  SqualLevelTracker squal_levels(rules.squal_level_readings);
  int squal_observed = 0;
  auto count_update = [&](int k) {
    while (UsesSqualLevel(rules) && squal_observed < k) {
      squal_levels.Observe(epochs[squal_observed++]);
    }
    used.clear();
    z.clear();
    for (int i = 0; i < num_sensors; ++i) {
      const OfsReading& r = epochs[k].readings[i];
      const ReadingUse use =
          ClassifyReading(r, rules, rig.sensors[i], rig.limits, epochs[k].t - epochs[k - 1].t,
                          squal_levels.Level(i));
      if (use == ReadingUse::kEmpty) continue;
      if (use == ReadingUse::kOutOfRange) {
        ++sum.readings_out_of_range;
        continue;
      }
      if (use == ReadingUse::kAcrossGap) {
        ++sum.readings_across_gap;
        continue;
      }
      if (!IsUsed(use)) {
        ++sum.readings_dropped;
        continue;
      }
      used.push_back(i);
      z.emplace_back(r.dx, r.dy);
    }
    if (used.empty()) ++sum.epochs_no_reading;
    force.assign(used.size(), 0);
    for (size_t j = 0; j < used.size(); ++j) {
      const double since = gated_since[used[j]];
      force[j] = std::isfinite(since) && epochs[k].t - since > options.count_gate_max_s;
    }
    filter.CountUpdate(used, z, epochs[k].t - epochs[k - 1].t, force, x, P, &gated);
    for (size_t j = 0; j < used.size(); ++j) {
      double& since = gated_since[used[j]];
      if (gated[j]) {
        ++sum.readings_gated;
        if (!std::isfinite(since)) since = epochs[k - 1].t;
      } else {
        ++sum.readings_used;
        since = std::numeric_limits<double>::infinity();
      }
    }
  };

  size_t fi = 1;
  int consecutive_gated = 0;
  // Fixes accepted since the (re-)initialisation: the initialising fix is unconfirmed until one
  // agrees with it. A gated fix right after it means the first fix (or this one) is wrong: the
  // filter restarts at once at the newer one (a wrong first fix must not poison the run; the
  // next fix checks the restart in turn), instead of after reinit_after_gated fixes.
  int accepted_since_init = 0;
  double nis_sum = 0.0;
  int nis_count = 0;
  auto apply_fixes_until = [&](double t_end) {
    for (; fi < fixes.size() && fixes[fi].t <= t_end; ++fi) {
      const CameraFix& f = fixes[fi];
      propagate_to(f.t);
      const Eigen::Matrix3d R = fix_cov(f);
      double nis = 0.0;
      if (filter.CameraUpdate(f, R, x, P, &nis)) {
        result.fixes.push_back({f.t, nis, EkfFixRecord::Use::kUsed});
        consecutive_gated = 0;
        ++accepted_since_init;
        nis_sum += nis;
        ++nis_count;
        ++sum.fixes_used;
        store_node(0.0, -1);
        continue;
      }
      ++sum.fixes_gated;
      ++consecutive_gated;
      result.fixes.push_back({f.t, nis, EkfFixRecord::Use::kGated});
      if (options.reinit_after_gated > 0 &&
          (consecutive_gated >= options.reinit_after_gated || accepted_since_init == 0)) {
        // The state that rejected them is not trusted: an accepted wrong fix (or a wrong first
        // one) is explained as drift, i.e. a wrong bias with a small covariance. Restart at this
        // fix as at the first one; only the twist-rate mean is kept (the counts re-fix it).
        const Eigen::Vector3d v = x.segment<3>(3);
        filter.Init(Eigen::Vector3d(f.T_GB.x(), f.T_GB.y(), f.T_GB.yaw()), R, x, P);
        x.segment<3>(3) = v;
        consecutive_gated = 0;
        accepted_since_init = 0;
        ++sum.reinitialisations;
        ++sum.fixes_used;
        result.fixes.back().use = EkfFixRecord::Use::kReinit;
        store_node(0.0, -1);
      }
    }
  };

  // Bias samples at these output epochs.
  std::vector<char> sample_bias(K, 0);
  {
    double next_t = epochs[std::min(e0, K - 1)].t;
    for (int k = e0; k < K; ++k) {
      if (epochs[k].t >= next_t || k == K - 1) {
        sample_bias[k] = 1;
        while (next_t <= epochs[k].t) next_t += options.bias_output_dt;
      }
    }
  }

  Trajectory& filtered = result.filtered;
  filtered.has_cov = filtered.has_vel = true;
  filtered.points.reserve(K - e0);
  auto output = [&](int k) {
    filtered.points.push_back(MakePoint(epochs[k].t, x, P));
    if (sample_bias[k]) AppendBias(L, epochs[k].t, x, P, result.bias_filtered);
  };

  if (e0 < K) {
    // The interval ending at e0 contains the first fix: its counts give that interval's twist
    // (the first epoch's counts cover an unknown interval and are ignored).
    if (e0 >= 1) {
      count_update(e0);
      store_node(0.0, -1);
    }
    apply_fixes_until(epochs[e0].t);
    for (int k = e0 + 1; k < K; ++k) {
      propagate_to(epochs[k - 1].t);
      output(k - 1);
      const double dt = epochs[k].t - epochs[k - 1].t;
      const bool gap = dt > rig.limits.max_gap_s;
      if (gap) {
        // A time gap: the readings of the interval are left out (ReadingUse::kAcrossGap) and
        // nothing is extrapolated over it; the next fix re-anchors the pose.
        ++sum.time_gaps;
        filter.EnterGap(dt, x, P);
      } else {
        filter.AddTwistBiasNoise(dt, P);
      }
      count_update(k);
      store_node(gap ? 0.0 : dt, k - 1);
      apply_fixes_until(epochs[k].t);
    }
    propagate_to(epochs[K - 1].t);
    output(K - 1);
    store_node(0.0, K - 1);  // terminal node: no measurement
  }
  sum.mean_fix_nis = nis_count > 0 ? nis_sum / nis_count : 0.0;

  if (!options.rts || nodes.empty()) return result;

  // RTS backward pass over the node chain, sub-step by sub-step.
  Trajectory& smoothed = result.smoothed;
  smoothed.has_cov = smoothed.has_vel = true;
  smoothed.points.resize(filtered.points.size());
  std::vector<std::pair<int, std::vector<BiasSample>>> bias_rev;
  auto smoothed_output = [&](int k, const VectorXd& xs, const MatrixXd& Ps) {
    smoothed.points[k - e0] = MakePoint(epochs[k].t, xs, Ps);
    if (sample_bias[k]) {
      std::vector<BiasSample> b;
      AppendBias(L, epochs[k].t, xs, Ps, b);
      bias_rev.emplace_back(k, std::move(b));
    }
  };
  const int n = L.n;
  VectorXd xs = nodes.back().x;
  MatrixXd Ps = nodes.back().P;
  for (int j = static_cast<int>(nodes.size()) - 2; j >= 0; --j) {
    const Node& next = nodes[j + 1];
    const Node& cur = nodes[j];
    // Sub-step 1: pose propagation; sub-step 2: twist/bias random walk (F = I).
    VectorXd xa = cur.x;
    MatrixXd Pa = cur.P;
    Eigen::Matrix<double, 3, 6> A = Eigen::Matrix<double, 3, 6>::Zero();
    A.leftCols<3>().setIdentity();
    if (next.prop_tau > 0.0) filter.PropagatePoseState(next.prop_tau, xa, Pa, &A);
    VectorXd xsa;
    MatrixXd Psa;
    if (next.vb_dt > 0.0) {
      MatrixXd Pb = Pa;
      filter.AddTwistBiasNoise(next.vb_dt, Pb);
      const MatrixXd G = Pb.ldlt().solve(Pa).transpose();  // Pa Pb^-1
      xsa = xa + G * BoxMinus(xs, xa);
      Psa = Pa + G * (Ps - Pb) * G.transpose();
    } else {
      xsa = xs;
      Psa = Ps;
    }
    xsa(2) = WrapAngle(xsa(2));
    Symmetrise(Psa);
    if (next.epoch_before >= 0) smoothed_output(next.epoch_before, xsa, Psa);
    if (next.prop_tau > 0.0) {
      MatrixXd F = MatrixXd::Identity(n, n);
      F.topLeftCorner<3, 6>() = A;
      const MatrixXd G = Pa.ldlt().solve(F * cur.P).transpose();  // P F^T Pa^-1
      xs = cur.x + G * BoxMinus(xsa, xa);
      Ps = cur.P + G * (Psa - Pa) * G.transpose();
    } else {
      xs = xsa;
      Ps = Psa;
    }
    xs(2) = WrapAngle(xs(2));
    Symmetrise(Ps);
  }
  std::reverse(bias_rev.begin(), bias_rev.end());
  for (auto& kb : bias_rev) {
    for (BiasSample& b : kb.second) result.bias_smoothed.push_back(b);
  }
  return result;
}

}  // namespace ofsfuse::baseline
