// ofsfuse online --rig R --ofs O|-|DEV --camera C|-|udp:HOST:PORT --out T|- [--final-out T2] [--tum F]
//                [--window S] [--rate realtime|max|X] [--udp HOST:PORT] [--serial DEV --baud B]
//                [--deterministic | --async] [--skip-bad-lines] [--camera-delay S]
//                [--solve-rate HZ] [--max-iterations N] [--config smoother.yaml] [--set K=V]
//                [--bias-model M] [--no-covariance] [--estimate-time-offset] [--record DIR]
//                [--camera live:SOURCE [--intrinsics C --markers M] [--workers N] ...]
// The live mode: flags only; the session is pipeline/online_session.h.
#include <cstdlib>
#include <memory>

#include "apps/commands.h"
#include "apps/live_flags.h"
#include "pipeline/online_session.h"

namespace ofsfuse {
namespace {

void SetupOnline(CLI::App& app) {
  auto args = std::make_shared<pipeline::OnlineConfig>();
  CLI::App* cmd = app.add_subcommand(
      "online", "Live sliding-window smoother: a pose per OFS epoch, final lagged estimates");
  cmd->add_option("--rig", args->rig, "rig.yaml")->required();
  cmd->add_option("--ofs", args->ofs,
                  "ofs.csv to replay, - (stdin) or a serial device such as /dev/ttyACM0");
  cmd->add_option("--camera", args->camera,
                  "camera.csv, - (stdin), udp:HOST:PORT, or live:SOURCE (the detector in this "
                  "process: a V4L2 device, a video or a frames.csv; docs/live.md)");
  cmd->add_option("--out", args->out, "newest pose per epoch (trajectory CSV), or -")->required();
  cmd->add_option("--final-out", args->final_out, "final (lagged) estimates as they leave");
  cmd->add_option("--tum", args->tum, "also write the --out poses in TUM format here (for evo)");
  cmd->add_option("--window", args->window_s, "window length, s (default 10)")
      ->check(CLI::Range(1e-3, 3600.0));
  cmd->add_option("--rate", args->rate,
                  "replay of a file or of stdin (and of a live:FILE camera): realtime | max | "
                  "factor (default max; stdin at max is read as it arrives)");
  cmd->add_option("--udp", args->udp, "also send each pose line as one datagram to HOST:PORT");
  cmd->add_option("--serial", args->serial, "the same as --ofs DEVICE (old name)");
  cmd->add_option("--record", args->record,
                  "write the run as a run folder (ofs.csv, camera.csv with every fix received, "
                  "rig.yaml) for ofsfuse run DIR; DIR must not hold a recording already");
  cmd->add_option("--intrinsics", args->live.intrinsics,
                  "live:SOURCE: camera.yaml (default: camera.yaml beside SOURCE)");
  cmd->add_option("--markers", args->live.markers,
                  "live:SOURCE: markers.yaml (default: markers.yaml beside SOURCE)");
  cmd->add_option("--quad-decimate", args->live.detector.detect.tag.quad_decimate,
                  "live:SOURCE: AprilTag quad decimation (as ofsfuse detect)")
      ->check(CLI::Range(1.0, 16.0))
      ->capture_default_str();
  cmd->add_option("--nthreads", args->live.detector.detect.tag.nthreads,
                  "live:SOURCE: libapriltag threads per worker")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  cmd->add_option("--corner-sigma", args->live.detector.detect.pnp.corner_sigma_px,
                  "live:SOURCE: corner noise, px (sets the fix covariance)")
      ->check(CLI::Range(1e-3, 100.0))
      ->capture_default_str();
  AddLiveSourceFlags(cmd, &args->live, /*with_rate=*/false);
  AddRoiFlags(cmd, &args->live.detector.detect.roi);
  cmd->add_option("--baud", args->baud, "serial baud rate (default 115200)")
      ->check(CLI::Range(50, 4000000));
  auto* det = cmd->add_flag("--deterministic", args->deterministic,
                            "solve synchronously (the default for file replay; live sources "
                            "solve on a worker thread)");
  cmd->add_flag("--async", args->async,
                "solve on a worker thread for a file replay too (no epoch waits for a solve)")
      ->excludes(det);
  cmd->add_flag("--skip-bad-lines", args->skip_bad_lines,
                "report and skip malformed OFS lines instead of stopping with exit code 2");
  cmd->add_option("--camera-delay", args->camera_delay_s,
                  "file replay: deliver each fix this many seconds after its time")
      ->check(CLI::Range(0.0, 3600.0));
  cmd->add_option("--solve-rate", args->solve_rate_hz,
                  "periodic re-solves per second of data (default 1; 0: on fixes only)")
      ->check(CLI::Range(0.0, 1000.0));
  cmd->add_option("--max-iterations", args->max_iterations_per_solve,
                  "iterations per window solve (default 5)")
      ->check(CLI::Range(0, 1000));
  cmd->add_option("--config", args->config,
                  "smoother.yaml: the model and solver options (BatchSmootherOptions keys) over "
                  "the online defaults; flags override");
  cmd->add_option("--set", args->set,
                  "KEY=VALUE: any smoother option (ofsfuse smooth --list-options), after --config");
  cmd->add_option("--bias-model", args->bias_model, "OFS bias model (default scale)")
      ->check(CLI::IsMember({"none", "additive", "scale", "additive+scale", "lostcount"}));
  cmd->add_flag("--quiet", args->quiet,
                "no summary paragraph on stderr (warnings and errors are still printed)");
  cmd->add_flag("--publish-unaligned", args->publish_unaligned,
                "also publish the epochs before the first camera fix aligned the run (dead "
                "reckoning from the start prior); default: withheld and counted");
  cmd->add_flag("--no-covariance", args->no_covariance,
                "skip the marginal covariance after each solve");
  cmd->add_flag("--estimate-time-offset", args->estimate_time_offset,
                "estimate the camera clock offset td in the window (estimate_time_offset; "
                "estimate and sd in the summary and the sidecar)");
  cmd->callback([args]() {
    const int code = pipeline::RunOnline(*args);
    if (code != 0) std::exit(code);
  });
}

const bool registered = RegisterCommand(&SetupOnline);

}  // namespace
}  // namespace ofsfuse
