// One model, stated (issue 18): the OFS model settings every estimator shares by default, taken
// from the smoother's options registry (graph/smoother_options.h), and the list of where an
// estimator's model differs, with the reason, for the sidecars and the report.
//
// Shared (the EKF takes the smoother's value): bias_model, drop_saturated, count_sigma,
// bias_prior_sigma_additive (EKF bias_additive_sigma0), bias_prior_sigma_scale
// (bias_scale_sigma0), bias_rw_sigma_additive (bias_additive_rw), squal_min (min_squal),
// squal_relative and squal_level_readings.
// Stated differences:
//   - the scale random walk: the smoother's has a time and a distance term
//     (bias_rw_sigma_scale, bias_rw_sigma_scale_per_m), the EKF's is time-only
//     (bias_scale_rw, 0.02/sqrt(s) by default: the smoother's at a constant speed of ~0.16 m/s);
//   - squal_action downweight: the EKF drops a low-SQUAL reading instead;
//   - ofs_loss: the smoother's robust count loss has no filter form; the EKF's count gate
//     (count_gate_chi2) leaves out a reading the other sensors contradict instead;
//   - bias_dt_s: the smoother holds a bias node for bias_dt_s, the EKF's bias walks every epoch;
//   - the thesis KF is the thesis (baseline/thesis_kf.h): no bias states (a reset at every fix,
//     eqs. 5.20-5.21), every reading the core's plausibility rules pass (no saturation or SQUAL
//     rule), its measurement noise from the rig's count_sigma times r_scale.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "graph/smoother_options.h"

namespace ofsfuse::pipeline {

// `base` (the EKF's own tuning: twist, pose noise, gate, RTS) with the shared model settings of
// `s` (above). bias_scale_rw is base's: the EKF has no distance-driven walk.
baseline::EkfOptions EkfWithSharedModel(const graph::BatchSmootherOptions& s,
                                        baseline::EkfOptions base = baseline::EkfOptions());

// One model setting of the three estimators. Values are JSON (a number, a bool, a name) or null
// where the estimator has no such setting.
struct ModelSetting {
  std::string name;  // the smoother's option name
  std::string unit;
  std::string doc;   // the registry's one-line doc
  nlohmann::json smoother, ekf, thesis_kf;
  std::string ekf_name;  // the EKF option holding it ("" when none)
  bool differs = false;  // the EKF's model differs from the smoother's here
  std::string note;      // how the EKF and the thesis KF treat it, and why when they differ
};
std::vector<ModelSetting> CompareModels(const graph::BatchSmootherOptions& s,
                                        const baseline::EkfOptions& e,
                                        const baseline::ThesisKfOptions& k);
// The thesis KF's model in one sentence, for its sidecars ("model").
extern const char* const kThesisKfModel;

// [{name, unit, doc, smoother, ekf, ekf_option, thesis_kf, differs, note}, ...]
nlohmann::json ModelSettingsJson(const std::vector<ModelSetting>& settings);
// Only the settings that differ between the smoother and the EKF, as "NAME: smoother V, EKF W
// (NOTE)" lines (the sidecars' "model_differences").
std::vector<std::string> ModelDifferences(const std::vector<ModelSetting>& settings);

}  // namespace ofsfuse::pipeline
