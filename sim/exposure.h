// Poses over a camera exposure (motion blur of rendered frames, frontend/lab_errors.h).
#pragma once

#include <vector>

#include "core/se2.h"
#include "core/types.h"

namespace ofsfuse::sim {

// The body poses at the centres of n equal sub-intervals of [t - exposure/2, t + exposure/2]:
// T_mid composed with the truth's relative motion from t (geodesic interpolation between the
// truth's epochs; times outside the truth are clamped to its ends), so the mean pose sits at
// T_mid for a constant twist. n is the least that keeps the motion between consecutive poses
// within max_step_m (a rotation counts as lever_m times its angle), capped at max_poses; when
// exposure <= 0 or the body is still: {T_mid}. InputError for an empty truth or max_step_m <= 0.
std::vector<SE2d> ExposurePoses(const Trajectory& truth, double t, const SE2d& T_mid,
                                double exposure_s, double max_step_m = 0.2e-3,
                                double lever_m = 0.15, int max_poses = 16);

}  // namespace ofsfuse::sim
