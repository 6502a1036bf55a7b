#include "pipeline/cross_validation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include <Eigen/Cholesky>

#include "core/error.h"

namespace ofsfuse::pipeline {
namespace {

// Covariance of est at t, linear between the bracketing stamps (as eval::Align). False when the
// estimate has none or t is outside it.
bool CovAt(const Trajectory& est, double t, Cov3* cov) {
  if (!est.has_cov || est.points.empty()) return false;
  const auto& p = est.points;
  if (t < p.front().t || t > p.back().t) return false;
  auto it = std::lower_bound(p.begin(), p.end(), t,
                             [](const TrajectoryPoint& a, double v) { return a.t < v; });
  if (it->t == t) {
    *cov = it->cov;
    return true;
  }
  const TrajectoryPoint& b = *it;
  const TrajectoryPoint& a = *(it - 1);
  const double s = (t - a.t) / (b.t - a.t);
  *cov = (1.0 - s) * a.cov + s * b.cov;
  return true;
}

}  // namespace

Trajectory FixesAsTrajectory(const std::vector<CameraFix>& fixes, const Rig& rig) {
  Trajectory t;
  t.has_cov = true;
  for (const CameraFix& f : fixes) {
    TrajectoryPoint p;
    p.t = f.t;
    p.T_GB = f.T_GB;
    p.cov = CameraFixCovariance(rig, f);
    t.points.push_back(p);
  }
  return t;
}

CrossValidationResult CrossValidate(const Rig& rig, const std::vector<CameraFix>& fixes, int folds,
                                    const FixEstimator& estimator,
                                    const eval::EvalOptions& options,
                                    const std::vector<bool>* evaluate) {
  const int n = static_cast<int>(fixes.size());
  if (evaluate && static_cast<int>(evaluate->size()) != n) {
    throw std::invalid_argument("CrossValidate: evaluate mask size differs from the fixes");
  }
  if (n < 2) {
    throw InputError("cross-validation against the camera needs at least 2 fixes, got " +
                     std::to_string(n));
  }
  const int k = (folds <= 0 || folds >= n) ? n : folds;
  CrossValidationResult r;
  r.folds = k;
  struct Row {
    double t;
    int index;
    SE2d T_true, T_est;
    Eigen::Vector3d e;
    double nis;
  };
  std::vector<Row> rows;
  for (int fold = 0; fold < k; ++fold) {
    std::vector<CameraFix> train, held;
    for (int j = 0; j < n; ++j) (j % k == fold ? held : train).push_back(fixes[j]);
    Trajectory est;
    try {
      est = estimator(train);
    } catch (const InputError&) {
      ++r.failed_folds;
      continue;
    }
    if (est.points.empty()) {
      ++r.failed_folds;
      continue;
    }
    const Trajectory ref = FixesAsTrajectory(held, rig);
    const eval::AlignedErrors a = eval::Align(ref, est);
    for (size_t i = 0; i < a.t.size(); ++i) {
      const int h = a.truth_index[i];
      Row row{a.t[i], h * k + fold, a.T_true[i], a.T_est[i], a.error[i],
              std::numeric_limits<double>::quiet_NaN()};
      Cov3 c;
      if (CovAt(est, a.t[i], &c)) {
        const Cov3 s = c + ref.points[h].cov;
        const Eigen::LLT<Cov3> llt(0.5 * (s + s.transpose()));
        if (llt.info() == Eigen::Success) row.nis = a.error[i].dot(llt.solve(a.error[i]));
      }
      rows.push_back(row);
    }
  }
  std::sort(rows.begin(), rows.end(), [](const Row& a, const Row& b) { return a.t < b.t; });
  int num_evaluated = n;
  if (evaluate) num_evaluated = static_cast<int>(std::count(evaluate->begin(), evaluate->end(), true));
  r.aligned.num_truth = num_evaluated;
  r.excluded.num_truth = n - num_evaluated;
  for (const Row& row : rows) {
    eval::AlignedErrors& al = (!evaluate || (*evaluate)[row.index]) ? r.aligned : r.excluded;
    al.t.push_back(row.t);
    al.truth_index.push_back(row.index);
    al.T_true.push_back(row.T_true);
    al.T_est.push_back(row.T_est);
    al.error.push_back(row.e);
    al.nees.push_back(row.nis);
  }
  r.metrics = eval::ComputeMetrics(r.aligned, options);
  return r;
}

}  // namespace ofsfuse::pipeline
