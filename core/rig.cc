#include "core/rig.h"

#include <cmath>

#include <Eigen/Dense>

namespace ofsfuse {

ThesisSensorParams ToThesisParams(const OfsSensor& s) {
  ThesisSensorParams p;
  p.k_m_per_count = s.scale_m_per_count;
  p.sigma_rad = -s.mount_angle_rad;
  p.tau_rad = std::atan2(s.p_B.y(), s.p_B.x()) - s.mount_angle_rad;
  p.r_m = s.p_B.norm();
  return p;
}

Eigen::MatrixXd ThesisA(const Rig& rig) {
  const int n = static_cast<int>(rig.sensors.size());
  Eigen::MatrixXd A(2 * n, 3);
  for (int i = 0; i < n; ++i) {
    const OfsSensor& s = rig.sensors[i];
    const ThesisSensorParams p = ToThesisParams(s);
    const double k = p.k_m_per_count;
    const double cs = std::cos(p.sigma_rad), ss = std::sin(p.sigma_rad);
    const double ct = std::cos(p.tau_rad), st = std::sin(p.tau_rad);
    A.row(2 * i) << cs / k, -ss / k, -p.r_m * st / k;
    A.row(2 * i + 1) << ss / k, cs / k, p.r_m * ct / k;
    A.row(2 * i + 1) *= double(s.handedness);
  }
  return A;
}

Eigen::MatrixXd ThesisAPseudoInverse(const Rig& rig) {
  const Eigen::MatrixXd A = ThesisA(rig);
  // Complete orthogonal decomposition: also the minimum-norm solution when A is rank deficient
  // (fewer than two sensors).
  return A.completeOrthogonalDecomposition().pseudoInverse();
}

Eigen::Matrix3d CameraFixCovariance(const Rig& rig, const CameraFix& fix) {
  if (fix.has_cov) return fix.cov;
  return Eigen::Vector3d(rig.camera_sigma_x * rig.camera_sigma_x,
                         rig.camera_sigma_y * rig.camera_sigma_y,
                         rig.camera_sigma_yaw * rig.camera_sigma_yaw)
      .asDiagonal();
}

}  // namespace ofsfuse
