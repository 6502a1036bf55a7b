#include "sim/exposure.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace ofsfuse::sim {
namespace {

SE2d TruthAt(const Trajectory& truth, double t) {
  const auto& p = truth.points;
  if (t <= p.front().t) return p.front().T_GB;
  if (t >= p.back().t) return p.back().T_GB;
  const auto it = std::upper_bound(p.begin(), p.end(), t,
                                   [](double v, const TrajectoryPoint& q) { return v < q.t; });
  const TrajectoryPoint& b = *it;
  const TrajectoryPoint& a = *(it - 1);
  return Interpolate(a.T_GB, b.T_GB, (t - a.t) / (b.t - a.t));
}

}  // namespace

std::vector<SE2d> ExposurePoses(const Trajectory& truth, double t, const SE2d& T_mid,
                                double exposure_s, double max_step_m, double lever_m,
                                int max_poses) {
  if (truth.points.empty()) throw InputError("ExposurePoses: empty truth");
  if (!(max_step_m > 0.0)) throw InputError("ExposurePoses: max_step_m must be > 0");
  if (!(exposure_s > 0.0)) return {T_mid};
  const SE2d mid = TruthAt(truth, t);
  const SE2d a = TruthAt(truth, t - 0.5 * exposure_s), b = TruthAt(truth, t + 0.5 * exposure_s);
  const SE2d d = a.Between(b);
  const double travel = d.translation().norm() + lever_m * std::abs(d.yaw());
  const int n = std::clamp(static_cast<int>(std::ceil(travel / max_step_m)), 1, max_poses);
  if (n == 1) return {T_mid};
  std::vector<SE2d> out;
  for (int i = 0; i < n; ++i) {
    const double ti = t - 0.5 * exposure_s + (i + 0.5) * exposure_s / n;
    out.push_back(T_mid * mid.Between(TruthAt(truth, ti)));
  }
  return out;
}

}  // namespace ofsfuse::sim
