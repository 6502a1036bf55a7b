#include "eval/metrics.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "core/error.h"

namespace ofsfuse::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kRadToDeg = 180.0 / kPi;

// e^T Sigma^-1 e, NaN when Sigma is not positive definite.
double Nees(const Eigen::Vector3d& e, const Cov3& sigma) {
  const Cov3 sym = 0.5 * (sigma + sigma.transpose());
  Eigen::LLT<Cov3> llt(sym);
  if (llt.info() != Eigen::Success) return kNaN;
  const Eigen::Vector3d w = llt.matrixL().solve(e);
  return w.squaredNorm();
}

}  // namespace

AlignedErrors Align(const Trajectory& truth, const Trajectory& est) {
  if (truth.points.empty()) throw InputError("evaluate: the truth trajectory is empty");
  if (est.points.empty()) throw InputError("evaluate: the estimated trajectory is empty");
  AlignedErrors out;
  out.num_truth = static_cast<int>(truth.points.size());
  const auto& ep = est.points;
  const double t_first = ep.front().t, t_last = ep.back().t;
  size_t j = 0;  // ep[j].t <= t < ep[j+1].t, advanced monotonically
  for (size_t i = 0; i < truth.points.size(); ++i) {
    const TrajectoryPoint& tp = truth.points[i];
    const double t = tp.t;
    if (t < t_first || t > t_last) continue;
    while (j + 1 < ep.size() && ep[j + 1].t <= t) ++j;
    SE2d T_est;
    Cov3 cov = Cov3::Zero();
    if (ep[j].t == t || j + 1 == ep.size()) {
      T_est = ep[j].T_GB;
      cov = ep[j].cov;
    } else {
      const double s = (t - ep[j].t) / (ep[j + 1].t - ep[j].t);
      T_est = Interpolate(ep[j].T_GB, ep[j + 1].T_GB, s);
      cov = (1.0 - s) * ep[j].cov + s * ep[j + 1].cov;
    }
    const Eigen::Vector3d e(T_est.x() - tp.T_GB.x(), T_est.y() - tp.T_GB.y(),
                            WrapAngle(T_est.yaw() - tp.T_GB.yaw()));
    out.t.push_back(t);
    out.truth_index.push_back(static_cast<int>(i));
    out.T_true.push_back(tp.T_GB);
    out.T_est.push_back(T_est);
    out.error.push_back(e);
    out.nees.push_back(est.has_cov ? Nees(e, cov) : kNaN);
  }
  return out;
}

Metrics ComputeMetrics(const AlignedErrors& a, const EvalOptions& options) {
  Metrics m;
  m.num_truth = a.num_truth;
  m.num_evaluated = static_cast<int>(a.t.size());
  m.coverage = a.num_truth > 0 ? double(m.num_evaluated) / a.num_truth : 0.0;
  const int n = m.num_evaluated;
  if (n == 0) {
    m.rmse_x_m = m.rmse_y_m = m.rmse_pos_m = m.rmse_yaw_deg = kNaN;
    m.max_pos_m = m.max_yaw_deg = m.mean_nees = kNaN;
    m.rpe_trans_per_m = m.rpe_rot_per_m = m.rpe_rot_per_rad = kNaN;
    return m;
  }
  double sx = 0, sy = 0, syaw = 0, snees = 0;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector3d& e = a.error[k];
    sx += e.x() * e.x();
    sy += e.y() * e.y();
    syaw += e.z() * e.z();
    m.max_pos_m = std::max(m.max_pos_m, e.head<2>().norm());
    m.max_yaw_deg = std::max(m.max_yaw_deg, std::abs(e.z()) * kRadToDeg);
    if (std::isfinite(a.nees[k])) {
      snees += a.nees[k];
      ++m.num_nees;
    }
  }
  m.rmse_x_m = std::sqrt(sx / n);
  m.rmse_y_m = std::sqrt(sy / n);
  m.rmse_pos_m = std::sqrt((sx + sy) / n);
  m.rmse_yaw_deg = std::sqrt(syaw / n) * kRadToDeg;
  m.mean_nees = m.num_nees > 0 ? snees / m.num_nees : kNaN;

  // Cumulative truth path length and turned angle over the evaluated epochs.
  std::vector<double> s(n, 0.0), ang(n, 0.0);
  for (int k = 1; k < n; ++k) {
    s[k] = s[k - 1] + (a.T_true[k].translation() - a.T_true[k - 1].translation()).norm();
    ang[k] = ang[k - 1] + std::abs(WrapAngle(a.T_true[k].yaw() - a.T_true[k - 1].yaw()));
  }
  auto relative_error = [&](int i, int j) {
    const SE2d rel_true = a.T_true[i].Between(a.T_true[j]);
    const SE2d rel_est = a.T_est[i].Between(a.T_est[j]);
    return rel_true.Between(rel_est);
  };
  double sum_t = 0, sum_rm = 0, sum_rr = 0;
  int j = 0;
  if (options.rpe_segment_m > 0) {
    for (int i = 0; i < n; ++i) {
      if (j <= i) j = i + 1;
      while (j < n && s[j] - s[i] < options.rpe_segment_m) ++j;
      if (j >= n) break;
      const SE2d E = relative_error(i, j);
      const double len = s[j] - s[i];
      sum_t += E.translation().norm() / len;
      sum_rm += std::abs(E.yaw()) / len;
      ++m.num_rpe_trans_segments;
    }
  }
  j = 0;
  if (options.rpe_segment_rad > 0) {
    for (int i = 0; i < n; ++i) {
      if (j <= i) j = i + 1;
      while (j < n && ang[j] - ang[i] < options.rpe_segment_rad) ++j;
      if (j >= n) break;
      const SE2d E = relative_error(i, j);
      sum_rr += std::abs(E.yaw()) / (ang[j] - ang[i]);
      ++m.num_rpe_rot_segments;
    }
  }
  m.rpe_trans_per_m = m.num_rpe_trans_segments > 0 ? sum_t / m.num_rpe_trans_segments : kNaN;
  m.rpe_rot_per_m = m.num_rpe_trans_segments > 0 ? sum_rm / m.num_rpe_trans_segments : kNaN;
  m.rpe_rot_per_rad = m.num_rpe_rot_segments > 0 ? sum_rr / m.num_rpe_rot_segments : kNaN;
  return m;
}

Metrics Evaluate(const Trajectory& truth, const Trajectory& est, const EvalOptions& options) {
  return ComputeMetrics(Align(truth, est), options);
}

// --- chi-square -----------------------------------------------------------------------------

double NormalQuantile(double p) {
  if (!(p > 0.0 && p < 1.0)) throw std::invalid_argument("NormalQuantile: p must be in (0, 1)");
  // Wichura, "Algorithm AS 241: The percentage points of the normal distribution" (PPND16).
  const double q = p - 0.5;
  if (std::abs(q) <= 0.425) {
    const double r = 0.180625 - q * q;
    return q *
           (((((((2509.0809287301226727 * r + 33430.575583588128105) * r + 67265.770927008700853) *
                    r +
                45921.953931549871457) *
                   r +
               13731.693765509461125) *
                  r +
              1971.5909503065514427) *
                 r +
             133.14166789178437745) *
                r +
            3.387132872796366608) /
           (((((((5226.495278852545925 * r + 28729.085735721942674) * r + 39307.89580009271061) *
                    r +
                21213.794301586595867) *
                   r +
               5394.1960214247511077) *
                  r +
              687.1870074920579083) *
                 r +
             42.313330701600911252) *
                r +
            1.0);
  }
  double r = q < 0 ? p : 1.0 - p;
  r = std::sqrt(-std::log(r));
  double val;
  if (r <= 5.0) {
    r -= 1.6;
    val = (((((((7.7454501427834140764e-4 * r + 0.0227238449892691845833) * r +
                0.24178072517745061177) *
                   r +
               1.27045825245236838258) *
                  r +
              3.64784832476320460504) *
                 r +
             5.7694972214606914055) *
                r +
            4.6303378461565452959) *
               r +
           1.42343711074968357734) /
          (((((((1.05075007164441684324e-9 * r + 5.475938084995344946e-4) * r +
                0.0151986665636164571966) *
                   r +
               0.14810397642748007459) *
                  r +
              0.68976733498510000455) *
                 r +
             1.6763848301838038494) *
                r +
            2.05319162663775882187) *
               r +
           1.0);
  } else {
    r -= 5.0;
    val = (((((((2.01033439929228813265e-7 * r + 2.71155556874348757815e-5) * r +
                0.0012426609473880784386) *
                   r +
               0.026532189526576123093) *
                  r +
              0.29656057182850489123) *
                 r +
             1.7848265399172913358) *
                r +
            5.4637849111641143699) *
               r +
           6.6579046435011037772) /
          (((((((2.04426310338993978564e-15 * r + 1.4215117583164458887e-7) * r +
                1.8463183175100546818e-5) *
                   r +
               7.868691311456132591e-4) *
                  r +
              0.0148753612908506148525) *
                 r +
             0.13692988092273580531) *
                r +
            0.59983220655588793769) *
               r +
           1.0);
  }
  return q < 0 ? -val : val;
}

namespace {
// Regularised lower incomplete gamma P(a, x) (Numerical Recipes gser / gcf).
double GammaP(double a, double x) {
  if (x <= 0.0) return 0.0;
  const double gln = std::lgamma(a);
  if (x < a + 1.0) {
    double ap = a, sum = 1.0 / a, del = sum;
    for (int n = 0; n < 1000; ++n) {
      ap += 1.0;
      del *= x / ap;
      sum += del;
      if (std::abs(del) < std::abs(sum) * 1e-16) break;
    }
    return sum * std::exp(-x + a * std::log(x) - gln);
  }
  // Continued fraction for Q(a, x) (modified Lentz).
  const double fpmin = 1e-300;
  double b = x + 1.0 - a, c = 1.0 / fpmin, d = 1.0 / b, h = d;
  for (int i = 1; i < 1000; ++i) {
    const double an = -i * (i - a);
    b += 2.0;
    d = an * d + b;
    if (std::abs(d) < fpmin) d = fpmin;
    c = b + an / c;
    if (std::abs(c) < fpmin) c = fpmin;
    d = 1.0 / d;
    const double del = d * c;
    h *= del;
    if (std::abs(del - 1.0) < 1e-16) break;
  }
  return 1.0 - std::exp(-x + a * std::log(x) - gln) * h;
}
}  // namespace

double ChiSquareCdf(double x, int dof) {
  if (dof < 1) throw std::invalid_argument("ChiSquareCdf: dof must be >= 1");
  return GammaP(0.5 * dof, 0.5 * x);
}

double ChiSquareQuantile(double p, int dof) {
  if (dof < 1) throw std::invalid_argument("ChiSquareQuantile: dof must be >= 1");
  if (!(p > 0.0 && p < 1.0)) throw std::invalid_argument("ChiSquareQuantile: p must be in (0, 1)");
  const double k = dof;
  const double z = NormalQuantile(p);
  const double h = 2.0 / (9.0 * k);
  double x = k * std::pow(std::max(1.0 - h + z * std::sqrt(h), 1e-3), 3);
  // Safeguarded Newton on F(x) - p with the chi2 density; bracket [lo, hi] kept for bisection.
  double lo = 0.0, hi = std::numeric_limits<double>::infinity();
  const double a = 0.5 * k, log_norm = std::lgamma(a) + a * std::log(2.0);
  for (int it = 0; it < 200; ++it) {
    const double f = ChiSquareCdf(x, dof) - p;
    if (f < 0)
      lo = x;
    else
      hi = x;
    const double pdf = std::exp((a - 1.0) * std::log(x) - 0.5 * x - log_norm);
    double x_new = pdf > 0 ? x - f / pdf : kNaN;
    if (!(x_new > lo && x_new < hi)) x_new = std::isfinite(hi) ? 0.5 * (lo + hi) : 2.0 * x;
    if (std::abs(x_new - x) <= 1e-13 * x) return x_new;
    x = x_new;
  }
  return x;
}

NeesConsistency EvaluateNeesConsistency(const std::vector<std::vector<double>>& nees,
                                        double confidence, int dof) {
  if (nees.empty()) throw InputError("NEES consistency: no seeds");
  if (!(confidence > 0 && confidence < 1)) throw InputError("NEES consistency: bad confidence");
  NeesConsistency c;
  c.num_seeds = static_cast<int>(nees.size());
  c.num_epochs = static_cast<int>(nees.front().size());
  c.dof = dof;
  for (const auto& run : nees) {
    if (static_cast<int>(run.size()) != c.num_epochs)
      throw InputError("NEES consistency: seeds have different numbers of epochs");
  }
  if (c.num_epochs == 0) throw InputError("NEES consistency: no epochs");
  const int M = c.num_seeds;
  c.band_lo = ChiSquareQuantile(0.5 * (1.0 - confidence), dof * M) / M;
  c.band_hi = ChiSquareQuantile(0.5 * (1.0 + confidence), dof * M) / M;
  int inside = 0, above = 0, below = 0;
  double total = 0;
  for (int k = 0; k < c.num_epochs; ++k) {
    double sum = 0;
    for (int m = 0; m < M; ++m) {
      const double v = nees[m][k];
      if (!std::isfinite(v)) throw InputError("NEES consistency: non-finite NEES value");
      sum += v;
    }
    total += sum;
    const double avg = sum / M;
    if (avg < c.band_lo)
      ++below;
    else if (avg > c.band_hi)
      ++above;
    else
      ++inside;
  }
  c.fraction_inside = double(inside) / c.num_epochs;
  c.fraction_above = double(above) / c.num_epochs;
  c.fraction_below = double(below) / c.num_epochs;
  c.mean_nees = total / (double(M) * c.num_epochs);
  return c;
}

}  // namespace ofsfuse::eval
