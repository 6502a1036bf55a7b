// A real lab's error sources for rendered runs (ofsfuse simulate --images; docs/lab_errors.md):
// what makes a real camera's fixes millimetres, not the 0.03 mm of ideal rendered frames, off.
//  - calibration: the intrinsics written to camera.yaml (used for detection) are the nominal
//    ones; the frames are rendered with nominal + N(0, sd) (fx, fy, cx, cy, k1): a typical
//    Zhang calibration's error;
//  - survey: markers.yaml holds the surveyed ground tags; the renderer draws them at surveyed +
//    N(0, sd) (x, y, yaw): a tape/ruler survey's mm error, common to every frame of the run;
//  - placement: the body tags are glued within sub-mm to mm of where markers.yaml says
//    (x, y, yaw and height);
//  - motion blur: the robot moves during the exposure (the frame is the mean over it, stamped at
//    mid-exposure);
//  - lighting: a gain and an offset drawn per frame (auto exposure, mains flicker, people
//    walking by) and a stronger vignetting.
// Every source has a scale factor (0: off, 1: the defaults below); the random draws do not
// depend on the scales, so two runs that differ in one scale differ only in that source.
#pragma once

#include <cstdint>

#include "frontend/camera_model.h"
#include "frontend/markers.h"

namespace ofsfuse::frontend {

struct LabErrorOptions {
  // Calibration error (sd): the upper end of a typical chessboard calibration of a 720p camera
  // (fx/fy 0.5-1 px, cx/cy 1-2 px, k1 ~0.005).
  double fx_sd_px = 1.0, fy_sd_px = 1.0, cx_sd_px = 2.0, cy_sd_px = 2.0, k1_sd = 0.005;
  // Ground-tag survey (sd per axis; yaw of each tag): a tape-and-square survey.
  double ground_sd_m = 1.5e-3, ground_yaw_sd_rad = 0.005;  // 1.5 mm, 0.29 deg
  // Body-tag placement (sd per axis; yaw; height): tags glued by hand on the top plate.
  double body_sd_m = 0.7e-3, body_yaw_sd_rad = 0.0087, body_height_sd_m = 0.5e-3;  // 0.5 deg
  double exposure_s = 0.008;  // motion blur: the frame integrates the motion over this time
  // Lighting: per-frame gain (1 + gain_sd N(0,1)) and offset (offset_sd N(0,1) grey levels);
  // the vignetting used instead of RenderOptions' (0.15) when lighting is on.
  double gain_sd = 0.10, offset_sd_grey = 6.0, vignetting = 0.30;
  // Scale of each source: 0 off, 1 the defaults above. >= 0.
  double calibration = 1.0, survey = 1.0, placement = 1.0, blur = 1.0, lighting = 1.0;
  std::uint64_t seed = 1;  // realisation of the calibration, survey and placement errors
};

// All scales 0: today's ideal frames (the intrinsics and markers of the files, no motion blur,
// constant lighting).
LabErrorOptions IdealLab();

// The intrinsics the frames are rendered with: nominal + the calibration error.
CameraIntrinsics RenderIntrinsics(const CameraIntrinsics& nominal, const LabErrorOptions& lab);
// Where the tags really are: the ground tags of `surveyed` moved by the survey error, the body
// tags by the placement error (ids, sizes and order kept).
MarkerMap TrueMarkers(const MarkerMap& surveyed, const LabErrorOptions& lab);
// Exposure of a frame, s (exposure_s * blur).
double ExposureTime(const LabErrorOptions& lab);

}  // namespace ofsfuse::frontend
