// Self-calibration of the OFS rig (DESIGN.md "calib/"): a batch smoothing of a run with camera
// fixes in which every sensor's [px, py, beta, k] is an extra estimated block with a Gaussian
// prior from a rough rig.yaml. One pose node per OFS epoch; factors:
//   - per sensor per reading: RigOfsCountFactor (count model with the rig block), Huber;
//   - per fix: factors::InterpolatedCameraPoseFactor (constant twist between epochs), Huber;
//   - factors::MotionSmoothnessFactor between consecutive intervals (weak);
//   - a weak prior on the first pose, RigPriorFactor per sensor.
// No bias states: the fitted scale is the effective one (mean lost counts included), which is
// what a smoother with that rig sees. graph::BatchSmoother takes the rig as constants, hence
// this separate problem (same functors' pattern, same dead-reckoning start).
// Handedness: each sensor is refitted mirrored; the mirrored fit is kept when its cost is lower
// by handedness_cost_ratio. Identifiability: the rig block of the data's information matrix
// (poses marginalised by a Schur complement) is eigen-decomposed in natural units; directions
// the motion does not determine are reported and their parameters held at the guess.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/identifiability.h"
#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::calib {

struct SelfCalibrationOptions {
  // Prior sigmas of the rough rig: position per axis (m), mount angle (rad), scale (relative).
  // Wider lets the data move further from the guess (and slows convergence from a bad start).
  // Defaults 3 cm, 0.2 rad, 10 %: a rig measured with a ruler.
  double prior_sigma_position_m = 0.03;
  double prior_sigma_mount_rad = 0.2;
  double prior_sigma_scale_rel = 0.10;
  // Count noise per axis per reading; <= 0 takes the rig's count_sigma.
  double count_sigma = 0.0;
  // Huber scale (sigmas) of OFS and camera factors. Defaults 3: as graph's smoother.
  double ofs_loss_scale = 3.0;
  double camera_loss_scale = 3.0;
  // Constant-twist random-walk densities (graph's defaults), m/s/sqrt(s) and rad/s/sqrt(s).
  double motion_sigma_xy = 1.0;
  double motion_sigma_yaw = 2.0;
  // Refit every sensor mirrored (costs one more solve per sensor). Default true.
  bool test_handedness = true;
  // A mirrored fit replaces the current one when its cost is lower by this factor. Default 1.2:
  // a wrong handedness costs orders of magnitude more on any motion that turns and translates.
  double handedness_cost_ratio = 1.2;
  // Identifiability limit on the data-only sd of a direction, in natural units (r, rad, k).
  // Default 0.05.
  double max_sd = 0.05;
  int max_iterations = 50;
  int num_threads = 2;
};

struct SelfCalibrationResult {
  Rig rig;                               // guess with the fitted sensors
  std::vector<Eigen::Matrix4d> cov;      // posterior covariance of [px, py, beta, k] per sensor
  std::vector<Eigen::Vector4d> sd;       // sqrt(diag(cov)); NaN for held parameters
  Identifiability identifiability;       // of the data-only information (priors excluded)
  Trajectory trajectory;                 // smoothed poses at every epoch
  double final_cost = 0.0;
  double chi2_per_dof = 0.0;             // whitened OFS + camera residuals
  std::vector<double> cost_mirrored;     // per sensor, final cost with it mirrored (0: not run)
  std::vector<std::string> warnings;
  // False when the final solve gave no usable solution or a non-finite rig / cost: the rig is
  // then the guess's and must not be written (calibrate-ofs exits 1).
  bool usable = true;
};

// Throws InputError for a log whose sensor count differs from the guess, fewer than two epochs,
// or no camera fix within the log.
SelfCalibrationResult SelfCalibrate(const Rig& guess, const OfsLog& log,
                                    const std::vector<CameraFix>& fixes,
                                    const SelfCalibrationOptions& options = {});

}  // namespace ofsfuse::calib
