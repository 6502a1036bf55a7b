// The lab run folder (docs/run_folder.md): one test day's run in one directory, with fixed file
// names, so that `ofsfuse run DIR` needs no other argument.
//
//   rig.yaml          required   the OFS rig (calibrated: ofsfuse calibrate-ofs)
//   ofs.csv           required   the OFS log
//   camera.csv        one of     camera fixes; when present, detection is not run
//   frames.csv        one of     t,file of every camera frame (files relative to the folder,
//                                usually frames/NNNNNN.png)
//   video.<ext>       one of     a recording (mp4, avi, mkv, mov); frame k at the t of row k of
//                                video_times.csv (column t), or k / fps when that file is absent
//   camera.yaml                  intrinsics; required with frames.csv or a video
//   markers.yaml                 the marker map; required with frames.csv or a video
//   truth.csv         optional   ground truth: the run is evaluated against it
//   motions.csv       optional   slide steps (for calibrate-ofs --method slides; listed only)
//   smoother.yaml     optional   BatchSmootherOptions for this run (graph/smoother_config.h)
// When camera.csv and frames coexist, camera.csv is used and the frames are ignored (a warning).
#pragma once

#include <string>
#include <vector>

namespace ofsfuse::pipeline {

enum class CameraSource { kCameraCsv, kFrames, kVideo };

struct RunFolder {
  std::string dir;
  std::string rig, ofs;            // always set (required)
  CameraSource camera_source = CameraSource::kCameraCsv;
  std::string camera_csv;          // set when camera_source == kCameraCsv
  std::string frames_csv;          // set when kFrames
  std::string video, video_times;  // set when kVideo (video_times empty: timestamps from fps)
  std::string camera_yaml, markers_yaml;  // set when kFrames or kVideo
  std::string truth, motions, smoother_yaml;  // empty when absent
  std::vector<std::string> notes;  // e.g. "camera.csv present: frames/ ignored"
};

// Looks at DIR and classifies its files. Throws InputError naming the missing file(s):
// "RUN/rig.yaml: missing (required in a run folder, see docs/run_folder.md)", and for the camera
// "RUN: no camera fixes: expected camera.csv, or frames.csv (+ camera.yaml, markers.yaml), or
// video.mp4|avi|mkv|mov". A DIR that is not a directory is an InputError too.
RunFolder ScanRunFolder(const std::string& dir);

const char* ToString(CameraSource s);

}  // namespace ofsfuse::pipeline
