// Identifiability of rig parameters from the information matrix of a calibration (the rig
// block, other states marginalised): eigen-decomposition in natural units, so that "how well is
// this direction determined" is comparable across metres, radians and metres per count.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/rig.h"

namespace ofsfuse::calib {

// Natural unit of each entry of a sensor's block [px, py, beta, k]: the nominal radius |p|
// (a position error of 1 unit is 100 % of r; at least 1 cm), 1 rad, and k itself (relative).
Eigen::Vector4d NaturalUnits(const OfsSensor& s);

struct Identifiability {
  // Eigenvalues of the information in natural units (ascending) and the sd of each eigen-
  // direction (1/sqrt(lambda), natural units; inf for lambda <= 0).
  Eigen::VectorXd eigenvalues, direction_sd;
  double condition = 0.0;         // lambda_max / lambda_min (inf when singular)
  std::vector<int> weak_params;   // indices of parameters taking part in an unobservable direction
  std::vector<std::string> warnings;  // one per unobservable direction, naming its parameters
};

// info: information matrix (inverse covariance) of the parameters, in their own units; names and
// units: one per parameter. A direction is unobservable when its sd exceeds max_sd natural
// units; a parameter takes part in it when its component in the unit eigenvector is >= 0.3.
Identifiability CheckIdentifiability(const Eigen::MatrixXd& info,
                                     const std::vector<std::string>& names,
                                     const Eigen::VectorXd& units, double max_sd);

}  // namespace ofsfuse::calib
