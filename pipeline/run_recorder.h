// `ofsfuse online --record DIR`: the live run as a run folder that `ofsfuse run DIR` accepts
// (docs/run_folder.md). DIR/ofs.csv gets every OFS line the session accepted, as received
// (the header first: the stream's own, or the rig's default columns when the stream has none),
// flushed per line; DIR/camera.csv every fix the session received (file, UDP, stdin or the live
// detector), streamed in arrival order and rewritten at the end in time order (atomically, so
// after EOF or SIGINT it is a valid camera.csv; after SIGKILL the streamed rows remain);
// DIR/rig.yaml a copy of the rig. Lines rejected by the session (malformed, time jumps) are not
// recorded: `ofsfuse run DIR` then reads what the live smoother used.
#pragma once

#include <cstdio>
#include <string>
#include <string_view>
#include <vector>

#include "core/types.h"

namespace ofsfuse::pipeline {

class RunRecorder {
 public:
  // Creates DIR if missing. InputError when DIR already holds an ofs.csv or camera.csv (a
  // recording is never overwritten) or cannot be created; copies rig_path to DIR/rig.yaml.
  RunRecorder(const std::string& dir, const std::string& rig_path);
  ~RunRecorder();
  RunRecorder(const RunRecorder&) = delete;
  RunRecorder& operator=(const RunRecorder&) = delete;

  // The files DIR/NAME it writes (for the path checks before anything is opened).
  static std::vector<std::string> Files(const std::string& dir);

  void OfsHeader(std::string_view header);  // once, before the first row
  void OfsRow(std::string_view row);
  void Fix(const CameraFix& fix);
  // camera.csv in time order (a fix repeating an earlier t is left out), all files closed.
  void Finish();

  long ofs_rows() const { return ofs_rows_; }
  long fixes() const { return static_cast<long>(fixes_.size()); }
  const std::string& dir() const { return dir_; }

 private:
  std::string dir_;
  FILE* ofs_ = nullptr;
  FILE* camera_ = nullptr;
  bool camera_cov_ = false;
  bool header_done_ = false;
  long ofs_rows_ = 0;
  std::vector<CameraFix> fixes_;
};

}  // namespace ofsfuse::pipeline
