#include "pipeline/run_recorder.h"

#include <algorithm>
#include <filesystem>
#include <stdexcept>
#include <system_error>

#include "core/error.h"
#include "io/files.h"

namespace ofsfuse::pipeline {
namespace {

namespace fs = std::filesystem;

void WriteLine(FILE* f, std::string_view s) {
  std::fwrite(s.data(), 1, s.size(), f);
  std::fputc('\n', f);
  std::fflush(f);
}

FILE* OpenNew(const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "wx");  // O_EXCL: never over an existing file
  if (f == nullptr) {
    throw InputError(path + ": cannot create the recording: " + std::error_code(errno, std::generic_category()).message());
  }
  return f;
}

}  // namespace

std::vector<std::string> RunRecorder::Files(const std::string& dir) {
  return {(fs::path(dir) / "ofs.csv").string(), (fs::path(dir) / "camera.csv").string(),
          (fs::path(dir) / "rig.yaml").string()};
}

RunRecorder::RunRecorder(const std::string& dir, const std::string& rig_path) : dir_(dir) {
  const std::vector<std::string> files = Files(dir);
  for (const std::string& f : {files[0], files[1]}) {
    std::error_code ec;
    if (fs::exists(fs::symlink_status(f, ec))) {
      throw InputError("--record " + dir + ": " + f +
                       " exists: a recording is never overwritten, choose a new folder");
    }
  }
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw InputError("--record " + dir + ": cannot create: " + ec.message());
  // The rig is copied, unless DIR/rig.yaml is the rig itself.
  if (!(fs::exists(files[2], ec) && fs::equivalent(rig_path, files[2], ec))) {
    io::WriteFileAtomic(files[2], io::ReadFile(rig_path));
  }
  ofs_ = OpenNew(files[0]);
  camera_ = OpenNew(files[1]);
}

RunRecorder::~RunRecorder() {
  if (ofs_) std::fclose(ofs_);
  if (camera_) std::fclose(camera_);
}

void RunRecorder::OfsHeader(std::string_view header) {
  if (header_done_ || ofs_ == nullptr) return;
  WriteLine(ofs_, header);
  header_done_ = true;
}

void RunRecorder::OfsRow(std::string_view row) {
  if (ofs_ == nullptr) return;
  WriteLine(ofs_, row);
  ++ofs_rows_;
}

void RunRecorder::Fix(const CameraFix& fix) {
  if (camera_ == nullptr) return;
  if (fixes_.empty()) {
    camera_cov_ = fix.has_cov;
    WriteLine(camera_, io::CameraCsvHeader(camera_cov_));
  }
  fixes_.push_back(fix);
  // A fix without covariance in a stream with it is kept for the rewrite (which then drops
  // the covariance columns), not streamed.
  if (fix.has_cov || !camera_cov_) WriteLine(camera_, io::FormatCameraRow(fix, camera_cov_));
}

void RunRecorder::Finish() {
  if (ofs_ == nullptr) return;
  std::fclose(ofs_);
  std::fclose(camera_);
  ofs_ = camera_ = nullptr;
  std::vector<CameraFix> sorted = fixes_;
  std::stable_sort(sorted.begin(), sorted.end(),
                   [](const CameraFix& a, const CameraFix& b) { return a.t < b.t; });
  sorted.erase(std::unique(sorted.begin(), sorted.end(),
                           [](const CameraFix& a, const CameraFix& b) { return a.t == b.t; }),
               sorted.end());
  bool all_cov = !sorted.empty();
  for (CameraFix& f : sorted) all_cov = all_cov && f.has_cov;
  if (!all_cov) {
    for (CameraFix& f : sorted) f.has_cov = false;
  }
  io::WriteCameraCsv(Files(dir_)[1], sorted);
}

}  // namespace ofsfuse::pipeline
