// Slide calibration of the OFS rig (seed sec. 5.4.2): known motions imposed by the mechanical
// slides (motions.csv), counts summed per step, then
//  1. the initial closed form (eqs. 5.6-5.8): k and sigma = -beta from pure translations, r and
//     tau from pure rotations about B's origin, averaged over steps;
//  2. the refinement (eqs. 5.9-5.11): least squares over all steps of the counts predicted by
//     core PredictCounts from the known twist xi = Log(dx, dy, dyaw), in DESIGN.md's
//     parameterisation [px, py, beta, k] per sensor, solved with Ceres.
// The handedness is fitted both ways per sensor and the better fit kept.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "calib/motions_csv.h"
#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::calib {

struct SlideCalibrationOptions {
  // A step is a pure translation when |dyaw| is below this (rad) and a pure rotation when |d| is
  // below translation_tol_m; other steps (combined) only enter the refinement. Defaults 1e-6 rad
  // and 1e-6 m: the slides impose one kind of motion at a time.
  double rotation_tol_rad = 1e-6;
  double translation_tol_m = 1e-6;
  // Identifiability limit: a direction of [px, py, beta, k] whose sd (from count_sigma per step)
  // exceeds this many natural units (r, rad, k; calib/identifiability.h) is reported and its
  // parameters are kept at the guess. Default 0.05 (5 % of r or of k, 2.9 deg).
  double max_sd = 0.05;
  // A handedness is kept only if the other one's refined cost is at least this factor larger;
  // otherwise the guess's handedness is kept (and a warning says the test was inconclusive).
  // Default 4: a mirrored sensor fits worse by orders of magnitude on the seed's steps.
  double handedness_cost_ratio = 4.0;
};

// Per sensor and step: counts summed over the readings whose interval overlaps the step (the
// robot rests between steps, so the reading that straddles t_start or t_end carries only the
// step's motion). A step with an empty reading of that sensor is not used for it.
struct StepCounts {
  Eigen::Vector3d xi = Eigen::Vector3d::Zero();  // Log(delta)
  SE2d delta;
  std::vector<Eigen::Vector2d> counts;  // per sensor
  std::vector<bool> valid;              // per sensor
  int readings = 0;
};
std::vector<StepCounts> SumStepCounts(const OfsLog& log, const std::vector<SlideStep>& steps,
                                      int num_sensors);

struct SensorFit {
  OfsSensor sensor;                                  // fitted (name from the guess)
  Eigen::Matrix4d cov = Eigen::Matrix4d::Zero();     // of [px, py, beta, k], scaled by s^2
  Eigen::Vector4d sd = Eigen::Vector4d::Zero();      // sqrt(diag(cov)); NaN: kept at the guess
  double rms_counts = 0.0;       // residual RMS per axis per step
  double residual_var = 0.0;     // s^2 = 2 cost / (residuals - free parameters), counts^2
  double cost = 0.0;             // Ceres cost of the kept handedness
  double cost_other = 0.0;       // Ceres cost of the other handedness
  int steps_used = 0;
  double sd_r_m = 0.0;           // sd of r = |p|
};

struct SlideCalibrationResult {
  Rig closed_form;               // eqs. 5.6-5.8, handedness from the closed-form spread
  Rig refined;                   // eqs. 5.9-5.11
  std::vector<SensorFit> fits;   // per sensor, of the refinement
  std::vector<std::string> warnings;
};

// guess: names, count_sigma and camera sigmas are kept; its parameters start the fits of
// directions the motions cannot determine. Throws InputError when the log's sensor count does
// not match the guess or no step overlaps the log.
SlideCalibrationResult CalibrateSlides(const Rig& guess, const OfsLog& log,
                                       const std::vector<SlideStep>& steps,
                                       const SlideCalibrationOptions& options = {});

// The seed's tab. 5.1 layout (k in mm/count, r in mm) plus mount angle (deg) and position (mm),
// each with its sd, and handedness. fits may be empty (closed form: no sd column values).
std::string FormatRigTable(const Rig& rig, const std::vector<SensorFit>& fits,
                           const std::string& title);

}  // namespace ofsfuse::calib
