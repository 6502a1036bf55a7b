// ofsfuse calibrate-ofs --method slides|self --rig-guess R --ofs O [--motions M | --camera C]
//                       [--bias-model M] --out rig.yaml
// OFS rig calibration (calib/): slides = seed sec. 5.4.2 closed form + refinement from known
// slide motions; self = smoothing of a run with camera fixes with the rig estimated. Prints the
// table of the seed's tab. 5.1 layout (plus mount angle and position, with sd) on stdout,
// warnings (handedness corrected, unidentifiable parameters) and the files written on stderr;
// writes rig.yaml and its sidecar rig.yaml.json (inputs, the fit's sd, chi2/dof, warnings).
#include <cmath>
#include <cstdio>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "calib/motions_csv.h"
#include "calib/self_calibration.h"
#include "calib/slide_calibration.h"
#include "core/bias_model.h"
#include "core/error.h"
#include "io/files.h"
#include "io/output_set.h"

namespace ofsfuse {
namespace {

nlohmann::json Num(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

struct CalibrateOfsArgs {
  std::string method, rig_guess, ofs, motions, camera, out;
  std::string bias_model;  // self: the smoother's bias model; empty: its default (scale)
  bool quiet = false;
};

void RunCalibrateOfs(const CalibrateOfsArgs& a) {
  if (a.method == "slides" && (a.motions.empty() || !a.camera.empty())) {
    throw InputError("calibrate-ofs --method slides needs --motions (and no --camera)");
  }
  if (a.method == "self" && (a.camera.empty() || !a.motions.empty())) {
    throw InputError("calibrate-ofs --method self needs --camera (and no --motions)");
  }
  if (a.method == "slides" && !a.bias_model.empty()) {
    throw InputError("calibrate-ofs --bias-model is for --method self");
  }
  calib::SelfCalibrationOptions self_options;
  if (!a.bias_model.empty()) {
    try {
      self_options.smoother.bias_model = ParseBiasModel(a.bias_model);
    } catch (const InputError& e) {
      throw InputError(std::string("calibrate-ofs --bias-model: ") + e.what());
    }
  }
  // rig.yaml and its sidecar rig.yaml.json, staged and renamed together (io/output_set.h).
  io::OutputSet outputs("calibrate-ofs");
  outputs.AddInput("--rig-guess", a.rig_guess);
  outputs.AddInput("--ofs", a.ofs);
  outputs.AddInput("--motions", a.motions);
  outputs.AddInput("--camera", a.camera);
  outputs.AddOutput("--out", a.out);
  outputs.AddOutput("--out (sidecar)", io::SidecarPath(a.out));
  outputs.CheckPaths();
  const Rig guess = io::ReadRigYaml(a.rig_guess);
  const OfsLog ofs = io::ReadOfsCsv(a.ofs, static_cast<int>(guess.sensors.size()));
  Rig rig;
  std::vector<std::string> warnings;
  std::string table;
  std::vector<calib::SensorFit> fits;  // the sd per sensor (empty entries: none)
  nlohmann::json summary = nlohmann::json::object();
  if (a.method == "slides") {
    const std::vector<calib::SlideStep> steps = calib::ReadMotionsCsv(a.motions);
    const calib::SlideCalibrationResult r = calib::CalibrateSlides(guess, ofs, steps);
    rig = r.refined;
    warnings = r.warnings;
    fits = r.fits;
    nlohmann::json residual = nlohmann::json::array();
    for (const calib::SensorFit& f : r.fits) {
      residual.push_back({{"rms_counts", f.rms_counts},
                          {"residual_var_counts2", f.residual_var},
                          {"steps_used", f.steps_used}});
    }
    summary["steps"] = steps.size();
    summary["fit_per_sensor"] = residual;
    table = calib::FormatRigTable(r.closed_form, {}, "closed form (seed eqs. 5.6-5.8)") + "\n" +
            calib::FormatRigTable(r.refined, r.fits, "refined (seed eqs. 5.9-5.11), +- 1 sd");
  } else {
    const std::vector<CameraFix> fixes = io::ReadCameraCsv(a.camera);
    const calib::SelfCalibrationResult r = calib::SelfCalibrate(guess, ofs, fixes, self_options);
    if (!r.usable) {
      for (const std::string& w : r.warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
      throw std::runtime_error("calibrate-ofs: self-calibration failed (no usable solution); " +
                               a.out + " not written");
    }
    rig = r.rig;
    warnings = r.warnings;
    fits.assign(rig.sensors.size(), calib::SensorFit());
    for (size_t i = 0; i < fits.size(); ++i) {
      fits[i].sd = r.sd[i];
      const Eigen::Vector2d p = rig.sensors[i].p_B;
      fits[i].sd_r_m = p.norm() > 0.0 && std::isfinite(r.sd[i](0))
                           ? std::sqrt(p.normalized().dot(r.cov[i].topLeftCorner<2, 2>() *
                                                          p.normalized()))
                           : std::nan("");
    }
    table = calib::FormatRigTable(rig, fits, "self-calibrated, +- 1 sd (posterior)");
    char line[128];
    std::snprintf(line, sizeof(line), "chi2/dof %.3f, condition of the rig information %.3g\n",
                  r.chi2_per_dof, r.identifiability.condition);
    table += line;
    summary["chi2_per_dof"] = Num(r.chi2_per_dof);
    summary["final_cost"] = Num(r.final_cost);
    summary["condition"] = Num(r.identifiability.condition);
    summary["fixes"] = fixes.size();
    summary["fixes_used"] = r.fixes_used;
    summary["bias_model"] = ToString(self_options.smoother.bias_model);
    summary["scale_held_by_gauge"] = r.scale_held_by_gauge;
  }
  for (const std::string& w : warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  nlohmann::json sensors = nlohmann::json::array();
  for (size_t i = 0; i < rig.sensors.size(); ++i) {
    const OfsSensor& s = rig.sensors[i];
    nlohmann::json j = {{"name", s.name},
                        {"p_B_m", {s.p_B.x(), s.p_B.y()}},
                        {"mount_angle_rad", s.mount_angle_rad},
                        {"scale_m_per_count", s.scale_m_per_count},
                        {"handedness", s.handedness}};
    if (i < fits.size()) {
      // sd of [px, py, beta, k] (m, m, rad, m/count); null: kept at the guess.
      j["sd"] = {Num(fits[i].sd(0)), Num(fits[i].sd(1)), Num(fits[i].sd(2)), Num(fits[i].sd(3))};
    }
    sensors.push_back(j);
  }
  summary["sensors"] = sensors;
  summary["warnings"] = warnings;
  nlohmann::json config = {{"command", "calibrate-ofs"}, {"method", a.method},
                                 {"rig_guess", a.rig_guess},   {"ofs", a.ofs},
                                 {"motions", a.motions},       {"camera", a.camera},
                                 {"out", a.out}};
  if (a.method == "self") {
    config["bias_model"] = ToString(self_options.smoother.bias_model);
  }
  outputs.Stage(a.out, io::RigYamlText(a.out, rig));
  outputs.Stage(io::SidecarPath(a.out), io::SidecarJsonText(config, summary));
  outputs.Commit();
  std::fputs(table.c_str(), stdout);
  std::fflush(stdout);
  if (!a.quiet) {
    std::fprintf(stderr, "calibrate-ofs: wrote %s and %s\n", a.out.c_str(),
                 io::SidecarPath(a.out).c_str());
  }
}

void SetupCalibrateOfs(CLI::App& app) {
  auto args = std::make_shared<CalibrateOfsArgs>();
  CLI::App* cmd = app.add_subcommand(
      "calibrate-ofs", "OFS rig calibration: slides (known motions) or self (camera fixes)");
  cmd->add_option("--method", args->method, "slides | self")
      ->required()
      ->check(CLI::IsMember({"slides", "self"}));
  cmd->add_option("--rig-guess", args->rig_guess, "rough rig.yaml (names, noise, start)")
      ->required();
  cmd->add_option("--ofs", args->ofs, "ofs.csv")->required();
  cmd->add_option("--motions", args->motions, "motions.csv (slides)");
  cmd->add_option("--camera", args->camera, "camera.csv (self)");
  cmd->add_option("--bias-model", args->bias_model,
                  "self: OFS bias model estimated with the rig, none|additive|scale|"
                  "additive+scale|lostcount (default scale; with a scale term the rig scale is "
                  "held at the effective scale fitted without bias states, the gauge)");
  cmd->add_option("--out", args->out, "calibrated rig.yaml")->required();
  cmd->add_flag("--quiet", args->quiet, "no \"wrote\" line on stderr (warnings are still printed)");
  cmd->callback([args]() { RunCalibrateOfs(*args); });
}

const bool registered = RegisterCommand(&SetupCalibrateOfs);

}  // namespace
}  // namespace ofsfuse
