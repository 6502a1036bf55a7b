// ofsfuse detect --intrinsics camera.yaml --markers markers.yaml --frames frames.csv --out camera.csv
// ofsfuse detect --intrinsics camera.yaml --markers markers.yaml --live SOURCE [--out camera.csv]
//                [--udp HOST:PORT] [--rate realtime|max|X] [--workers N] [--queue N] [--times CSV]
//                [--width W --height H --fps F] [--exposure-offset S] [--time-offset S]
//   (pipeline/detect_live.h: a device, a video or a frames.csv, fixes streamed as they come)
// For each frame (frames.csv: t,file; file relative to frames.csv's folder): AprilTag detection,
// ground-tag PnP -> T_CG, body-tag PnP -> T_CB, T_GB = T_CG^-1 T_CB projected onto the plane, with
// the covariance propagated from --corner-sigma (frontend/tag_pose.h). --pose planar (default)
// replaces the body-tag PnP by the planar 3-DoF fit of frontend/planar_pnp.h (x, y, yaw with T_CG
// fixed and the tag heights known), the more accurate one (planar_pnp_test, frame_renderer_test;
// bench/README.md). Frames without a fix are
// reported on stderr and skipped. Writes camera.csv with covariance and a sidecar camera.csv.json.
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <fmt/core.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "apps/commands.h"
#include "apps/live_flags.h"
#include "core/error.h"
#include "frontend/apriltag_detector.h"
#include "frontend/camera_model.h"
#include "frontend/markers.h"
#include "frontend/planar_pnp.h"
#include "frontend/tag_pose.h"
#include "io/csv.h"
#include "io/files.h"
#include "io/output_set.h"
#include "pipeline/detect_live.h"

namespace ofsfuse {
namespace {

struct DetectArgs {
  std::string intrinsics, markers, frames, out;
  frontend::AprilTagOptions tag;
  frontend::PnpOptions pnp;
  bool fixed_ground = false;
  double max_tilt_deg = 5.0;
  std::string pose = "planar";  // planar | 6dof
  pipeline::LiveCameraConfig live;  // --live SOURCE
  std::string udp;
};

struct Frame {
  double t = 0.0;
  std::string file;
};

std::vector<Frame> ReadFramesCsv(const std::string& path) {
  const std::string text = io::ReadFile(path);
  const std::filesystem::path base = std::filesystem::path(path).parent_path();
  io::csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) throw InputError(path + ":1:1: empty file, expected header t,file");
  const io::csv::Header header = io::csv::ParseHeader(line, path, line_no);
  const int col_t = header.Find("t"), col_file = header.Find("file");
  if (col_t < 0 || col_file < 0 || header.fields.size() != 2)
    throw InputError(path + ":1:1: expected the header t,file");
  std::vector<Frame> frames;
  std::vector<io::csv::Field> fields;
  while (lines.Next(&line, &line_no)) {
    io::csv::SplitFields(line, &fields);
    if (fields.size() != 2)
      io::csv::Fail(path, line_no, 1, "expected 2 fields (t,file)", line);
    Frame f;
    f.t = io::csv::ParseDouble(path, line_no, fields[col_t], "t");
    if (!frames.empty() && !(f.t > frames.back().t))
      io::csv::Fail(path, line_no, fields[col_t].column, "t must be strictly increasing",
                    fields[col_t].text);
    if (fields[col_file].text.empty())
      io::csv::Fail(path, line_no, fields[col_file].column, "empty file name", "");
    const std::filesystem::path p(std::string(fields[col_file].text));
    f.file = p.is_absolute() ? p.string() : (base / p).string();
    frames.push_back(f);
  }
  if (frames.empty()) throw InputError(path + ": no frames");
  return frames;
}

void RunDetect(const DetectArgs& args) {
  io::OutputSet outputs("detect");
  outputs.AddInput("--intrinsics", args.intrinsics);
  outputs.AddInput("--markers", args.markers);
  outputs.AddInput("--frames", args.frames);
  outputs.AddOutput("--out", args.out);
  outputs.AddOutput("--out (sidecar)", io::SidecarPath(args.out));
  outputs.CheckPaths();
  const frontend::CameraIntrinsics camera = frontend::ReadCameraYaml(args.intrinsics);
  const frontend::MarkerMap markers = frontend::ReadMarkersYaml(args.markers);
  const std::vector<Frame> frames = ReadFramesCsv(args.frames);
  frontend::AprilTagOptions tag_options = args.tag;
  tag_options.family = markers.family;
  frontend::AprilTagDetector detector(tag_options);
  if (args.pose != "planar" && args.pose != "6dof")
    throw InputError("--pose: expected planar or 6dof, got '" + args.pose + "'");
  const bool planar = args.pose == "planar";
  frontend::PlanarPnpOptions planar_options;
  planar_options.corner_sigma_px = args.pnp.corner_sigma_px;
  planar_options.outlier_threshold_px = args.pnp.ransac_threshold_px;

  std::vector<CameraFix> fixes;
  std::optional<frontend::ObjectPose> ground;  // the latest T_CG
  bool ground_from_this_frame = false;
  int no_ground = 0, no_body = 0, tilted = 0;
  double sum_rms = 0.0;
  for (size_t i = 0; i < frames.size(); ++i) {
    const Frame& f = frames[i];
    const cv::Mat grey = cv::imread(f.file, cv::IMREAD_GRAYSCALE);
    if (grey.empty()) throw InputError(f.file + ": cannot read image (frame " + std::to_string(i + 1) + ")");
    if (grey.cols != camera.width || grey.rows != camera.height)
      throw InputError(fmt::format("{}: image is {}x{}, {} says {}x{}", f.file, grey.cols, grey.rows,
                                   args.intrinsics, camera.width, camera.height));
    const std::vector<frontend::TagDetection> dets = detector.Detect(grey);
    ground_from_this_frame = false;
    if (!(args.fixed_ground && ground)) {
      auto g = frontend::SolveTagPnp(dets, markers, frontend::MarkerFrame::kGround, camera, args.pnp);
      if (g) {
        ground = g;
        ground_from_this_frame = true;
      }
    }
    if (!ground) {
      ++no_ground;
      std::fprintf(stderr, "warning: %s (t=%g): no ground tag seen yet, no fix\n", f.file.c_str(), f.t);
      continue;
    }
    CameraFix c;
    c.t = f.t;
    c.has_cov = true;
    int body_used = 0, body_seen = 0;
    double body_rms = 0.0, tilt_deg = 0.0;
    if (planar) {
      // T_CG reused from an earlier frame (or fixed) is treated as exact, as below.
      const auto body = frontend::SolvePlanarPnp(dets, markers, camera, *ground, planar_options,
                                                 ground_from_this_frame);
      if (!body) {
        ++no_body;
        std::fprintf(stderr, "warning: %s (t=%g): no body tag, no fix\n", f.file.c_str(), f.t);
        continue;
      }
      for (const frontend::TagDetection& d : dets) {
        const frontend::Marker* m = markers.Find(d.id);
        body_seen += (m && m->frame == frontend::MarkerFrame::kBody) ? 4 : 0;
      }
      c.T_GB = body->T_GB;
      c.cov = body->cov;
      body_used = body->num_corners;
      body_rms = body->rms_px;
    } else {
      const auto body =
          frontend::SolveTagPnp(dets, markers, frontend::MarkerFrame::kBody, camera, args.pnp);
      if (!body) {
        ++no_body;
        std::fprintf(stderr, "warning: %s (t=%g): no body tag, no fix\n", f.file.c_str(), f.t);
        continue;
      }
      // A T_CG reused from an earlier frame (or fixed) is treated as exact here: its error is
      // common to the fixes that share it, which independent per-fix covariances cannot express.
      const frontend::PlanarFix fix =
          frontend::ComposePlanarFix(*ground, *body, ground_from_this_frame);
      if (fix.tilt_rad > args.max_tilt_deg * kPi / 180.0) {
        ++tilted;
        std::fprintf(stderr, "warning: %s (t=%g): body tilt %.2f deg > %.2f deg, fix dropped\n",
                     f.file.c_str(), f.t, fix.tilt_rad * 180.0 / kPi, args.max_tilt_deg);
        continue;
      }
      c.T_GB = fix.T_GB;
      c.cov = fix.cov;
      body_used = body->num_inliers;
      body_seen = body->num_corners;
      body_rms = body->rms_px;
      tilt_deg = fix.tilt_rad * 180.0 / kPi;
    }
    fixes.push_back(c);
    sum_rms += body_rms;
    std::fprintf(stderr, "[%zu/%zu] t=%g: %zu tags, body %d/%d corners, rms %.3f px, tilt %.2f deg\n",
                 i + 1, frames.size(), f.t, dets.size(), body_used, body_seen, body_rms, tilt_deg);
  }
  outputs.Stage(args.out, io::CameraCsvText(args.out, fixes));
  nlohmann::json config = {{"intrinsics", args.intrinsics},
                           {"markers", args.markers},
                           {"frames", args.frames},
                           {"family", tag_options.family},
                           {"quad_decimate", tag_options.quad_decimate},
                           {"quad_sigma", tag_options.quad_sigma},
                           {"nthreads", tag_options.nthreads},
                           {"refine_edges", tag_options.refine_edges},
                           {"decode_sharpening", tag_options.decode_sharpening},
                           {"corner_sigma_px", args.pnp.corner_sigma_px},
                           {"ransac_threshold_px", args.pnp.ransac_threshold_px},
                           {"fixed_ground", args.fixed_ground},
                           {"max_tilt_deg", args.max_tilt_deg},
                           {"pose", args.pose}};
  nlohmann::json summary = {{"frames", frames.size()},
                            {"fixes", fixes.size()},
                            {"no_ground", no_ground},
                            {"no_body", no_body},
                            {"tilted", tilted},
                            {"mean_body_rms_px", fixes.empty() ? 0.0 : sum_rms / fixes.size()}};
  outputs.Stage(io::SidecarPath(args.out), io::SidecarJsonText(config, summary));
  outputs.Commit();
  std::fprintf(stderr, "detect: %zu fixes from %zu frames (%d without ground, %d without body, %d tilted); wrote %s\n",
               fixes.size(), frames.size(), no_ground, no_body, tilted, args.out.c_str());
}

void SetupDetect(CLI::App& app) {
  auto args = std::make_shared<DetectArgs>();
  CLI::App* cmd = app.add_subcommand(
      "detect", "AprilTag camera fixes: frames -> camera.csv (T_GB with covariance)");
  cmd->add_option("--intrinsics", args->intrinsics, "camera.yaml (OpenCV FileStorage)")->required();
  cmd->add_option("--markers", args->markers, "markers.yaml")->required();
  auto* frames = cmd->add_option("--frames", args->frames, "frames.csv: t,file");
  auto* live = cmd->add_option("--live", args->live.source,
                               "live source: a V4L2 device (/dev/video0), a video file or a "
                               "frames.csv replayed at --rate (docs/live.md)");
  frames->excludes(live);
  cmd->add_option("--out", args->out,
                  "camera.csv to write (with --live: a stream, one row per fix as it is solved)");
  cmd->add_option("--udp", args->udp, "with --live: send each fix row as one datagram to HOST:PORT");
  AddLiveSourceFlags(cmd, &args->live, /*with_rate=*/true);
  cmd->add_option("--quad-decimate", args->tag.quad_decimate,
                  "detect quads on an image decimated by this factor (1 = full resolution, best corners)")
      ->capture_default_str();
  cmd->add_option("--quad-sigma", args->tag.quad_sigma, "Gaussian blur of the quad image, px")
      ->capture_default_str();
  cmd->add_option("--nthreads", args->tag.nthreads, "detector threads")->capture_default_str();
  cmd->add_option("--refine-edges", args->tag.refine_edges,
                  "snap quad edges to gradients (useful when decimating)")
      ->capture_default_str();
  cmd->add_option("--decode-sharpening", args->tag.decode_sharpening,
                  "sharpening of the decoded payload")
      ->capture_default_str();
  cmd->add_option("--corner-sigma", args->pnp.corner_sigma_px,
                  "corner noise, px per axis: sets the fix covariance")
      ->capture_default_str();
  cmd->add_option("--ransac-threshold", args->pnp.ransac_threshold_px,
                  "corner outlier threshold, px")
      ->capture_default_str();
  cmd->add_flag("--fixed-ground", args->fixed_ground,
                "estimate T_GC once, from the first frame with ground tags, and keep it");
  cmd->add_option("--max-tilt-deg", args->max_tilt_deg,
                  "drop a fix whose body z axis is tilted more than this from the table normal")
      ->capture_default_str();
  cmd->add_option("--pose", args->pose,
                  "body pose: planar (3-DoF fit with T_CG fixed and known tag heights) | 6dof "
                  "(PnP, then projected onto the plane)")
      ->capture_default_str();
  cmd->callback([args]() {
    if (args->live.source.empty()) {
      if (args->frames.empty()) throw InputError("detect: give --frames frames.csv or --live SOURCE");
      if (args->out.empty()) throw InputError("detect: --out is required with --frames");
      if (!args->udp.empty()) throw InputError("detect: --udp needs --live");
      RunDetect(*args);
      return;
    }
    if (args->pose != "planar" && args->pose != "6dof")
      throw InputError("--pose: expected planar or 6dof, got '" + args->pose + "'");
    pipeline::DetectLiveConfig c;
    c.camera = args->live;
    c.camera.intrinsics = args->intrinsics;
    c.camera.markers = args->markers;
    c.camera.detector.detect.tag = args->tag;
    c.camera.detector.detect.pnp = args->pnp;
    c.camera.detector.detect.planar = args->pose == "planar";
    c.camera.detector.detect.fixed_ground = args->fixed_ground;
    c.camera.detector.detect.max_tilt_deg = args->max_tilt_deg;
    c.out = args->out;
    c.udp = args->udp;
    const int code = pipeline::RunDetectLive(c);
    if (code != 0) std::exit(code);
  });
}

const bool registered = RegisterCommand(&SetupDetect);

}  // namespace
}  // namespace ofsfuse
