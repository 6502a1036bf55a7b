// ofsfuse detect --intrinsics camera.yaml --markers markers.yaml --frames frames.csv --out camera.csv
// ofsfuse detect --intrinsics camera.yaml --markers markers.yaml --live SOURCE [--out camera.csv]
//                [--udp HOST:PORT] [--rate realtime|max|X] [--workers N] [--queue N] [--times CSV]
//                [--width W --height H --fps F] [--exposure-offset S] [--time-offset S]
//   (pipeline/detect_live.h: a device, a video or a frames.csv, fixes streamed as they come)
// For each frame (frames.csv: t,file; file relative to frames.csv's folder): AprilTag detection,
// ground-tag PnP -> T_CG, body-tag PnP -> T_CB, T_GB = T_CG^-1 T_CB projected onto the plane, with
// the covariance propagated from --corner-sigma (frontend/tag_pose.h); the loop is
// pipeline/detect.h's DetectFrames, the one `ofsfuse run` uses. --pose planar (default)
// replaces the body-tag PnP by the planar 3-DoF fit of frontend/planar_pnp.h (x, y, yaw with T_CG
// fixed and the tag heights known), the more accurate one (planar_pnp_test, frame_renderer_test;
// bench/README.md). Progress every 10% on stderr; frames without a fix are reported on stderr
// and skipped. Writes camera.csv with covariance and a sidecar camera.csv.json.
// Several robots (markers.yaml with `robots`, docs/multi_robot.md "Detection"): a fix per
// visible robot per frame, all from the frame's one T_CG; camera.csv gets a robot column and
// camera_frames.csv (beside --out, or --camera-frames) each frame's shared T_CG error.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "apps/live_flags.h"
#include "core/error.h"
#include "io/files.h"
#include "io/output_set.h"
#include "io/robots.h"
#include "frontend/markers.h"
#include "pipeline/detect.h"
#include "pipeline/detect_live.h"

namespace ofsfuse {
namespace {

struct DetectArgs {
  std::string intrinsics, markers, frames, out;
  frontend::AprilTagOptions tag;
  frontend::PnpOptions pnp = pipeline::DefaultDetectPnp();
  frontend::RoiOptions roi;
  bool fixed_ground = false;
  double max_tilt_deg = 5.0;
  std::string pose = "planar";  // planar | 6dof
  bool quiet = false;           // no per-frame lines or summary (warnings still)
  pipeline::LiveCameraConfig live;  // --live SOURCE
  std::string udp;
  std::string camera_frames;  // several robots: camera_frames.csv (default: beside --out)
};

// Several robots: camera_frames.csv beside --out unless --camera-frames.
std::string CameraFramesPath(const DetectArgs& args) {
  if (!args.camera_frames.empty()) return args.camera_frames;
  return (std::filesystem::path(args.out).parent_path() / "camera_frames.csv").string();
}

// Several robots: warnings for the robots not fixed, a line per fix; the fixes with their robot.
std::vector<io::RobotFix> RobotFixes(const pipeline::DetectResult& r, bool quiet) {
  for (const pipeline::RejectedFrame& f : r.rejected) {
    std::fprintf(stderr, "warning: %s (t=%g): %s, no fix\n", f.file.c_str(), f.t, f.reason.c_str());
  }
  std::vector<io::RobotFix> fixes;
  for (size_t k = 0; k < r.fixes.size(); ++k) {
    const std::string& robot = r.robots[r.fix_robot[k]];
    fixes.push_back({robot, r.fixes[k]});
    if (quiet) continue;
    const pipeline::FixStats& s = r.fix_stats[k];
    std::fprintf(stderr, "t=%g robot %s: body %d/%d corners, rms %.3f px\n", r.fixes[k].t,
                 robot.c_str(), s.body_corners_used, s.body_corners_seen, s.body_rms_px);
  }
  return fixes;
}

// The options of the library loop (pipeline/detect.h) from the flags.
pipeline::DetectOptions ToDetectOptions(const DetectArgs& args) {
  pipeline::DetectOptions o;
  o.tag = args.tag;
  o.pnp = args.pnp;
  o.roi = args.roi;
  o.planar = args.pose == "planar";
  o.fixed_ground = args.fixed_ground;
  o.max_tilt_deg = args.max_tilt_deg;
  return o;
}

// The run's inputs and outputs (several robots: camera_frames.csv too).
void AddPaths(const DetectArgs& args, bool robots, io::OutputSet* outputs) {
  outputs->AddInput("--intrinsics", args.intrinsics);
  outputs->AddInput("--markers", args.markers);
  outputs->AddInput("--frames", args.frames);
  outputs->AddOutput("--out", args.out);
  outputs->AddOutput("--out (sidecar)", io::SidecarPath(args.out));
  if (robots) outputs->AddOutput("--camera-frames", CameraFramesPath(args));
  outputs->CheckPaths();
}

void RunDetect(const DetectArgs& args) {
  {
    io::OutputSet paths("detect");  // the paths first, before markers.yaml is read
    AddPaths(args, false, &paths);
  }
  const bool robots = !frontend::ReadMarkersYaml(args.markers).robots.empty();
  if (!robots && !args.camera_frames.empty()) {
    throw InputError("--camera-frames: only for a markers.yaml with `robots` (several robots)");
  }
  io::OutputSet outputs("detect");
  AddPaths(args, robots, &outputs);
  const std::vector<pipeline::FrameRef> frames = pipeline::ReadFramesCsv(args.frames);
  const pipeline::DetectOptions options = ToDetectOptions(args);
  const pipeline::DetectResult r =
      pipeline::DetectFrames(frames, args.intrinsics, args.markers, options,
                             args.quiet ? nullptr : &std::cerr);
  int no_ground = 0, no_body = 0, tilted = 0;
  if (robots) {
    for (const pipeline::RejectedFrame& f : r.rejected) {
      no_ground += f.kind == pipeline::RejectedFrame::kNoGround;
      no_body += f.kind == pipeline::RejectedFrame::kNoBody;
    }
    outputs.Stage(args.out, io::RobotCameraCsvText(args.out, RobotFixes(r, args.quiet)));
    std::vector<io::FrameError> shared;
    for (const pipeline::SharedFrameError& e : r.shared) shared.push_back({e.t, e.cov});
    const std::string frames_path = CameraFramesPath(args);
    outputs.Stage(frames_path, io::CameraFramesCsvText(frames_path, shared));
  }
  // One line per frame, in frame order (the times are strictly increasing): the fix's quality
  // or why there is none.
  size_t i_fix = 0, i_rejected = 0;
  for (int k = 1; !robots && k <= r.frames; ++k) {
    if (i_rejected < r.rejected.size() &&
        (i_fix == r.fixes.size() || r.rejected[i_rejected].t < r.fixes[i_fix].t)) {
      const pipeline::RejectedFrame& f = r.rejected[i_rejected++];
      no_ground += f.kind == pipeline::RejectedFrame::kNoGround;
      no_body += f.kind == pipeline::RejectedFrame::kNoBody;
      tilted += f.kind == pipeline::RejectedFrame::kTilted;
      std::fprintf(stderr, "warning: %s (t=%g): %s, no fix\n", f.file.c_str(), f.t,
                   f.reason.c_str());
    } else if (i_fix < r.fixes.size()) {
      const pipeline::FixStats& s = r.fix_stats[i_fix];
      if (args.quiet) {
        ++i_fix;
        continue;
      }
      std::fprintf(stderr,
                   "[%d/%d] t=%g: %d tags, body %d/%d corners, rms %.3f px, tilt %.2f deg\n", k,
                   r.frames, r.fixes[i_fix++].t, s.tags, s.body_corners_used,
                   s.body_corners_seen, s.body_rms_px, s.tilt_deg);
    }
  }
  if (!robots) outputs.Stage(args.out, io::CameraCsvText(args.out, r.fixes));
  nlohmann::json config = pipeline::DetectOptionsJson(options);  // what changes the fixes
  config["intrinsics"] = args.intrinsics;
  config["markers"] = args.markers;
  config["frames"] = args.frames;
  config["family"] = r.family;
  config["nthreads"] = args.tag.nthreads;
  nlohmann::json summary = {{"frames", r.frames},
                            {"fixes", r.fixes.size()},
                            {"no_ground", no_ground},
                            {"no_body", no_body},
                            {"tilted", tilted},
                            {"mean_body_rms_px", r.mean_body_rms_px}};
  if (robots) {
    summary["robots"] = r.robots;
    summary["shared_frames"] = r.shared.size();
    summary["no_body"] = no_body;  // robot-frames without a fix
  }
  outputs.Stage(io::SidecarPath(args.out), io::SidecarJsonText(config, summary));
  outputs.Commit();
  if (args.quiet) return;
  if (robots) {
    std::fprintf(stderr,
                 "detect: %zu fixes of %zu robots from %d frames (%d without ground, %d robot "
                 "fixes missing), %zu frames with a shared T_CG error; wrote %s, %s\n",
                 r.fixes.size(), r.robots.size(), r.frames, no_ground, no_body, r.shared.size(),
                 args.out.c_str(), CameraFramesPath(args).c_str());
    return;
  }
  std::fprintf(stderr,
               "detect: %zu fixes from %d frames (%d without ground, %d without body, %d "
               "tilted); wrote %s\n",
               r.fixes.size(), r.frames, no_ground, no_body, tilted, args.out.c_str());
}

void SetupDetect(CLI::App& app) {
  auto args = std::make_shared<DetectArgs>();
  CLI::App* cmd = app.add_subcommand(
      "detect", "AprilTag camera fixes: frames -> camera.csv (T_GB with covariance)");
  cmd->add_option("--intrinsics", args->intrinsics, "camera.yaml (OpenCV FileStorage)")->required();
  cmd->add_option("--markers", args->markers, "markers.yaml")->required();
  cmd->add_flag("--quiet", args->quiet,
                "no per-frame lines or summary on stderr (warnings are still printed; "
                "--frames only)");
  auto* frames = cmd->add_option("--frames", args->frames, "frames.csv: t,file");
  auto* live = cmd->add_option("--live", args->live.source,
                               "live source: a V4L2 device (/dev/video0), a video file or a "
                               "frames.csv replayed at --rate (docs/live.md)");
  frames->excludes(live);
  cmd->add_option("--out", args->out,
                  "camera.csv to write (with --live: a stream, one row per fix as it is solved)");
  cmd->add_option("--camera-frames", args->camera_frames,
                  "several robots (markers.yaml `robots`): camera_frames.csv to write, each "
                  "frame's shared T_CG error (default: beside --out; docs/multi_robot.md)");
  cmd->add_option("--udp", args->udp, "with --live: send each fix row as one datagram to HOST:PORT");
  AddLiveSourceFlags(cmd, &args->live, /*with_rate=*/true);
  AddRoiFlags(cmd, &args->roi);
  cmd->add_option("--quad-decimate", args->tag.quad_decimate,
                  "detect quads on an image decimated by this factor (1 = full resolution, best corners)")
      ->check(CLI::Range(1.0, 16.0))
      ->capture_default_str();
  cmd->add_option("--quad-sigma", args->tag.quad_sigma, "Gaussian blur of the quad image, px")
      ->check(CLI::Range(-10.0, 10.0))
      ->capture_default_str();
  cmd->add_option("--nthreads", args->tag.nthreads, "detector threads")->check(CLI::Range(1, 256))
      ->capture_default_str();
  cmd->add_option("--refine-edges", args->tag.refine_edges,
                  "snap quad edges to gradients (useful when decimating)")
      ->capture_default_str();
  cmd->add_option("--decode-sharpening", args->tag.decode_sharpening,
                  "sharpening of the decoded payload")
      ->check(CLI::Range(0.0, 10.0))
      ->capture_default_str();
  cmd->add_option("--corner-sigma", args->pnp.corner_sigma_px,
                  "corner sigma, px per axis: sets the fix covariance (default: a lab's errors, "
                  "docs/lab_errors.md; 0.3 = corner noise only, for ideal rendered frames)")
      ->check(CLI::Range(1e-3, 100.0))
      ->capture_default_str();
  cmd->add_option("--ransac-threshold", args->pnp.ransac_threshold_px,
                  "corner outlier threshold, px")
      ->check(CLI::Range(1e-2, 1000.0))
      ->capture_default_str();
  cmd->add_flag("--fixed-ground", args->fixed_ground,
                "estimate T_GC once, from the first frame with ground tags, and keep it");
  cmd->add_option("--max-tilt-deg", args->max_tilt_deg,
                  "drop a fix whose body z axis is tilted more than this from the table normal")
      ->check(CLI::Range(0.0, 90.0))
      ->capture_default_str();
  cmd->add_option("--pose", args->pose,
                  "body pose: planar (3-DoF fit with T_CG fixed and known tag heights) | 6dof "
                  "(PnP, then projected onto the plane)")
      ->capture_default_str();
  cmd->callback([args]() {
    if (args->pose != "planar" && args->pose != "6dof")
      throw InputError("--pose: expected planar or 6dof, got '" + args->pose + "'");
    if (args->live.source.empty()) {
      if (args->frames.empty()) throw InputError("detect: give --frames frames.csv or --live SOURCE");
      if (args->out.empty()) throw InputError("detect: --out is required with --frames");
      if (!args->udp.empty()) throw InputError("detect: --udp needs --live");
      RunDetect(*args);
      return;
    }
    pipeline::DetectLiveConfig c;
    c.camera = args->live;
    c.camera.intrinsics = args->intrinsics;
    c.camera.markers = args->markers;
    c.camera.detector.detect = ToDetectOptions(*args);
    c.out = args->out;
    c.udp = args->udp;
    const int code = pipeline::RunDetectLive(c);
    if (code != 0) std::exit(code);
  });
}

const bool registered = RegisterCommand(&SetupDetect);

}  // namespace
}  // namespace ofsfuse
