// The EKF's process model (baseline/ekf.h) as a factor graph, solved by the project's sparse LM:
// the MAP smoother of exactly the model EKF+RTS smooths. On a linear-Gaussian case the two are
// the same estimator (the RTS smoother is the MAP smoother of a linear-Gaussian model,
// tests/graph/process_model_smoother_test.cc holds them equal to 1e-6); on real runs it tells a
// model difference from a solver or gating difference (docs/model_study.md "Equivalence").
//
// States (graph/factor_graph.h), per OFS epoch k from the first fix on:
//   pose_k (kPose, at t_k), v_k (kTwist, the constant twist rate of the interval (t_k-1, t_k]),
//   per sensor b_k (kBiasAdditive) and s_k (kBiasScale) as the bias model has them,
// plus one pose state at every camera fix that falls between epochs (and at the first fix).
// Factors, one per EKF rule:
//   the first fix: a camera factor on its pose (the EKF initialises at it with its covariance);
//   v at the first output epoch: TwistPriorFactor (initial_twist_sigma_*), biases there:
//     BiasPriorFactor (bias_*_sigma0);
//   v_k - v_k-1: TwistRandomWalkFactor (twist_rate_sigma_*), bias k - bias k-1:
//     BiasRandomWalkFactor (bias_*_rw; a zero walk shares one state);
//   counts of epoch k: TwistCountFactor on (v_k, b_k, s_k) with the EKF's reading rules
//     (min_squal dropped, drop_saturated, out of range);
//   pose chain through the interval: TwistPoseFactor(pose_a, v_k, pose_b, tau) for every piece
//     between the interval start, the fixes inside it and t_k (pose_sigma_*);
//   every later fix: CameraPoseFactor on its pose (additive innovation, as the EKF's update).
// Not modelled (the EKF's nonlinear extras, named so a comparison can switch them off there):
// the chi2 gate and re-initialisation (no fix is gated here), the twist-variance ceiling
// (twist_sigma_max_*), time gaps (an interval longer than limits.max_gap_s is an InputError).
#pragma once

#include <string>
#include <vector>

#include "baseline/ekf.h"
#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::graph {

struct ProcessModelSummary {
  int epochs_out = 0;     // output epochs (from the first fix on)
  int states = 0;         // states in the graph
  int factors = 0;        // factors in the graph
  int readings_used = 0;  // count factors
  int fixes_used = 0;     // camera factors (the first fix included)
  int iterations = 0;     // LM iterations
  double final_cost = 0.0;
  bool converged = false;
  bool covariance_ok = false;
};

struct ProcessModelResult {
  Trajectory smoothed;           // one point per OFS epoch from the first fix on, cov and vel (v_k)
  std::vector<BiasSample> bias;  // every bias_output_dt (and the last epoch), with sd
  ProcessModelSummary summary;
};

// Builds and solves the graph. Initial values: dead reckoning from the first fix (each
// interval's twist from its counts by least squares, biases 0). covariance: the marginal
// covariance of every output pose (and bias sample) from the sparse inverse. Throws InputError
// on the EKF's input errors, a time gap, or pose_sigma_* = 0 (a pose chain without noise is a
// constraint, not a factor).
ProcessModelResult RunProcessModelSmoother(const Rig& rig, const OfsLog& ofs,
                                           const std::vector<CameraFix>& fixes,
                                           const baseline::EkfOptions& options,
                                           bool covariance = true);

}  // namespace ofsfuse::graph
