// Analytic derivative of the relative twist xi = Log(T_a^-1 T_b) of two pose blocks [x, y, yaw],
// shared by the analytic (SizedCostFunction) OFS count and motion smoothness factors. The
// autodiff functors of those factors are the reference it is tested against.
#pragma once

#include <cmath>
#include <cstring>

#include <Eigen/Core>

#include "core/se2.h"

namespace ofsfuse::factors {

// With u = R(-yaw_a) (t_b - t_a) (the translation of T_a^-1 T_b) and theta = Wrap(yaw_b - yaw_a):
//   xi = (Vinv(theta) u, theta),  Vinv = [c  theta/2; -theta/2  c],  c = (theta/2) cot(theta/2)
//   du/dt_a = -R_a^T,  du/dt_b = R_a^T,  du/dyaw_a = -J u = (u_y, -u_x)
//   drho/dtheta = dVinv/dtheta u = (c' u_x + u_y / 2, -u_x / 2 + c' u_y)
//   c' = 1 / (2 tan(theta/2)) - (theta/2) / (2 sin^2(theta/2)); series -theta/6 - theta^3/180
//   below core's kSmallAngle (the derivative of core's series, so it matches the Jet path).
// J_a, J_b: d xi / d block (3x3, ambient = tangent of Se2Manifold), may be null.
inline void RelativeTwist(const double* pose_a, const double* pose_b, Eigen::Vector3d* xi,
                          Eigen::Matrix3d* J_a, Eigen::Matrix3d* J_b) {
  const double ca = std::cos(pose_a[2]), sa = std::sin(pose_a[2]);
  const double dx = pose_b[0] - pose_a[0], dy = pose_b[1] - pose_a[1];
  const double ux = ca * dx + sa * dy, uy = -sa * dx + ca * dy;
  const double theta = WrapAngle(pose_b[2] - pose_a[2]);
  const double half = 0.5 * theta;
  double c, dc;
  if (std::abs(theta) < kSmallAngle) {
    const double t2 = theta * theta;
    c = 1.0 - t2 / 12.0 - t2 * t2 / 720.0;
    dc = -theta / 6.0 - theta * t2 / 180.0;
  } else {
    const double th = std::tan(half), sh = std::sin(half);
    c = half / th;
    dc = 0.5 / th - 0.5 * half / (sh * sh);
  }
  (*xi) << c * ux + half * uy, -half * ux + c * uy, theta;
  if (J_a == nullptr && J_b == nullptr) return;
  // Vinv R_a^T, the derivative of rho by t_b (and minus that by t_a).
  const double m00 = c * ca - half * sa, m01 = c * sa + half * ca;
  const double m10 = -half * ca - c * sa, m11 = -half * sa + c * ca;
  const double drho_dth_x = dc * ux + 0.5 * uy, drho_dth_y = -0.5 * ux + dc * uy;
  if (J_b != nullptr) {
    *J_b << m00, m01, drho_dth_x, m10, m11, drho_dth_y, 0.0, 0.0, 1.0;
  }
  if (J_a != nullptr) {
    // drho/dyaw_a = Vinv (u_y, -u_x) - drho/dtheta.
    const double gx = c * uy - half * ux - drho_dth_x;
    const double gy = -half * uy - c * ux - drho_dth_y;
    *J_a << -m00, -m01, gx, -m10, -m11, gy, 0.0, 0.0, -1.0;
  }
}

// RelativeTwist with a small cache per thread (kTwistCacheEntries intervals, the oldest
// replaced): the smoothers evaluate the three sensors' count factors of one epoch one after the
// other, all on the same two poses, and the motion factor of epoch k then reads the intervals
// (k-2, k-1) and (k-1, k), both evaluated just before (one entry kept only the last: three
// evaluations per epoch instead of one). A call whose two blocks are bit for bit those of a
// stored entry returns the stored result (the same bits RelativeTwist would compute again);
// anything else computes and replaces the oldest entry. Never stale: the key is the values.
constexpr int kTwistCacheEntries = 4;

inline void CachedRelativeTwist(const double* pose_a, const double* pose_b, Eigen::Vector3d* xi,
                                Eigen::Matrix3d* J_a, Eigen::Matrix3d* J_b) {
  struct Entry {
    double in[6];
    Eigen::Vector3d xi;
    Eigen::Matrix3d J_a, J_b;
    bool valid = false, with_j = false;
  };
  struct Cache {
    Entry e[kTwistCacheEntries];
    int next = 0;  // the entry replaced next (the oldest)
  };
  thread_local Cache cache;
  const bool want_j = J_a != nullptr || J_b != nullptr;
  for (int k = 0; k < kTwistCacheEntries; ++k) {
    // Newest first: the three readings of an epoch hit the entry stored just before.
    const Entry& e = cache.e[(cache.next + kTwistCacheEntries - 1 - k) % kTwistCacheEntries];
    if (e.valid && (e.with_j || !want_j) && std::memcmp(e.in, pose_a, 3 * sizeof(double)) == 0 &&
        std::memcmp(e.in + 3, pose_b, 3 * sizeof(double)) == 0) {
      *xi = e.xi;
      if (J_a != nullptr) *J_a = e.J_a;
      if (J_b != nullptr) *J_b = e.J_b;
      return;
    }
  }
  Entry& e = cache.e[cache.next];
  cache.next = (cache.next + 1) % kTwistCacheEntries;
  RelativeTwist(pose_a, pose_b, &e.xi, want_j ? &e.J_a : nullptr, want_j ? &e.J_b : nullptr);
  std::memcpy(e.in, pose_a, 3 * sizeof(double));
  std::memcpy(e.in + 3, pose_b, 3 * sizeof(double));
  e.valid = true;
  e.with_j = want_j;
  *xi = e.xi;
  if (J_a != nullptr) *J_a = e.J_a;
  if (J_b != nullptr) *J_b = e.J_b;
}

}  // namespace ofsfuse::factors
