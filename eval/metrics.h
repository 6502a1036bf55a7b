// Accuracy metrics of an estimated trajectory against ground truth (DESIGN.md "eval/"), and the
// multi-seed NEES consistency test (DESIGN.md "Consistency (NEES)").
//
// Alignment. Truth epochs are the evaluation grid. For each truth epoch t inside the estimate's
// time span [t_est_first, t_est_last], the estimate is interpolated on the manifold between its
// two bracketing stamps t0 <= t <= t1: T_est(t) = Interpolate(T0, T1, (t - t0) / (t1 - t0)) (the
// constant-twist motion of core/se2.h), its covariance linearly, Sigma = (1 - s) S0 + s S1. When
// t equals an estimate stamp the estimate point is used as is. Truth epochs outside the span are
// not evaluated; coverage = (number of evaluated truth epochs) / (number of truth epochs). No
// spatial alignment (Umeyama) is applied: both trajectories live in the same G frame.
//
// Errors, per evaluated epoch, additive in G (the convention of every covariance in the files):
//   e = (x_est - x_true, y_est - y_true, WrapAngle(yaw_est - yaw_true)).
// Metrics over the n evaluated epochs:
//   rmse_x_m, rmse_y_m   sqrt(mean e_x^2), sqrt(mean e_y^2)
//   rmse_pos_m           sqrt(mean (e_x^2 + e_y^2))
//   rmse_yaw_deg         sqrt(mean e_yaw^2), in degrees
//   max_pos_m            max |e_xy|;  max_yaw_deg  max |e_yaw| in degrees
//   mean_nees            mean of e^T Sigma^-1 e over the epochs whose interpolated covariance is
//                        positive definite (estimate with covariance only; NaN otherwise). For a
//                        consistent estimator its expectation is 3.
// Relative pose error (RPE), the drift measures. Let s_i be the truth path length (sum of
// |t_{k+1} - t_k| over evaluated truth epochs) and a_i the truth turned angle (sum of
// |WrapAngle(yaw_{k+1} - yaw_k)|) up to evaluated epoch i. From every evaluated epoch i, the
// segment ends at the first evaluated epoch j > i with s_j - s_i >= L (translation) or
// a_j - a_i >= L_rot (rotation); segments that would run past the last epoch are dropped. With
// the relative pose error E_ij = (Tt_i^-1 Tt_j)^-1 (Te_i^-1 Te_j) (truth t, estimate e):
//   rpe_trans_per_m   mean over translation segments of |translation(E_ij)| / (s_j - s_i)
//                     (m of relative-position error per m travelled; dimensionless)
//   rpe_rot_per_m     mean over translation segments of |yaw(E_ij)| / (s_j - s_i)  (rad/m)
//   rpe_rot_per_rad   mean over rotation segments of |yaw(E_ij)| / (a_j - a_i)    (rad/rad)
// Dividing by the actual segment length (>= L, within one epoch's motion of L) instead of L
// keeps the ratio unbiased at coarse sampling. A metric without any segment is NaN.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/types.h"

namespace ofsfuse::eval {

struct EvalOptions {
  double rpe_segment_m = 1.0;  // L: truth path length of a translation RPE segment, m
  // L_rot: truth turned angle of a rotation RPE segment, rad. 0.1 rad (5.7 deg) so that runs with
  // small rotations (the phase1 slide steps turn 4 deg each) still give segments.
  double rpe_segment_rad = 0.1;
};

// The estimate at the truth epochs it spans, with the errors defined above.
struct AlignedErrors {
  std::vector<double> t;               // evaluated truth epochs
  std::vector<int> truth_index;        // index of each evaluated epoch in truth.points
  std::vector<SE2d> T_true, T_est;     // truth and interpolated estimate
  std::vector<Eigen::Vector3d> error;  // e = (dx, dy, dyaw) in G
  std::vector<double> nees;            // e^T Sigma^-1 e; NaN when no (or no PD) covariance
  int num_truth = 0;
};

AlignedErrors Align(const Trajectory& truth, const Trajectory& est);

struct Metrics {
  int num_truth = 0, num_evaluated = 0;
  double coverage = 0.0;
  double rmse_x_m = 0.0, rmse_y_m = 0.0, rmse_pos_m = 0.0, rmse_yaw_deg = 0.0;
  double max_pos_m = 0.0, max_yaw_deg = 0.0;
  double mean_nees = 0.0;  // NaN without covariance
  int num_nees = 0;        // epochs that entered mean_nees
  double rpe_trans_per_m = 0.0, rpe_rot_per_m = 0.0, rpe_rot_per_rad = 0.0;  // NaN: no segment
  int num_rpe_trans_segments = 0, num_rpe_rot_segments = 0;
};

// Throws InputError when truth or estimate is empty. An estimate that spans no truth epoch gives
// coverage 0 and NaN error metrics.
Metrics ComputeMetrics(const AlignedErrors& aligned, const EvalOptions& options = {});
Metrics Evaluate(const Trajectory& truth, const Trajectory& est, const EvalOptions& options = {});

// Quantile x with P(chi2_dof <= x) = p, 0 < p < 1, dof >= 1. Computed by inverting the regularised
// lower incomplete gamma function P(dof/2, x/2) (series / continued fraction, as in Numerical
// Recipes' gammp) by safeguarded Newton iteration started from the Wilson-Hilferty approximation
// x ~ dof (1 - 2/(9 dof) + z sqrt(2/(9 dof)))^3 (z the standard normal quantile; WH alone is
// within 0.1% for dof >= 9, the iteration makes it exact to ~1e-12 relative for every dof).
double ChiSquareQuantile(double p, int dof);
// P(chi2_dof <= x).
double ChiSquareCdf(double x, int dof);
// Standard normal quantile (Wichura's AS241, ~1e-16 relative).
double NormalQuantile(double p);

// NEES consistency over M seeds (DESIGN.md): nees[m][k] is the 3-DoF NEES of seed m at epoch k
// (all seeds on the same epoch grid, equal lengths; NaN entries are not allowed). At each epoch
// the average over seeds, nbar_k = (1/M) sum_m nees[m][k], is M^-1 times a chi2(3M) variable for
// a consistent estimator, so its two-sided band at `confidence` is
//   [chi2^-1((1 - c)/2; 3M) / M,  chi2^-1((1 + c)/2; 3M) / M].
// fraction_inside ~ confidence for a consistent estimator; below it with most epochs above the
// band means overconfident. Never build the band from the epochs of one run: their errors are
// correlated in time.
struct NeesConsistency {
  int num_seeds = 0, num_epochs = 0, dof = 3;
  double band_lo = 0.0, band_hi = 0.0;  // on the seed-averaged NEES
  double fraction_inside = 0.0;
  double fraction_above = 0.0;  // overconfident epochs
  double fraction_below = 0.0;  // underconfident epochs
  double mean_nees = 0.0;       // overall average over seeds and epochs (expect 3)
};
NeesConsistency EvaluateNeesConsistency(const std::vector<std::vector<double>>& nees,
                                        double confidence = 0.95, int dof = 3);

}  // namespace ofsfuse::eval
