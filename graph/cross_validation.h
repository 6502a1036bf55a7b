// k-fold cross-validation of the bias models on held-out camera fixes, and the camera-rate
// planner's decimated solves (issue 7, parts 1 and 3): the orchestration of the batch smoother.
// The scores, folds and decimation are eval/drift_models.h and eval/drift_planner.h (values
// only); this file only runs BatchSmoother on subsets of the fixes.
#pragma once

#include <ostream>
#include <vector>

#include "core/bias_model.h"
#include "eval/drift_models.h"
#include "eval/drift_planner.h"
#include "graph/batch_smoother.h"

namespace ofsfuse::graph {

struct CrossValidationOptions {
  // Base smoother options; bias_model is set per model and covariance forced on (the NLL needs
  // the marginal covariance at the held-out fix), progress is not forwarded.
  BatchSmootherOptions smoother;
  // Number of folds k (>= 2, <= the fixes in the OFS span). Cost: k + 1 solves with covariance
  // per model (k folds and the full fit). Default 5.
  int folds = 5;
  eval::FoldScheme scheme = eval::FoldScheme::kInterleaved;
  std::vector<BiasModel> models = {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                                   BiasModel::kAdditiveScale};
  // Also fit each model with all fixes (ModelEvaluation::full, empirical). Cost: one solve per
  // model. Default true; tests that only rank models turn it off.
  bool full_fit = true;
  // One line per fold per model ("cv additive fold 2/5: ...") when non-null.
  std::ostream* progress = nullptr;
};

struct ModelEvaluation {
  BiasModel model = BiasModel::kNone;
  eval::HeldOutScore score;
  std::vector<eval::HeldOutResidual> residuals;  // one per held-out fix, in time order
  int rank = 0;                                  // by held-out NLL, 1 = best
  // Process noise: the configured random-walk densities (NaN for a state the model lacks) and
  // the empirical increments of the full fit's bias nodes (eval::EmpiricalBiasIncrements).
  double rw_sigma_additive = 0.0, rw_sigma_scale = 0.0;
  eval::BiasIncrementStats empirical;
  BatchSmootherResult full;  // the fit with all fixes, with covariance (when full_fit)
  double time_s = 0.0;       // wall time of this model's k + 1 solves
};

// Fixes outside the OFS span are dropped first (the smoother rejects them anyway). Throws
// InputError when fewer fixes than folds remain, std::runtime_error when a solve is unusable.
std::vector<ModelEvaluation> CrossValidateModels(const Rig& rig, const OfsLog& log,
                                                 const std::vector<CameraFix>& fixes,
                                                 const CrossValidationOptions& options);

// The camera-rate planner: for each fix interval, keep one fix per interval
// (eval::DecimateFixes), smooth with covariance under the fitted model (options.smoother), and
// report the model's predicted position error (marginal covariance) and the error measured at
// the dropped fixes (eval::PlannerPoint).
struct PlannerOptions {
  BatchSmootherOptions smoother;  // covariance forced on
  // Fix intervals to try, s. Empty: the median spacing of the fixes times 1, 2, 3, 5, 8, 12, 20
  // (those that leave at least 3 fixes).
  std::vector<double> intervals_s;
  std::ostream* progress = nullptr;
  bool keep_trajectories = false;  // fill PlannerRun::trajectory (tests compare with truth)
};

struct PlannerRun {
  eval::PlannerPoint point;
  std::vector<int> kept;  // indices of the kept fixes (into the in-span fixes)
  Trajectory trajectory;  // when keep_trajectories
};

std::vector<PlannerRun> PlanCameraRate(const Rig& rig, const OfsLog& log,
                                       const std::vector<CameraFix>& fixes,
                                       const PlannerOptions& options);

// The noise of the fitted drift model, by held-out likelihood (the planner's covariance is only
// as good as these): first the count sigma from the full fit's OFS chi2 per dof (variance factor
// sigma^2 chi2/dof); then that sigma times each of count_multipliers, scored by k-fold held-out
// NLL (the simulator's and the chip's quantisation error is bounded over a span, not white, so a
// white model fitted per reading overstates the error it accumulates between fixes); then the
// model's random-walk densities times each of rw_multipliers, likewise. The best of each grid is
// kept. Cost: 1 + k * (count_multipliers + rw_multipliers) solves with covariance.
struct ProcessNoiseFit {
  BatchSmootherOptions options;  // cv.smoother with model, count_sigma and densities fitted
  double count_sigma_chi2 = 0.0;
  std::vector<double> count_nll, rw_nll;  // held-out NLL per multiplier
};
ProcessNoiseFit FitProcessNoise(const Rig& rig, const OfsLog& log,
                                const std::vector<CameraFix>& fixes,
                                const CrossValidationOptions& cv, BiasModel model,
                                const std::vector<double>& count_multipliers,
                                const std::vector<double>& rw_multipliers);

// Fix covariance as the smoother uses it: the fix's own, else the rig's camera sigmas.
Eigen::Matrix3d CameraFixCovariance(const Rig& rig, const CameraFix& fix);

// Fixes inside [first epoch, last epoch] of log.
std::vector<CameraFix> FixesInSpan(const OfsLog& log, const std::vector<CameraFix>& fixes);

}  // namespace ofsfuse::graph
