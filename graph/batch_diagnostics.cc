#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>

#include "factors/ofs_epoch_factor.h"
#include "graph/batch_steps.h"

namespace ofsfuse::graph::batch {

// Step 4, residual statistics per factor type (robust loss not applied; gated camera factors
// included).
void FactorStatistics(const BatchGraph& bg, const Rig& rig, const BatchSmootherOptions& o,
                      BatchSmootherResult* result) {
  const FactorGraph& g = bg.g;
  const int n_sensors = static_cast<int>(rig.sensors.size());
  std::vector<FactorStats> per_sensor(n_sensors);
  for (int i = 0; i < n_sensors; ++i) {
    per_sensor[i].type =
        "ofs/" + (rig.sensors[i].name.empty() ? std::to_string(i) : rig.sensors[i].name);
    per_sensor[i].dof = 2;
  }
  const std::array<FactorKind, 5> others{FactorKind::kCamera, FactorKind::kMotion,
                                         FactorKind::kPosePrior, FactorKind::kBiasRandomWalk,
                                         FactorKind::kBiasPrior};
  std::array<FactorStats, 5> other;
  const std::array<int, 5> dof{3, 3, 3, 2, 2};
  for (size_t k = 0; k < others.size(); ++k) {
    other[k].type = ToString(others[k]);
    other[k].dof = dof[k];
  }
  auto add = [](FactorStats* st, double chi2, double outlier_scale) {
    ++st->count;
    st->chi2 += chi2;
    if (outlier_scale > 0.0 && chi2 > outlier_scale * outlier_scale) ++st->outliers;
  };
  // The camera factors of the fixes (a fix re-placed with the time offset left its earlier
  // factor behind, removed: that one is not a gated fix).
  std::vector<bool> fix_factor(g.next_factor_id(), false);
  for (FactorId id : bg.camera) fix_factor[id] = true;
  for (FactorId id = 0; id < g.next_factor_id(); ++id) {
    const FactorGraph::Factor& f = g.factor(id);
    const bool gated = f.kind == FactorKind::kCamera && !f.alive && fix_factor[id];
    if (!f.alive && !gated) continue;
    if (f.kind == FactorKind::kOfsEpoch) {  // per reading, in sensor order within the epoch
      const auto& e = static_cast<const factors::OfsEpochCost&>(*f.cost);
      std::array<const double*, 2 + 3 * factors::OfsEpochCost::kMaxReadings> params{};
      for (size_t i = 0; i < f.states.size(); ++i) params[i] = g.value(f.states[i]);
      std::array<double, 2 * factors::OfsEpochCost::kMaxReadings> r{};
      const bool ok = e.Evaluate(params.data(), r.data(), nullptr);
      for (int q = 0; q < e.num_readings(); ++q) {
        const double chi2 = ok ? r[2 * q] * r[2 * q] + r[2 * q + 1] * r[2 * q + 1]
                               : std::numeric_limits<double>::infinity();
        add(&per_sensor[e.sensor(q)], chi2, o.ofs_loss_scale);
      }
      continue;
    }
    const double chi2 = Chi2(g, id);
    if (f.kind == FactorKind::kOfs) {
      add(&per_sensor[f.tag], chi2, o.ofs_loss_scale);
      continue;
    }
    for (size_t k = 0; k < others.size(); ++k) {
      if (f.kind == others[k]) add(&other[k], chi2, k == 0 ? o.camera_loss_scale : -1.0);
    }
  }
  FactorStats ofs_all;
  ofs_all.type = "ofs";
  ofs_all.dof = 2;
  for (FactorStats& st : per_sensor) {
    st.chi2_per_dof = st.count > 0 ? st.chi2 / (st.count * st.dof) : 0.0;
    ofs_all.count += st.count;
    ofs_all.chi2 += st.chi2;
    ofs_all.outliers += st.outliers;
  }
  ofs_all.chi2_per_dof = ofs_all.count > 0 ? ofs_all.chi2 / (2.0 * ofs_all.count) : 0.0;
  result->factors.push_back(ofs_all);
  for (const FactorStats& st : per_sensor) result->factors.push_back(st);
  for (FactorStats& st : other) {
    if (st.count == 0) continue;
    st.chi2_per_dof = st.chi2 / (st.count * st.dof);
    result->factors.push_back(st);
  }
  result->ofs_outliers = ofs_all.outliers;
  result->camera_outliers = other[0].outliers;
}

// Step 5, diagnostics: the camera residuals' chi2 (all fixes a little off), the camera clock
// lag, the longest interval without a fix, epochs without any reading.
void Diagnostics(const BatchGraph& bg, const Rig& rig, const OfsLog& log,
                 const std::vector<CameraFix>& fixes, const GraphBuilder& builder,
                 BatchSmootherResult* result) {
  const BatchSmootherOptions& o = builder.options();
  const FactorGraph& g = bg.g;
  const std::vector<double>& t = bg.t;
  const int n_epochs = static_cast<int>(t.size());
  const double t_first = t.front(), t_last = t.back();
  // Fixes that disagree with the OFS motion more than their covariance allows, all of them a
  // little (not a few gross outliers): a camera clock offset, wrong camera sigmas or a wrong
  // rig. chi2/dof of the inliers; at 1 Hz on the simulator's runs it is 0.3-0.6.
  std::vector<int> used;  // indices of the fixes in use
  {
    double chi2 = 0.0;
    for (FactorId id : bg.camera) {
      if (!g.alive(id)) continue;
      chi2 += Chi2(g, id);
      used.push_back(g.factor(id).tag);
    }
    const int n = static_cast<int>(used.size());
    result->camera_chi2_per_dof = n > 0 ? chi2 / (3.0 * n) : 0.0;
    if (n == 0) {
      result->warnings.push_back(
          "no camera fix used: nothing anchors the trajectory to the table; it is the dead "
          "reckoning from the first-pose prior (--initial-pose) with that prior's uncertainty");
    } else if (n == 1) {
      result->warnings.push_back(
          "one camera fix used: the trajectory is anchored at that fix only; away from it the "
          "pose is dead reckoning with the estimated biases");
    }
    if (n >= 10 && result->camera_chi2_per_dof > o.camera_chi2_warn) {
      std::ostringstream w;
      w.precision(3);
      w << "camera residuals chi2/dof " << result->camera_chi2_per_dof << " over " << n
        << " fixes (> " << o.camera_chi2_warn
        << "): the fixes disagree with the OFS motion; check the camera clock offset "
           "(frames.csv t), the camera sigmas and the rig";
      result->warnings.push_back(w.str());
    }
  }
  // Camera clock offset: a fix stamped delta late shows the pose of t - delta, so its residual
  // e = z - p(t) ~ -v_G(t) delta. Weighted least squares of e on -v over the fixes used, with
  // the fixes' information: delta and its sd. After the solve the trajectory has partly
  // followed the fixes, so |delta| is an underestimate; the sd tells whether it is significant.
  double num = 0.0, den = 0.0;
  std::vector<double> used_t;
  for (int f : used) {
    const CameraFix& fix = fixes[f];
    const double tf = fix.t + bg.time_offset();  // what is left after an estimated offset
    used_t.push_back(fix.t);
    if (n_epochs < 2) continue;
    FixPlacement w = PlaceFix(
        n_epochs, [&t](int i) { return t[i]; }, tf);
    const int k = std::min(w.k, n_epochs - 2);
    const double dt = t[k + 1] - t[k];
    const double sk = std::clamp((tf - t[k]) / dt, 0.0, 1.0);
    const SE2d a = SE2d::FromArray(g.value(bg.pose[k])),
               c = SE2d::FromArray(g.value(bg.pose[k + 1]));
    const SE2d p = Interpolate(a, c, sk);
    const Eigen::Vector3d v((c.x() - a.x()) / dt, (c.y() - a.y()) / dt,
                            WrapAngle(c.yaw() - a.yaw()) / dt);
    const Eigen::Vector3d e(fix.T_GB.x() - p.x(), fix.T_GB.y() - p.y(),
                            WrapAngle(fix.T_GB.yaw() - p.yaw()));
    const Eigen::Matrix3d W = CameraFixCovariance(rig, fix).inverse();
    num += -v.dot(W * e);
    den += v.dot(W * v);
  }
  if (den > 0.0 && used.size() >= 10) {
    result->camera_time_offset_s = num / den;
    result->camera_time_offset_sd_s = 1.0 / std::sqrt(den);
    const double z = std::abs(result->camera_time_offset_s) / result->camera_time_offset_sd_s;
    if (z > o.camera_offset_warn_sigma) {
      std::ostringstream w;
      w.precision(3);
      w << "camera fixes lag the OFS motion by " << 1e3 * result->camera_time_offset_s << " ms (sd "
        << 1e3 * result->camera_time_offset_sd_s << " ms, " << z
        << " sigma; an underestimate): check the camera clock offset (frames.csv t)";
      result->warnings.push_back(w.str());
    }
  }
  std::sort(used_t.begin(), used_t.end());
  double max_gap = 0.0, gap_from = t_first, prev = t_first;
  for (double tf : used_t) {
    if (tf - prev > max_gap) {
      max_gap = tf - prev;
      gap_from = prev;
    }
    prev = tf;
  }
  if (t_last - prev > max_gap) {
    max_gap = t_last - prev;
    gap_from = prev;
  }
  result->max_fix_gap_s = max_gap;
  if (used_t.size() >= 2) {
    std::vector<double> gaps;
    for (size_t j = 1; j < used_t.size(); ++j) gaps.push_back(used_t[j] - used_t[j - 1]);
    std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
    const double median = gaps[gaps.size() / 2];
    if (max_gap > 5.0 * median && max_gap > 2.0) {
      std::ostringstream w;
      w.precision(4);
      w << "no camera fix for " << max_gap << " s (t " << gap_from << " to " << gap_from + max_gap
        << "; median interval " << median
        << " s): the pose there is dead reckoning with the estimated biases";
      result->warnings.push_back(w.str());
    }
  }
  // OFS gaps: epochs where no sensor reading entered the graph (the motion model and the fixes
  // carry the pose there).
  double gap_s = 0.0;
  const size_t n_sq = log.epochs.empty() ? 0 : log.epochs.front().readings.size();
  const std::vector<int> squal_levels = SqualLevels(log.epochs, n_sq, builder.rules());
  for (int k = 1; k < n_epochs; ++k) {
    bool has = false;
    const std::vector<OfsReading>& rs = log.epochs[k].readings;
    for (size_t i = 0; i < rs.size(); ++i) {
      has = has || IsUsed(ClassifyReading(rs[i], builder.rules(), builder.rig().sensors[i],
                                          builder.rig().limits, t[k] - t[k - 1],
                                          SqualLevelAt(squal_levels, k, i, n_sq)));
    }
    if (has) continue;
    ++result->epochs_no_reading;
    gap_s += t[k] - t[k - 1];
  }
  if (result->epochs_no_reading > 0) {
    std::ostringstream w;
    w.precision(3);
    w << result->epochs_no_reading << " OFS epochs (" << gap_s
      << " s) without any usable reading: the pose there comes from the motion model and "
         "the camera fixes only";
    result->warnings.push_back(w.str());
  }
}

}  // namespace ofsfuse::graph::batch
