// Self-calibration of the OFS rig (DESIGN.md "calib/"): the batch smoother's graph of a run with
// camera fixes (graph/batch_steps.h Build, graph/graph_builder.h, the store of
// graph/factor_graph.h, solved by the smoother's solver) in which every sensor's rig
// [px, py, beta, k] is one more state (StateKind::kRig) with a Gaussian prior from a rough
// rig.yaml (factors/rig_prior_factor.h), and every count factor reads it
// (factors/rig_ofs_count_factor.h). The bias states of the smoother's bias model (default scale)
// are estimated with it: lost counts go into the bias, not into the geometry.
// Two stages. 1: no bias states (the rig alone): the handedness, the effective scale (the mean
// lost counts included), identifiability. 2: the bias states of the smoother's bias model
// (default scale) estimated with the rig, from stage 1's rig: the geometry no longer takes up the
// lost counts. Gauge: with a scale term in the bias model (scale, additivescale, lostcount) the
// rig scale k and the common mode of a sensor's scale-error states are one direction
// (pred = (1 + s) c / k): only their product is in the data, the split is the priors'. The rig
// scale is then held at stage 1's effective scale (its sd stage 1's), so that the bias states
// are deviations from it (mean near zero, as their zero-mean prior says); with bias model none
// or additive stage 2 estimates the scale too.
// Handedness (stage 1): each sensor is refitted mirrored; the mirrored fit is kept when its cost
// is lower by handedness_cost_ratio. Identifiability (both stages): the rig block of the data's information matrix
// (every other state marginalised by a Schur complement, rig priors excluded) is
// eigen-decomposed in natural units; directions the motion does not determine are reported and
// their parameters held at the guess.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/identifiability.h"
#include "core/rig.h"
#include "core/types.h"
#include "graph/smoother_options.h"

namespace ofsfuse::calib {

struct SelfCalibrationOptions {
  // Prior sigmas of the rough rig: position per axis (m), mount angle (rad), scale (relative).
  // Wider lets the data move further from the guess (and slows convergence from a bad start).
  // Defaults 3 cm, 0.2 rad, 10 %: a rig measured with a ruler.
  double prior_sigma_position_m = 0.03;
  double prior_sigma_mount_rad = 0.2;
  double prior_sigma_scale_rel = 0.10;
  // The smoother's model and solver: bias model (default scale), count noise (count_sigma <= 0:
  // the rig's), losses, motion factor, camera gate, solver, iterations. covariance is ignored
  // (the rig's posterior comes from the information below).
  graph::BatchSmootherOptions smoother;
  // Refit every sensor mirrored (costs one more solve per sensor). Default true.
  bool test_handedness = true;
  // A mirrored fit replaces the current one when its cost is lower by this factor. Default 1.2:
  // a wrong handedness costs orders of magnitude more on any motion that turns and translates.
  double handedness_cost_ratio = 1.2;
  // Identifiability limit on the data-only sd of a direction, in natural units (r, rad, k).
  // Default 0.05.
  double max_sd = 0.05;
};

struct SelfCalibrationResult {
  Rig rig;                               // guess with the fitted sensors
  std::vector<Eigen::Matrix4d> cov;      // posterior covariance of [px, py, beta, k] per sensor
  std::vector<Eigen::Vector4d> sd;       // sqrt(diag(cov)); NaN for held parameters
  // Of stage 2's data-only information (rig priors excluded) over the parameters not held;
  // weak_params: 4 i + j of every parameter held as weak (both stages); warnings of both.
  Identifiability identifiability;
  bool scale_held_by_gauge = false;      // the bias model has a scale term: k is stage 1's
  Trajectory trajectory;                 // smoothed poses at every epoch
  std::vector<BiasSample> bias;          // per bias node per sensor (empty for bias model none)
  double final_cost = 0.0;
  double chi2_per_dof = 0.0;             // whitened residuals of every factor but the rig priors
  int fixes_used = 0;                    // camera fixes in the final solve (gated ones out)
  std::vector<double> cost_mirrored;     // per sensor, final cost with it mirrored (0: not run)
  std::vector<std::string> warnings;
  // False when the final solve gave no usable solution or a non-finite rig / cost: the rig is
  // then the guess's and must not be written (calibrate-ofs exits 1).
  bool usable = true;
};

// Throws InputError for a log whose sensor count differs from the guess, fewer than two epochs,
// epoch times that do not increase, or no camera fix within the log.
SelfCalibrationResult SelfCalibrate(const Rig& guess, const OfsLog& log,
                                    const std::vector<CameraFix>& fixes,
                                    const SelfCalibrationOptions& options = {});

}  // namespace ofsfuse::calib
