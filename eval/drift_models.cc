#include "eval/drift_models.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>

#include <Eigen/Cholesky>

#include "core/error.h"
#include "core/se2.h"

namespace ofsfuse::eval {
namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}  // namespace

FoldScheme ParseFoldScheme(const std::string& s) {
  if (s == "interleaved") return FoldScheme::kInterleaved;
  if (s == "contiguous") return FoldScheme::kContiguous;
  throw InputError("unknown fold scheme '" + s + "' (expected interleaved|contiguous)");
}

std::string ToString(FoldScheme s) {
  return s == FoldScheme::kInterleaved ? "interleaved" : "contiguous";
}

std::vector<int> AssignFolds(int num_fixes, int k, FoldScheme scheme) {
  if (k < 2) throw InputError("--folds: need at least 2 folds, got " + std::to_string(k));
  if (k > num_fixes) {
    throw InputError("--folds: " + std::to_string(k) + " folds but only " +
                     std::to_string(num_fixes) + " camera fixes in the OFS span");
  }
  std::vector<int> fold(num_fixes);
  for (int j = 0; j < num_fixes; ++j) {
    // Contiguous: block f holds fixes [f N / k, (f + 1) N / k).
    fold[j] = scheme == FoldScheme::kInterleaved
                  ? j % k
                  : static_cast<int>((static_cast<long long>(j) * k) / num_fixes);
  }
  return fold;
}

HeldOutResidual PredictFix(const Trajectory& est, const CameraFix& fix,
                           const Eigen::Matrix3d& fix_cov) {
  const auto& pts = est.points;
  if (!est.has_cov || pts.empty()) throw InputError("held-out prediction needs a covariance");
  if (fix.t < pts.front().t || fix.t > pts.back().t) {
    throw InputError("held-out fix at t=" + std::to_string(fix.t) + " outside the estimate");
  }
  const auto it = std::upper_bound(pts.begin(), pts.end(), fix.t,
                                   [](double t, const TrajectoryPoint& p) { return t < p.t; });
  size_t j = static_cast<size_t>(it - pts.begin());
  j = j == 0 ? 0 : j - 1;
  SE2d T = pts[j].T_GB;
  Eigen::Matrix3d P = pts[j].cov;
  if (j + 1 < pts.size() && fix.t > pts[j].t) {
    const double s = (fix.t - pts[j].t) / (pts[j + 1].t - pts[j].t);
    T = Interpolate(pts[j].T_GB, pts[j + 1].T_GB, s);
    P = (1.0 - s) * pts[j].cov + s * pts[j + 1].cov;
  }
  HeldOutResidual r;
  r.t = fix.t;
  r.error << T.x() - fix.T_GB.x(), T.y() - fix.T_GB.y(), WrapAngle(T.yaw() - fix.T_GB.yaw());
  r.cov_pred = P;
  r.cov_fix = fix_cov;
  const Eigen::Matrix3d S = 0.5 * ((P + fix_cov) + (P + fix_cov).transpose());
  const Eigen::LLT<Eigen::Matrix3d> llt(S);
  if (llt.info() != Eigen::Success) {
    throw InputError("held-out fix at t=" + std::to_string(fix.t) +
                     ": predicted covariance not positive definite");
  }
  r.nees = r.error.dot(llt.solve(r.error));
  const Eigen::Matrix3d L = llt.matrixL();
  const double log_det = 2.0 * L.diagonal().array().log().sum();
  r.nll = 0.5 * (r.nees + log_det + 3.0 * std::log(2.0 * kPi));
  return r;
}

HeldOutScore ScoreHeldOut(const std::vector<HeldOutResidual>& residuals) {
  HeldOutScore s;
  s.n = static_cast<int>(residuals.size());
  if (s.n == 0) {
    s.rmse_pos_m = s.rmse_yaw_deg = s.mean_nees = s.mean_nll = kNaN;
    s.excess_rms_pos_m = s.predicted_rms_pos_m = kNaN;
    return s;
  }
  double pos2 = 0, yaw2 = 0, nees = 0, nll = 0, fix_tr = 0, pred_tr = 0;
  for (const HeldOutResidual& r : residuals) {
    pos2 += r.error.head<2>().squaredNorm();
    yaw2 += r.error(2) * r.error(2);
    nees += r.nees;
    nll += r.nll;
    fix_tr += r.cov_fix(0, 0) + r.cov_fix(1, 1);
    pred_tr += r.cov_pred(0, 0) + r.cov_pred(1, 1);
  }
  s.rmse_pos_m = std::sqrt(pos2 / s.n);
  s.rmse_yaw_deg = std::sqrt(yaw2 / s.n) * 180.0 / kPi;
  s.mean_nees = nees / s.n;
  s.mean_nll = nll / s.n;
  s.excess_rms_pos_m = std::sqrt(std::max(0.0, (pos2 - fix_tr) / s.n));
  s.predicted_rms_pos_m = std::sqrt(pred_tr / s.n);
  return s;
}

std::vector<int> RankByNll(const std::vector<double>& nll) {
  std::vector<int> order(nll.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    const bool na = std::isnan(nll[a]), nb = std::isnan(nll[b]);
    if (na != nb) return nb;  // non-NaN first
    return !na && nll[a] < nll[b];
  });
  std::vector<int> rank(nll.size());
  for (size_t r = 0; r < order.size(); ++r) rank[order[r]] = static_cast<int>(r) + 1;
  return rank;
}

BiasIncrementStats EmpiricalBiasIncrements(const std::vector<BiasSample>& bias) {
  std::map<int, std::vector<const BiasSample*>> per_sensor;
  for (const BiasSample& b : bias) per_sensor[b.sensor].push_back(&b);
  double sum_b = 0, sum_s = 0;
  BiasIncrementStats st;
  for (auto& [sensor, v] : per_sensor) {
    std::sort(v.begin(), v.end(), [](auto* a, auto* b) { return a->t < b->t; });
    for (size_t j = 1; j < v.size(); ++j) {
      const double dt = v[j]->t - v[j - 1]->t;
      if (!(dt > 0)) continue;
      // Increment / sqrt(dt) has variance q for a random walk of density q^(1/2); pool the axes.
      if (v[j]->has_additive && v[j - 1]->has_additive) {
        sum_b += (v[j]->b - v[j - 1]->b).squaredNorm() / dt;
        st.n_additive += 2;
      }
      if (v[j]->has_scale && v[j - 1]->has_scale) {
        sum_s += (v[j]->s - v[j - 1]->s).squaredNorm() / dt;
        st.n_scale += 2;
      }
    }
  }
  st.additive_sd_per_sqrt_s = st.n_additive > 0 ? std::sqrt(sum_b / st.n_additive) : kNaN;
  st.scale_sd_per_sqrt_s = st.n_scale > 0 ? std::sqrt(sum_s / st.n_scale) : kNaN;
  return st;
}

double CameraRmsPosition(const std::vector<Eigen::Matrix3d>& fix_covs) {
  if (fix_covs.empty()) return kNaN;
  double tr = 0;
  for (const Eigen::Matrix3d& c : fix_covs) tr += c(0, 0) + c(1, 1);
  return std::sqrt(tr / fix_covs.size());
}

}  // namespace ofsfuse::eval
