// Camera-rate planner (issue 7, part 3), the values-only half: decimation of the fixes and the
// lowest rate read off an error-vs-interval curve. The curve itself comes from smoothing
// (research/cross_validation.h, PlanCameraRate).
#pragma once

#include <vector>

#include "core/types.h"

namespace ofsfuse::eval {

// Indices of the fixes kept when the camera runs at one fix per interval_s: the first fix, then
// each next fix at least interval_s (minus 1 % of it, for jitter) after the last kept one.
// interval_s <= 0 keeps all.
std::vector<int> DecimateFixes(const std::vector<CameraFix>& fixes, double interval_s);

// One fix interval of the planner.
struct PlannerPoint {
  double interval_s = 0.0;
  int fixes_kept = 0, fixes_dropped = 0;
  // The model's claim: RMS over the epochs between the first and last kept fix of the marginal
  // position sd, sqrt(mean tr_xy P_k), and of the yaw sd (deg); and the same at the dropped
  // fixes' times (comparable with measured_rms_pos_m).
  double predicted_rms_pos_m = 0.0, predicted_rms_yaw_deg = 0.0;
  double predicted_at_dropped_rms_pos_m = 0.0;
  // Measured at the dropped fixes, camera noise removed: sqrt(max(0, mean(|e_xy|^2 - tr_xy R))).
  // NaN without dropped fixes inside the span.
  double measured_rms_pos_m = 0.0;
};

struct PlannerAnswer {
  double target_rms_pos_m = 0.0;
  // Longest fix interval whose predicted RMS position error stays <= target, log-log
  // interpolated between the grid points around the first crossing; the grid's largest interval
  // when it never crosses (bounded = false), NaN when even the smallest interval exceeds it.
  double max_interval_s = 0.0;
  double min_rate_hz = 0.0;  // 1 / max_interval_s
  bool bounded = false;
};

// points sorted by interval (any order accepted).
PlannerAnswer LowestRate(std::vector<PlannerPoint> points, double target_rms_pos_m);

}  // namespace ofsfuse::eval
