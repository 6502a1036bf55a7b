#include <algorithm>

#include "graph/sliding_window_smoother.h"

namespace ofsfuse::graph {

WindowReplay ReplaySlidingWindow(const Rig& rig, const OfsLog& log,
                                 const std::vector<CameraFix>& fixes,
                                 const SlidingWindowOptions& options) {
  std::vector<CameraFix> by_time = fixes;
  std::stable_sort(by_time.begin(), by_time.end(),
                   [](const CameraFix& a, const CameraFix& b) { return a.t < b.t; });
  SlidingWindowSmoother s(rig, options);
  WindowReplay out;
  out.final_estimates.has_cov = options.covariance;
  out.final_estimates.has_vel = true;
  out.published.has_cov = true;
  out.published.has_vel = true;
  const bool known_start = options.batch.initial_pose_GB.has_value();
  size_t next = 0;
  for (const OfsEpoch& e : log.epochs) {
    while (next < by_time.size() && by_time[next].t <= e.t) s.AddFix(by_time[next++]);
    const TrajectoryPoint p = s.AddEpoch(e);
    if (known_start || s.stats().fixes_used > 0) out.published.points.push_back(p);
    if (s.SolveDue()) s.Solve();
    for (const TrajectoryPoint& f : s.TakeFinal()) out.final_estimates.points.push_back(f);
  }
  s.Finish();
  for (const TrajectoryPoint& f : s.TakeFinal()) out.final_estimates.points.push_back(f);
  out.stats = s.stats();
  return out;
}

}  // namespace ofsfuse::graph
