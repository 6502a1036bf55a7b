#include "eval/drift_planner.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace ofsfuse::eval {

std::vector<int> DecimateFixes(const std::vector<CameraFix>& fixes, double interval_s) {
  std::vector<int> kept;
  for (int j = 0; j < static_cast<int>(fixes.size()); ++j) {
    if (interval_s <= 0.0 || kept.empty() ||
        fixes[j].t - fixes[kept.back()].t >= 0.99 * interval_s) {
      kept.push_back(j);
    }
  }
  return kept;
}

PlannerAnswer LowestRate(std::vector<PlannerPoint> points, double target) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  std::sort(points.begin(), points.end(),
            [](const PlannerPoint& a, const PlannerPoint& b) { return a.interval_s < b.interval_s; });
  PlannerAnswer a;
  a.target_rms_pos_m = target;
  a.max_interval_s = a.min_rate_hz = kNaN;
  if (points.empty() || !(points.front().predicted_rms_pos_m <= target)) return a;
  for (size_t i = 1; i < points.size(); ++i) {
    const PlannerPoint &p0 = points[i - 1], &p1 = points[i];
    if (p1.predicted_rms_pos_m <= target) continue;
    // Error grows like a power of the interval between grid points: interpolate in log-log.
    const double l0 = std::log(std::max(p0.predicted_rms_pos_m, 1e-12));
    const double l1 = std::log(p1.predicted_rms_pos_m);
    const double u = l1 > l0 ? (std::log(target) - l0) / (l1 - l0) : 0.0;
    a.max_interval_s =
        std::exp(std::log(p0.interval_s) + u * (std::log(p1.interval_s) - std::log(p0.interval_s)));
    a.min_rate_hz = 1.0 / a.max_interval_s;
    a.bounded = true;
    return a;
  }
  a.max_interval_s = points.back().interval_s;
  a.min_rate_hz = 1.0 / a.max_interval_s;
  return a;
}

}  // namespace ofsfuse::eval
