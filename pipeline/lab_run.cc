#include "pipeline/lab_run.h"

#include <filesystem>

#include "io/files.h"
#include "sim/exposure.h"

namespace ofsfuse::pipeline {
namespace {

nlohmann::json MarkersJson(const frontend::MarkerMap& m) {
  nlohmann::json a = nlohmann::json::array();
  for (const frontend::Marker& t : m.tags)
    a.push_back({{"id", t.id}, {"x", t.position.x()}, {"y", t.position.y()}, {"z", t.position.z()},
                 {"yaw", t.yaw_rad}});
  return a;
}

}  // namespace

Eigen::Isometry3d SimulatedCameraPose(double height_m) {
  return frontend::DownwardCameraPose(height_m, 0.012, -0.008, 0.02);
}

LabRun RenderLabRun(const std::string& dir, const sim::SimRun& run,
                    const frontend::CameraIntrinsics& camera, const frontend::MarkerMap& markers,
                    const Eigen::Isometry3d& T_GC, frontend::RenderOptions options,
                    const frontend::LabErrorOptions& lab, std::ostream* log, bool write_files) {
  options.gain_sd = lab.lighting * lab.gain_sd;
  options.offset_sd = lab.lighting * lab.offset_sd_grey;
  if (lab.lighting > 0.0) options.vignetting += lab.lighting * (lab.vignetting - options.vignetting);
  const frontend::CameraIntrinsics render_camera = frontend::RenderIntrinsics(camera, lab);
  const frontend::MarkerMap true_markers = frontend::TrueMarkers(markers, lab);
  const frontend::FrameRenderer renderer(render_camera, T_GC, true_markers, options);
  std::vector<std::pair<double, SE2d>> poses;
  frontend::RenderedRunOptions files;
  files.written_camera = &camera;
  files.written_markers = &markers;
  const double exposure = frontend::ExposureTime(lab);
  for (std::size_t j = 0; j < run.camera.size(); ++j) {
    poses.emplace_back(run.camera[j].t, run.camera_truth[j]);
    files.exposure.push_back(
        sim::ExposurePoses(run.truth, run.camera[j].t, run.camera_truth[j], exposure));
  }
  LabRun out;
  out.lab = {{"seed", lab.seed},
             {"calibration", lab.calibration},
             {"survey", lab.survey},
             {"placement", lab.placement},
             {"exposure_s", exposure},
             {"lighting", lab.lighting},
             {"gain_sd", options.gain_sd},
             {"offset_sd_grey", options.offset_sd},
             {"vignetting", options.vignetting},
             {"render_fx", render_camera.K(0, 0)},
             {"render_fy", render_camera.K(1, 1)},
             {"render_cx", render_camera.K(0, 2)},
             {"render_cy", render_camera.K(1, 2)},
             {"render_k1", render_camera.dist.total() ? render_camera.dist.at<double>(0) : 0.0},
             {"true_markers", MarkersJson(true_markers)}};
  out.files = frontend::RenderRunFrames(dir, renderer, poses, log, files);
  if (write_files) {
    namespace fs = std::filesystem;
    const fs::path d(dir);
    io::WriteFileAtomic((d / "frames.csv").string(), out.files.frames_csv);
    io::WriteFileAtomic((d / "frames_truth.csv").string(), out.files.frames_truth_csv);
    io::WriteFileAtomic((d / "camera.yaml").string(), out.files.camera_yaml);
    io::WriteFileAtomic((d / "markers.yaml").string(), out.files.markers_yaml);
  }
  return out;
}

}  // namespace ofsfuse::pipeline
