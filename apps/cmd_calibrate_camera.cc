// ofsfuse calibrate-camera --images DIR|LIST --board 9x6 --square 0.025 --out camera.yaml
//                          [--fix-aspect-ratio] [--zero-tangent] [--fix-k3] [--corner-detector sb|classic]
// Zhang calibration (frontend/camera_calibration.h); progress and skipped images on stderr.
// Writes camera.yaml and its sidecar camera.yaml.json (options, RMS and per-view reprojection
// errors, intrinsics with sd) as one output set (io/output_set.h): never over an input image or
// list, nothing left behind by a failure or a signal.
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "apps/commands.h"
#include "core/error.h"
#include "frontend/camera_calibration.h"
#include "io/files.h"
#include "io/output_set.h"

namespace ofsfuse {
namespace {

struct CalibrateArgs {
  std::string images, board, out, detector = "sb";
  double square_m = 0.0;
  frontend::CalibrationOptions options;
  bool quiet = false;
};

void RunCalibrate(CalibrateArgs& args) {
  args.options.board = frontend::ParseBoardSize(args.board);
  args.options.square_m = args.square_m;
  args.options.detector = frontend::ParseCornerDetector(args.detector);
  const std::vector<std::string> images = frontend::ListCalibrationImages(args.images);
  io::OutputSet outputs("calibrate-camera");
  outputs.AddInput("--images", args.images);  // the folder or the list file
  for (const std::string& image : images) outputs.AddInput("--images", image);
  outputs.AddOutput("--out", args.out);
  outputs.AddOutput("--out (sidecar)", io::SidecarPath(args.out));
  outputs.CheckPaths();
  const frontend::CalibrationResult r = frontend::CalibrateCamera(images, args.options, args.quiet ? nullptr : &std::cerr);
  outputs.Stage(args.out, frontend::CameraYamlText(r, args.options));
  nlohmann::json config = frontend::CalibrationOptionsJson(args.options);
  config["command"] = "calibrate-camera";
  config["images"] = args.images;
  outputs.Stage(io::SidecarPath(args.out),
                io::SidecarJsonText(config, frontend::CalibrationSummaryJson(r, images.size())));
  outputs.Commit();
  if (args.quiet) return;
  std::fprintf(stderr, "%s\n", frontend::FormatCalibrationSummary(r, images.size()).c_str());
  std::fprintf(stderr, "calibrate-camera: wrote %s and %s\n", args.out.c_str(),
               io::SidecarPath(args.out).c_str());
}

void SetupCalibrate(CLI::App& app) {
  auto args = std::make_shared<CalibrateArgs>();
  CLI::App* cmd = app.add_subcommand(
      "calibrate-camera",
      "Zhang chessboard calibration (OpenCV), 5-parameter distortion, OpenCV FileStorage YAML out");
  cmd->add_flag("--quiet", args->quiet, "no progress or summary on stderr (errors still)");
  cmd->add_option("--images", args->images,
                  "directory of images, OpenCV image list (.xml/.yaml) or text list (one per line)")
      ->required();
  cmd->add_option("--board", args->board, "inner corners per row x per column, e.g. 9x6")
      ->required();
  cmd->add_option("--square", args->square_m,
                  "square edge, m (0.025 for 25 mm; above 0.5 m is refused as a unit slip)")
      ->required();
  cmd->add_option("--out", args->out, "camera.yaml to write (and its sidecar OUT.json)")->required();
  cmd->add_flag("--fix-aspect-ratio", args->options.fix_aspect_ratio,
                "CALIB_FIX_ASPECT_RATIO: fx = fy (square pixels)");
  cmd->add_flag("--zero-tangent", args->options.zero_tangent,
                "CALIB_ZERO_TANGENT_DIST: p1 = p2 = 0");
  cmd->add_flag("--fix-k3", args->options.fix_k3, "CALIB_FIX_K3: k3 = 0");
  cmd->add_option("--corner-detector", args->detector,
                  "sb: findChessboardCornersSB (fallback classic); classic: findChessboardCorners "
                  "+ cornerSubPix, as OpenCV's sample")
      ->capture_default_str();
  cmd->callback([args]() { RunCalibrate(*args); });
}

const bool registered = RegisterCommand(&SetupCalibrate);

}  // namespace
}  // namespace ofsfuse
