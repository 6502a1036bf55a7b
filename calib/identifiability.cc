#include "calib/identifiability.h"

#include <cmath>
#include <limits>
#include <sstream>

#include <Eigen/Eigenvalues>

namespace ofsfuse::calib {

Eigen::Vector4d NaturalUnits(const OfsSensor& s) {
  return Eigen::Vector4d(std::max(0.01, s.p_B.norm()), std::max(0.01, s.p_B.norm()), 1.0,
                         s.scale_m_per_count);
}

Identifiability CheckIdentifiability(const Eigen::MatrixXd& info,
                                     const std::vector<std::string>& names,
                                     const Eigen::VectorXd& units, double max_sd) {
  const int n = static_cast<int>(info.rows());
  Identifiability out;
  if (n == 0) return out;  // nothing free (every parameter held): nothing to identify
  const Eigen::MatrixXd D = units.asDiagonal();
  const Eigen::MatrixXd info_n = D * (0.5 * (info + info.transpose())) * D;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(info_n);
  out.eigenvalues = es.eigenvalues();
  out.direction_sd.resize(n);
  const double inf = std::numeric_limits<double>::infinity();
  const double lmax = out.eigenvalues.maxCoeff();
  // Eigenvalues below this are round-off of an exactly zero direction.
  const double floor = 1e-12 * std::max(lmax, 1e-300);
  std::vector<bool> weak(n, false);
  for (int e = 0; e < n; ++e) {
    const double l = out.eigenvalues(e);
    out.direction_sd(e) = l > floor ? 1.0 / std::sqrt(l) : inf;
    if (out.direction_sd(e) <= max_sd) continue;
    std::ostringstream w;
    w << "not identifiable from this motion: ";
    bool first = true;
    for (int j = 0; j < n; ++j) {
      const double c = es.eigenvectors()(j, e);
      if (std::abs(c) < 0.3) continue;
      weak[j] = true;
      w << (first ? "" : (c > 0 ? " + " : " - ")) << (first && c < 0 ? "-" : "")
        << std::abs(c) << " " << names[j];
      first = false;
    }
    w << " (sd ";
    if (std::isfinite(out.direction_sd(e))) {
      w << out.direction_sd(e);
    } else {
      w << "inf";
    }
    w << " in units of r, rad, k; limit " << max_sd
      << "): these parameters are kept at the guess";
    out.warnings.push_back(w.str());
  }
  for (int j = 0; j < n; ++j) {
    if (weak[j]) out.weak_params.push_back(j);
  }
  const double lmin = out.eigenvalues.minCoeff();
  out.condition = lmin > floor ? lmax / lmin : inf;
  return out;
}

}  // namespace ofsfuse::calib
