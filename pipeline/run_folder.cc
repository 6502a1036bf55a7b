#include "pipeline/run_folder.h"

#include <filesystem>

#include "core/error.h"

namespace ofsfuse::pipeline {
namespace fs = std::filesystem;

namespace {

std::string Join(const fs::path& dir, const char* name) { return (dir / name).string(); }

bool IsFile(const std::string& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

[[noreturn]] void Missing(const std::string& path, const std::string& why) {
  throw InputError(path + ": missing (" + why + ", see docs/run_folder.md)");
}

}  // namespace

const char* ToString(CameraSource s) {
  switch (s) {
    case CameraSource::kCameraCsv: return "camera.csv";
    case CameraSource::kFrames: return "frames";
    case CameraSource::kVideo: return "video";
  }
  return "camera.csv";
}

RunFolder ScanRunFolder(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw InputError(dir + ": not a directory (expected a run folder)");
  const fs::path d(dir);
  RunFolder r;
  r.dir = dir;
  r.rig = Join(d, "rig.yaml");
  r.ofs = Join(d, "ofs.csv");
  if (!IsFile(r.rig)) Missing(r.rig, "required in a run folder");
  if (!IsFile(r.ofs)) Missing(r.ofs, "required in a run folder");

  const std::string camera_csv = Join(d, "camera.csv");
  const std::string frames_csv = Join(d, "frames.csv");
  std::string video;
  for (const char* ext : {"mp4", "avi", "mkv", "mov"}) {
    const std::string v = (d / (std::string("video.") + ext)).string();
    if (IsFile(v)) {
      video = v;
      break;
    }
  }
  if (IsFile(camera_csv)) {
    r.camera_source = CameraSource::kCameraCsv;
    r.camera_csv = camera_csv;
    if (IsFile(frames_csv) || !video.empty()) {
      r.notes.push_back("camera.csv present: the frames/video are not detected again (delete "
                        "camera.csv to detect)");
    }
  } else if (IsFile(frames_csv) || !video.empty()) {
    if (IsFile(frames_csv)) {
      r.camera_source = CameraSource::kFrames;
      r.frames_csv = frames_csv;
    } else {
      r.camera_source = CameraSource::kVideo;
      r.video = video;
      const std::string times = Join(d, "video_times.csv");
      if (IsFile(times)) r.video_times = times;
    }
    r.camera_yaml = Join(d, "camera.yaml");
    r.markers_yaml = Join(d, "markers.yaml");
    const std::string what = r.camera_source == CameraSource::kFrames ? "frames.csv" : "a video";
    if (!IsFile(r.camera_yaml)) Missing(r.camera_yaml, "the intrinsics, required with " + what);
    if (!IsFile(r.markers_yaml)) Missing(r.markers_yaml, "the marker map, required with " + what);
  } else {
    throw InputError(camera_csv +
                     ": missing, and no frames to detect fixes from (expected camera.csv, or "
                     "frames.csv + camera.yaml + markers.yaml, or video.mp4|avi|mkv|mov + "
                     "camera.yaml + markers.yaml; see docs/run_folder.md)");
  }
  for (auto [field, name] : {std::pair{&r.truth, "truth.csv"}, std::pair{&r.motions, "motions.csv"},
                             std::pair{&r.smoother_yaml, "smoother.yaml"}}) {
    const std::string p = Join(d, name);
    if (IsFile(p)) *field = p;
  }
  return r;
}

}  // namespace ofsfuse::pipeline
