// `ofsfuse detect --live SOURCE` without the flag parsing (apps/cmd_detect.cc): the live
// detector (pipeline/live_detector.h) with its outputs. Every fix is one camera.csv row (with
// covariance), sent as one UDP datagram to `udp` (the row without its newline; the header
// "t,x,y,yaw,var_x,..." goes first as its own datagram) and/or appended to `out`, which is a
// stream like `ofsfuse online --out` (flushed per row: an interrupted run keeps every fix sent;
// the sidecar OUT.json is written at the end). SIGINT/SIGTERM stop the source; the frames
// already taken are finished and written. Progress on stderr every 5 s.
#pragma once

#include <string>

#include "pipeline/live_detector.h"

namespace ofsfuse::pipeline {

// The options shared by `detect --live` and `online --camera live:SOURCE`.
struct LiveCameraConfig {
  std::string source;
  std::string intrinsics, markers;  // empty (online only): camera.yaml / markers.yaml beside SOURCE
  std::string rate = "realtime";    // file sources: realtime | max | factor
  LiveSourceOptions source_options;  // rate is filled from `rate`
  LiveDetectorOptions detector;
};

struct DetectLiveConfig {
  LiveCameraConfig camera;
  std::string out;  // camera.csv stream; empty: none
  std::string udp;  // HOST:PORT; empty: none
};

// realtime -> 1, max -> nullopt, a positive factor; InputError naming `flag` otherwise.
std::optional<double> ParseReplayRate(const std::string& s, const std::string& flag);
// HOST:PORT with a port 1..65535; InputError naming `flag` otherwise.
std::pair<std::string, std::string> SplitHostPort(const std::string& s, const std::string& flag);
// Fills intrinsics/markers from SOURCE's folder when empty and checks they exist.
void ResolveLiveCameraFiles(LiveCameraConfig* c, const std::string& flag_prefix);

// Returns the exit code (0; 1 when a datagram could not be sent at all). InputError for bad
// arguments or a bad source or frame (exit 2).
int RunDetectLive(const DetectLiveConfig& config);

}  // namespace ofsfuse::pipeline
