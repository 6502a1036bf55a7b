#include "eval/drift_maneuver.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

#include <Eigen/Cholesky>
#include <Eigen/Dense>

#include "core/error.h"
#include "core/se2.h"
#include "eval/metrics.h"

namespace ofsfuse::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Per-cluster numerator and denominator sums of one ratio.
struct Clusters {
  std::vector<double> num, den;
  void Open() {
    num.push_back(0.0);
    den.push_back(0.0);
  }
  void Add(double n, double d) {
    num.back() += n;
    den.back() += d;
  }
};

RatioCi Ratio(const Clusters& c, double min_den) {
  RatioCi r;
  double sn = 0, sd = 0;
  int n = 0;
  for (size_t g = 0; g < c.num.size(); ++g) {
    if (c.den[g] <= 0.0) continue;
    sn += c.num[g];
    sd += c.den[g];
    ++n;
  }
  r.clusters = n;
  if (n < 2 || !(sd >= min_den) || sd <= 0.0) {
    r.value = r.lo = r.hi = kNaN;
    return r;
  }
  r.value = sn / sd;
  double ss = 0;
  for (size_t g = 0; g < c.num.size(); ++g) {
    if (c.den[g] <= 0.0) continue;
    ss += std::pow(c.num[g] - r.value * c.den[g], 2);
  }
  const double se = std::sqrt(n / (n - 1.0) * ss) / sd;
  const double tq = StudentTQuantile(0.975, n - 1);
  r.lo = r.value - tq * se;
  r.hi = r.value + tq * se;
  return r;
}

}  // namespace

std::string ToString(MotionClass c) {
  switch (c) {
    case MotionClass::kStill: return "still";
    case MotionClass::kTranslation: return "translation";
    case MotionClass::kRotation: return "rotation";
    case MotionClass::kRotoTranslation: return "roto-translation";
  }
  return "still";
}

double StudentTQuantile(double p, int dof) {
  if (dof < 1 || !(p > 0.0 && p < 1.0)) return kNaN;
  if (dof == 1) return std::tan(kPi * (p - 0.5));
  if (dof == 2) return (2.0 * p - 1.0) / std::sqrt(2.0 * p * (1.0 - p));
  const double x = NormalQuantile(p), n = dof;
  const double x2 = x * x, x3 = x2 * x, x5 = x3 * x2, x7 = x5 * x2, x9 = x7 * x2;
  const double g1 = (x3 + x) / 4.0;
  const double g2 = (5 * x5 + 16 * x3 + 3 * x) / 96.0;
  const double g3 = (3 * x7 + 19 * x5 + 17 * x3 - 15 * x) / 384.0;
  const double g4 = (79 * x9 + 776 * x7 + 1482 * x5 - 1920 * x3 - 945 * x) / 92160.0;
  return x + g1 / n + g2 / (n * n) + g3 / (n * n * n) + g4 / (n * n * n * n);
}

std::vector<MotionClass> ClassifyMotion(const Trajectory& traj,
                                        const SegmentationOptions& o) {
  if (!traj.has_vel) throw InputError("motion segmentation needs the trajectory's velocity");
  const auto& p = traj.points;
  const int n = static_cast<int>(p.size());
  std::vector<MotionClass> labels(n, MotionClass::kStill);
  if (n == 0) return labels;
  // Prefix sums for the centred moving average.
  std::vector<Eigen::Vector3d> cum(n + 1, Eigen::Vector3d::Zero());
  for (int k = 0; k < n; ++k) cum[k + 1] = cum[k] + p[k].vel_B;
  const double half = 0.5 * std::max(0.0, o.smoothing_window_s);
  int lo = 0, hi = 0;  // window [lo, hi)
  for (int k = 0; k < n; ++k) {
    while (lo < k && p[lo].t < p[k].t - half) ++lo;
    if (hi < k + 1) hi = k + 1;
    while (hi < n && p[hi].t <= p[k].t + half) ++hi;
    const Eigen::Vector3d v = (cum[hi] - cum[lo]) / double(hi - lo);
    const double speed = v.head<2>().norm(), u = std::abs(v(2)) * o.rotation_radius_m;
    const bool moving = speed >= o.still_speed_m_s;
    const bool turning = std::abs(v(2)) >= o.still_yaw_rate_rad_s;
    if (moving && turning) {
      labels[k] = u < o.purity * speed   ? MotionClass::kTranslation
                  : speed < o.purity * u ? MotionClass::kRotation
                                         : MotionClass::kRotoTranslation;
    } else {
      labels[k] = moving ? MotionClass::kTranslation
                         : (turning ? MotionClass::kRotation : MotionClass::kStill);
    }
  }
  // Merge short runs into the preceding run (the first run into the following one).
  if (o.min_run_s > 0.0) {
    bool changed = true;
    for (int pass = 0; pass < 4 && changed; ++pass) {
      changed = false;
      const std::vector<MotionSegment> segs = Segments(traj, labels);
      for (size_t s = 0; s < segs.size(); ++s) {
        if (segs.size() < 2) break;
        const double len = segs[s].t_end - segs[s].t_start +
                           (segs[s].last + 1 < n ? p[segs[s].last + 1].t - p[segs[s].last].t : 0);
        if (len >= o.min_run_s) continue;
        const MotionClass to = s > 0 ? labels[segs[s - 1].last] : labels[segs[s + 1].first];
        if (to == segs[s].label) continue;
        for (int k = segs[s].first; k <= segs[s].last; ++k) labels[k] = to;
        changed = true;
      }
    }
  }
  return labels;
}

std::vector<MotionSegment> Segments(const Trajectory& traj,
                                    const std::vector<MotionClass>& labels) {
  std::vector<MotionSegment> segs;
  const int n = std::min<int>(traj.points.size(), labels.size());
  for (int k = 0; k < n; ++k) {
    if (segs.empty() || labels[k] != segs.back().label) {
      MotionSegment s;
      s.label = labels[k];
      s.first = k;
      s.t_start = traj.points[k].t;
      segs.push_back(s);
    }
    segs.back().last = k;
    segs.back().t_end = traj.points[k].t;
  }
  return segs;
}

std::vector<ClassDrift> DriftByClass(const Rig& rig, const OfsLog& log, const Trajectory& traj,
                                     const std::vector<MotionClass>& labels,
                                     const std::vector<BiasSample>& bias,
                                     const DriftRateOptions& o) {
  const int n = static_cast<int>(log.epochs.size());
  if (static_cast<int>(traj.points.size()) != n || static_cast<int>(labels.size()) != n) {
    throw InputError("drift by class: trajectory, labels and OFS log differ in length");
  }
  const int ns = static_cast<int>(rig.sensors.size());
  // Per-epoch twist xi_k (k >= 1) and its centred moving average over direction_window_s.
  std::vector<Eigen::Vector3d> xi(n, Eigen::Vector3d::Zero()), xi_avg(n, Eigen::Vector3d::Zero());
  for (int k = 1; k < n; ++k) xi[k] = traj.points[k - 1].T_GB.Between(traj.points[k].T_GB).Log();
  {
    std::vector<Eigen::Vector3d> cum(n + 1, Eigen::Vector3d::Zero());
    for (int k = 0; k < n; ++k) cum[k + 1] = cum[k] + xi[k];
    const double half = 0.5 * std::max(0.0, o.direction_window_s);
    int lo = 1, hi = 1;  // window [lo, hi) over k >= 1
    for (int k = 1; k < n; ++k) {
      while (lo < k && traj.points[lo].t < traj.points[k].t - half) ++lo;
      if (hi < k + 1) hi = k + 1;
      while (hi < n && traj.points[hi].t <= traj.points[k].t + half) ++hi;
      xi_avg[k] = (cum[hi] - cum[lo]) / double(hi - lo);
    }
  }
  std::vector<ClassDrift> out;
  for (int i = 0; i < ns; ++i) {
    const OfsSensor& sensor = rig.sensors[i];
    for (int c = 0; c < kNumMotionClasses; ++c) {
      ClassDrift d;
      d.sensor = i;
      d.label = static_cast<MotionClass>(c);
      Clusters loss, loss_frac, loss_rad, rx, ry;
      // Sums per cluster: a new cluster at every entry into the class or every cluster_s.
      double cluster_start = -1e300;
      int prev_k = -2;
      for (int k = 1; k < n; ++k) {
        // Reading k covers (t_k-1, t_k]: its class is the label of epoch k.
        if (static_cast<int>(labels[k]) != c) continue;
        const OfsReading& r = log.epochs[k].readings[i];
        if (!r.valid) continue;
        const double t = log.epochs[k].t, dt = t - log.epochs[k - 1].t;
        if (k != prev_k + 1 || t - cluster_start > o.cluster_s) {
          for (Clusters* cl : {&loss, &loss_frac, &loss_rad, &rx, &ry}) cl->Open();
          cluster_start = t;
        }
        prev_k = k;
        const Eigen::Vector2d c_pred = PredictCounts<double>(sensor, xi[k]);
        const Eigen::Vector2d res = Eigen::Vector2d(r.dx, r.dy) - c_pred;
        const Eigen::Vector2d c_dir = PredictCounts<double>(sensor, xi_avg[k]);
        const double cn = c_dir.norm();
        const Eigen::Vector2d u = cn > 1e-12 ? Eigen::Vector2d(c_dir / cn) : Eigen::Vector2d::Zero();
        const double lost = -res.dot(u);
        const double travel = sensor.scale_m_per_count * c_pred.dot(u);
        const double turn = xi_avg[k](2) >= 0.0 ? xi[k](2) : -xi[k](2);
        loss.Add(lost, travel);
        loss_frac.Add(sensor.scale_m_per_count * lost, travel);
        loss_rad.Add(lost, turn);
        rx.Add(res.x(), dt);
        ry.Add(res.y(), dt);
        ++d.readings;
        d.duration_s += dt;
        d.travel_m += travel;
        d.turn_rad += turn;
      }
      d.loss_per_m = Ratio(loss, o.min_travel_m);
      d.loss_fraction = Ratio(loss_frac, o.min_travel_m);
      d.loss_per_rad = Ratio(loss_rad, o.min_turn_rad);
      d.rate_x = Ratio(rx, o.min_duration_s);
      d.rate_y = Ratio(ry, o.min_duration_s);

      // Bias growth: node pairs of this sensor whose whole interval carries label c.
      std::vector<const BiasSample*> nodes;
      for (const BiasSample& b : bias) {
        if (b.sensor == i) nodes.push_back(&b);
      }
      std::sort(nodes.begin(), nodes.end(), [](auto* a, auto* b) { return a->t < b->t; });
      Clusters bx, by;
      if (!nodes.empty()) {
        const bool scale = nodes.front()->has_scale;
        d.bias_rate_unit = scale ? "1/s" : "counts/s^2";
        for (size_t j = 0; j + 1 < nodes.size(); ++j) {
          const double t0 = nodes[j]->t, t1 = nodes[j + 1]->t;
          const auto first = std::lower_bound(
              traj.points.begin(), traj.points.end(), t0,
              [](const TrajectoryPoint& p, double t) { return p.t < t; });
          bool all = first != traj.points.end() && first->t < t1;
          for (auto it = first; all && it != traj.points.end() && it->t < t1; ++it) {
            all = static_cast<int>(labels[it - traj.points.begin()]) == c;
          }
          if (!all) continue;
          const Eigen::Vector2d du =
              scale ? Eigen::Vector2d(nodes[j + 1]->s - nodes[j]->s)
                    : Eigen::Vector2d(nodes[j + 1]->b - nodes[j]->b);
          bx.Open();
          by.Open();
          bx.Add(du.x(), t1 - t0);
          by.Add(du.y(), t1 - t0);
        }
      }
      d.bias_rate_x = Ratio(bx, o.min_duration_s);
      d.bias_rate_y = Ratio(by, o.min_duration_s);
      out.push_back(d);
    }
  }
  if (o.interval_edges_s.size() < 2) return out;

  // Interval regression of the loss per metre (see the header): per sensor, per interval j
  // between consecutive edges, L_j = sum_c D_jc R_c + e_j over the classes with enough travel.
  const std::vector<double>& edges = o.interval_edges_s;
  const int m = static_cast<int>(edges.size()) - 1;
  for (int i = 0; i < ns; ++i) {
    const OfsSensor& sensor = rig.sensors[i];
    Eigen::VectorXd L = Eigen::VectorXd::Zero(m);
    Eigen::MatrixXd D = Eigen::MatrixXd::Zero(m, kNumMotionClasses);
    Eigen::MatrixXd Th = Eigen::MatrixXd::Zero(m, kNumMotionClasses);
    for (int k = 1; k < n; ++k) {
      const OfsReading& r = log.epochs[k].readings[i];
      if (!r.valid) continue;
      const double t = log.epochs[k].t;
      const int j = static_cast<int>(std::upper_bound(edges.begin(), edges.end(), t) -
                                     edges.begin()) - 1;
      if (j < 0 || j >= m) continue;
      const Eigen::Vector2d c_pred = PredictCounts<double>(sensor, xi[k]);
      const Eigen::Vector2d c_dir = PredictCounts<double>(sensor, xi_avg[k]);
      const double cn = c_dir.norm();
      const Eigen::Vector2d u = cn > 1e-12 ? Eigen::Vector2d(c_dir / cn) : Eigen::Vector2d::Zero();
      const int c = static_cast<int>(labels[k]);
      L[j] += -(Eigen::Vector2d(r.dx, r.dy) - c_pred).dot(u);
      D(j, c) += sensor.scale_m_per_count * c_pred.dot(u);
      Th(j, c) += xi_avg[k](2) >= 0.0 ? xi[k](2) : -xi[k](2);
    }
    std::vector<int> cols;
    for (int c = 0; c < kNumMotionClasses; ++c) {
      if (D.col(c).sum() >= o.min_travel_m) cols.push_back(c);
    }
    const int p = static_cast<int>(cols.size());
    if (p == 0) continue;
    Eigen::MatrixXd A(m, p);
    for (int q = 0; q < p; ++q) A.col(q) = D.col(cols[q]);
    // Intervals with no travel in any kept class carry no information.
    std::vector<int> rows;
    for (int j = 0; j < m; ++j) {
      if (A.row(j).cwiseAbs().sum() > 0.0) rows.push_back(j);
    }
    const int mr = static_cast<int>(rows.size());
    for (int q = 0; q < p; ++q) {
      ClassDrift& d = out[i * kNumMotionClasses + cols[q]];
      d.loss_per_m = d.loss_fraction = d.loss_per_rad = RatioCi{kNaN, kNaN, kNaN, mr};
    }
    if (mr - p < 2) continue;
    Eigen::MatrixXd Ar(mr, p);
    Eigen::VectorXd Lr(mr);
    for (int j = 0; j < mr; ++j) {
      Ar.row(j) = A.row(rows[j]);
      Lr[j] = L[rows[j]];
    }
    const Eigen::MatrixXd AtA = Ar.transpose() * Ar;
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(AtA);
    if (ldlt.info() != Eigen::Success || ldlt.rcond() < 1e-12) continue;
    const Eigen::VectorXd R = ldlt.solve(Ar.transpose() * Lr);
    const Eigen::VectorXd e = Lr - Ar * R;
    Eigen::MatrixXd meat = Eigen::MatrixXd::Zero(p, p);
    for (int j = 0; j < mr; ++j) meat += e[j] * e[j] * Ar.row(j).transpose() * Ar.row(j);
    const Eigen::MatrixXd inv = ldlt.solve(Eigen::MatrixXd::Identity(p, p));
    const Eigen::MatrixXd V = inv * meat * inv * (double(mr) / (mr - p));
    const double tq = StudentTQuantile(0.975, mr - p);
    for (int q = 0; q < p; ++q) {
      ClassDrift& d = out[i * kNumMotionClasses + cols[q]];
      const double se = std::sqrt(std::max(0.0, V(q, q)));
      d.loss_per_m = RatioCi{R[q], R[q] - tq * se, R[q] + tq * se, mr};
      const double km = sensor.scale_m_per_count;
      d.loss_fraction = RatioCi{km * R[q], km * (R[q] - tq * se), km * (R[q] + tq * se), mr};
      const double turn = Th.col(cols[q]).sum(), travel = D.col(cols[q]).sum();
      if (turn >= o.min_turn_rad) {
        const double f = travel / turn;  // metres per radian of the class
        d.loss_per_rad = RatioCi{f * R[q], f * (R[q] - tq * se), f * (R[q] + tq * se), mr};
      }
    }
  }
  return out;
}

}  // namespace ofsfuse::eval
