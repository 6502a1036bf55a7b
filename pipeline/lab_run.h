// The rendered frames of a simulated run with a real lab's errors (frontend/lab_errors.h): what
// `ofsfuse simulate --images` writes, as a library call (bench/lab_errors.cc, tests).
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>

#include "frontend/camera_model.h"
#include "frontend/frame_renderer.h"
#include "frontend/lab_errors.h"
#include "frontend/markers.h"
#include "sim/formation.h"
#include "sim/simulator.h"

namespace ofsfuse::pipeline {

struct LabRun {
  // The frames written and the texts of frames.csv, frames_truth.csv, camera.yaml, markers.yaml
  // (written into dir too when RenderLabRun's write_files).
  frontend::RenderedRunFiles files;
  nlohmann::json lab;  // the realised errors (sidecar "lab_errors": render intrinsics, true tags)
};

// The simulated camera's mounting: looking down from height_m above the table with a small,
// fixed mounting error (tilts 0.012, -0.008 rad, yaw 0.02 rad).
Eigen::Isometry3d SimulatedCameraPose(double height_m);

// Renders the frame of every fix of `run` at its true pose (run.camera_truth) into dir
// (WriteRenderedRun): with the intrinsics RenderIntrinsics(camera, lab), the tags at
// TrueMarkers(markers, lab), the motion over ExposureTime(lab) (sim::ExposurePoses), the
// lighting change of `lab` on top of `options`; camera.yaml and markers.yaml hold `camera` and
// `markers` (the calibrated and surveyed ones). write_files = false: only the images are written,
// the other files are returned for the caller to stage (`simulate`).
LabRun RenderLabRun(const std::string& dir, const sim::SimRun& run,
                    const frontend::CameraIntrinsics& camera, const frontend::MarkerMap& markers,
                    const Eigen::Isometry3d& T_GC, frontend::RenderOptions options,
                    const frontend::LabErrorOptions& lab, std::ostream* log,
                    bool write_files = true);

// Several robots (ofsfuse simulate --robots N --images): one frame per camera frame of `run`
// with every robot at its true pose (run.robots[r].camera_truth[j]; markers: a map with
// `robots` in run.names' order, frontend::FormationMarkers), the same lab errors as
// RenderLabRun (motion blur: each robot's own motion over the exposure). files.frames_truth_csv
// is empty (the truth is truth_<robot>.csv); the images are written, the other texts returned.
LabRun RenderFormationLabRun(const std::string& dir, const sim::FormationRun& run,
                             const frontend::CameraIntrinsics& camera,
                             const frontend::MarkerMap& markers, const Eigen::Isometry3d& T_GC,
                             frontend::RenderOptions options, const frontend::LabErrorOptions& lab,
                             std::ostream* log);

}  // namespace ofsfuse::pipeline
