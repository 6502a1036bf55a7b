// Evaluation without ground truth: against the camera fixes, each held out of the estimate it is
// compared with (leave-one-out), or, for long runs, K-fold (fix j in fold j mod K; the estimator
// runs once per fold without that fold's fixes and is compared at each held-out fix). A fix that
// the estimator also used would be compared with itself, which says nothing.
//
// The errors e = est(t_j) - fix_j (additive in G, yaw wrapped, the estimate interpolated at t_j
// along the constant twist, exactly as eval::Align does against truth) include the fix's own
// noise: RMSE^2 ~ (estimate error)^2 + (camera noise)^2. The consistency number replaces the
// NEES by the held-out NIS e^T (Sigma_est(t_j) + R_j)^-1 e (expectation 3 when both covariances
// are right; NaN when the estimate has no covariance). K-fold with K = number of fixes is
// leave-one-out. Removing every K-th fix widens the gaps between the remaining fixes by a factor
// K/(K-1) at most, so the K-fold errors are close to (slightly above) the leave-one-out ones.
#pragma once

#include <functional>
#include <vector>

#include "core/rig.h"
#include "core/types.h"
#include "eval/metrics.h"

namespace ofsfuse::pipeline {

// Runs an estimator on a subset of the fixes. May throw InputError (e.g. no fix left inside the
// log): that fold is counted as failed and its fixes are not evaluated (coverage < 1).
using FixEstimator = std::function<Trajectory(const std::vector<CameraFix>& fixes)>;

// The fixes as a trajectory (cov = the fix's, or the rig's camera sigmas), the reference grid.
Trajectory FixesAsTrajectory(const std::vector<CameraFix>& fixes, const Rig& rig);

struct CrossValidationResult {
  int folds = 0, failed_folds = 0;
  // Errors at the held-out fixes, sorted by t; nees holds the held-out NIS defined above;
  // truth_index is the index of the fix.
  eval::AlignedErrors aligned;
  // The same at the fixes excluded from the metrics (evaluate mask false), e.g. outliers.
  eval::AlignedErrors excluded;
  // eval::ComputeMetrics over `aligned` (num_truth = number of evaluated fixes; mean_nees =
  // mean NIS).
  eval::Metrics metrics;
};

// folds <= 0 or >= fixes.size(): leave-one-out. InputError with fewer than 2 fixes. evaluate
// (nullptr: all) selects the fixes that enter the metrics: the others are still held out in
// their fold (and used to train the other folds) but their errors go to `excluded`: a gross
// outlier fix says how wrong the camera was, not the estimator.
CrossValidationResult CrossValidate(const Rig& rig, const std::vector<CameraFix>& fixes, int folds,
                                    const FixEstimator& estimator,
                                    const eval::EvalOptions& options = {},
                                    const std::vector<bool>* evaluate = nullptr);

}  // namespace ofsfuse::pipeline
