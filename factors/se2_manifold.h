// Ceres manifold of a pose parameter block [x, y, yaw] (the layout of SE2::FromArray).
#pragma once

#include <ceres/manifold.h>

#include "core/se2.h"

namespace ofsfuse::factors {

// Tangent delta = (dx, dy, dyaw): additive errors of (x, y) in G and of yaw, the convention of
// every covariance in the project (DESIGN.md "Files"), so a tangent-space covariance from Ceres
// is directly the (x, y, yaw) covariance the files carry.
//   Plus(p, d)  = (x + dx, y + dy, WrapAngle(yaw + dyaw))
//   Minus(q, p) = (qx - px, qy - py, WrapAngle(qyaw - pyaw))
// Both Jacobians are the identity (WrapAngle has derivative 1), written analytically so Ceres
// does no autodiff per block per iteration. (ceres examples/slam/pose_graph_2d angle_manifold.h.)
class Se2Manifold final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 3; }
  int TangentSize() const override { return 3; }

  bool Plus(const double* p, const double* d, double* p_plus_d) const override {
    p_plus_d[0] = p[0] + d[0];
    p_plus_d[1] = p[1] + d[1];
    p_plus_d[2] = WrapAngle(p[2] + d[2]);
    return true;
  }
  bool PlusJacobian(const double* /*p*/, double* jacobian) const override {
    SetIdentity(jacobian);
    return true;
  }
  bool RightMultiplyByPlusJacobian(const double* /*p*/, int num_rows, const double* ambient_matrix,
                                   double* tangent_matrix) const override {
    for (int i = 0; i < 3 * num_rows; ++i) tangent_matrix[i] = ambient_matrix[i];
    return true;
  }
  bool Minus(const double* q, const double* p, double* q_minus_p) const override {
    q_minus_p[0] = q[0] - p[0];
    q_minus_p[1] = q[1] - p[1];
    q_minus_p[2] = WrapAngle(q[2] - p[2]);
    return true;
  }
  bool MinusJacobian(const double* /*p*/, double* jacobian) const override {
    SetIdentity(jacobian);
    return true;
  }

 private:
  static void SetIdentity(double* m) {
    for (int i = 0; i < 9; ++i) m[i] = (i % 4 == 0) ? 1.0 : 0.0;
  }
};

}  // namespace ofsfuse::factors
