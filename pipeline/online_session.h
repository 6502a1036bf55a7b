// `ofsfuse online` without the flag parsing (apps/cmd_online.cc): sources, replay pacing, the
// event queue, signals, outputs and the summary around pipeline::OnlineEstimator.
//
// Sources. A file is replayed at `rate` (data time / wall time; "max" = as fast as possible);
// "-" is read live by a reader thread at "max", and replayed like a file (its lines still
// come through the reader thread, so a signal stops an idle pipe) at any other rate; a serial
// device (`ofs` naming a character device; `serial` is another name for it) is opened before
// anything is written (InputError with the system's text) and read by a reader thread.
// camera "live:SOURCE" runs the live detector (pipeline/live_detector.h) on a thread of the
// session: its fixes enter the queue as camera.csv rows; a file source runs on the OFS
// replay's clock (PaceAnchor) and needs a rate other than max.
// Start-up: an epoch before the first fix aligned the window (OnlineEstimator::aligned) is not
// published unless `publish_unaligned`; the summary counts withheld and published epochs.
// `record` writes the run as a run folder (pipeline/run_recorder.h). A first line whose first field is "t" is the header, otherwise the rig's
// default columns apply. Camera fixes from a file are delivered when the OFS stream passes
// t_fix + camera_delay_s (to replay a detector's latency); from udp:HOST:PORT one camera.csv
// row per datagram (a datagram starting with "t," sets the header), in any order.
//
// Solving: synchronous (`deterministic`, the default for file replay: runs repeat exactly) or
// on a worker thread (the default for live sources, or `async` for a file): then no epoch
// waits for a solve (pipeline/online_estimator.h).
//
// Nothing lost: EOF, SIGINT and SIGTERM (asio::signal_set) stop reading, process every line
// already received, run the final solve, and write the remaining final estimates and the
// sidecar. A malformed line is reported with its line number; with skip_bad_lines it is
// skipped, otherwise input stops there and the exit code is 2 (everything before is written).
// A time jump backwards is rejected with a message and skipped (counted in the summary).
// A solver failure (any exception from the smoother, pipeline/online_estimator.h) stops input
// the same way: every epoch processed is written (the one in hand too), with the final
// estimates produced before the failure and the sidecar; "online: solver failed: REASON" on
// stderr, exit code 1.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "pipeline/detect_live.h"

namespace ofsfuse::pipeline {

struct OnlineConfig {
  std::string rig, ofs, camera, out, final_out, udp;
  std::string serial;  // another name for ofs = DEVICE (kept for old scripts)
  std::string tum;     // --tum: the --out poses in TUM format too (empty: none)
  std::string record;  // --record DIR: the run as a run folder (pipeline/run_recorder.h)
  LiveCameraConfig live;  // --camera live:SOURCE: its options (source and rate are set here)
  std::string rate = "max";  // realtime | max | factor (file replay)
  std::string config;        // smoother.yaml (graph/smoother_config.h) on top of the online
                             // defaults; the flags override it. Empty: none
  std::vector<std::string> set;  // KEY=VALUE smoother options after `config` (--set)
  std::string bias_model;    // empty: the smoother's default
  int baud = 115200;
  double window_s = 10.0;
  double camera_delay_s = 0.0;
  double solve_rate_hz = 1.0;
  int max_iterations_per_solve = 5;
  bool deterministic = false;  // solve synchronously even for a live source
  bool async = false;          // solve on a worker thread even for a file
  bool skip_bad_lines = false;
  bool no_covariance = false;
  // --estimate-time-offset: the camera clock offset td as a window state (graph/
  // sliding_window_smoother.h); its estimate and sd in the summary and the sidecar.
  bool estimate_time_offset = false;
  // Publish (--out, --udp) the epochs before the first fix aligned the window too: the start
  // prior dead reckoned. Default: they are withheld and counted (summary withheld_unaligned).
  bool publish_unaligned = false;
  bool quiet = false;  // --quiet: no summary paragraph on stderr (warnings and errors still)
  // Tests only: OnlineEstimator::SolveHook (fault injection); empty from the command line.
  std::function<void(int solve_index)> before_solve;
};

// Runs the session; returns the exit code (0, 1 for a failed source or a solver failure, 2 for
// a bad line).
// Throws InputError for bad arguments or inputs found before streaming starts.
int RunOnline(const OnlineConfig& config);

}  // namespace ofsfuse::pipeline
