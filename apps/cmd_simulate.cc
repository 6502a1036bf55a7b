// ofsfuse simulate --scenario phase1|phase2 --seed N --out DIR [--duration S] [--ofs-rate HZ]
//                  [--camera-rate HZ] [--drift lostcount|additive|scale|none] [--drift-strength K]
//                  [--camera-outliers FRACTION] [--camera-time-offset S]
//                  [--dropout SENSOR:T0:T1 ...] [--left-handed I]
//                  [--images [--intrinsics camera.yaml] [--markers markers.yaml]
//                   [--camera-height M] [--supersample N] [--blur PX] [--noise GREY]
//                   [--video run.mkv [--video-codec ffv1|mjpg]]
//                   [--ideal-camera] [--calibration-error K] [--survey-error K]
//                   [--placement-error K] [--exposure S] [--lighting-drift K] [--lab-seed N]]
// Writes DIR/rig.yaml, ofs.csv, camera.csv, truth.csv (+ truth.csv.json with the configuration
// and summary), truth.tum (the truth in TUM format, for evo) and, for phase1, motions.csv (the slide steps, as calibrate-ofs reads them).
// --images also renders the camera's frame at every fix time from the TRUE pose there
// (frontend/frame_renderer.h): DIR/frames/NNNNNN.png, frames.csv (t,file), frames_truth.csv
// (t,x,y,yaw), camera.yaml, markers.yaml. Default camera: the seed's (frontend::SeedCamera),
// 1.16 m above the body tags, looking down with a small tilt; default markers:
// frontend::TestbedMarkers (3 body tags 0.05 m above the table, 4 ground tags).
// A real lab's errors are on by default (frontend/lab_errors.h, docs/lab_errors.md): the frames
// are rendered with the intrinsics off by a calibration's error, the tags where they really are
// (survey and placement error), motion blur over the exposure and lighting changes, while
// camera.yaml / markers.yaml hold the nominal intrinsics and the surveyed markers. K scales a
// source (0 off, 1 default); --ideal-camera turns them all off (frames as before).
#include <fmt/core.h>

#include <iostream>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <system_error>
#include <tuple>
#include <vector>

#include "apps/commands.h"
#include "core/error.h"
#include "frontend/camera_model.h"
#include "frontend/frame_renderer.h"
#include "frontend/lab_errors.h"
#include "frontend/markers.h"
#include "io/files.h"
#include "io/output_set.h"
#include "pipeline/lab_run.h"
#include "pipeline/multi_robot.h"
#include "sim/formation.h"
#include "sim/simulator.h"

namespace ofsfuse {
namespace {

// Lab-error scales and exposure not given on the command line (resolved in RenderImages).
frontend::LabErrorOptions Unset() {
  frontend::LabErrorOptions o;
  o.calibration = o.survey = o.placement = o.lighting = o.exposure_s = -1.0;
  return o;
}

struct SimulateArgs {
  std::string scenario, drift = "lostcount", out;
  double drift_strength = 1.0;
  double camera_time_offset = 0.0;  // s
  std::uint64_t seed = 1;
  double duration = 0.0, ofs_rate = 0.0, camera_rate = 0.0, outliers = 0.0;
  std::vector<std::string> dropouts;
  int left_handed = -1;
  bool images = false;
  std::string intrinsics, markers;
  double camera_height = -1.0;  // above the body tags, m; < 0: 1.16 (one robot) or 2.2 (--robots)
  int supersample = 4;
  double blur = 0.6, noise = 2.0;
  std::string video, video_codec = "ffv1";
  bool ideal_camera = false;
  bool quiet = false;
  frontend::LabErrorOptions lab = Unset();
  std::uint64_t lab_seed = 0;  // 0: --seed
  // --robots N (2-4): a formation run (sim/formation.h, docs/multi_robot.md).
  int robots = 0;
  double frame_sigma_xy = 0.0015, frame_sigma_yaw_deg = 0.1;
  double survey_sigma_xy = 0.003, survey_sigma_yaw_deg = 0.2;
  double own_sigma_scale = 1.0;
};

// The frame times of --video: video_times.csv beside the video (as a run folder has it).
std::string VideoTimesPath(const std::string& video) {
  return (std::filesystem::path(video).parent_path() / "video_times.csv").string();
}

// Resolved lab errors of the flags: a source given explicitly is on even with --ideal-camera
// (one source at a time).
frontend::LabErrorOptions ResolvedLab(const SimulateArgs& args) {
  frontend::LabErrorOptions lab = args.lab;
  const frontend::LabErrorOptions ideal = frontend::IdealLab(), real;
  for (auto [v, off, on] : {std::tuple{&lab.calibration, ideal.calibration, real.calibration},
                            std::tuple{&lab.survey, ideal.survey, real.survey},
                            std::tuple{&lab.placement, ideal.placement, real.placement},
                            std::tuple{&lab.lighting, ideal.lighting, real.lighting}})
    if (*v < 0.0) *v = args.ideal_camera ? off : on;
  if (lab.exposure_s < 0.0) lab.exposure_s = args.ideal_camera ? 0.0 : real.exposure_s;
  lab.seed = args.lab_seed != 0 ? args.lab_seed : args.seed;
  return lab;
}

frontend::RenderOptions RenderOptionsOf(const SimulateArgs& args) {
  frontend::RenderOptions options;
  options.supersample = args.supersample;
  options.blur_sigma_px = args.blur;
  options.noise_sigma = args.noise;
  options.seed = args.seed;
  return options;
}

// The camera --camera-height (default_m when not given) above the highest body tag.
Eigen::Isometry3d CameraPose(const SimulateArgs& args, const frontend::MarkerMap& markers,
                             double default_m) {
  double body_z = 0.0;
  for (const frontend::Marker& m : markers.tags)
    if (m.frame == frontend::MarkerFrame::kBody) body_z = std::max(body_z, m.position.z());
  const double h = args.camera_height < 0.0 ? default_m : args.camera_height;
  return pipeline::SimulatedCameraPose(h + body_z);
}

void PrintLab(const SimulateArgs& args, const frontend::LabErrorOptions& lab) {
  std::fprintf(stderr,
               "lab errors: calibration x%g, survey x%g, placement x%g, exposure %.1f ms, "
               "lighting x%g%s\n",
               lab.calibration, lab.survey, lab.placement, frontend::ExposureTime(lab) * 1e3,
               lab.lighting, args.ideal_camera ? " (--ideal-camera)" : "");
}

void FramesSummary(const SimulateArgs& args, const std::vector<frontend::RenderedFrame>& frames,
                   nlohmann::json* summary) {
  int no_body = 0, no_ground = 0;
  for (const auto& f : frames) {
    no_body += f.body_tags_visible == 0;
    no_ground += f.ground_tags_visible == 0;
  }
  (*summary)["frames"] = frames.size();
  (*summary)["frames_without_body_tags"] = no_body;
  (*summary)["frames_without_ground_tags"] = no_ground;
  if (!args.quiet)
    std::fprintf(stderr, "rendered %zu frames (%d without a body tag, %d without a ground tag)\n",
               frames.size(), no_body, no_ground);
}

// Renders the fixes' frames (the true poses, not the noisy fixes). The images DIR/frames/*.png
// (and the --video, its own temp + rename) are written directly, one file per frame: too large
// to hold as texts. frames.csv, frames_truth.csv, camera.yaml and markers.yaml are staged in
// *outputs with the run's other files, so an interrupted run leaves no new index or camera
// beside an old camera.csv.
void RenderImages(const SimulateArgs& args, const sim::SimRun& run, io::OutputSet* outputs,
                  nlohmann::json* summary) {
  const frontend::CameraIntrinsics camera = args.intrinsics.empty()
                                                ? frontend::SeedCamera()
                                                : frontend::ReadCameraYaml(args.intrinsics);
  const frontend::MarkerMap markers = args.markers.empty()
                                          ? frontend::TestbedMarkers(0.05)
                                          : frontend::ReadMarkersYaml(args.markers);
  if (!markers.robots.empty()) {
    throw InputError(args.markers + ": `robots` (several robots) needs simulate --robots N");
  }
  const Eigen::Isometry3d T_GC = CameraPose(args, markers, 1.16);
  const frontend::LabErrorOptions lab = ResolvedLab(args);
  const frontend::RenderOptions options = RenderOptionsOf(args);
  if (!args.quiet) PrintLab(args, lab);
  // The images are written as they are rendered; the run's other files are staged with the
  // run's outputs (io/output_set.h).
  const pipeline::LabRun lab_run = pipeline::RenderLabRun(args.out, run, camera, markers, T_GC,
                                                          options, lab, args.quiet ? nullptr : &std::cerr,
                                                          false);
  (*summary)["lab_errors"] = lab_run.lab;
  const std::filesystem::path dir(args.out);
  outputs->Stage((dir / "frames.csv").string(), lab_run.files.frames_csv);
  outputs->Stage((dir / "frames_truth.csv").string(), lab_run.files.frames_truth_csv);
  outputs->Stage((dir / "camera.yaml").string(), lab_run.files.camera_yaml);
  outputs->Stage((dir / "markers.yaml").string(), lab_run.files.markers_yaml);
  const auto& frames = lab_run.files.frames;
  if (!args.video.empty()) {
    frontend::WriteRenderedVideo(args.out, frames, args.video, args.video_codec);
    (*summary)["video"] = args.video;
    (*summary)["video_codec"] = args.video_codec;
    if (!args.quiet)
      std::fprintf(stderr, "wrote %s (%s, %zu frames; frame times in %s)\n", args.video.c_str(),
                 args.video_codec.c_str(), frames.size(), VideoTimesPath(args.video).c_str());
  }
  FramesSummary(args, frames, summary);
}

// --robots N --images: every robot in one frame (pipeline::RenderFormationLabRun); default
// markers frontend::FormationMarkers, camera 2.2 m above the body tags.
void RenderRobotImages(const SimulateArgs& args, const sim::FormationRun& run,
                       io::OutputSet* outputs, nlohmann::json* summary) {
  const frontend::CameraIntrinsics camera = args.intrinsics.empty()
                                                ? frontend::SeedCamera()
                                                : frontend::ReadCameraYaml(args.intrinsics);
  const frontend::MarkerMap markers = args.markers.empty()
                                          ? frontend::FormationMarkers(run.names, 0.05)
                                          : frontend::ReadMarkersYaml(args.markers);
  const Eigen::Isometry3d T_GC = CameraPose(args, markers, frontend::kFormationCameraHeightM);
  const frontend::LabErrorOptions lab = ResolvedLab(args);
  frontend::RenderOptions options = RenderOptionsOf(args);
  options.plate_radius_m = frontend::kFormationPlateRadiusM;
  if (!args.quiet) PrintLab(args, lab);
  const pipeline::LabRun lab_run = pipeline::RenderFormationLabRun(
      args.out, run, camera, markers, T_GC, options, lab, args.quiet ? nullptr : &std::cerr);
  (*summary)["lab_errors"] = lab_run.lab;
  const std::filesystem::path dir(args.out);
  outputs->Stage((dir / "frames.csv").string(), lab_run.files.frames_csv);
  outputs->Stage((dir / "camera.yaml").string(), lab_run.files.camera_yaml);
  outputs->Stage((dir / "markers.yaml").string(), lab_run.files.markers_yaml);
  FramesSummary(args, lab_run.files.frames, summary);
}

double ParseNumber(const std::string& field, const std::string& whole) {
  double v = 0.0;
  const char* end = field.data() + field.size();
  auto [ptr, ec] = std::from_chars(field.data(), end, v);
  if (ec != std::errc() || ptr != end || !std::isfinite(v)) {
    throw InputError(fmt::format("--dropout '{}': '{}' is not a number", whole, field));
  }
  return v;
}

// SENSOR:T0:T1
sim::Dropout ParseDropout(const std::string& s) {
  std::vector<std::string> parts;
  std::size_t start = 0;
  for (std::size_t i = 0; i <= s.size(); ++i) {
    if (i == s.size() || s[i] == ':') {
      parts.push_back(s.substr(start, i - start));
      start = i + 1;
    }
  }
  if (parts.size() != 3) {
    throw InputError(fmt::format("--dropout '{}': expected SENSOR:T0:T1", s));
  }
  const double sensor = ParseNumber(parts[0], s);
  if (sensor != std::floor(sensor) || sensor < 0) {
    throw InputError(fmt::format("--dropout '{}': sensor must be a non-negative integer", s));
  }
  sim::Dropout d;
  d.sensor = static_cast<int>(sensor);
  d.t_start = ParseNumber(parts[1], s);
  d.t_end = ParseNumber(parts[2], s);
  return d;
}

std::string MotionsCsv(const std::vector<sim::SlideMotion>& motions) {
  std::string text = "t_start,t_end,dx,dy,dyaw\n";
  for (const sim::SlideMotion& m : motions) {
    text += fmt::format("{:.9g},{:.9g},{:.12g},{:.12g},{:.12g}\n", m.t_start, m.t_end, m.delta.x(),
                        m.delta.y(), m.delta.yaw());
  }
  return text;
}

// The simulator configuration of the flags every run has (one robot adds its own).
sim::SimConfig SimConfigOf(const SimulateArgs& args) {
  sim::SimConfig config;
  config.scenario = sim::ParseScenario(args.scenario);
  config.drift = sim::ParseDrift(args.drift);
  config.drift_strength = args.drift_strength;
  config.seed = args.seed;
  config.duration_s = args.duration;
  config.ofs_rate_hz = args.ofs_rate;
  config.camera_rate_hz = args.camera_rate;
  config.camera_time_offset_s = args.camera_time_offset;
  return config;
}

// --robots N: the formation run's files (pipeline/multi_robot.h); --images: every robot in one
// frame (frames/, frames.csv, camera.yaml, markers.yaml with `robots`).
void RunSimulateRobots(const SimulateArgs& args) {
  if (!args.dropouts.empty() || args.left_handed >= 0 || args.outliers > 0.0) {
    throw InputError("--robots: --dropout, --left-handed and --camera-outliers are one-robot "
                     "options");
  }
  if (!args.video.empty()) throw InputError("--robots: --video is a one-robot option (yet)");
  io::OutputSet outputs("simulate");
  outputs.AddInput("--intrinsics", args.intrinsics);
  outputs.AddInput("--markers", args.markers);
  for (const std::string& p : pipeline::FormationRunPaths(args.out, std::max(args.robots, 0))) {
    outputs.AddOutput("--out", p);
  }
  if (args.images) {
    for (const char* name : {"frames.csv", "frames.csv.json", "camera.yaml", "markers.yaml"}) {
      outputs.AddOutput("--out (" + std::string(name) + ")",
                        (std::filesystem::path(args.out) / name).string());
    }
  }
  io::CheckOutputDirectory("simulate", "--out", args.out);
  outputs.CheckPaths();
  sim::FormationConfig fc;
  fc.base = SimConfigOf(args);
  fc.robots = args.robots;
  fc.frame_sigma_xy_m = args.frame_sigma_xy;
  fc.frame_sigma_yaw_rad = args.frame_sigma_yaw_deg * kPi / 180.0;
  fc.survey_sigma_xy_m = args.survey_sigma_xy;
  fc.own_sigma_scale = args.own_sigma_scale;
  fc.survey_sigma_yaw_rad = args.survey_sigma_yaw_deg * kPi / 180.0;
  const sim::FormationRun run = sim::SimulateFormation(fc);
  std::error_code ec;
  std::filesystem::create_directories(args.out, ec);
  if (ec) throw std::runtime_error(fmt::format("{}: cannot create: {}", args.out, ec.message()));
  pipeline::StageFormationRun(args.out, run, &outputs);
  nlohmann::json summary;
  if (args.images) {
    RenderRobotImages(args, run, &outputs, &summary);
    const std::string frames = (std::filesystem::path(args.out) / "frames.csv").string();
    const nlohmann::json cfg = {{"command", "simulate"}, {"robots", args.robots},
                                {"seed", args.seed}, {"images", true}};
    outputs.Stage(io::SidecarPath(frames), io::SidecarJsonText(cfg, summary));
  }
  outputs.Commit();
  if (args.quiet) return;
  std::fprintf(stderr,
               "simulate %s seed %llu: %d robots, %zu epochs each, %zu camera frames; closest "
               "approach of two robots %.3f m\n",
               args.scenario.c_str(), static_cast<unsigned long long>(args.seed), args.robots,
               run.robots[0].ofs.epochs.size(), run.frames.size(), run.min_distance_m);
}

void RunSimulate(const SimulateArgs& args) {
  if (args.robots != 0) {
    RunSimulateRobots(args);
    return;
  }
  const std::filesystem::path out_dir(args.out);
  io::OutputSet outputs("simulate");
  outputs.AddInput("--intrinsics", args.intrinsics);
  outputs.AddInput("--markers", args.markers);
  for (const char* name : {"rig.yaml", "ofs.csv", "camera.csv", "truth.csv", "truth.csv.json",
                           "truth.tum", "motions.csv", "frames.csv", "frames_truth.csv", "camera.yaml",
                           "markers.yaml"}) {
    outputs.AddOutput("--out (" + std::string(name) + ")", (out_dir / name).string());
  }
  if (!args.video.empty()) {
    if (!args.images) throw InputError("--video needs --images (the video holds the rendered frames)");
    outputs.AddOutput("--video", args.video);
    outputs.AddOutput("--video (times)", VideoTimesPath(args.video));
  }
  io::CheckOutputDirectory("simulate", "--out", args.out);
  outputs.CheckPaths();
  if (!args.video.empty()) frontend::CheckVideoWritable(args.video, args.video_codec);
  sim::SimConfig config = SimConfigOf(args);
  config.camera_outlier_fraction = args.outliers;
  config.left_handed_sensor = args.left_handed;
  for (const std::string& d : args.dropouts) config.dropouts.push_back(ParseDropout(d));

  const sim::SimRun run = sim::Simulate(config);
  const SE2d T0 = run.truth.points.front().T_GB;
  const Trajectory dr = sim::DeadReckon(run.rig, run.ofs, T0);
  const double t_end = run.truth.points.back().t;
  const sim::PoseError drift = sim::ErrorAt(run.truth, dr, t_end);
  int n_outliers = 0;
  for (bool o : run.camera_outlier) n_outliers += o ? 1 : 0;

  std::error_code ec;
  std::filesystem::create_directories(args.out, ec);
  if (ec) throw std::runtime_error(fmt::format("{}: cannot create: {}", args.out, ec.message()));
  const std::filesystem::path dir(args.out);
  // The run's files are staged and renamed together after the images (io/output_set.h).
  auto stage = [&outputs, &dir](const char* name, auto text_of) {
    const std::string path = (dir / name).string();
    outputs.Stage(path, text_of(path));
  };
  stage("rig.yaml", [&](const std::string& p) { return io::RigYamlText(p, run.rig); });
  stage("ofs.csv", [&](const std::string& p) { return io::OfsCsvText(p, run.ofs); });
  stage("camera.csv", [&](const std::string& p) { return io::CameraCsvText(p, run.camera); });
  const std::string truth_path = (dir / "truth.csv").string();
  stage("truth.csv", [&](const std::string& p) { return io::TrajectoryCsvText(p, run.truth); });
  stage("truth.tum", [&](const std::string&) { return io::TumText(run.truth); });
  if (!run.motions.empty()) {
    stage("motions.csv", [&](const std::string&) { return MotionsCsv(run.motions); });
  }

  nlohmann::json dropouts = nlohmann::json::array();
  for (const sim::Dropout& d : config.dropouts) {
    dropouts.push_back({{"sensor", d.sensor}, {"t_start", d.t_start}, {"t_end", d.t_end}});
  }
  std::vector<int> outlier_indices;
  for (std::size_t j = 0; j < run.camera_outlier.size(); ++j) {
    if (run.camera_outlier[j]) outlier_indices.push_back(static_cast<int>(j));
  }
  const nlohmann::json cfg = {{"command", "simulate"},
                              {"scenario", args.scenario},
                              {"seed", args.seed},
                              {"duration_s", args.duration},
                              {"ofs_rate_hz", args.ofs_rate},
                              {"camera_rate_hz", args.camera_rate},
                              {"drift", args.drift},
                              {"drift_strength", args.drift_strength},
                              {"camera_outlier_fraction", args.outliers},
                              {"camera_time_offset_s", args.camera_time_offset},
                              {"dropouts", dropouts},
                              {"left_handed_sensor", args.left_handed},
                              {"images", args.images}};
  nlohmann::json summary = {{"epochs", run.ofs.epochs.size()},
                                  {"fixes", run.camera.size()},
                                  {"outlier_fix_indices", outlier_indices},
                                  {"duration_s", t_end},
                                  {"dead_reckoning_error_end_m", drift.position_m},
                                  {"dead_reckoning_error_end_yaw_rad", drift.yaw_rad}};
  if (args.images) RenderImages(args, run, &outputs, &summary);
  if (!args.video.empty()) {
    std::string times = "t\n";
    for (const CameraFix& f : run.camera) times += fmt::format("{:.9g}\n", f.t);
    outputs.Stage(VideoTimesPath(args.video), times);
  }
  outputs.Stage(io::SidecarPath(truth_path), io::SidecarJsonText(cfg, summary));
  outputs.Commit();

  if (args.quiet) return;
  std::fprintf(stderr,
               "simulate %s seed %llu: %zu epochs over %.1f s, %zu fixes (%d outliers), "
               "dead-reckoning drift at the end %.1f mm / %.2f deg\n",
               args.scenario.c_str(), static_cast<unsigned long long>(args.seed),
               run.ofs.epochs.size(), t_end, run.camera.size(), n_outliers, drift.position_m * 1e3,
               drift.yaw_rad * 180.0 / kPi);
}

void SetupSimulate(CLI::App& app) {
  auto args = std::make_shared<SimulateArgs>();
  CLI::App* cmd = app.add_subcommand("simulate", "Simulate a testbed run (sim/simulator.h)");
  cmd->add_flag("--quiet", args->quiet, "no progress or summary on stderr");
  cmd->add_option("--scenario", args->scenario, "phase1 (slide tests) | phase2 (air bearing)")
      ->required();
  cmd->add_option("--seed", args->seed, "random seed (deterministic output)");
  cmd->add_option("--out", args->out, "output folder (created if missing)")->required();
  cmd->add_option("--duration", args->duration,
                  "s; phase2 default 120; phase1 runs its steps (a smaller value truncates)")
      ->check(CLI::Range(1e-3, 86400.0));
  cmd->add_option("--ofs-rate", args->ofs_rate, "Hz; default phase1 10, phase2 100")
      ->check(CLI::Range(0.1, 2000.0));
  cmd->add_option("--camera-rate", args->camera_rate,
                  "Hz; default phase2 0.2, phase1 a fix at the start and after each step")
      ->check(CLI::Range(1e-4, 1000.0));
  cmd->add_option("--drift", args->drift, "lostcount (default) | additive | scale | none");
  cmd->add_option("--drift-strength", args->drift_strength,
                  "multiplies the --drift mechanism (default 1; docs/drift.md)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--camera-outliers", args->outliers, "fraction of fixes that are outliers")
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--camera-time-offset", args->camera_time_offset,
                  "s: the fix stamped t shows the pose at t + OFFSET (a late stamp: < 0)")
      ->check(CLI::Range(-1.0, 1.0));
  cmd->add_option("--dropout", args->dropouts, "SENSOR:T0:T1, readings in [T0, T1) empty");
  cmd->add_option("--left-handed", args->left_handed, "index of a sensor with mirrored y axis")
      ->check(CLI::Range(0, 63));
  cmd->add_flag("--images", args->images,
                "also render the camera frames at the fix times (frames/, frames.csv, "
                "frames_truth.csv, camera.yaml, markers.yaml)");
  cmd->add_option("--intrinsics", args->intrinsics,
                  "camera.yaml for --images (default: the seed's 1280x720, 68 deg camera)");
  cmd->add_option("--markers", args->markers, "markers.yaml for --images (default: 3 body + 4 ground tags)");
  cmd->add_option("--camera-height", args->camera_height,
                  "m above the body tags, for --images (default 1.16; --robots 2.2)")
      ->check(CLI::Range(0.05, 100.0));
  cmd->add_option("--supersample", args->supersample, "sub-pixels per axis, for --images")
      ->capture_default_str()
      ->check(CLI::Range(1, 16));
  cmd->add_option("--blur", args->blur, "Gaussian blur sigma, px, for --images")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 100.0));
  cmd->add_option("--noise", args->noise, "image noise sigma, grey levels, for --images")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 255.0));
  cmd->add_option("--video", args->video,
                  "with --images: also write the frames as one video (.mkv or .avi); frame k's "
                  "time is row k of video_times.csv beside it (and of frames.csv)");
  cmd->add_option("--video-codec", args->video_codec,
                  "ffv1 (lossless, default) | mjpg (lossy JPEG frames)")
      ->check(CLI::IsMember({"ffv1", "mjpg"}));
  cmd->add_flag("--ideal-camera", args->ideal_camera,
                "with --images: no lab errors (the rendering's intrinsics and markers are the "
                "files', no motion blur, constant lighting): fixes ~0.03 mm from the truth; a "
                "source flag given with it turns that source on");
  auto scale = [&](const char* flag, double* v, const char* what) {
    cmd->add_option(flag, *v, std::string(what) + "; scale, 0 = off (default 1, with --ideal-camera 0)")
        ->check(CLI::Range(0.0, 100.0));
  };
  scale("--calibration-error", &args->lab.calibration,
        "with --images: render with intrinsics off by a calibration's error (sd fx/fy 1 px, "
        "cx/cy 2 px, k1 0.005); camera.yaml holds the nominal ones");
  scale("--survey-error", &args->lab.survey,
        "with --images: ground tags 1.5 mm (sd per axis) and 0.3 deg from where markers.yaml says");
  scale("--placement-error", &args->lab.placement,
        "with --images: body tags 0.7 mm (sd per axis; height 0.5 mm) and 0.5 deg from where "
        "markers.yaml says");
  scale("--lighting-drift", &args->lab.lighting,
        "with --images: per-frame gain (sd 10 %) and offset (sd 6 grey levels), vignetting 0.30");
  cmd->add_option("--exposure", args->lab.exposure_s,
                  "with --images: exposure, s, over which the motion blurs each frame (0 = none; "
                  "default 0.008, with --ideal-camera 0)")
      ->check(CLI::Range(0.0, 1.0));
  cmd->add_option("--lab-seed", args->lab_seed,
                  "with --images: realisation of the calibration/survey/placement errors "
                  "(default: --seed)");
  cmd->add_option("--robots", args->robots,
                  "2-4: several robots in formation under one camera (rig_<r>.yaml, ofs_<r>.csv, "
                  "truth_<r>.csv, camera.csv with a robot column, camera_frames.csv; "
                  "docs/multi_robot.md)");
  cmd->add_option("--frame-sigma-xy", args->frame_sigma_xy,
                  "--robots: sd of each frame's shared ground-fit error, m per axis")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--frame-sigma-yaw", args->frame_sigma_yaw_deg,
                  "--robots: sd of each frame's shared ground-fit yaw error, deg")
      ->check(CLI::Range(0.0, 45.0))
      ->capture_default_str();
  cmd->add_option("--own-sigma-scale", args->own_sigma_scale,
                  "--robots: each robot's own fix error, the rig camera sigmas (tab. 5.4) times this")
      ->check(CLI::Range(0.0, 100.0))
      ->capture_default_str();
  cmd->add_option("--survey-sigma-xy", args->survey_sigma_xy,
                  "--robots: sd of the run's constant ground-survey error, m per axis")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--survey-sigma-yaw", args->survey_sigma_yaw_deg,
                  "--robots: sd of the run's constant ground-survey yaw error, deg")
      ->check(CLI::Range(0.0, 45.0))
      ->capture_default_str();
  cmd->callback([args]() { RunSimulate(*args); });
}

const bool registered = RegisterCommand(&SetupSimulate);

}  // namespace
}  // namespace ofsfuse
