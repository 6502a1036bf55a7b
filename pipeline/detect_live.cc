#include "pipeline/detect_live.h"

#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <stdexcept>

#include <asio.hpp>
#include <fmt/core.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "io/files.h"
#include "io/output_set.h"

namespace ofsfuse::pipeline {

std::optional<double> ParseReplayRate(const std::string& s, const std::string& flag) {
  if (s == "max") return std::nullopt;
  if (s == "realtime") return 1.0;
  double v = 0.0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || ptr != s.data() + s.size() || !(v > 0.0) || !std::isfinite(v)) {
    throw InputError(flag + ": expected realtime, max or a positive factor, got '" + s + "'");
  }
  return v;
}

std::pair<std::string, std::string> SplitHostPort(const std::string& s, const std::string& flag) {
  const size_t colon = s.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == s.size()) {
    throw InputError(flag + ": expected HOST:PORT, got '" + s + "'");
  }
  // A port number 1..65535 (a service name or 99999 would be resolved, or fail, late).
  const std::string port = s.substr(colon + 1);
  int p = 0;
  const auto [ptr, ec] = std::from_chars(port.data(), port.data() + port.size(), p);
  if (ec != std::errc() || ptr != port.data() + port.size() || p < 1 || p > 65535) {
    throw InputError(flag + ": expected a port number 1..65535 in HOST:PORT, got '" + port + "'");
  }
  return {s.substr(0, colon), port};
}

void ResolveLiveCameraFiles(LiveCameraConfig* c, const std::string& flag_prefix) {
  const std::filesystem::path dir = std::filesystem::path(c->source).parent_path();
  auto resolve = [&](std::string* path, const char* name, const char* flag) {
    if (path->empty()) {
      const std::filesystem::path beside = dir / name;
      if (c->source.rfind("/dev/", 0) != 0 && std::filesystem::is_regular_file(beside)) {
        *path = beside.string();
      } else {
        throw InputError(fmt::format("{}{}: required (no {} beside the live source '{}')",
                                     flag_prefix, flag, name, c->source));
      }
    }
  };
  resolve(&c->intrinsics, "camera.yaml", "--intrinsics");
  resolve(&c->markers, "markers.yaml", "--markers");
  c->source_options.rate = ParseReplayRate(c->rate, flag_prefix + "--rate");
}

namespace {

std::atomic<bool> g_stop{false};
extern "C" void OnStopSignal(int) { g_stop = true; }

// SIGINT/SIGTERM set g_stop while alive; the previous handlers come back after.
class StopSignals {
 public:
  StopSignals() {
    g_stop = false;
    struct sigaction sa {};
    sa.sa_handler = &OnStopSignal;
    sigemptyset(&sa.sa_mask);
    ::sigaction(SIGINT, &sa, &old_int_);
    ::sigaction(SIGTERM, &sa, &old_term_);
  }
  ~StopSignals() {
    ::sigaction(SIGINT, &old_int_, nullptr);
    ::sigaction(SIGTERM, &old_term_, nullptr);
  }

 private:
  struct sigaction old_int_ {}, old_term_ {};
};

void WriteLine(FILE* f, const std::string& s) {
  std::fwrite(s.data(), 1, s.size(), f);
  std::fputc('\n', f);
  std::fflush(f);
}

}  // namespace

int RunDetectLive(const DetectLiveConfig& config) {
  LiveCameraConfig cam = config.camera;
  ResolveLiveCameraFiles(&cam, "detect ");
  if (config.out.empty() && config.udp.empty()) {
    throw InputError("detect --live: give --out FILE and/or --udp HOST:PORT");
  }
  if (!config.udp.empty()) SplitHostPort(config.udp, "--udp");
  {
    io::OutputSet paths("detect");
    paths.AddInput("--live", cam.source);
    paths.AddInput("--intrinsics", cam.intrinsics);
    paths.AddInput("--markers", cam.markers);
    paths.AddInput("--times", cam.source_options.times);
    paths.AddOutput("--out", config.out);
    if (!config.out.empty()) paths.AddOutput("--out (sidecar)", io::SidecarPath(config.out));
    paths.CheckPaths();
  }
  // Every input checked before --out is truncated (a bad markers.yaml leaves it as it was).
  CheckLiveDetectorInputs(cam.intrinsics, cam.markers, cam.detector);
  std::unique_ptr<FrameSource> source = OpenFrameSource(cam.source, cam.source_options);

  asio::io_context io;
  std::unique_ptr<asio::ip::udp::socket> socket;
  asio::ip::udp::endpoint target;
  if (!config.udp.empty()) {
    const auto [host, port] = SplitHostPort(config.udp, "--udp");
    asio::ip::udp::resolver resolver(io);
    asio::error_code ec;
    const auto results = resolver.resolve(asio::ip::udp::v4(), host, port, ec);
    if (ec || results.empty()) {
      throw InputError("--udp: cannot resolve '" + host + "': " + ec.message());
    }
    target = *results.begin();
    socket = std::make_unique<asio::ip::udp::socket>(io);
    socket->open(asio::ip::udp::v4());
  }
  long udp_errors = 0, udp_sent = 0;
  auto send = [&](const std::string& text) {
    if (!socket) return;
    asio::error_code ec;
    socket->send_to(asio::buffer(text), target, 0, ec);
    if (ec) {
      ++udp_errors;
    } else {
      ++udp_sent;
    }
  };

  FILE* out = nullptr;
  if (!config.out.empty()) {
    out = std::fopen(config.out.c_str(), "w");
    if (out == nullptr) throw std::runtime_error(config.out + ": cannot open for writing");
    const std::string sidecar = io::SidecarPath(config.out);
    struct stat st {};
    if (::lstat(sidecar.c_str(), &st) == 0 && S_ISREG(st.st_mode)) ::unlink(sidecar.c_str());
  }
  const std::string header = io::CameraCsvHeader(true);
  if (out) WriteLine(out, header);
  send(header);

  StopSignals signals;
  long reported_rejects = 0;
  auto last_progress = LiveClock::now();
  long frames_seen = 0, fixes = 0;
  const long n_total = source->size();
  nlohmann::json reasons = nlohmann::json::object();
  auto on_result = [&](const LiveResult& r) {
    ++frames_seen;
    if (r.has_fix) {
      const std::string row = io::FormatCameraRow(r.fix, true);
      if (out) WriteLine(out, row);
      send(row);
      ++fixes;
    } else {
      const std::string& why = r.rejected.reason;
      reasons[why] = reasons.value(why, 0) + 1;
      if (reported_rejects++ < 10) {
        std::fprintf(stderr, "warning: %s (t=%.9g): %s, no fix%s\n", r.rejected.file.c_str(),
                     r.rejected.t, why.c_str(),
                     reported_rejects == 10 ? " (further rejected frames only counted)" : "");
      }
    }
    const auto now = LiveClock::now();
    if (now - last_progress > std::chrono::seconds(5)) {
      last_progress = now;
      std::fprintf(stderr, "  detect --live: %ld%s frames, %ld fixes, latency %.1f ms\n",
                   frames_seen, n_total > 0 ? fmt::format("/{}", n_total).c_str() : "", fixes,
                   1e3 * r.latency_s);
    }
  };
  LiveStats stats;
  try {
    stats = RunLiveDetector(*source, cam.intrinsics, cam.markers, cam.detector, on_result, g_stop);
  } catch (...) {
    if (out) std::fclose(out);
    throw;
  }
  if (out) std::fclose(out);
  const nlohmann::json summary = {
      {"frames", stats.frames},
      {"detected", stats.detected},
      {"fixes", stats.fixes},
      {"rejected", stats.rejected},
      {"rejected_reasons", reasons},
      {"dropped", stats.dropped},
      {"queue_capacity", stats.queue_capacity},
      {"max_queued", stats.max_queued},
      {"full_searches", stats.full_searches},
      {"roi_fallbacks", stats.roi_fallbacks},
      {"latency_ms",
       {{"p50", 1e3 * stats.latency_p50_s}, {"p99", 1e3 * stats.latency_p99_s},
        {"max", 1e3 * stats.latency_max_s}}},
      {"wall_s", stats.wall_s},
      {"udp_datagrams", udp_sent},
      {"udp_send_errors", udp_errors},
      {"interrupted", g_stop.load()}};
  if (!config.out.empty()) {
    nlohmann::json cfg = {{"command", "detect --live"},
                          {"source", cam.source},
                          {"intrinsics", cam.intrinsics},
                          {"markers", cam.markers},
                          {"times", cam.source_options.times},
                          {"rate", cam.rate},
                          {"udp", config.udp},
                          {"workers", cam.detector.workers},
                          {"queue", stats.queue_capacity},
                          {"exposure_offset_s", cam.detector.exposure_offset_s},
                          {"time_offset_s", cam.detector.time_offset_s},
                          {"nthreads", cam.detector.detect.tag.nthreads}};
    cfg.update(DetectOptionsJson(cam.detector.detect));
    io::WriteSidecarJson(config.out, cfg, summary);
  }
  std::fprintf(stderr,
               "detect --live: %ld frames, %ld fixes, %ld without a fix, %ld dropped (fell "
               "behind); latency p50 %.1f ms, p99 %.1f ms%s%s\n",
               stats.frames, stats.fixes, stats.rejected, stats.dropped,
               1e3 * stats.latency_p50_s, 1e3 * stats.latency_p99_s,
               g_stop ? "; interrupted" : "",
               config.out.empty() ? "" : ("; wrote " + config.out).c_str());
  if (udp_errors > 0 && udp_sent == 0) {
    std::fprintf(stderr, "error: --udp %s: no datagram could be sent\n", config.udp.c_str());
    return 1;
  }
  return 0;
}

}  // namespace ofsfuse::pipeline
