// Drift-model comparison by held-out camera fixes (issue 7, part 1): the values-only half. The
// smoothing itself is research/cross_validation.h; eval never uses graph (DESIGN.md "Layout").
//
// Folds. The camera fixes are split into k folds; fold f's fixes are held out, the run is
// smoothed with the others, and the smoothed pose at each held-out fix time predicts the fix.
//   kInterleaved: fix j is in fold j mod k. Every held-out fix has used neighbours on both sides
//                 (gap 2 / camera rate): short-range prediction, every part of the run scored.
//                 The default.
//   kContiguous:  k blocks of consecutive fixes (sizes differing by at most one). A held-out
//                 block is a gap of about N / k fixes: long-range drift, harsher on wrong models,
//                 but the first and last blocks are extrapolations from one side only.
//
// Scores of one model, over all held-out fixes (each fix is held out exactly once). With the
// prediction error e = (x_s - x_f, y_s - y_f, WrapAngle(yaw_s - yaw_f)) (s smoothed at the fix
// time, interpolated on the manifold between the bracketing epochs like eval/metrics.h, f the fix)
// and S = P_s(t) + R_f (smoother marginal covariance at t, linearly interpolated, plus the fix
// covariance; the two are independent because the fix was not used):
//   rmse_pos_m   sqrt(mean |e_xy|^2);  rmse_yaw_deg  sqrt(mean e_yaw^2) in degrees
//   mean_nees    mean e^T S^-1 e  (3 for a consistent model)
//   mean_nll     mean 0.5 (e^T S^-1 e + log det(2 pi S))   (nats per fix; lower is better).
// NLL rewards a model that is both accurate and honest about its uncertainty, so models are
// ranked by it (RankByNll); RMSE alone would prefer an overconfident model as readily as a right
// one.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/types.h"

namespace ofsfuse::eval {

enum class FoldScheme { kInterleaved, kContiguous };
FoldScheme ParseFoldScheme(const std::string& s);  // "interleaved" | "contiguous"; InputError
std::string ToString(FoldScheme s);

// Fold index (0..k-1) of each of num_fixes fixes. Throws InputError when k < 2 or k > num_fixes.
std::vector<int> AssignFolds(int num_fixes, int k, FoldScheme scheme);

// One held-out fix and its prediction.
struct HeldOutResidual {
  double t = 0.0;
  Eigen::Vector3d error = Eigen::Vector3d::Zero();  // e above
  Eigen::Matrix3d cov_pred = Eigen::Matrix3d::Zero();  // P_s(t)
  Eigen::Matrix3d cov_fix = Eigen::Matrix3d::Zero();   // R_f
  double nees = 0.0, nll = 0.0;
};

// The prediction of fix (with covariance fix_cov, the file's or the rig's) by est, which must
// have covariance and span fix.t. Throws InputError otherwise, or when S is not positive definite.
HeldOutResidual PredictFix(const Trajectory& est, const CameraFix& fix,
                           const Eigen::Matrix3d& fix_cov);

struct HeldOutScore {
  int n = 0;
  double rmse_pos_m = 0.0, rmse_yaw_deg = 0.0;
  double mean_nees = 0.0, mean_nll = 0.0;
  // Camera-noise-free position error of the prediction: sqrt(max(0, mean(|e_xy|^2 - tr_xy R_f))),
  // what the fix interval costs beyond the camera's own noise (the planner's "measured" error),
  // and the model's own claim for it, sqrt(mean tr_xy P_s).
  double excess_rms_pos_m = 0.0, predicted_rms_pos_m = 0.0;
};
HeldOutScore ScoreHeldOut(const std::vector<HeldOutResidual>& residuals);

// Rank (1 = best) of each entry by ascending NLL; NaN ranks last.
std::vector<int> RankByNll(const std::vector<double>& nll);

// Empirical process noise of a fitted bias chain: the sd of the node-to-node increments divided
// by sqrt(node spacing), pooled over sensors and axes (same units as the smoother's random-walk
// density: counts/s/sqrt(s) for the additive bias, 1/sqrt(s) for the scale error). The MAP
// increments of a random walk are shrunk towards 0 where the data say little, so this is a lower
// bound of the true density where the bias is weakly observed, an upper one where the estimate is
// noisy; compare it with the configured density. NaN (n = 0) without two nodes of one sensor.
struct BiasIncrementStats {
  int n_additive = 0, n_scale = 0;
  double additive_sd_per_sqrt_s = 0.0, scale_sd_per_sqrt_s = 0.0;
};
BiasIncrementStats EmpiricalBiasIncrements(const std::vector<BiasSample>& bias);

// Camera's own position RMSE implied by fix covariances: sqrt(mean tr_xy R_f).
double CameraRmsPosition(const std::vector<Eigen::Matrix3d>& fix_covs);

}  // namespace ofsfuse::eval
