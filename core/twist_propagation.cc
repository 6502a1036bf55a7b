#include "core/twist_propagation.h"

#include <cmath>

#include "core/se2.h"

namespace ofsfuse {

PosePropagation PropagatePose(const Eigen::Vector3d& pose, const Eigen::Vector3d& v_B,
                              double tau_s) {
  // T' = T Exp(xi), xi = v tau: p' = p + R(yaw) V(theta) rho, yaw' = yaw + theta.
  const double theta = v_B.z() * tau_s;
  const Eigen::Vector2d rho = v_B.head<2>() * tau_s;
  const Eigen::Matrix2d R = Rotation2(pose.z());
  const Eigen::Matrix2d V = LeftJacobianSE2(theta);
  const Eigen::Vector2d dp = R * V * rho;

  // dV/dtheta = [a' -b'; b' a'], a = sin(t)/t, b = (1 - cos(t))/t; series below kSmallAngle.
  double da, db;
  if (std::abs(theta) < kSmallAngle) {
    const double t2 = theta * theta;
    da = -theta / 3.0 + theta * t2 / 30.0;
    db = 0.5 - t2 / 8.0 + t2 * t2 / 144.0;
  } else {
    const double c = std::cos(theta), s = std::sin(theta), t2 = theta * theta;
    da = (theta * c - s) / t2;
    db = (theta * s - 1.0 + c) / t2;
  }
  Eigen::Matrix2d dV;
  dV << da, -db, db, da;

  PosePropagation out;
  out.pose << pose.x() + dp.x(), pose.y() + dp.y(), WrapAngle(pose.z() + theta);
  // d p' / d yaw = J R V rho = J dp.
  out.J_pose.setIdentity();
  out.J_pose(0, 2) = -dp.y();
  out.J_pose(1, 2) = dp.x();
  out.J_twist_rate.setZero();
  out.J_twist_rate.block<2, 2>(0, 0) = R * V * tau_s;
  out.J_twist_rate.block<2, 1>(0, 2) = R * dV * rho * tau_s;
  out.J_twist_rate(2, 2) = tau_s;
  return out;
}

}  // namespace ofsfuse
