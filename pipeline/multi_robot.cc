#include "pipeline/multi_robot.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fmt/core.h>
#include <map>
#include <stdexcept>
#include <utility>

#include "baseline/ekf.h"
#include "baseline/thesis_kf.h"
#include "core/error.h"
#include "graph/graph_builder.h"
#include "io/files.h"
#include "io/robots.h"
#include "pipeline/model_settings.h"
#include "pipeline/run.h"

namespace ofsfuse::pipeline {
namespace fs = std::filesystem;

namespace {

std::string Join(const std::string& dir, const std::string& name) {
  return (fs::path(dir) / name).string();
}

// Robot names of the rig_<robot>.yaml files in dir, sorted.
std::vector<std::string> RigNames(const std::string& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    const std::string f = e.path().filename().string();
    if (f.size() > 9 && f.rfind("rig_", 0) == 0 && f.substr(f.size() - 5) == ".yaml") {
      names.push_back(f.substr(4, f.size() - 9));
    }
  }
  std::sort(names.begin(), names.end());
  return names;
}

bool Exists(const std::string& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

// Index of the point of traj at t (within 1e-9 s), -1 when none.
int PointAt(const Trajectory& traj, double t) {
  const auto it = std::lower_bound(traj.points.begin(), traj.points.end(), t - 1e-9,
                                   [](const TrajectoryPoint& p, double v) { return p.t < v; });
  if (it == traj.points.end() || std::abs(it->t - t) > 1e-9) return -1;
  return static_cast<int>(it - traj.points.begin());
}

struct Errors {
  double sum_xy2 = 0.0, sum_yaw2 = 0.0, sum_nees = 0.0;
  int n = 0, n_nees = 0;
  void Add(const SE2d& est, const SE2d& truth, const Cov3* cov) {
    const Eigen::Vector3d e(est.x() - truth.x(), est.y() - truth.y(),
                            WrapAngle(est.yaw() - truth.yaw()));
    sum_xy2 += e.head<2>().squaredNorm();
    sum_yaw2 += e(2) * e(2);
    ++n;
    if (cov != nullptr) {
      Eigen::LDLT<Cov3> ldlt(*cov);
      if (ldlt.info() == Eigen::Success) {
        sum_nees += e.dot(ldlt.solve(e));
        ++n_nees;
      }
    }
  }
  double rmse_xy_mm() const { return n ? 1e3 * std::sqrt(sum_xy2 / n) : 0.0; }
  double rmse_yaw_deg() const { return n ? std::sqrt(sum_yaw2 / n) * 180.0 / kPi : 0.0; }
  double nees() const { return n_nees ? sum_nees / n_nees : 0.0; }
};

nlohmann::json Metrics(const MultiRobotRun& run, const std::vector<Trajectory>& truth) {
  const int n = static_cast<int>(truth.size());
  const std::vector<std::string>& names = run.folder.names;
  nlohmann::json pairs = nlohmann::json::array(), robots = nlohmann::json::array();
  // Joint relative rows by (from, to): from < to.
  std::map<std::pair<int, int>, Errors> joint_rel;
  for (const graph::RelativePose& r : run.joint.relative) {
    if (r.from >= r.to) continue;
    const int ia = PointAt(truth[r.from], r.t), ib = PointAt(truth[r.to], r.t);
    if (ia < 0 || ib < 0) continue;
    const SE2d rel_true = truth[r.from].points[ia].T_GB.Between(truth[r.to].points[ib].T_GB);
    joint_rel[{r.from, r.to}].Add(r.T, rel_true, run.joint.relative_has_cov ? &r.cov : nullptr);
  }
  // b in a's frame from two per-robot estimates, against the truth.
  auto difference = [&truth](int a, int b, const Trajectory& ea, const Trajectory& eb) {
    Errors e;
    for (const TrajectoryPoint& p : ea.points) {
      const int kb = PointAt(eb, p.t), ta = PointAt(truth[a], p.t), tb = PointAt(truth[b], p.t);
      if (kb < 0 || ta < 0 || tb < 0) continue;
      e.Add(p.T_GB.Between(eb.points[kb].T_GB),
            truth[a].points[ta].T_GB.Between(truth[b].points[tb].T_GB), nullptr);
    }
    return e;
  };
  // Errors of each robot's own estimate (traj) against its truth; nees: also its NEES.
  auto absolute = [&truth](int r, const Trajectory& traj, bool nees) {
    Errors e;
    for (const TrajectoryPoint& p : traj.points) {
      const int k = PointAt(truth[r], p.t);
      if (k >= 0) e.Add(p.T_GB, truth[r].points[k].T_GB, nees ? &p.cov : nullptr);
    }
    return e;
  };
  const bool baselines = run.kf.size() == static_cast<size_t>(n) &&
                         std::none_of(run.kf.begin(), run.kf.end(),
                                      [](const Trajectory& t) { return t.points.empty(); });
  for (int a = 0; a < n; ++a) {
    for (int b = a + 1; b < n; ++b) {
      const Errors ind =
          difference(a, b, run.independent[a].trajectory, run.independent[b].trajectory);
      const Errors& j = joint_rel[{a, b}];
      nlohmann::json pj = {{"from", names[a]},
                           {"to", names[b]},
                           {"epochs", j.n},
                           {"relative_rmse_xy_mm", j.rmse_xy_mm()},
                           {"independent_relative_rmse_xy_mm", ind.rmse_xy_mm()},
                           {"relative_rmse_yaw_deg", j.rmse_yaw_deg()},
                           {"independent_relative_rmse_yaw_deg", ind.rmse_yaw_deg()},
                           {"ratio_xy", ind.rmse_xy_mm() > 0 ? j.rmse_xy_mm() / ind.rmse_xy_mm()
                                                             : 0.0}};
      if (run.joint.relative_has_cov) pj["relative_nees"] = j.nees();
      if (baselines) {
        pj["kf_relative_rmse_xy_mm"] = difference(a, b, run.kf[a], run.kf[b]).rmse_xy_mm();
        pj["ekf_rts_relative_rmse_xy_mm"] = difference(a, b, run.ekf[a], run.ekf[b]).rmse_xy_mm();
      }
      pairs.push_back(pj);
    }
  }
  for (int r = 0; r < n; ++r) {
    const Trajectory& tj = run.joint.trajectories[r];
    const Errors joint = absolute(r, tj, tj.has_cov);
    const Errors ind = absolute(r, run.independent[r].trajectory, false);
    nlohmann::json rj = {{"robot", names[r]},
                         {"absolute_rmse_xy_mm", joint.rmse_xy_mm()},
                         {"independent_absolute_rmse_xy_mm", ind.rmse_xy_mm()},
                         {"absolute_rmse_yaw_deg", joint.rmse_yaw_deg()},
                         {"independent_absolute_rmse_yaw_deg", ind.rmse_yaw_deg()}};
    if (tj.has_cov) rj["absolute_nees"] = joint.nees();
    if (baselines) {
      const Errors kf = absolute(r, run.kf[r], false), ekf = absolute(r, run.ekf[r], false);
      rj["kf_absolute_rmse_xy_mm"] = kf.rmse_xy_mm();
      rj["kf_absolute_rmse_yaw_deg"] = kf.rmse_yaw_deg();
      rj["ekf_rts_absolute_rmse_xy_mm"] = ekf.rmse_xy_mm();
      rj["ekf_rts_absolute_rmse_yaw_deg"] = ekf.rmse_yaw_deg();
    }
    robots.push_back(rj);
  }
  return {{"pairs", pairs}, {"robots", robots}};
}

}  // namespace

bool IsMultiRobotFolder(const std::string& dir) { return !RigNames(dir).empty(); }

MultiRobotFolder ScanMultiRobotFolder(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw InputError(dir + ": not a directory");
  MultiRobotFolder f;
  f.dir = dir;
  f.names = RigNames(dir);
  if (f.names.empty()) {
    throw InputError(dir + ": no rig_<robot>.yaml: not a multi-robot folder (one robot: `ofsfuse "
                           "run DIR`, or smooth --rig --ofs --camera; docs/run_folder.md)");
  }
  if (Exists(Join(dir, "rig.yaml"))) {
    throw InputError(Join(dir, "rig.yaml") +
                     ": a one-robot rig beside rig_<robot>.yaml files; a run folder is one or "
                     "the other (docs/run_folder.md)");
  }
  if (f.names.size() < 2) {
    throw InputError(dir + ": one rig_<robot>.yaml only; a multi-robot folder needs two or more "
                           "(one robot: rig.yaml, ofs.csv)");
  }
  for (const std::string& n : f.names) {
    if (!io::IsValidRobotName(n)) {
      throw InputError(Join(dir, "rig_" + n + ".yaml") +
                       ": robot name '" + n + "' not 1-32 characters of A-Z a-z 0-9 _ -");
    }
    f.rig.push_back(Join(dir, "rig_" + n + ".yaml"));
    f.ofs.push_back(Join(dir, "ofs_" + n + ".csv"));
    if (!Exists(f.ofs.back())) {
      throw InputError(f.ofs.back() + ": missing (rig_" + n +
                       ".yaml is there; see docs/run_folder.md)");
    }
    const std::string truth = Join(dir, "truth_" + n + ".csv");
    f.truth.push_back(Exists(truth) ? truth : "");
  }
  f.camera_csv = Join(dir, "camera.csv");
  const bool frames = Exists(Join(dir, "frames.csv"));
  if (!Exists(f.camera_csv)) {
    f.camera_csv.clear();
    if (!frames) {
      throw InputError(Join(dir, "camera.csv") +
                       ": missing (a multi-robot folder needs camera.csv with a robot column, or "
                       "frames.csv + camera.yaml + markers.yaml to detect)");
    }
    f.frames_csv = Join(dir, "frames.csv");
    for (auto [path, name] : {std::pair{&f.camera_yaml, "camera.yaml"},
                              std::pair{&f.markers_yaml, "markers.yaml"}}) {
      *path = Join(dir, name);
      if (!Exists(*path)) throw InputError(*path + ": missing (required with frames.csv)");
    }
    return f;
  }
  if (frames) f.notes.push_back("camera.csv present: frames.csv ignored");
  if (Exists(Join(dir, "camera_frames.csv"))) f.camera_frames = Join(dir, "camera_frames.csv");
  return f;
}

std::vector<std::string> FormationRunPaths(const std::string& dir, int robots) {
  std::vector<std::string> p = {Join(dir, "camera.csv"), Join(dir, "camera_frames.csv"),
                                Join(dir, "formation.json")};
  for (int r = 0; r < robots; ++r) {
    const std::string n = "r" + std::to_string(r);
    for (const std::string& f : {"rig_" + n + ".yaml", "ofs_" + n + ".csv", "truth_" + n + ".csv"})
      p.push_back(Join(dir, f));
  }
  return p;
}

void StageFormationRun(const std::string& dir, const sim::FormationRun& run, io::OutputSet* out) {
  std::vector<io::RobotFix> fixes;
  const size_t n_frames = run.frames.size();
  for (size_t j = 0; j < n_frames; ++j) {
    for (size_t r = 0; r < run.robots.size(); ++r) {
      fixes.push_back({run.names[r], run.robots[r].camera[j]});
    }
  }
  out->Stage(Join(dir, "camera.csv"), io::RobotCameraCsvText(Join(dir, "camera.csv"), fixes));
  std::vector<io::FrameError> frames;
  for (const sim::SharedFrame& f : run.frames) frames.push_back({f.t, f.cov});
  out->Stage(Join(dir, "camera_frames.csv"),
             io::CameraFramesCsvText(Join(dir, "camera_frames.csv"), frames));
  nlohmann::json deltas = nlohmann::json::array();
  for (const sim::SharedFrame& f : run.frames) {
    deltas.push_back({f.t, f.delta(0), f.delta(1), f.delta(2)});
  }
  const nlohmann::json truth = {
      {"robots", run.names},
      {"min_distance_m", run.min_distance_m},
      {"survey_error", {run.survey_delta(0), run.survey_delta(1), run.survey_delta(2)}},
      {"frame_errors_t_dx_dy_dyaw", deltas}};
  out->Stage(Join(dir, "formation.json"), truth.dump(1) + "\n");
  for (size_t r = 0; r < run.robots.size(); ++r) {
    const std::string& n = run.names[r];
    const std::string rig = Join(dir, "rig_" + n + ".yaml"), ofs = Join(dir, "ofs_" + n + ".csv"),
                      tr = Join(dir, "truth_" + n + ".csv");
    out->Stage(rig, io::RigYamlText(rig, run.robots[r].rig));
    out->Stage(ofs, io::OfsCsvText(ofs, run.robots[r].ofs));
    out->Stage(tr, io::TrajectoryCsvText(tr, run.robots[r].truth));
  }
}
namespace {
// camera_frames.csv promises one row per camera frame (docs/file_formats.md): every fix's t has
// a row (within graph::kSnapTolS, the rule SolveMultiRobot applies) and every row is the t of a
// fix. A row without a fix or a fix without a row is a file that does not describe this run
// (exit 2 at its line), not fixes to be silently treated as independent.
void CheckFramesMatchFixes(const MultiRobotFolder& folder, const std::vector<io::RobotFix>& fixes,
                           const std::vector<graph::FrameCovariance>& frames) {
  std::vector<double> t_fix;
  for (const io::RobotFix& f : fixes) t_fix.push_back(f.fix.t);
  std::sort(t_fix.begin(), t_fix.end());
  auto near = [](const std::vector<double>& sorted, double t) {
    const auto it = std::lower_bound(sorted.begin(), sorted.end(), t - graph::kSnapTolS);
    return it != sorted.end() && std::abs(*it - t) <= graph::kSnapTolS;
  };
  std::vector<double> t_frame;
  for (const graph::FrameCovariance& f : frames) t_frame.push_back(f.t);
  for (size_t k = 0; k < frames.size(); ++k) {
    if (!near(t_fix, frames[k].t)) {
      throw InputError(fmt::format("{}:{}:1: field 't': {} is the time of no fix in {}",
                                   folder.camera_frames, k + 2, frames[k].t, folder.camera_csv));
    }
  }
  for (size_t k = 0; k < fixes.size(); ++k) {
    if (!near(t_frame, fixes[k].fix.t)) {
      throw InputError(fmt::format("{}:{}:1: field 't': the fix at {} has no row in {}",
                                   folder.camera_csv, k + 2, fixes[k].fix.t,
                                   folder.camera_frames));
    }
  }
}
}  // namespace

namespace {

// Detection of a multi-robot folder's frames: the fixes by robot index and the frames.
void DetectRobots(const MultiRobotFolder& folder, const DetectOptions& detect,
                  const std::map<std::string, int>& index, std::ostream* log,
                  std::vector<graph::RobotInput>* in, std::vector<graph::FrameCovariance>* frames,
                  MultiRobotRun* run) {
  if (log) *log << "run: detecting " << folder.frames_csv << "\n";
  const DetectResult d = DetectFrames(ReadFramesCsv(folder.frames_csv), folder.camera_yaml,
                                      folder.markers_yaml, detect, log);
  if (d.robots.empty()) {
    throw InputError(folder.markers_yaml + ": no `robots` in a multi-robot folder (one body tag "
                                           "set per robot, docs/file_formats.md)");
  }
  for (const std::string& name : d.robots) {
    if (!index.count(name)) {
      throw InputError(folder.markers_yaml + ": robot '" + name + "' has no rig_" + name +
                       ".yaml in " + folder.dir);
    }
  }
  for (size_t k = 0; k < d.fixes.size(); ++k) {
    const std::string& name = d.robots[d.fix_robot[k]];
    (*in)[index.at(name)].fixes.push_back(d.fixes[k]);
    run->detected.push_back({name, d.fixes[k]});
  }
  for (const SharedFrameError& e : d.shared) {
    frames->push_back({e.t, e.cov});
    run->detected_frames.push_back({e.t, e.cov});
  }
  if (log) {
    *log << "run: " << d.fixes.size() << " fixes from " << d.frames << " frames, "
         << d.rejected.size() << " robot-frames without a fix\n";
  }
}

// The readings the robot's smoother left out (the builder's rule, graph/graph_builder.h, the
// same for the joint solve): absurd counts and speeds, time gaps, rows out of order. Issue 17:
// left out and counted (the sidecar traj_<robot>.csv.json), never silently.
std::vector<std::string> ReadingWarnings(const std::string& robot, const std::string& ofs,
                                         const graph::BatchSmootherResult& own) {
  std::vector<std::string> w;
  if (own.readings_out_of_range > 0) {
    w.push_back(fmt::format("robot {} ({}): {} readings beyond the sensor's range or speed left "
                            "out (readings_out_of_range)",
                            robot, ofs, own.readings_out_of_range));
  }
  if (own.time_gaps > 0) {
    w.push_back(fmt::format("robot {} ({}): {} time gaps longer than limits.max_gap_s, {} "
                            "readings across them left out (time_gaps, readings_across_gap)",
                            robot, ofs, own.time_gaps, own.readings_across_gap));
  }
  if (own.epochs_out_of_order > 0) {
    w.push_back(fmt::format("robot {} ({}): {} rows not after the previous one left out "
                            "(epochs_out_of_order)",
                            robot, ofs, own.epochs_out_of_order));
  }
  return w;
}

// The sidecar of traj_<robot>.csv: what the robot's log gave (counted as ReadingWarnings).
std::string RobotSidecarText(const MultiRobotRun& run, size_t r) {
  const MultiRobotFolder& f = run.folder;
  const graph::BatchSmootherResult& own = run.independent[r];
  const nlohmann::json config = {{"command", "run"},       {"estimator", "multi_robot_joint"},
                                 {"folder", f.dir},        {"robot", f.names[r]},
                                 {"rig", f.rig[r]},        {"ofs", f.ofs[r]},
                                 {"camera", f.detects() ? f.frames_csv : f.camera_csv}};
  const nlohmann::json summary = {{"epochs", run.joint.trajectories[r].points.size()},
                                  {"readings_used", own.readings_used},
                                  {"readings_empty", own.readings_empty},
                                  {"readings_squal", own.readings_squal},
                                  {"readings_saturated", own.readings_saturated},
                                  {"readings_out_of_range", own.readings_out_of_range},
                                  {"readings_across_gap", own.readings_across_gap},
                                  {"time_gaps", own.time_gaps},
                                  {"epochs_out_of_order", own.epochs_out_of_order},
                                  {"fixes_rejected", own.fixes_rejected},
                                  {"warnings", ReadingWarnings(f.names[r], f.ofs[r], own)}};
  return io::SidecarJsonText(config, summary);
}

}  // namespace

MultiRobotRun RunMultiRobot(const MultiRobotFolder& folder,
                            const graph::BatchSmootherOptions& options, std::ostream* log,
                            const DetectOptions& detect) {
  MultiRobotRun run;
  run.folder = folder;
  const int n = static_cast<int>(folder.names.size());
  std::vector<graph::RobotInput> in(n);
  for (int r = 0; r < n; ++r) {
    in[r].name = folder.names[r];
    in[r].rig = io::ReadRigYaml(folder.rig[r]);
    in[r].log = io::ReadOfsCsv(folder.ofs[r], static_cast<int>(in[r].rig.sensors.size()));
  }
  std::map<std::string, int> index;
  for (int r = 0; r < n; ++r) index[folder.names[r]] = r;
  std::vector<io::RobotFix> fixes;
  if (!folder.detects()) {
    // A robot without rig_<robot>.yaml fails at its row's robot field.
    fixes = io::ReadRobotCameraCsv(folder.camera_csv, folder.names);
    if (fixes.empty()) {
      // As on one robot (run.cc): every estimator anchors the robots in G at their fixes.
      throw InputError(folder.camera_csv + ":2:1: expected at least one camera fix after the "
                                           "header (the run's estimators anchor each robot in G "
                                           "at its fixes), got none");
    }
  }
  for (const io::RobotFix& f : fixes) in[index.at(f.robot)].fixes.push_back(f.fix);
  std::vector<graph::FrameCovariance> frames;
  if (folder.detects()) {
    DetectRobots(folder, detect, index, log, &in, &frames, &run);
    if (run.detected.empty()) {
      throw InputError(folder.frames_csv + ": no robot was fixed in any frame (" +
                       folder.markers_yaml + "'s body tags not seen): nothing anchors the "
                                             "robots in G");
    }
  }
  if (!folder.camera_frames.empty()) {
    for (const io::FrameError& e : io::ReadCameraFramesCsv(folder.camera_frames)) {
      frames.push_back({e.t, e.cov});
    }
    CheckFramesMatchFixes(folder, fixes, frames);
  }
  // A robot without a fix inside its log has nothing that places it in G (the shared frame
  // errors correlate fixes, they do not anchor): its poses and relative poses would be its
  // prior's, written with exit 0. Refused, naming the robot and its log's span.
  for (int r = 0; r < n; ++r) {
    const std::vector<OfsEpoch>& e = in[r].log.epochs;
    const bool fixed =
        !e.empty() && std::any_of(in[r].fixes.begin(), in[r].fixes.end(), [&](const CameraFix& f) {
          return f.t >= e.front().t && f.t <= e.back().t;
        });
    if (!fixed) {
      throw InputError(fmt::format(
          "{}: robot '{}' has no fix inside {} (t = {} .. {} s): nothing anchors it in G",
          folder.detects() ? folder.frames_csv : folder.camera_csv, folder.names[r],
          folder.ofs[r], e.empty() ? 0.0 : e.front().t, e.empty() ? 0.0 : e.back().t));
    }
  }
  if (log) *log << "run: " << n << " robots, " << (fixes.size() + run.detected.size()) << " fixes in " << frames.size()
                << " frames; joint smoother\n";
  run.joint = graph::SolveMultiRobot(in, frames, options);
  graph::BatchSmootherOptions alone = options;
  alone.covariance = false;
  for (int r = 0; r < n; ++r) {
    if (log) *log << "run: robot " << folder.names[r] << " alone (independent smoother)\n";
    run.independent.push_back(graph::BatchSmoother(alone).Solve(in[r].rig, in[r].log, in[r].fixes));
  }
  for (int r = 0; r < n; ++r) {
    for (const std::string& w : ReadingWarnings(folder.names[r], folder.ofs[r], run.independent[r])) {
      run.joint.warnings.push_back(w);
    }
  }
  baseline::EkfOptions ekf = EkfWithSharedModel(options, baseline::EkfOptions());
  ekf.rts = true;
  for (int r = 0; r < n; ++r) {
    const Trajectory& own = run.independent[r].trajectory;
    const bool fixed = std::any_of(in[r].fixes.begin(), in[r].fixes.end(), [&](const CameraFix& f) {
      return !own.points.empty() && f.t >= own.points.front().t && f.t <= own.points.back().t;
    });
    if (!fixed) {
      if (log) *log << "run: robot " << folder.names[r] << ": no fix inside its log, no KF / EKF\n";
      run.kf.emplace_back();
      run.ekf.emplace_back();
      continue;
    }
    if (log) *log << "run: robot " << folder.names[r] << ": thesis KF, EKF+RTS\n";
    run.kf.push_back(baseline::RunThesisKf(in[r].rig, in[r].log, in[r].fixes));
    run.ekf.push_back(baseline::RunEkf(in[r].rig, in[r].log, in[r].fixes, ekf).best());
  }
  run.has_truth = std::all_of(folder.truth.begin(), folder.truth.end(),
                              [](const std::string& t) { return !t.empty(); });
  if (run.has_truth) {
    std::vector<Trajectory> truth;
    for (const std::string& t : folder.truth) truth.push_back(io::ReadTrajectoryCsv(t));
    run.metrics = Metrics(run, truth);
  }
  return run;
}

std::vector<std::string> MultiRobotOutputPaths(const std::string& out_dir,
                                               const MultiRobotFolder& folder) {
  std::vector<std::string> p = {Join(out_dir, "relative.csv"),
                                Join(out_dir, "camera_correction.csv"),
                                Join(out_dir, "metrics.json")};
  for (const std::string& n : folder.names) {
    for (const char* kind : {"traj_", "independent_", "kf_", "ekf_"}) {
      p.push_back(Join(out_dir, kind + n + ".csv"));
    }
    p.push_back(io::SidecarPath(Join(out_dir, "traj_" + n + ".csv")));
  }
  if (folder.detects()) {
    p.push_back(Join(out_dir, "camera.csv"));
    p.push_back(Join(out_dir, "camera_frames.csv"));
  }
  return p;
}

void StageMultiRobotOutputs(const std::string& out_dir, const MultiRobotRun& run,
                            io::OutputSet* out) {
  const std::vector<std::string>& names = run.folder.names;
  std::vector<io::RelativeRow> rows;
  rows.reserve(run.joint.relative.size());
  for (const graph::RelativePose& r : run.joint.relative) {
    rows.push_back({r.t, names[r.from], names[r.to], r.T, r.cov});
  }
  const std::string rel = Join(out_dir, "relative.csv");
  out->Stage(rel, io::RelativeCsvText(rel, rows, run.joint.relative_has_cov));
  const std::string corr = Join(out_dir, "camera_correction.csv");
  if (!run.joint.corrections.points.empty()) {
    out->Stage(corr, io::TrajectoryCsvText(corr, run.joint.corrections));
  }
  for (size_t r = 0; r < names.size(); ++r) {
    const std::string tj = Join(out_dir, "traj_" + names[r] + ".csv");
    out->Stage(tj, io::TrajectoryCsvText(tj, run.joint.trajectories[r]));
    out->Stage(io::SidecarPath(tj), RobotSidecarText(run, r));
    const std::string ti = Join(out_dir, "independent_" + names[r] + ".csv");
    out->Stage(ti, io::TrajectoryCsvText(ti, run.independent[r].trajectory));
    const std::string tk = Join(out_dir, "kf_" + names[r] + ".csv"),
                      te = Join(out_dir, "ekf_" + names[r] + ".csv");
    if (r < run.kf.size() && !run.kf[r].points.empty()) {
      out->Stage(tk, io::TrajectoryCsvText(tk, run.kf[r]));
      out->Stage(te, io::TrajectoryCsvText(te, run.ekf[r]));
    }
  }
  if (run.has_truth) out->Stage(Join(out_dir, "metrics.json"), run.metrics.dump(1) + "\n");
  if (run.folder.detects()) {
    const std::string cam = Join(out_dir, "camera.csv"), fr = Join(out_dir, "camera_frames.csv");
    out->Stage(cam, io::RobotCameraCsvText(cam, run.detected));
    out->Stage(fr, io::CameraFramesCsvText(fr, run.detected_frames));
  }
}

MultiRobotRun WriteMultiRobotRun(const MultiRobotFolder& folder, const std::string& out_dir,
                                 const graph::BatchSmootherOptions& options,
                                 const DetectOptions& detect, std::ostream* log,
                                 std::ostream* table) {
  io::OutputSet outputs("run");
  for (const std::string& p : folder.rig) outputs.AddInput("DIR", p);
  for (const std::string& p : folder.ofs) outputs.AddInput("DIR", p);
  for (const std::string& p : folder.truth) outputs.AddInput("DIR", p);
  for (const std::string* p : {&folder.camera_csv, &folder.camera_frames, &folder.frames_csv,
                               &folder.camera_yaml, &folder.markers_yaml}) {
    outputs.AddInput("DIR", *p);
  }
  for (const std::string& p : MultiRobotOutputPaths(out_dir, folder)) outputs.AddOutput("--out", p);
  io::CheckOutputDirectory("run", "--out", out_dir);
  outputs.CheckPaths();
  if (log) {
    for (const std::string& note : folder.notes) *log << "run: " << note << "\n";
  }
  MultiRobotRun run = RunMultiRobot(folder, options, log, detect);
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) throw std::runtime_error(out_dir + ": cannot create: " + ec.message());
  StageMultiRobotOutputs(out_dir, run, &outputs);
  outputs.Commit();
  if (table) *table << MultiRobotTable(run);
  return run;
}

std::string WriteMultiRobotReport(const MultiRobotRun& run, const std::string& out_dir,
                                   const std::string& python) {
  const std::string script = FindScript("plot_formation.py", "OFSFUSE_FORMATION_SCRIPT");
  if (script.empty()) {
    throw std::runtime_error("scripts/plot_formation.py not found (set OFSFUSE_FORMATION_SCRIPT, "
                             "or --no-report); the CSV outputs in " + out_dir + " are complete");
  }
  const std::string figures = Join(out_dir, "figures"), html = Join(out_dir, "report.html");
  const int rc = RunPythonScript(python, script,
                                 {"--run", run.folder.dir, "--results", out_dir, "--out", figures,
                                  "--title", fs::path(run.folder.dir).filename().string(),
                                  "--html", html});
  if (rc != 0) {
    throw std::runtime_error(fmt::format("figures: '{} {}' failed (status {}); the CSV outputs in "
                                         "{} are complete", python, script, rc, out_dir));
  }
  return html;
}

std::string MultiRobotTable(const MultiRobotRun& run) {
  std::string s;
  s += fmt::format("joint: {} fixes through {} frame corrections, {} independent; {} iterations, "
                   "{:.3f} s solve\n",
                   run.joint.fixes_shared, run.joint.corrections.points.size(),
                   run.joint.fixes_independent, run.joint.solver.iterations,
                   run.joint.solver.solve_time_s);
  if (!run.has_truth) return s;
  // A metric's value at 3 decimals, "-" where the metrics do not hold it (no baseline run).
  auto num = [](const nlohmann::json& j, const char* key) {
    return j.contains(key) ? fmt::format("{:.3f}", j[key].get<double>()) : std::string("-");
  };
  s += "pair        relative xy RMSE mm: joint  independent  ratio   NEES (3)  EKF+RTS  thesis KF\n";
  for (const auto& p : run.metrics["pairs"]) {
    s += fmt::format("{:>4} -> {:<4}                {:7.3f}  {:11.3f}  {:5.3f}   {:>8}  {:>7}  {:>9}\n",
                     p["from"].get<std::string>(), p["to"].get<std::string>(),
                     p["relative_rmse_xy_mm"].get<double>(),
                     p["independent_relative_rmse_xy_mm"].get<double>(),
                     p["ratio_xy"].get<double>(),
                     p.contains("relative_nees") ? fmt::format("{:.2f}", p["relative_nees"].get<double>())
                                                 : "-",
                     num(p, "ekf_rts_relative_rmse_xy_mm"), num(p, "kf_relative_rmse_xy_mm"));
  }
  s += "robot       absolute xy RMSE mm: joint  independent  EKF+RTS  thesis KF\n";
  for (const auto& r : run.metrics["robots"]) {
    s += fmt::format("{:<12}                {:7.3f}  {:11.3f}  {:>7}  {:>9}\n",
                     r["robot"].get<std::string>(), r["absolute_rmse_xy_mm"].get<double>(),
                     r["independent_absolute_rmse_xy_mm"].get<double>(),
                     num(r, "ekf_rts_absolute_rmse_xy_mm"), num(r, "kf_absolute_rmse_xy_mm"));
  }
  return s;
}

}  // namespace ofsfuse::pipeline
