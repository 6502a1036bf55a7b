// The drift summary of a run: how much each OFS lost, as the smoother's bias states say (per
// sensor, per bias field: statistics over the bias nodes), as the thesis KF's bias resets say
// (the OFS-vs-camera pose difference at each fix, seed eqs. 5.20-5.21), and the health of the
// OFS log (readings missing, saturated registers).
#pragma once

#include <string>
#include <vector>

#include "baseline/thesis_kf.h"
#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::pipeline {

// One bias field ("bx", "by" in counts/s; "sx", "sy" dimensionless) of one sensor over its nodes.
struct BiasFieldStats {
  int sensor = 0;
  std::string sensor_name, field;
  int nodes = 0;
  double mean = 0.0, sd = 0.0;    // over the nodes (sd: population, 0 for one node)
  double min = 0.0, max = 0.0;
  double first = 0.0, last = 0.0;
  double mean_posterior_sd = 0.0;  // mean of the nodes' marginal sd; NaN without sd
};

// Statistics of the fields present in `bias` (has_additive / has_scale), sensor-major, fields in
// the order bx, by, sx, sy. Sensor names from the rig ("s<i>" for an index it lacks).
std::vector<BiasFieldStats> BiasStats(const std::vector<BiasSample>& bias, const Rig& rig);

// The thesis KF's resets: |bias_xy| (m) and |bias_yaw| (rad) at each fix, and the same divided by
// the time since the previous reset (drift rate; the first reset, at the KF's start, has no rate).
struct ResetStats {
  int resets = 0;
  double mean_xy_m = 0.0, max_xy_m = 0.0, mean_yaw_rad = 0.0, max_yaw_rad = 0.0;
  double mean_rate_xy_m_per_s = 0.0, mean_rate_yaw_rad_per_s = 0.0;  // NaN with < 2 resets
};
ResetStats SummarizeResets(const std::vector<baseline::BiasReset>& resets);

// Per sensor: readings missing (empty fields), saturated (-128 or +127 on an axis), and the spans
// of consecutive missing readings that last at least min_gap_s (dropouts), as [t_start, t_end]
// (t of the first and of the last missing epoch). The first epoch is not counted (its counts
// are ignored anyway).
struct Dropout {
  int sensor = 0;
  double t_start = 0.0, t_end = 0.0;
  int epochs = 0;
};
struct OfsHealth {
  std::vector<int> missing, saturated;  // per sensor
  std::vector<Dropout> dropouts;
  int epochs = 0;
};
OfsHealth CheckOfsLog(const OfsLog& log, double min_gap_s = 0.2);

}  // namespace ofsfuse::pipeline
