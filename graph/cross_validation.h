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
  BatchSmootherResult full;  // the fit with all fixes, with covariance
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

// The process noise fitted by held-out likelihood: for each multiplier m, the model's
// random-walk densities (both, where the model has them) times m, scored by k-fold NLL; returns
// the options with the best multiplier applied (and, in *nll_out, the NLL per multiplier). The
// count sigma is first set from the full fit's OFS chi2 per dof (the variance-factor estimate
// sigma^2 chi2/dof), since the planner's covariance must not carry a wrong count noise.
// Cost: 1 + k * multipliers solves.
BatchSmootherOptions FitProcessNoise(const Rig& rig, const OfsLog& log,
                                     const std::vector<CameraFix>& fixes,
                                     const CrossValidationOptions& cv, BiasModel model,
                                     const std::vector<double>& multipliers,
                                     std::vector<double>* nll_out = nullptr);

// Fix covariance as the smoother uses it: the fix's own, else the rig's camera sigmas.
Eigen::Matrix3d CameraFixCovariance(const Rig& rig, const CameraFix& fix);

// Fixes inside [first epoch, last epoch] of log.
std::vector<CameraFix> FixesInSpan(const OfsLog& log, const std::vector<CameraFix>& fixes);

}  // namespace ofsfuse::graph
