#include "pipeline/options_json.h"

#include <cmath>

namespace ofsfuse::pipeline {

using nlohmann::json;

json JsonNumber(double v) { return std::isfinite(v) ? json(v) : json(); }

json SmootherOptionsJson(const graph::BatchSmootherOptions& o) {
  // Every field of the options registry (graph/smoother_options.h), under its name.
  using T = graph::OptionField::Type;
  json j = json::object();
  for (const graph::OptionField& f : graph::SmootherOptionFields()) {
    switch (f.type) {
      case T::kDouble: j[f.name] = JsonNumber(o.*f.d); break;
      case T::kInt: j[f.name] = o.*f.i; break;
      case T::kBool: j[f.name] = o.*f.b; break;
      case T::kChoice: j[f.name] = f.get_text(o); break;
      case T::kPose:
        if (o.initial_pose_GB) {
          j[f.name] = {(*o.initial_pose_GB)(0), (*o.initial_pose_GB)(1), (*o.initial_pose_GB)(2)};
        }
        break;
    }
  }
  return j;
}

json SmootherSummaryJson(const graph::BatchSmootherResult& r) {
  json factors = json::array();
  for (const graph::FactorStats& f : r.factors) {
    factors.push_back({{"type", f.type},
                       {"count", f.count},
                       {"dof", f.dof},
                       {"chi2", f.chi2},
                       {"chi2_per_dof", f.chi2_per_dof},
                       {"outliers", f.outliers}});
  }
  return {{"epochs", r.epochs},
          {"readings_used", r.readings_used},
          {"readings_empty", r.readings_empty},
          {"readings_low_squal", r.readings_squal},
          {"readings_saturated", r.readings_saturated},
          {"readings_across_gap", r.readings_across_gap},
          {"readings_out_of_range", r.readings_out_of_range},
          {"time_gaps", r.time_gaps},
          {"fixes_used", r.fixes_used},
          {"fixes_rejected", r.fixes_rejected},
          {"camera_outliers", r.camera_outliers},
          {"camera_gated", r.camera_gated},
          {"camera_chi2_per_dof", r.camera_chi2_per_dof},
          {"camera_time_offset_s", r.camera_time_offset_s},
          {"camera_time_offset_sd_s", r.camera_time_offset_sd_s},
          {"time_offset_estimated", r.time_offset_estimated},
          {"time_offset_s", JsonNumber(r.time_offset_s)},
          {"time_offset_sd_s", JsonNumber(r.time_offset_sd_s)},
          {"turn_loss_s_per_rad", r.turn_loss},
          {"max_fix_gap_s", r.max_fix_gap_s},
          {"epochs_no_reading", r.epochs_no_reading},
          {"epochs_out_of_order", r.epochs_out_of_order},
          {"ofs_outliers", r.ofs_outliers},
          {"factors", factors},
          {"iterations", r.solver.iterations},
          {"solve_time_s", r.solver.solve_time_s},
          {"covariance_time_s", r.solver.covariance_time_s},
          {"covariance", r.covariance_ok},
          {"initial_cost", r.solver.initial_cost},
          {"final_cost", r.solver.final_cost},
          {"termination", r.solver.termination},
          {"t_first", r.trajectory.points.empty() ? 0.0 : r.trajectory.points.front().t},
          {"t_last", r.trajectory.points.empty() ? 0.0 : r.trajectory.points.back().t}};
}

json EkfOptionsJson(const baseline::EkfOptions& o) {
  return {{"bias_model", ToString(o.bias_model)},
          {"twist_rate_sigma_xy", o.twist_rate_sigma_xy},
          {"twist_rate_sigma_yaw", o.twist_rate_sigma_yaw},
          {"initial_twist_sigma_xy", o.initial_twist_sigma_xy},
          {"initial_twist_sigma_yaw", o.initial_twist_sigma_yaw},
          {"twist_sigma_max_xy", o.twist_sigma_max_xy},
          {"twist_sigma_max_yaw", o.twist_sigma_max_yaw},
          {"bias_additive_sigma0", o.bias_additive_sigma0},
          {"bias_additive_rw", o.bias_additive_rw},
          {"bias_scale_sigma0", o.bias_scale_sigma0},
          {"bias_scale_rw", o.bias_scale_rw},
          {"pose_sigma_xy", o.pose_sigma_xy},
          {"pose_sigma_yaw", o.pose_sigma_yaw},
          {"count_sigma", o.count_sigma},
          {"min_squal", o.min_squal},
          {"drop_saturated", o.drop_saturated},
          {"count_iterations", o.count_iterations},
          {"gate_chi2", o.gate_chi2},
          {"count_gate_chi2", o.count_gate_chi2},
          {"count_gate_max_s", o.count_gate_max_s},
          {"reinit_after_gated", o.reinit_after_gated},
          {"gap_pose_sigma_xy", o.gap_pose_sigma_xy},
          {"rts", o.rts},
          {"bias_output_dt", o.bias_output_dt}};
}

json KfOptionsJson(const baseline::ThesisKfOptions& o) {
  const baseline::ThesisKfTuning& t = o.tuning;
  return {{"integration", baseline::ToString(o.integration)},
          {"q_pos_m2_per_s3", t.q_pos_m2_per_s3},
          {"q_yaw_rad2_per_s3", t.q_yaw_rad2_per_s3},
          {"r_scale", t.r_scale},
          {"r_floor_xy_m", t.r_floor_xy_m},
          {"r_floor_yaw_rad", t.r_floor_yaw_rad},
          {"init_vel_sigma_mps", t.init_vel_sigma_mps},
          {"init_yaw_rate_sigma_radps", t.init_yaw_rate_sigma_radps}};
}

json MetricsJson(const eval::Metrics& m) {
  return {{"num_truth", m.num_truth},
          {"num_evaluated", m.num_evaluated},
          {"coverage", m.coverage},
          {"rmse_x_m", JsonNumber(m.rmse_x_m)},
          {"rmse_y_m", JsonNumber(m.rmse_y_m)},
          {"rmse_pos_m", JsonNumber(m.rmse_pos_m)},
          {"rmse_yaw_deg", JsonNumber(m.rmse_yaw_deg)},
          {"max_pos_m", JsonNumber(m.max_pos_m)},
          {"max_yaw_deg", JsonNumber(m.max_yaw_deg)},
          {"mean_nees", JsonNumber(m.mean_nees)},
          {"num_nees", m.num_nees},
          {"rpe_trans_per_m", JsonNumber(m.rpe_trans_per_m)},
          {"rpe_rot_per_m", JsonNumber(m.rpe_rot_per_m)},
          {"rpe_rot_per_rad", JsonNumber(m.rpe_rot_per_rad)},
          {"num_rpe_trans_segments", m.num_rpe_trans_segments},
          {"num_rpe_rot_segments", m.num_rpe_rot_segments}};
}

}  // namespace ofsfuse::pipeline
