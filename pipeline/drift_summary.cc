#include "pipeline/drift_summary.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

namespace ofsfuse::pipeline {

std::vector<BiasFieldStats> BiasStats(const std::vector<BiasSample>& bias, const Rig& rig) {
  // (sensor, field index) -> values and posterior sds, in node order (bias.csv is time-sorted
  // per sensor).
  struct Acc {
    std::vector<double> v, sd;
  };
  std::map<std::pair<int, int>, Acc> acc;
  for (const BiasSample& b : bias) {
    for (int f = 0; f < 4; ++f) {
      const bool present = f < 2 ? b.has_additive : b.has_scale;
      if (!present) continue;
      Acc& a = acc[{b.sensor, f}];
      a.v.push_back(f < 2 ? b.b(f) : b.s(f - 2));
      if (b.has_sd) a.sd.push_back(b.sd(f));
    }
  }
  static const char* kNames[4] = {"bx", "by", "sx", "sy"};
  std::vector<BiasFieldStats> out;
  for (const auto& [key, a] : acc) {
    BiasFieldStats s;
    s.sensor = key.first;
    s.sensor_name = key.first < static_cast<int>(rig.sensors.size())
                        ? rig.sensors[key.first].name
                        : "s" + std::to_string(key.first);
    s.field = kNames[key.second];
    s.nodes = static_cast<int>(a.v.size());
    double sum = 0.0;
    for (double v : a.v) sum += v;
    s.mean = sum / s.nodes;
    double ss = 0.0;
    for (double v : a.v) ss += (v - s.mean) * (v - s.mean);
    s.sd = std::sqrt(ss / s.nodes);
    s.min = *std::min_element(a.v.begin(), a.v.end());
    s.max = *std::max_element(a.v.begin(), a.v.end());
    s.first = a.v.front();
    s.last = a.v.back();
    if (a.sd.empty()) {
      s.mean_posterior_sd = std::numeric_limits<double>::quiet_NaN();
    } else {
      double sd_sum = 0.0;
      for (double v : a.sd) sd_sum += v;
      s.mean_posterior_sd = sd_sum / a.sd.size();
    }
    out.push_back(s);
  }
  return out;
}

ResetStats SummarizeResets(const std::vector<baseline::BiasReset>& resets) {
  ResetStats s;
  s.resets = static_cast<int>(resets.size());
  s.mean_rate_xy_m_per_s = s.mean_rate_yaw_rad_per_s = std::numeric_limits<double>::quiet_NaN();
  if (resets.empty()) return s;
  double rate_xy = 0.0, rate_yaw = 0.0;
  int rates = 0;
  for (size_t i = 0; i < resets.size(); ++i) {
    const double xy = resets[i].bias.head<2>().norm();
    const double yaw = std::abs(resets[i].bias.z());
    s.mean_xy_m += xy;
    s.mean_yaw_rad += yaw;
    s.max_xy_m = std::max(s.max_xy_m, xy);
    s.max_yaw_rad = std::max(s.max_yaw_rad, yaw);
    if (i > 0 && resets[i].t > resets[i - 1].t) {
      const double dt = resets[i].t - resets[i - 1].t;
      rate_xy += xy / dt;
      rate_yaw += yaw / dt;
      ++rates;
    }
  }
  s.mean_xy_m /= s.resets;
  s.mean_yaw_rad /= s.resets;
  if (rates > 0) {
    s.mean_rate_xy_m_per_s = rate_xy / rates;
    s.mean_rate_yaw_rad_per_s = rate_yaw / rates;
  }
  return s;
}

OfsHealth CheckOfsLog(const OfsLog& log, double min_gap_s) {
  OfsHealth h;
  h.epochs = static_cast<int>(log.epochs.size());
  const int n = log.num_sensors;
  h.missing.assign(n, 0);
  h.saturated.assign(n, 0);
  std::vector<int> gap_start(n, -1);  // first missing epoch of the current gap
  auto close_gap = [&](int i, int last_missing) {
    if (gap_start[i] < 0) return;
    Dropout d{i, log.epochs[gap_start[i]].t, log.epochs[last_missing].t,
              last_missing - gap_start[i] + 1};
    // The gap's duration counts the intervals lost: from the epoch before the first missing one.
    const double t_before = log.epochs[std::max(0, gap_start[i] - 1)].t;
    if (d.t_end - t_before >= min_gap_s) h.dropouts.push_back(d);
    gap_start[i] = -1;
  };
  for (int k = 1; k < h.epochs; ++k) {
    const OfsEpoch& e = log.epochs[k];
    for (int i = 0; i < n && i < static_cast<int>(e.readings.size()); ++i) {
      const OfsReading& r = e.readings[i];
      if (!r.valid) {
        ++h.missing[i];
        if (gap_start[i] < 0) gap_start[i] = k;
        continue;
      }
      close_gap(i, k - 1);
      const auto sat = [](double c) { return c <= -128.0 || c >= 127.0; };
      if (sat(r.dx) || sat(r.dy)) ++h.saturated[i];
    }
  }
  for (int i = 0; i < n; ++i) close_gap(i, h.epochs - 1);
  std::sort(h.dropouts.begin(), h.dropouts.end(),
            [](const Dropout& a, const Dropout& b) { return a.t_start < b.t_start; });
  return h;
}

}  // namespace ofsfuse::pipeline
