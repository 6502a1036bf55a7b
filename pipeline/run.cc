#include "pipeline/run.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <limits>
#include <optional>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "core/error.h"
#include "eval/metrics.h"
#include "frontend/camera_model.h"
#include "frontend/markers.h"
#include "graph/batch_smoother.h"
#include "graph/smoother_config.h"
#include "io/csv.h"
#include "io/files.h"
#include "io/output_set.h"
#include "pipeline/cross_validation.h"
#include "pipeline/drift_summary.h"
#include "pipeline/model_settings.h"
#include "pipeline/options_json.h"
#include "pipeline/report_data.h"
#include "pipeline/run_folder.h"
#include "pipeline/stage_cache.h"

namespace ofsfuse::pipeline {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Bumped when a stage's outputs change meaning, so that old stages.json keys never match.
constexpr int kStageSchema = 1;

std::string CsvSafe(std::string s) {
  for (char& c : s) {
    if (c == ',' || c == '\n' || c == '\r') c = ';';
  }
  return s;
}

std::string Fmt(double v) { return std::isfinite(v) ? io::csv::FormatDouble(v) : ""; }

void WriteMetricsCsv(const std::string& path, const json& estimators, const std::string& ref) {
  static const char* kCols[] = {"coverage",     "rmse_x_m",        "rmse_y_m",
                                "rmse_pos_m",   "rmse_yaw_deg",    "max_pos_m",
                                "max_yaw_deg",  "mean_nees",       "rpe_trans_per_m",
                                "rpe_rot_per_m", "rpe_rot_per_rad"};
  std::string text = "name,file,reference";
  for (const char* c : kCols) text += std::string(",") + c;
  text += "\n";
  for (const json& e : estimators) {
    text += e["name"].get<std::string>() + "," + e["file"].get<std::string>() + "," + ref;
    for (const char* c : kCols) {
      const json& v = e["metrics"][c];
      text += "," + (v.is_number() ? Fmt(v.get<double>()) : std::string());
    }
    text += "\n";
  }
  io::WriteFileAtomic(path, text);
}

// The comparison table as text, in the columns and units of `ofsfuse evaluate`.
std::string MetricsTable(const json& metrics) {
  auto cell = [](const json& v, double scale, int prec) {
    return v.is_number() ? fmt::format("{:>8.{}f}", v.get<double>() * scale, prec)
                         : fmt::format("{:>8}", "-");
  };
  std::string s = fmt::format("reference: {}\n", metrics["reference"].get<std::string>());
  s += fmt::format("{:<12} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}\n", "estimator",
                   "cov%", "rmse_x", "rmse_y", "rmse_p", "rmse_yw", "max_p", "max_yw",
                   metrics["reference"] == "truth" ? "nees" : "nis");
  s += fmt::format("{:<12} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}\n", "", "%", "mm",
                   "mm", "mm", "deg", "mm", "deg", "exp. 3");
  for (const json& e : metrics["estimators"]) {
    const json& m = e["metrics"];
    s += fmt::format("{:<12} {:>6.1f} {} {} {} {} {} {} {}\n", e["name"].get<std::string>(),
                     100.0 * m["coverage"].get<double>(), cell(m["rmse_x_m"], 1e3, 3),
                     cell(m["rmse_y_m"], 1e3, 3), cell(m["rmse_pos_m"], 1e3, 3),
                     cell(m["rmse_yaw_deg"], 1, 3), cell(m["max_pos_m"], 1e3, 3),
                     cell(m["max_yaw_deg"], 1, 3), cell(m["mean_nees"], 1, 2));
  }
  return s;
}

json ReadJsonFile(const std::string& path) {
  try {
    return json::parse(io::ReadFile(path));
  } catch (const json::exception& e) {
    throw InputError(path + ": not valid JSON: " + e.what());
  }
}

// ofs.csv with malformed data rows skipped (RunOptions::skip_bad_lines): each one named in
// *skipped ("FILE:LINE:COLUMN: what (line skipped)"). The header must parse, and a row must.
OfsLog ReadOfsCsvSkippingBadLines(const std::string& path, int num_sensors,
                                  std::vector<std::string>* skipped) {
  const std::string text = io::ReadFile(path);
  io::csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    io::csv::Fail(path, 1, 1, "expected a header line 't,dx0,dy0,...', the file is empty", "");
  }
  io::OfsCsvParser parser(path, num_sensors);
  parser.ParseHeader(line, line_no);
  OfsLog log;
  log.num_sensors = parser.num_sensors();
  log.has_squal = parser.has_squal();
  while (lines.Next(&line, &line_no)) {
    try {
      log.epochs.push_back(parser.ParseRow(line, line_no));
    } catch (const InputError& e) {  // the parser is unchanged: the next row goes on
      skipped->push_back(std::string(e.what()) + " (line skipped)");
    }
  }
  if (log.epochs.empty()) {
    io::csv::Fail(path, line_no + 1, 1, "expected at least one valid data row after the header",
                  "");
  }
  return log;
}

std::vector<std::string> SidecarWarnings(const std::string& output) {
  std::vector<std::string> w;
  const std::string p = output + ".json";
  std::error_code ec;
  if (!fs::is_regular_file(p, ec)) return w;
  const json j = ReadJsonFile(p);
  if (j.contains("summary") && j["summary"].contains("warnings")) {
    for (const json& s : j["summary"]["warnings"]) w.push_back(s.get<std::string>());
  }
  return w;
}

class Pipeline {
 public:
  Pipeline(const std::string& dir, const RunOptions& options)
      : options_(options),
        folder_(ScanRunFolder(dir)),
        out_(options.out_dir.empty() ? (fs::path(dir) / "out") : fs::path(options.out_dir)),
        log_(options.log) {}

  RunResult Run() {
    // Read and check every input before writing anything.
    Log(fmt::format("run folder {}: camera from {}{}{}\n", folder_.dir,
                    ToString(folder_.camera_source), folder_.truth.empty() ? "" : ", truth.csv",
                    folder_.smoother_yaml.empty() ? "" : ", smoother.yaml"));
    for (const std::string& n : folder_.notes) Log("note: " + n + "\n");
    CheckOutputPaths();
    rig_ = io::ReadRigYaml(folder_.rig);
    if (options_.skip_bad_lines) {
      ofs_ = ReadOfsCsvSkippingBadLines(folder_.ofs, static_cast<int>(rig_.sensors.size()),
                                        &skipped_lines_);
      for (const std::string& s : skipped_lines_) Log("warning: " + s + "\n");
    } else {
      ofs_ = io::ReadOfsCsv(folder_.ofs, static_cast<int>(rig_.sensors.size()));
    }
    if (!folder_.truth.empty()) truth_ = io::ReadTrajectoryCsv(folder_.truth);
    smoother_config_ = options_.smoother_config.empty() ? folder_.smoother_yaml
                                                        : options_.smoother_config;
    if (!smoother_config_.empty()) {
      graph::ApplySmootherYaml(io::ReadFile(smoother_config_), smoother_config_,
                               &smoother_options_);
    }
    if (!options_.bias_model.empty()) {
      smoother_options_.bias_model = ParseBiasModel(options_.bias_model);
    }
    smoother_options_.covariance = options_.covariance;
    // One model: the EKF takes the smoother's OFS model settings (smoother.yaml included).
    ekf_options_ = EkfWithSharedModel(smoother_options_, ekf_options_);
    ekf_options_.rts = true;
    graph::BatchSmoother check(smoother_options_);  // validates the options
    (void)check;
    std::vector<FrameRef> frames;
    std::vector<double> video_times;
    if (folder_.camera_source == CameraSource::kFrames) {
      frames = ReadFramesCsv(folder_.frames_csv);
      for (const FrameRef& f : frames) {
        std::error_code ec;
        if (!fs::is_regular_file(f.file, ec)) {
          throw InputError(f.file + ": missing (listed in " + folder_.frames_csv + ")");
        }
      }
    } else if (folder_.camera_source == CameraSource::kVideo && !folder_.video_times.empty()) {
      video_times = ReadVideoTimes(folder_.video_times);
    }
    if (folder_.camera_source != CameraSource::kCameraCsv) {
      frontend::ReadCameraYaml(folder_.camera_yaml);  // both are read again by detect
      frontend::ReadMarkersYaml(folder_.markers_yaml);
    }
    if (options_.report) {
      report_script_ = options_.report_script.empty() ? FindReportScript() : options_.report_script;
      if (report_script_.empty()) {
        throw std::runtime_error(
            "scripts/report.py not found (set OFSFUSE_REPORT_SCRIPT or --report-script, or "
            "--no-report)");
      }
    }

    std::error_code ec;
    fs::create_directories(out_, ec);
    if (ec) throw std::runtime_error(out_.string() + ": cannot create: " + ec.message());
    cache_.emplace(out_.string());
    result_.out_dir = out_.string();
    num_stages_ = (folder_.camera_source == CameraSource::kCameraCsv ? 0 : 1) + 5 +
                  (options_.report ? 1 : 0);

    camera_csv_ = folder_.camera_source == CameraSource::kCameraCsv ? folder_.camera_csv
                                                                    : Out("camera.csv");
    if (folder_.camera_source != CameraSource::kCameraCsv) StageDetect(frames, video_times);
    fixes_ = io::ReadCameraCsv(camera_csv_);
    if (fixes_.empty()) {
      // A header-only camera.csv is a valid file, but every estimator of the run needs a fix to
      // anchor the OFS track in G (and the per-fix residuals need one to compare with).
      throw InputError(camera_csv_ + ":2:1: expected at least one camera fix after the header " +
                       "(the run's estimators anchor the OFS track in G at a fix), got none");
    }
    StageSmooth();
    StageKf();
    StageEkf();
    StageEvaluate();
    StageDrift();
    CollectWarnings();
    if (options_.report) StageReport();
    result_.metrics_table = MetricsTable(ReadJsonFile(Out("metrics.json")));
    return result_;
  }

 private:
  std::string Out(const std::string& name) const { return (out_ / name).string(); }

  // No file of out/ may be a file of the run folder (--out DIR with a camera.csv in it, a
  // link): io/output_set.h. Each stage's files are written atomically, one by one.
  void CheckOutputPaths() const {
    std::vector<io::NamedPath> inputs;
    for (const std::string* p :
         {&folder_.rig, &folder_.ofs, &folder_.camera_csv, &folder_.frames_csv, &folder_.video,
          &folder_.video_times, &folder_.camera_yaml, &folder_.markers_yaml, &folder_.truth,
          &folder_.motions, &folder_.smoother_yaml, &options_.smoother_config}) {
      if (!p->empty()) inputs.push_back({"the run folder's", *p});
    }
    std::vector<io::NamedPath> outputs;
    if (folder_.camera_source != CameraSource::kCameraCsv) {  // the detect stage's files
      for (const char* name : {"camera.csv", "camera.csv.json", "detect_rejected.csv"}) {
        outputs.push_back({"--out (" + std::string(name) + ")", Out(name)});
      }
    }
    for (const char* name :
         {"cv_errors.csv", "bias_stats.csv", "bias_stats.json",
          "ekf.csv", "ekf.csv.json", "ekf.tum", "ekf_bias.csv", "ekf_fixes.csv", "kf.csv", "kf.csv.json", "kf.tum",
          "kf_ofs.csv", "kf_resets.csv", "metrics.csv", "metrics.json", "report_data.json",
          "smooth.csv", "smooth.csv.json", "smooth.tum", "smooth_bias.csv", "smooth_bias.csv.json",
          "smooth_fixes.csv", "stages.json"}) {
      outputs.push_back({"--out (" + std::string(name) + ")", Out(name)});
    }
    io::CheckOutputDirectory("run", "--out", out_.string());
    io::CheckOutputPaths("run", inputs, outputs);
    io::CheckOutputKinds("run", outputs);
  }
  void Log(const std::string& s) const {
    if (log_) *log_ << s << std::flush;
  }

  // Runs `body` unless the stage is up to date.
  void Stage(const std::string& name, json options, const std::vector<std::string>& inputs,
             const std::vector<std::string>& outputs, const std::function<void()>& body) {
    ++stage_index_;
    options["_schema"] = kStageSchema;
    options["_stage"] = name;
    const std::string key = StageCache::Key(options, inputs);
    StageStatus st;
    st.name = name;
    const std::string tag = fmt::format("[{}/{}] {}", stage_index_, num_stages_, name);
    if (!options_.force && cache_->UpToDate(name, key)) {
      Log(tag + ": inputs unchanged, skipped\n");
      result_.stages.push_back(st);
      return;
    }
    cache_->Invalidate(name);
    Log(tag + " ...\n");
    const auto t0 = std::chrono::steady_clock::now();
    body();
    st.ran = true;
    st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    cache_->Record(name, key, outputs);
    Log(fmt::format("{}: done in {:.2f} s\n", tag, st.seconds));
    result_.stages.push_back(st);
  }

  void StageDetect(const std::vector<FrameRef>& frames, const std::vector<double>& video_times) {
    std::vector<std::string> inputs = {folder_.camera_yaml, folder_.markers_yaml};
    if (folder_.camera_source == CameraSource::kFrames) {
      inputs.push_back(folder_.frames_csv);
      for (const FrameRef& f : frames) inputs.push_back(f.file);
    } else {
      inputs.push_back(folder_.video);
      if (!folder_.video_times.empty()) inputs.push_back(folder_.video_times);
    }
    const std::string rejected_csv = Out("detect_rejected.csv");
    Stage("detect", DetectOptionsJson(options_.detect), inputs, {camera_csv_, rejected_csv}, [&] {
      io::OutputSet stage_out("run");  // the stage's files renamed together
      const DetectResult r =
          folder_.camera_source == CameraSource::kFrames
              ? DetectFrames(frames, folder_.camera_yaml, folder_.markers_yaml, options_.detect,
                             log_)
              : DetectVideo(folder_.video, video_times, folder_.camera_yaml, folder_.markers_yaml,
                            options_.detect, log_);
      stage_out.Stage(camera_csv_, io::CameraCsvText(camera_csv_, r.fixes));
      std::string text = "t,file,reason\n";
      json warnings = json::array();
      for (const RejectedFrame& f : r.rejected) {
        text += Fmt(f.t) + "," + CsvSafe(fs::path(f.file).filename().string()) + "," +
                CsvSafe(f.reason) + "\n";
        warnings.push_back(fmt::format("detect: frame {} (t={:.3f} s) rejected: {}",
                                       fs::path(f.file).filename().string(), f.t, f.reason));
      }
      stage_out.Stage(rejected_csv, text);
      stage_out.Stage(io::SidecarPath(camera_csv_), io::SidecarJsonText(
                           {{"command", "run"}, {"stage", "detect"},
                            {"options", DetectOptionsJson(options_.detect)}},
                           {{"frames", r.frames},
                            {"fixes", r.fixes.size()},
                            {"rejected", r.rejected.size()},
                            {"mean_body_rms_px", r.mean_body_rms_px},
                            {"warnings", warnings}}));
      stage_out.Commit();
      Log(fmt::format("  detect: {} fixes from {} frames, {} rejected, mean body rms {:.3f} px\n",
                      r.fixes.size(), r.frames, r.rejected.size(), r.mean_body_rms_px));
    });
  }

  // Whitened residual of each fix against a smoothed trajectory at its time: the robust loss'
  // view of which fixes are outliers (|r| above camera_loss_scale sigmas; 3 without a loss).
  struct FixResidual {
    int index = 0;
    double t = 0.0;
    Eigen::Vector3d e = Eigen::Vector3d::Zero();
    double r_sigma = 0.0;
    bool outlier = false;
  };
  std::vector<FixResidual> FixResiduals(const Trajectory& smoothed,
                                        const graph::BatchSmootherOptions& o) const {
    const double thr = o.camera_loss == graph::LossType::kNone ? 3.0 : o.camera_loss_scale;
    const Trajectory ref = FixesAsTrajectory(fixes_, rig_);
    const eval::AlignedErrors a = eval::Align(ref, smoothed);
    std::vector<FixResidual> out;
    for (size_t i = 0; i < a.t.size(); ++i) {
      FixResidual f;
      f.index = a.truth_index[i];
      f.t = a.t[i];
      f.e = a.error[i];
      f.r_sigma = std::sqrt(f.e.dot(ref.points[f.index].cov.llt().solve(f.e)));
      f.outlier = f.r_sigma > thr;
      out.push_back(f);
    }
    return out;
  }

  std::vector<std::string> EstimatorInputs() const {
    std::vector<std::string> in = {folder_.rig, folder_.ofs, camera_csv_};
    if (!smoother_config_.empty()) in.push_back(smoother_config_);
    return in;
  }

  void StageSmooth() {
    const std::string traj = Out("smooth.csv"), tum = Out("smooth.tum"),
                      bias = Out("smooth_bias.csv"), per_fix = Out("smooth_fixes.csv");
    Stage("smooth", SmootherOptionsJson(smoother_options_), EstimatorInputs(),
          {traj, tum, bias, per_fix}, [&] {
            io::OutputSet stage_out("run");  // the stage's files renamed together
            graph::BatchSmootherOptions o = smoother_options_;
            const graph::BatchSmoother smoother(o);
            const graph::BatchSmootherResult r = smoother.Solve(rig_, ofs_, fixes_);
            if (!r.solver.usable) {
              throw std::runtime_error("smoother: Ceres returned no usable solution: " +
                                       r.solver.termination);
            }
            json warnings = json::array();
            for (const std::string& w : r.warnings) warnings.push_back("smooth: " + w);
            const std::vector<FixResidual> res = FixResiduals(r.trajectory, o);
            // nis: the squared whitened residual (chi2(3) for a consistent fit); gated: left
            // out by camera_gate_sigma (graph/batch_steps.h), its residual that of a fix unused.
            std::vector<char> gated(fixes_.size(), 0);
            for (int i : r.camera_gated_fixes) {
              if (i >= 0 && i < static_cast<int>(gated.size())) gated[i] = 1;
            }
            json gated_fixes = json::array();
            std::string text = "t,ex,ey,eyaw,r_sigma,outlier,nis,gated\n";
            for (const FixResidual& f : res) {
              const bool g = gated[f.index] != 0;
              text += Fmt(f.t) + "," + Fmt(f.e.x()) + "," + Fmt(f.e.y()) + "," + Fmt(f.e.z()) +
                      "," + Fmt(f.r_sigma) + "," + (f.outlier ? "1" : "0") + "," +
                      Fmt(f.r_sigma * f.r_sigma) + "," + (g ? "1" : "0") + "\n";
              if (g) {
                gated_fixes.push_back({{"index", f.index}, {"t", f.t},
                                       {"nis", f.r_sigma * f.r_sigma}});
              }
              if (f.outlier) {
                warnings.push_back(fmt::format(
                    "smooth: camera fix at t={:.3f} s is an outlier: {:.1f} sigma from the "
                    "smoothed pose ({:.1f} mm, {:.2f} deg)",
                    f.t, f.r_sigma, 1e3 * f.e.head<2>().norm(), f.e.z() * 180.0 / kPi));
              }
            }
            stage_out.Stage(per_fix, text);
            stage_out.Stage(traj, io::TrajectoryCsvText(traj, r.trajectory));
            stage_out.Stage(tum, io::TumText(r.trajectory));
            stage_out.Stage(bias, io::BiasCsvText(bias, r.bias));
            const json config = {{"command", "run"},
                                 {"stage", "smooth"},
                                 {"estimator", "batch_smoother"},
                                 {"camera", camera_csv_},
                                 {"config_file", smoother_config_},
                                 {"options", SmootherOptionsJson(o)}};
            json summary = SmootherSummaryJson(r);
            summary["warnings"] = warnings;
            summary["gated_fixes"] = gated_fixes;
            stage_out.Stage(io::SidecarPath(traj), io::SidecarJsonText(config, summary));
            stage_out.Stage(io::SidecarPath(bias), io::SidecarJsonText(config, summary));
            stage_out.Commit();
            Log(fmt::format("  smooth: {} epochs, {} fixes used ({} rejected, {} outliers), {} "
                            "iterations, solve {:.2f} s, covariance {:.2f} s\n",
                            r.epochs, r.fixes_used, r.fixes_rejected, r.camera_outliers,
                            r.solver.iterations, r.solver.solve_time_s,
                            r.solver.covariance_time_s));
          });
  }

  void StageKf() {
    const std::string traj = Out("kf.csv"), tum = Out("kf.tum"), track = Out("kf_ofs.csv"),
                      resets = Out("kf_resets.csv");
    Stage("kf", KfOptionsJson(kf_options_), {folder_.rig, folder_.ofs, camera_csv_},
          {traj, tum, track, resets}, [&] {
            io::OutputSet stage_out("run");  // the stage's files renamed together
            const baseline::ThesisKfResult r =
                baseline::RunThesisKfDetailed(rig_, ofs_, fixes_, kf_options_);
            stage_out.Stage(traj, io::TrajectoryCsvText(traj, r.trajectory));
            stage_out.Stage(tum, io::TumText(r.trajectory));
            stage_out.Stage(track, io::TrajectoryCsvText(track, r.ofs_track));
            std::string text = "t,bias_x,bias_y,bias_yaw\n";
            for (const baseline::BiasReset& b : r.resets) {
              text += Fmt(b.t) + "," + Fmt(b.bias.x()) + "," + Fmt(b.bias.y()) + "," +
                      Fmt(b.bias.z()) + "\n";
            }
            stage_out.Stage(resets, text);
            const ResetStats s = SummarizeResets(r.resets);
            json warnings = json::array();
            if (r.fixes_ignored > 0) {
              warnings.push_back(fmt::format(
                  "kf: {} camera fixes outside the OFS log ignored", r.fixes_ignored));
            }
            stage_out.Stage(io::SidecarPath(traj), io::SidecarJsonText(
                {{"command", "run"}, {"stage", "kf"}, {"estimator", "thesis_kf"},
                 {"options", KfOptionsJson(kf_options_)}, {"model", kThesisKfModel}},
                {{"epochs_out", r.trajectory.points.size()},
                 {"fixes_ignored", r.fixes_ignored},
                 {"resets",
                  {{"count", s.resets},
                   {"mean_xy_m", s.mean_xy_m},
                   {"max_xy_m", s.max_xy_m},
                   {"mean_yaw_rad", s.mean_yaw_rad},
                   {"max_yaw_rad", s.max_yaw_rad},
                   {"mean_rate_xy_m_per_s", JsonNumber(s.mean_rate_xy_m_per_s)},
                   {"mean_rate_yaw_rad_per_s", JsonNumber(s.mean_rate_yaw_rad_per_s)}}},
                 {"warnings", warnings}}));
            stage_out.Commit();
            Log(fmt::format("  kf: {} resets, mean reset {:.1f} mm / {:.2f} deg, max {:.1f} mm / "
                            "{:.2f} deg\n",
                            s.resets, 1e3 * s.mean_xy_m, s.mean_yaw_rad * 180.0 / kPi,
                            1e3 * s.max_xy_m, s.max_yaw_rad * 180.0 / kPi));
          });
  }

  void StageEkf() {
    const std::string traj = Out("ekf.csv"), tum = Out("ekf.tum"), bias = Out("ekf_bias.csv"),
                      per_fix = Out("ekf_fixes.csv");
    Stage("ekf", EkfOptionsJson(ekf_options_), {folder_.rig, folder_.ofs, camera_csv_},
          {traj, tum, bias, per_fix}, [&] {
            io::OutputSet stage_out("run");  // the stage's files renamed together
            const baseline::EkfResult r = baseline::RunEkf(rig_, ofs_, fixes_, ekf_options_);
            const baseline::EkfSummary& s = r.summary;
            stage_out.Stage(traj, io::TrajectoryCsvText(traj, r.best()));
            stage_out.Stage(tum, io::TumText(r.best()));
            const std::vector<BiasSample>& b =
                r.bias_smoothed.empty() ? r.bias_filtered : r.bias_smoothed;
            stage_out.Stage(bias, io::BiasCsvText(bias, b));
            // Per fix: the innovation's NIS before the update (chi2(3)) and what the filter did.
            std::string text = "t,nis,use\n";
            json gated_fixes = json::array();
            for (const baseline::EkfFixRecord& f : r.fixes) {
              using U = baseline::EkfFixRecord::Use;
              const char* use = f.use == U::kInit     ? "init"
                                : f.use == U::kUsed   ? "used"
                                : f.use == U::kGated  ? "gated"
                                                      : "reinit";
              text += Fmt(f.t) + "," + Fmt(f.nis) + "," + use + "\n";
              if (f.use == U::kGated || f.use == U::kReinit) {
                gated_fixes.push_back({{"t", f.t}, {"nis", f.nis}, {"reinit", f.use == U::kReinit}});
              }
            }
            stage_out.Stage(per_fix, text);
            json warnings = json::array();
            if (s.fixes_gated > 0) {
              warnings.push_back(fmt::format("ekf: {} camera fixes gated (chi2 > {})",
                                             s.fixes_gated, ekf_options_.gate_chi2));
            }
            if (s.reinitialisations > 0) {
              warnings.push_back(fmt::format("ekf: re-initialised {} times after gated fixes",
                                             s.reinitialisations));
            }
            stage_out.Stage(io::SidecarPath(traj), io::SidecarJsonText(
                                 {{"command", "run"}, {"stage", "ekf"}, {"estimator", "ekf+rts"},
                                  {"options", EkfOptionsJson(ekf_options_)},
                                  {"model_differences", ModelDifferences(CompareModels(
                                       smoother_options_, ekf_options_, kf_options_))}},
                                 {{"epochs_out", s.epochs_out},
                                  {"fixes_used", s.fixes_used},
                                  {"fixes_gated", s.fixes_gated},
                                  {"gated_fixes", gated_fixes},
                                  {"reinitialisations", s.reinitialisations},
                                  {"mean_fix_nis", s.mean_fix_nis},
                                  {"warnings", warnings}}));
            stage_out.Commit();
            Log(fmt::format("  ekf: {} fixes used, {} gated, mean fix NIS {:.2f}\n", s.fixes_used,
                            s.fixes_gated, s.mean_fix_nis));
          });
  }

  struct EstimatorDef {
    std::string name, label, file;
    FixEstimator run;
  };

  std::vector<EstimatorDef> Estimators() const {
    std::vector<EstimatorDef> e;
    e.push_back({"smoother", "batch smoother", "smooth.csv",
                 [this](const std::vector<CameraFix>& f) {
                   return graph::BatchSmoother(smoother_options_).Solve(rig_, ofs_, f).trajectory;
                 }});
    e.push_back({"thesis_kf", "thesis KF + reset", "kf.csv", [this](const std::vector<CameraFix>& f) {
                   return baseline::RunThesisKf(rig_, ofs_, f, kf_options_);
                 }});
    e.push_back({"ekf_rts", "EKF + RTS", "ekf.csv", [this](const std::vector<CameraFix>& f) {
                   return baseline::RunEkf(rig_, ofs_, f, ekf_options_).best();
                 }});
    return e;
  }

  void StageEvaluate() {
    const std::string metrics = Out("metrics.json"), metrics_csv = Out("metrics.csv"),
                      cv_csv = Out("cv_errors.csv");
    const bool with_truth = !folder_.truth.empty();
    const int n = static_cast<int>(fixes_.size());
    int folds = options_.cv_folds;
    if (folds <= 0) folds = n <= options_.loo_max_fixes ? n : 10;
    if (folds >= n) folds = n;
    json opts = {{"truth", with_truth}};
    std::vector<std::string> inputs = {Out("smooth.csv"), Out("kf.csv"), Out("ekf.csv")};
    std::vector<std::string> outputs = {metrics, metrics_csv};
    if (with_truth) {
      inputs.push_back(folder_.truth);
    } else {
      opts["folds"] = folds;
      opts["smoother"] = SmootherOptionsJson(smoother_options_);
      opts["ekf"] = EkfOptionsJson(ekf_options_);
      opts["kf"] = KfOptionsJson(kf_options_);
      for (const std::string& s : EstimatorInputs()) inputs.push_back(s);
      outputs.push_back(cv_csv);
    }
    Stage("evaluate", opts, inputs, outputs, [&] {
      json estimators = json::array();
      std::string reference;
      int excluded = 0;
      if (with_truth) {
        reference = "truth";
        for (const EstimatorDef& e : Estimators()) {
          const eval::Metrics m = eval::Evaluate(truth_, io::ReadTrajectoryCsv(Out(e.file)));
          estimators.push_back(
              {{"name", e.name}, {"label", e.label}, {"file", e.file}, {"metrics", MetricsJson(m)}});
        }
      } else {
        reference = folds == n ? "camera fixes, leave-one-out"
                               : fmt::format("camera fixes, {}-fold", folds);
        // Fixes the smoother (with all fixes) flags as outliers are held out like the others
        // but kept out of the metrics.
        std::vector<bool> evaluate(fixes_.size(), true);
        for (const FixResidual& f :
             FixResiduals(io::ReadTrajectoryCsv(Out("smooth.csv")), smoother_options_)) {
          if (f.outlier) evaluate[f.index] = false;
        }
        excluded = static_cast<int>(std::count(evaluate.begin(), evaluate.end(), false));
        std::string text = "estimator,t,ex,ey,eyaw,nis,used\n";
        for (const EstimatorDef& e : Estimators()) {
          Log(fmt::format("  evaluate: {} over {} folds\n", e.name, folds));
          const CrossValidationResult cv =
              CrossValidate(rig_, fixes_, folds, e.run, eval::EvalOptions(), &evaluate);
          std::vector<std::pair<double, std::string>> lines;
          for (const auto* al : {&cv.aligned, &cv.excluded}) {
            for (size_t i = 0; i < al->t.size(); ++i) {
              const Eigen::Vector3d& d = al->error[i];
              lines.emplace_back(al->t[i], e.name + "," + Fmt(al->t[i]) + "," + Fmt(d.x()) + "," +
                                               Fmt(d.y()) + "," + Fmt(d.z()) + "," +
                                               Fmt(al->nees[i]) + "," +
                                               (al == &cv.aligned ? "1" : "0") + "\n");
            }
          }
          std::sort(lines.begin(), lines.end());
          for (const auto& l : lines) text += l.second;
          json m = MetricsJson(cv.metrics);
          m["failed_folds"] = cv.failed_folds;
          estimators.push_back(
              {{"name", e.name}, {"label", e.label}, {"file", e.file}, {"metrics", m}});
        }
        io::WriteFileAtomic(cv_csv, text);
      }
      const json j = {{"reference", reference},
                      {"truth", with_truth ? json(folder_.truth) : json()},
                      {"folds", with_truth ? json() : json(folds)},
                      {"excluded_outlier_fixes", excluded},
                      {"estimators", estimators}};
      io::WriteFileAtomic(metrics, j.dump(2) + "\n");
      WriteMetricsCsv(metrics_csv, estimators, reference);
    });
  }

  void StageDrift() {
    // Bias statistics and OFS log health (not `ofsfuse drift`, the drift research tool).
    const std::string drift_csv = Out("bias_stats.csv"), drift_json = Out("bias_stats.json");
    Stage("bias_stats", {{"dropout_min_s", options_.dropout_min_s}},
          {folder_.rig, folder_.ofs, Out("smooth_bias.csv"), Out("kf.csv"), Out("kf.csv.json"),
           Out("ekf_bias.csv")},
          {drift_csv, drift_json}, [&] {
            const std::vector<BiasFieldStats> stats =
                BiasStats(io::ReadBiasCsv(Out("smooth_bias.csv")), rig_);
            const std::vector<BiasFieldStats> ekf_stats =
                BiasStats(io::ReadBiasCsv(Out("ekf_bias.csv")), rig_);
            std::string text = "estimator,sensor,name,field,nodes,mean,sd,min,max,first,last,"
                               "mean_posterior_sd\n";
            json bias = json::array();
            for (const auto& [est, list] : {std::pair{"smoother", &stats},
                                            std::pair{"ekf_rts", &ekf_stats}}) {
              for (const BiasFieldStats& s : *list) {
                text += fmt::format("{},{},{},{},{},{},{},{},{},{},{},{}\n", est, s.sensor,
                                    CsvSafe(s.sensor_name), s.field, s.nodes, Fmt(s.mean),
                                    Fmt(s.sd), Fmt(s.min), Fmt(s.max), Fmt(s.first), Fmt(s.last),
                                    Fmt(s.mean_posterior_sd));
                bias.push_back({{"estimator", est},
                                {"sensor", s.sensor},
                                {"name", s.sensor_name},
                                {"field", s.field},
                                {"nodes", s.nodes},
                                {"mean", s.mean},
                                {"sd", s.sd},
                                {"min", s.min},
                                {"max", s.max},
                                {"first", s.first},
                                {"last", s.last},
                                {"mean_posterior_sd", JsonNumber(s.mean_posterior_sd)}});
              }
            }
            io::WriteFileAtomic(drift_csv, text);
            const OfsHealth h = CheckOfsLog(ofs_, options_.dropout_min_s);
            json warnings = json::array();
            for (const Dropout& d : h.dropouts) {
              warnings.push_back(fmt::format(
                  "ofs: sensor {} ({}) gave no reading from t={:.3f} to {:.3f} s ({} epochs)",
                  d.sensor, rig_.sensors[d.sensor].name, d.t_start, d.t_end, d.epochs));
            }
            json sensors = json::array();
            for (int i = 0; i < static_cast<int>(rig_.sensors.size()); ++i) {
              if (h.saturated[i] > 0) {
                warnings.push_back(fmt::format(
                    "ofs: sensor {} ({}) has {} saturated readings (-128 or +127)", i,
                    rig_.sensors[i].name, h.saturated[i]));
              }
              sensors.push_back({{"sensor", i},
                                 {"name", rig_.sensors[i].name},
                                 {"missing", h.missing[i]},
                                 {"saturated", h.saturated[i]}});
            }
            const json kf = ReadJsonFile(Out("kf.csv.json"));
            const json j = {{"bias", bias},
                            {"kf_resets", kf["summary"].value("resets", json())},
                            {"ofs", {{"epochs", h.epochs}, {"sensors", sensors}}},
                            {"warnings", warnings}};
            io::WriteFileAtomic(drift_json, j.dump(2) + "\n");
            for (const BiasFieldStats& s : stats) {
              const bool scale = !s.field.empty() && s.field[0] == 's';
              const double k = scale ? 100.0 : 1.0;
              const char* unit = scale ? " %" : " counts/s";
              Log(fmt::format("  bias_stats: {} {}: mean {:.3g}{}, sd {:.3g}{}, range [{:.3g}, "
                              "{:.3g}]{}\n",
                              s.sensor_name, s.field, k * s.mean, unit, k * s.sd, unit,
                              k * s.min, k * s.max, unit));
            }
          });
  }

  void CollectWarnings() {
    for (const std::string& n : folder_.notes) result_.warnings.push_back("run folder: " + n);
    for (const std::string& s : skipped_lines_) result_.warnings.push_back("ofs: " + s);
    std::vector<std::string> sources = {Out("smooth.csv"), Out("kf.csv"), Out("ekf.csv")};
    if (folder_.camera_source != CameraSource::kCameraCsv) sources.insert(sources.begin(), camera_csv_);
    for (const std::string& s : sources) {
      for (const std::string& w : SidecarWarnings(s)) result_.warnings.push_back(w);
    }
    const json drift = ReadJsonFile(Out("bias_stats.json"));
    for (const json& w : drift["warnings"]) result_.warnings.push_back(w.get<std::string>());
  }

  // Every fix an estimator gated, from the stage sidecars (a skipped stage's too):
  // [{"estimator", "t", "nis"}, ...] in time order per estimator.
  json GatedFixes() const {
    json out = json::array();
    for (const auto& [name, file] : {std::pair{"smoother", "smooth.csv"},
                                     std::pair{"ekf_rts", "ekf.csv"}}) {
      const json j = ReadJsonFile(io::SidecarPath(Out(file)));
      if (!j.contains("summary") || !j["summary"].contains("gated_fixes")) continue;
      for (const json& g : j["summary"]["gated_fixes"]) {
        out.push_back({{"estimator", name}, {"t", g["t"]}, {"nis", g["nis"]}});
      }
    }
    return out;
  }

  void StageReport() {
    const std::string html = Out("report.html"), data = Out("report_data.json");
    const fs::path figures = out_ / "figures";
    const bool with_truth = !folder_.truth.empty();
    std::vector<std::string> inputs = {report_script_, camera_csv_,       Out("smooth.csv"),
                                       Out("smooth_bias.csv"), Out("smooth_fixes.csv"),
                                       Out("kf.csv"),     Out("kf_ofs.csv"), Out("kf_resets.csv"),
                                       Out("ekf.csv"),    Out("ekf_bias.csv"), Out("metrics.json"),
                                       Out("bias_stats.json"), Out("ekf_fixes.csv"),
                                       Out("smooth.csv.json"), Out("ekf.csv.json")};
    if (with_truth) inputs.push_back(folder_.truth);
    else inputs.push_back(Out("cv_errors.csv"));
    json warnings = result_.warnings;
    const std::vector<std::string> figs = {"xy.png",   "pose.png", "errors.png", "nees.png",
                                           "fixes.png", "bias.png", "ofs_drift.png"};
    std::vector<std::string> outputs = {html, data};
    for (const std::string& f : figs) outputs.push_back((figures / f).string());
    Stage("report", {{"python", options_.python}, {"warnings", warnings}}, inputs, outputs, [&] {
      auto abs = [](const std::string& p) { return fs::absolute(p).string(); };
      json stages = json::array();
      for (const StageStatus& s : result_.stages) {
        stages.push_back({{"name", s.name}, {"ran", s.ran}, {"seconds", s.seconds}});
      }
      json d = {
          {"title", fs::path(fs::absolute(folder_.dir)).lexically_normal().filename().string()},
          {"run_dir", abs(folder_.dir)},
          {"camera_source", ToString(folder_.camera_source)},
          {"camera", abs(camera_csv_)},
          {"truth", with_truth ? json(abs(folder_.truth)) : json()},
          {"cv_errors", with_truth ? json() : json(abs(Out("cv_errors.csv")))},
          {"estimators",
           {{{"name", "smoother"}, {"label", "batch smoother"},
             {"traj", abs(Out("smooth.csv"))}, {"bias", abs(Out("smooth_bias.csv"))}},
            {{"name", "thesis_kf"}, {"label", "thesis KF + reset"}, {"traj", abs(Out("kf.csv"))}},
            {{"name", "ekf_rts"}, {"label", "EKF + RTS"}, {"traj", abs(Out("ekf.csv"))},
             {"bias", abs(Out("ekf_bias.csv"))}}}},
          {"kf_ofs_track", abs(Out("kf_ofs.csv"))},
          {"kf_resets", abs(Out("kf_resets.csv"))},
          {"smooth_fixes", abs(Out("smooth_fixes.csv"))},
          {"ekf_fixes", abs(Out("ekf_fixes.csv"))},
          {"gated_fixes", GatedFixes()},
          {"gates",
           {{"smoother_nis", smoother_options_.camera_gate_sigma > 0
                                 ? json(smoother_options_.camera_gate_sigma *
                                        smoother_options_.camera_gate_sigma)
                                 : json()},
            {"smoother_outlier_nis",
             smoother_options_.camera_loss == graph::LossType::kNone
                 ? 9.0
                 : smoother_options_.camera_loss_scale * smoother_options_.camera_loss_scale},
            {"ekf_rts_nis", ekf_options_.gate_chi2 > 0 ? json(ekf_options_.gate_chi2) : json()}}},
          {"chi2", ChiSquareBoundsJson()},
          {"provenance",
           ProvenanceJson(options_.command_line, smoother_options_, ekf_options_, kf_options_)},
          {"metrics", ReadJsonFile(Out("metrics.json"))},
          {"drift", ReadJsonFile(Out("bias_stats.json"))},
          {"sensors", json::array()},
          {"warnings", warnings},
          {"stages", stages},
          {"figures_dir", abs(figures.string())}};
      for (const OfsSensor& s : rig_.sensors) d["sensors"].push_back(s.name);
      io::WriteFileAtomic(data, d.dump(2) + "\n");
      std::error_code ec;
      fs::create_directories(figures, ec);
      const int rc = RunPythonScript(options_.python, report_script_, {"--data", data, "--out", html});
      if (rc != 0) {
        throw std::runtime_error(fmt::format(
            "report: '{} {} --data {} --out {}' failed (status {}); the CSV outputs in {} are "
            "complete", options_.python, report_script_, data, html, rc,
            out_.string()));
      }
    });
    result_.report_html = html;
  }

  RunOptions options_;
  RunFolder folder_;
  fs::path out_;
  std::ostream* log_;
  std::optional<StageCache> cache_;
  RunResult result_;
  int stage_index_ = 0, num_stages_ = 0;
  Rig rig_;
  OfsLog ofs_;
  Trajectory truth_;
  std::vector<CameraFix> fixes_;
  std::vector<std::string> skipped_lines_;  // skip_bad_lines: the malformed ofs.csv rows
  std::string camera_csv_, smoother_config_, report_script_;
  graph::BatchSmootherOptions smoother_options_;
  baseline::ThesisKfOptions kf_options_;
  baseline::EkfOptions ekf_options_;
};

}  // namespace

RunResult RunPipeline(const std::string& dir, const RunOptions& options) {
  Pipeline p(dir, options);
  return p.Run();
}

std::string FindScript(const std::string& name, const char* env_var) {
  std::vector<fs::path> candidates;
  if (const char* env = env_var != nullptr ? std::getenv(env_var) : nullptr) {
    candidates.emplace_back(env);
  }
#ifdef OFSFUSE_SOURCE_DIR
  candidates.push_back(fs::path(OFSFUSE_SOURCE_DIR) / "scripts" / name);
#endif
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    candidates.push_back(exe.parent_path().parent_path() / "scripts" / name);
    candidates.push_back(exe.parent_path().parent_path().parent_path() / "scripts" / name);
  }
  candidates.push_back(fs::path("scripts") / name);
  for (const fs::path& c : candidates) {
    if (fs::is_regular_file(c, ec)) return fs::absolute(c).lexically_normal().string();
  }
  return "";
}

std::string FindReportScript() { return FindScript("report.py", "OFSFUSE_REPORT_SCRIPT"); }

int RunPythonScript(const std::string& python, const std::string& script,
                    const std::vector<std::string>& args) {
  auto quote = [](const std::string& a) {
    std::string q = "'";
    for (char c : a) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
    return q + "'";
  };
  std::string cmd = quote(python) + " " + quote(script);
  for (const std::string& a : args) cmd += " " + quote(a);
  return std::system((cmd + " >&2").c_str());
}

}  // namespace ofsfuse::pipeline
