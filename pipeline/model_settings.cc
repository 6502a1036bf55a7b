#include "pipeline/model_settings.h"

#include <fmt/core.h>

#include <cmath>

#include "pipeline/options_json.h"

namespace ofsfuse::pipeline {

using nlohmann::json;

const char* const kThesisKfModel =
    "the thesis' own (baseline/thesis_kf.h): OFS poses from A+ increments, constant-velocity KF, "
    "no bias states (a bias reset at every fix, eqs. 5.20-5.21), every plausible reading (no "
    "saturation or SQUAL rule), measurement noise from the rig's count_sigma times r_scale";

baseline::EkfOptions EkfWithSharedModel(const graph::BatchSmootherOptions& s,
                                        baseline::EkfOptions base) {
  // The EKF has no turn-loss state: with lostcount it runs the scale model lostcount contains
  // (CompareModels states the difference).
  base.bias_model = s.bias_model == BiasModel::kLostCount ? BiasModel::kScale : s.bias_model;
  base.drop_saturated = s.drop_saturated;
  base.count_sigma = s.count_sigma;
  base.bias_additive_sigma0 = s.bias_prior_sigma_additive;
  base.bias_scale_sigma0 = s.bias_prior_sigma_scale;
  base.bias_additive_rw = s.bias_rw_sigma_additive;
  base.min_squal = s.squal_min;
  base.squal_relative = s.squal_relative;
  base.squal_level_readings = s.squal_level_readings;
  return base;
}

namespace {

ModelSetting FromRegistry(const std::string& name, const json& smoother_json) {
  ModelSetting m;
  m.name = name;
  if (const graph::OptionField* f = graph::FindSmootherOption(name)) {
    m.unit = f->unit;
    m.doc = f->doc;
  }
  m.smoother = smoother_json.value(name, json());
  return m;
}

// Equal as the files show them (the sidecars' JSON numbers are the doubles themselves).
bool Same(const json& a, const json& b) {
  if (a.is_number() && b.is_number()) return a.get<double>() == b.get<double>();
  return a == b;
}

}  // namespace

std::vector<ModelSetting> CompareModels(const graph::BatchSmootherOptions& s,
                                        const baseline::EkfOptions& e,
                                        const baseline::ThesisKfOptions& k) {
  const json sj = SmootherOptionsJson(s);
  std::vector<ModelSetting> out;
  auto shared = [&](const std::string& name, const std::string& ekf_name, json ekf_value,
                    json kf_value, const std::string& kf_note) {
    ModelSetting m = FromRegistry(name, sj);
    m.ekf_name = ekf_name;
    m.ekf = std::move(ekf_value);
    m.thesis_kf = std::move(kf_value);
    m.differs = !Same(m.smoother, m.ekf);
    m.note = m.differs ? "set apart: the EKF's " + ekf_name + " is not the smoother's" : "shared";
    if (!kf_note.empty()) m.note += "; thesis KF: " + kf_note;
    out.push_back(std::move(m));
  };
  shared("bias_model", "bias_model", ToString(e.bias_model), "none",
         "no bias state, a bias reset at every fix (thesis eqs. 5.20-5.21)");
  shared("drop_saturated", "drop_saturated", e.drop_saturated, false,
         "uses every reading the plausibility rules pass (the thesis has no saturation rule)");
  shared("count_sigma", "count_sigma", e.count_sigma, json(),
         fmt::format("measurement noise from the rig's count_sigma times r_scale = {}",
                     k.tuning.r_scale));
  shared("bias_prior_sigma_additive", "bias_additive_sigma0", e.bias_additive_sigma0, json(),
         "no bias state");
  shared("bias_prior_sigma_scale", "bias_scale_sigma0", e.bias_scale_sigma0, json(),
         "no bias state");
  shared("bias_rw_sigma_additive", "bias_additive_rw", e.bias_additive_rw, json(),
         "no bias state");
  shared("squal_min", "min_squal", e.min_squal, json(), "no SQUAL rule");
  shared("squal_relative", "squal_relative", e.squal_relative, json(), "no SQUAL rule");
  shared("squal_level_readings", "squal_level_readings", e.squal_level_readings, json(),
         "no SQUAL rule");
  {
    // The EKF's scale walk has no distance term: state the speed at which the two agree.
    ModelSetting m = FromRegistry("bias_rw_sigma_scale", sj);
    m.ekf_name = "bias_scale_rw";
    m.ekf = e.bias_scale_rw;
    m.differs = true;
    const double a = s.bias_rw_sigma_scale, b = s.bias_rw_sigma_scale_per_m;
    const double v = b > 0.0 ? (e.bias_scale_rw * e.bias_scale_rw - a * a) / (b * b) : NAN;
    m.note = fmt::format(
        "the smoother's scale random walk has a time term ({} /sqrt(s)) and a distance term "
        "(bias_rw_sigma_scale_per_m {} /sqrt(m)); the EKF's is time-only ({} /sqrt(s)){}; "
        "thesis KF: no bias state",
        a, b, e.bias_scale_rw,
        std::isfinite(v) && v > 0.0
            ? fmt::format(", equal to the smoother's at a constant speed of {:.2f} m/s", v)
            : "");
    out.push_back(std::move(m));
    ModelSetting d = FromRegistry("bias_rw_sigma_scale_per_m", sj);
    d.differs = true;
    d.note = "the EKF has no distance-driven scale walk (see bias_rw_sigma_scale)";
    out.push_back(std::move(d));
  }
  {
    ModelSetting m = FromRegistry("squal_action", sj);
    m.ekf_name = "min_squal";
    m.ekf = "drop";
    m.differs = s.squal_min > 0 && s.squal_action != graph::SqualAction::kDrop;
    m.note = s.squal_min > 0 ? "the EKF drops a reading below min_squal"
                             : "no SQUAL rule in use (squal_min 0)";
    out.push_back(std::move(m));
  }
  {
    // The robust count loss has no filter form; the EKF's count gate stands in for it.
    ModelSetting m = FromRegistry("ofs_loss", sj);
    m.ekf_name = "count_gate_chi2";
    m.ekf = e.count_gate_chi2;
    m.differs = true;
    m.note = fmt::format(
        "the EKF has no robust count loss: its count gate leaves out a reading whose "
        "deleted-residual chi2 (2 dof) against the other sensors' exceeds {} (a filter cannot "
        "undo a reading it took in)",
        e.count_gate_chi2);
    out.push_back(std::move(m));
  }
  {
    ModelSetting m = FromRegistry("bias_dt_s", sj);
    m.differs = false;  // the same walk density; only how it is discretised
    m.note = "the EKF's bias walks every OFS epoch (same density; the smoother holds a node for "
             "bias_dt_s)";
    out.push_back(std::move(m));
  }
  return out;
}

json ModelSettingsJson(const std::vector<ModelSetting>& settings) {
  json a = json::array();
  for (const ModelSetting& m : settings) {
    a.push_back({{"name", m.name},
                 {"unit", m.unit},
                 {"doc", m.doc},
                 {"smoother", m.smoother},
                 {"ekf", m.ekf},
                 {"ekf_option", m.ekf_name.empty() ? json() : json(m.ekf_name)},
                 {"thesis_kf", m.thesis_kf},
                 {"differs", m.differs},
                 {"note", m.note}});
  }
  return a;
}

std::vector<std::string> ModelDifferences(const std::vector<ModelSetting>& settings) {
  std::vector<std::string> out;
  for (const ModelSetting& m : settings) {
    if (!m.differs) continue;
    out.push_back(fmt::format("{}: smoother {}, EKF {} ({})", m.name, m.smoother.dump(),
                              m.ekf.is_null() ? std::string("-") : m.ekf.dump(), m.note));
  }
  return out;
}

}  // namespace ofsfuse::pipeline
