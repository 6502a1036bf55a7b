// Drift research (research/, DESIGN.md "Layout"): k-fold cross-validation of the bias models on
// held-out camera fixes, model selection, and the camera-rate planner's decimated solves
// (issue 7, parts 1 and 3): the orchestration of the batch smoother, which knows nothing of it.
// The scores, folds and decimation are eval/drift_models.h and eval/drift_planner.h (values
// only); this file only runs graph::BatchSmoother on subsets of the fixes.
#pragma once

#include <ostream>
#include <string>
#include <utility>
#include <vector>

#include "core/bias_model.h"
#include "eval/drift_models.h"
#include "eval/drift_planner.h"
#include "graph/batch_smoother.h"
#include "research/progress.h"

namespace ofsfuse::research {

struct CrossValidationOptions {
  // Base smoother options; bias_model is set per model and covariance forced on (the NLL needs
  // the marginal covariance at the held-out fix), progress is not forwarded.
  graph::BatchSmootherOptions smoother;
  // Number of folds k (>= 2, <= the fixes in the OFS span). Default 5.
  int folds = 5;
  eval::FoldScheme scheme = eval::FoldScheme::kInterleaved;
  // Guard time, s: when fold f is held out, the fixes within guard_s of any of its fixes are
  // dropped from its training set too (they are still scored in their own fold). Without a guard
  // a held-out fix sits between two used fixes one camera period away, and when the drift over
  // that span is below the camera noise every model predicts it alike. With interleaved folds a
  // guard of g camera periods needs k > 2g + 1 (else a fold has no training fix left: InputError).
  // Default 0 here; the CLI's --guard defaults to 1.5 median fix spacings; the ranking tests
  // use 1.5 periods with k = 4.
  double guard_s = 0.0;
  std::vector<BiasModel> models = {BiasModel::kNone, BiasModel::kAdditive, BiasModel::kScale,
                                   BiasModel::kAdditiveScale, BiasModel::kLostCount};
  // Process noise per model, estimated rather than set by hand: when fit_noise, each model's
  // count sigma (start: the full fit's OFS chi2, then x count_multipliers) and then its bias
  // random-walk densities (x rw_multipliers; one multiplier for both densities of
  // additive+scale) are chosen by the lowest k-fold held-out NLL, and the model is scored at
  // that choice (FitProcessNoise). Every model gets the same grids, so the small optimism of
  // choosing the best of a few grid points on the scored fixes is shared (the none model has the
  // count grid only). Cost per model: 2 + k (count + rw grid sizes) solves with covariance.
  // Off: the base smoother's sigmas for every model (k + 1 solves per model).
  bool fit_noise = true;
  std::vector<double> count_multipliers = {0.1, 0.2, 0.3, 0.5, 1.0};
  std::vector<double> rw_multipliers = {0.01, 0.03, 0.1, 0.3, 1.0, 3.0};
  // Also fit each model with all fixes (ModelEvaluation::full, empirical). Cost: one solve per
  // model. Default true; tests that only rank models turn it off.
  bool full_fit = true;
  // Grid search (issue 13, drift CPU): true walks each grid from the multiplier nearest 1 (the
  // chi2 count sigma, the configured random walk) towards the lower held-out NLL and stops at the
  // first grid point that is worse than the best so far (then the end extensions as before):
  // the same minimum as the full grid when the NLL over the grid has one minimum, without the
  // solves at the far, mis-tuned end (count sigma x0.1 put 23k OFS factors past the Huber knee and
  // took the longest solves). false: every grid point.
  bool grid_walk = true;
  // LM iterations cap of every research solve (0: the smoother's max_iterations), applied on top
  // of options.smoother.max_iterations (the smaller wins).
  int max_iterations = 0;
  // LM function tolerance of the k-fold solves (0: the smoother's function_tolerance, 1e-6). A
  // fold solve only predicts its held-out fixes; 1e-4 stops it a few iterations earlier and moves
  // the held-out NLL by < 0.01 nats/fix on the 120 s phase2 run (the SE of the model differences
  // there: 0.37-1.2), a quarter less CPU for the study. The count sigma's chi2 solve, the full
  // fits and the planner keep the smoother's tolerance, so the files made from them (bias.csv,
  // trajectory.csv, planner.csv, the figures) do not depend on it.
  double fold_function_tolerance = 1e-4;
  // One line per model and per grid point when non-null.
  std::ostream* progress = nullptr;
  // Overall progress (solves done of planned, time left) appended to the progress lines and
  // counted per solve, when non-null.
  StudyProgress* meter = nullptr;
};

struct ModelEvaluation {
  BiasModel model = BiasModel::kNone;
  eval::HeldOutScore score;
  std::vector<eval::HeldOutResidual> residuals;  // one per held-out fix, in time order
  int rank = 0;                                  // by held-out NLL, 1 = best
  // The model chosen by the one-standard-error rule: the simplest model (none < additive = scale
  // < additive+scale = lostcount, in bias state kinds per sensor) whose mean held-out NLL is
  // within one standard error of the best's, the SE being that of the paired per-fix NLL difference to the best,
  // sd / sqrt(n); ties in complexity go to the lower NLL. A nested model (additive+scale
  // contains both) can always match the true simpler one up to noise, so rank 1 alone would
  // pick it half the time; the rule keeps the mechanism the data actually need.
  bool selected = false;
  double nll_minus_best = 0.0, nll_minus_best_se = 0.0;  // paired, vs the rank-1 model
  // Process noise: the count sigma and random-walk densities the model was scored with (fitted
  // when fit_noise; NaN for a state the model lacks), and the empirical increments of the full
  // fit's bias nodes (eval::EmpiricalBiasIncrements).
  double count_sigma = 0.0;
  double rw_sigma_additive = 0.0, rw_sigma_scale = 0.0;
  // (multiplier, held-out NLL) in the order tried (fit_noise; see ProcessNoiseFit).
  std::vector<std::pair<double, double>> count_nll, rw_nll;
  graph::BatchSmootherOptions options;  // the smoother options the model was scored with
  eval::BiasIncrementStats empirical;
  graph::BatchSmootherResult full;  // the fit with all fixes, with covariance (when full_fit)
  double time_s = 0.0;              // wall time of this model's solves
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
  graph::BatchSmootherOptions smoother;  // covariance forced on
  // Fix intervals to try, s. Empty: the median spacing of the fixes times 1, 2, 3, 5, 8, 12, 20
  // (those that leave at least 3 fixes).
  std::vector<double> intervals_s;
  std::ostream* progress = nullptr;
  StudyProgress* meter = nullptr;  // counts the planner's solves (Plan at the start)
  bool keep_trajectories = false;  // fill PlannerRun::trajectory (tests compare with truth)
};

// The planner's intervals: options.intervals_s, or the default multiples of the median spacing;
// an interval that keeps fewer than 3 fixes is not run, and is listed in *skipped with the
// reason (when skipped is non-null).
struct PlannerSkip {
  double interval_s = 0.0;
  int fixes_kept = 0;
  std::string reason;
};
std::vector<double> PlannerIntervals(const std::vector<CameraFix>& fixes,
                                     const std::vector<double>& requested,
                                     std::vector<PlannerSkip>* skipped);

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
// white model fitted per reading overstates the error it accumulates between fixes); then each
// random-walk density of the model times each of rw_multipliers, likewise (scale, then additive).
// The best of each grid is kept; a grid whose best is at an end is extended by its end ratio, at
// most twice per end. The folds honour cv.guard_s. Cost: 1 + k * (grid points) solves with
// covariance.
struct ProcessNoiseFit {
  graph::BatchSmootherOptions options;  // cv.smoother with model, count_sigma and densities fitted
  double count_sigma_chi2 = 0.0;
  // (multiplier, held-out NLL) in the order tried; rw_nll holds the scale grid, then the
  // additive grid (additive+scale fits the two densities one after the other).
  std::vector<std::pair<double, double>> count_nll, rw_nll;
  std::vector<eval::HeldOutResidual> residuals;  // the k-fold residuals at the chosen options
};
ProcessNoiseFit FitProcessNoise(const Rig& rig, const OfsLog& log,
                                const std::vector<CameraFix>& fixes,
                                const CrossValidationOptions& cv, BiasModel model,
                                const std::vector<double>& count_multipliers,
                                const std::vector<double>& rw_multipliers);

// The k-fold held-out residuals of one option set (one per fix of `fixes`, which must lie in the
// OFS span, in their order): fold f is solved from the other folds' fixes (minus those within
// guard_s of fold f's), with covariance, from the smoother's own start, and predicts fold f's
// fixes. The score of a configuration by held-out fixes, never by truth (docs/model_study.md).
std::vector<eval::HeldOutResidual> KFoldHeldOut(const graph::BatchSmootherOptions& options,
                                                const Rig& rig, const OfsLog& log,
                                                const std::vector<CameraFix>& fixes, int folds,
                                                eval::FoldScheme scheme, double guard_s,
                                                std::ostream* progress = nullptr);

// The training fixes of fold f: not in fold f and farther than guard_s from every fix of fold f.
std::vector<int> TrainingFixes(const std::vector<CameraFix>& fixes, const std::vector<int>& fold,
                               int f, double guard_s);

// Fixes inside [first epoch, last epoch] of log.
std::vector<CameraFix> FixesInSpan(const OfsLog& log, const std::vector<CameraFix>& fixes);

}  // namespace ofsfuse::research
