// motions.csv of `ofsfuse calibrate-ofs --method slides` (DESIGN.md "Command line"): the known
// slide steps imposed on the robot, one per row,
//   t_start,t_end,dx,dy,dyaw
// with (dx, dy, dyaw) = T_start^-1 T_end expressed in B at the step start (m, m, rad); rotation
// steps turn about B's origin (seed eq. 5.7). Columns may come in any order; all five are required
// and no other column is allowed. Steps must have t_start < t_end and must not overlap.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "core/se2.h"

namespace ofsfuse::calib {

struct SlideStep {
  double t_start = 0.0, t_end = 0.0;  // s, on the OFS clock
  SE2d delta;                         // T_start^-1 T_end, in B at the step start
};

// Throws InputError("NAME:LINE:COLUMN: ...") on a missing/unknown/duplicate column, a field that
// is not a finite number, a wrong field count, t_end <= t_start, an overlap with the previous
// step, or a file without steps.
std::vector<SlideStep> ParseMotionsCsv(std::string_view text, const std::string& name);
std::vector<SlideStep> ReadMotionsCsv(const std::string& path);
// The text ParseMotionsCsv reads back (round-trip precision).
std::string FormatMotionsCsv(const std::vector<SlideStep>& steps);

}  // namespace ofsfuse::calib
