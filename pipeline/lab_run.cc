#include "pipeline/lab_run.h"

#include <filesystem>
#include <stdexcept>

#include <fmt/core.h>
#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "frontend/camera_calibration.h"
#include "io/files.h"
#include "sim/exposure.h"

namespace ofsfuse::pipeline {

Eigen::Isometry3d SimulatedCameraPose(double height_m) {
  return frontend::DownwardCameraPose(height_m, 0.012, -0.008, 0.02);
}

namespace {

nlohmann::json MarkersJson(const frontend::MarkerMap& m) {
  nlohmann::json a = nlohmann::json::array();
  for (const frontend::Marker& t : m.tags)
    a.push_back({{"id", t.id}, {"x", t.position.x()}, {"y", t.position.y()}, {"z", t.position.z()},
                 {"yaw", t.yaw_rad}});
  return a;
}

// The lighting of `lab` on top of options.
frontend::RenderOptions LabLighting(frontend::RenderOptions options,
                                    const frontend::LabErrorOptions& lab) {
  options.gain_sd = lab.lighting * lab.gain_sd;
  options.offset_sd = lab.lighting * lab.offset_sd_grey;
  if (lab.lighting > 0.0) options.vignetting += lab.lighting * (lab.vignetting - options.vignetting);
  return options;
}

// The realised errors (the sidecar's "lab_errors").
nlohmann::json LabJson(const frontend::LabErrorOptions& lab, const frontend::RenderOptions& options,
                       const frontend::CameraIntrinsics& render_camera,
                       const frontend::MarkerMap& true_markers, double exposure) {
  return {{"seed", lab.seed},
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
}

}  // namespace

LabRun RenderLabRun(const std::string& dir, const sim::SimRun& run,
                    const frontend::CameraIntrinsics& camera, const frontend::MarkerMap& markers,
                    const Eigen::Isometry3d& T_GC, frontend::RenderOptions options,
                    const frontend::LabErrorOptions& lab, std::ostream* log, bool write_files) {
  options = LabLighting(options, lab);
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
  out.lab = LabJson(lab, options, render_camera, true_markers, exposure);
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

LabRun RenderFormationLabRun(const std::string& dir, const sim::FormationRun& run,
                             const frontend::CameraIntrinsics& camera,
                             const frontend::MarkerMap& markers, const Eigen::Isometry3d& T_GC,
                             frontend::RenderOptions options, const frontend::LabErrorOptions& lab,
                             std::ostream* log) {
  namespace fs = std::filesystem;
  if (markers.robots != run.names)
    throw InputError("simulate --robots --images: markers.yaml must have the robots " +
                     fmt::format("{}", fmt::join(run.names, ", ")) + " under `robots:`, in order");
  options = LabLighting(options, lab);
  const frontend::CameraIntrinsics render_camera = frontend::RenderIntrinsics(camera, lab);
  const frontend::MarkerMap true_markers = frontend::TrueMarkers(markers, lab);
  const frontend::FrameRenderer renderer(render_camera, T_GC, true_markers, options);
  const double exposure = frontend::ExposureTime(lab);
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "frames", ec);
  if (ec) throw std::runtime_error(dir + "/frames: cannot create: " + ec.message());
  LabRun out;
  out.lab = LabJson(lab, options, render_camera, true_markers, exposure);
  std::string csv = "t,file\n";
  const size_t n_robots = run.robots.size(), n_frames = run.frames.size();
  for (size_t j = 0; j < n_frames; ++j) {
    const double t = run.frames[j].t;
    std::vector<SE2d> mid;
    std::vector<std::vector<SE2d>> own;  // per robot, its poses over the exposure
    size_t samples = 1;
    for (size_t r = 0; r < n_robots; ++r) {
      mid.push_back(run.robots[r].camera_truth[j]);
      own.push_back(sim::ExposurePoses(run.robots[r].truth, t, mid.back(), exposure));
      samples = std::max(samples, own.back().size());
    }
    // Sample k of the exposure: each robot's pose in the sub-interval holding k's centre.
    std::vector<std::vector<SE2d>> poses(samples, std::vector<SE2d>(n_robots));
    for (size_t k = 0; k < samples; ++k)
      for (size_t r = 0; r < n_robots; ++r)
        poses[k][r] = own[r][(2 * k + 1) * own[r].size() / (2 * samples)];
    frontend::RenderedFrame f;
    f.t = t;
    f.T_GB = mid.front();
    f.file = fmt::format("frames/{:06d}.png", j);
    for (int id : renderer.VisibleTagsRobots(mid)) {
      const frontend::Marker* m = renderer.markers().Find(id);
      (m->frame == frontend::MarkerFrame::kBody ? f.body_tags_visible : f.ground_tags_visible)++;
    }
    const std::string path = (fs::path(dir) / f.file).string();
    if (!cv::imwrite(path, renderer.RenderRobots(poses, j)))
      throw std::runtime_error(path + ": cannot write");
    csv += fmt::format("{:.9g},{}\n", t, f.file);
    if (log) {
      *log << fmt::format("[{}/{}] t={:.3f}: body tags {}/{}, ground tags {}\n", j + 1, n_frames, t,
                          f.body_tags_visible, 3 * n_robots, f.ground_tags_visible);
      if (f.body_tags_visible < static_cast<int>(n_robots) || f.ground_tags_visible == 0)
        *log << "warning: " << f.file << " (t=" << t << "): fewer body tags than robots or no "
             << "ground tag in view: some fixes will be missing\n";
    }
    out.files.frames.push_back(f);
  }
  out.files.frames_csv = csv;
  out.files.camera_yaml = frontend::CameraYamlText(camera);
  out.files.markers_yaml = frontend::FormatMarkersYaml(markers);
  return out;
}

}  // namespace ofsfuse::pipeline
