// The live-camera flags shared by `ofsfuse detect --live` and `ofsfuse online --camera
// live:SOURCE` (pipeline/detect_live.h): the source's options, the worker pool and the clock
// model. The AprilTag/PnP options are added by the caller (detect has them already).
#pragma once

#include <CLI/CLI.hpp>

#include "pipeline/detect_live.h"

namespace ofsfuse {

inline void AddLiveSourceFlags(CLI::App* cmd, pipeline::LiveCameraConfig* c, bool with_rate) {
  if (with_rate) {
    cmd->add_option("--rate", c->rate,
                    "live file source (frames.csv, video): realtime | max | factor of real time")
        ->capture_default_str();
  }
  cmd->add_option("--times", c->source_options.times,
                  "live video: CSV with a column t, one row per frame (default: video_times.csv "
                  "beside the video, else frame k at k / fps)");
  cmd->add_option("--width", c->source_options.width, "live device: frame width, px")
      ->check(CLI::Range(0, 16384));
  cmd->add_option("--height", c->source_options.height, "live device: frame height, px")
      ->check(CLI::Range(0, 16384));
  cmd->add_option("--fps", c->source_options.fps, "live device: frames per second")
      ->check(CLI::Range(0.0, 1000.0));
  cmd->add_option("--workers", c->detector.workers,
                  "live: detection threads, one frame each (frames stay in order)")
      ->capture_default_str()
      ->check(CLI::Range(1, 64));
  cmd->add_option("--queue", c->detector.queue,
                  "live: frames waiting for a worker; a real-time source drops the oldest when "
                  "full (default = --workers)")
      ->check(CLI::Range(0, 1000));
  cmd->add_option("--exposure-offset", c->detector.exposure_offset_s,
                  "live: s from the capture stamp to mid-exposure (t_fix = stamp + this + "
                  "--time-offset)")
      ->check(CLI::Range(-1.0, 1.0));
  cmd->add_option("--time-offset", c->detector.time_offset_s,
                  "live: camera clock offset td, s (smooth --estimate-time-offset's time_offset_s; "
                  "for a device also CLOCK_MONOTONIC -> OFS clock)")
      ->check(CLI::Range(-1e9, 1e9));
}

// --roi on|off, --roi-margin, --roi-full-every (frontend/roi_tracker.h), for detect and online.
inline void AddRoiFlags(CLI::App* cmd, frontend::RoiOptions* roi) {
  cmd->add_option_function<std::string>(
         "--roi", [roi](const std::string& v) { roi->enabled = v == "on"; },
         "detect tags in regions around their predicted positions, the whole frame when one is "
         "lost and every --roi-full-every frames: on | off (every frame whole)")
      ->check(CLI::IsMember({"on", "off"}))
      ->default_str(roi->enabled ? "on" : "off");
  cmd->add_option("--roi-margin", roi->margin_px,
                  "px added around each predicted tag (covers the motion between frames)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 10000.0));
  cmd->add_option("--roi-full-every", roi->full_every,
                  "a full-frame search every N frames (finds tags that came into view)")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000));
}

}  // namespace ofsfuse
