#include "pipeline/online_session.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <stdexcept>
#include <cerrno>
#include <cstring>
#include <filesystem>

#include <algorithm>
#include <array>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <csignal>
#include <cstdio>
#include <deque>
#include <fstream>
#include <iostream>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <asio.hpp>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/stop.h"
#include "graph/sliding_window_smoother.h"
#include "graph/smoother_config.h"
#include "io/files.h"
#include "io/output_set.h"
#include "pipeline/options_json.h"
#include "pipeline/detect_live.h"
#include "pipeline/latency_histogram.h"
#include "pipeline/online_estimator.h"
#include "pipeline/run_recorder.h"
#include "pipeline/live_detector.h"

namespace ofsfuse::pipeline {
namespace {

using Clock = std::chrono::steady_clock;

using OnlineArgs = OnlineConfig;

enum class EventType { kOfsLine, kOfsEnd, kCameraLine, kStop };

struct Event {
  EventType type = EventType::kOfsLine;
  std::string text;
  Clock::time_point arrival;
  std::string error;  // kOfsEnd: why the source ended, if not a clean EOF
};

// Lines from reader threads, UDP datagrams and signals, in arrival order.
class EventQueue {
 public:
  void Push(Event e) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      events_.push_back(std::move(e));
    }
    cv_.notify_one();
  }
  Event Pop() {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [&] { return !events_.empty(); });
    Event e = std::move(events_.front());
    events_.pop_front();
    return e;
  }
  bool TryPop(Event* e) {
    std::lock_guard<std::mutex> lock(mutex_);
    if (events_.empty()) return false;
    *e = std::move(events_.front());
    events_.pop_front();
    return true;
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<Event> events_;
};

bool IsCharDevice(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISCHR(st.st_mode);
}

// Reads lines from a file descriptor (stdin, a camera pipe) until EOF.
void FdReader(int fd, EventType line_type, std::shared_ptr<EventQueue> queue) {
  std::string buffer;
  char chunk[4096];
  for (;;) {
    const ssize_t n = ::read(fd, chunk, sizeof chunk);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    buffer.append(chunk, static_cast<size_t>(n));
    size_t start = 0, nl;
    while ((nl = buffer.find('\n', start)) != std::string::npos) {
      queue->Push({line_type, buffer.substr(start, nl - start), Clock::now(), {}});
      start = nl + 1;
    }
    buffer.erase(0, start);
  }
  if (!buffer.empty()) queue->Push({line_type, buffer, Clock::now(), {}});
  if (line_type == EventType::kOfsLine) queue->Push({EventType::kOfsEnd, {}, Clock::now(), {}});
}

// A serial device (asio::serial_port: raw mode, 8N1, the given baud rate), opened before the
// stream starts so that a missing device, a permission or a device that is no tty is an
// InputError with the system's text (exit code 2) and nothing is written.
struct SerialPort {
  asio::io_context io;
  asio::serial_port port{io};
};

std::shared_ptr<SerialPort> OpenSerial(const std::string& device, int baud) {
  auto s = std::make_shared<SerialPort>();
  asio::error_code ec;
  s->port.open(device, ec);
  if (!ec) s->port.set_option(asio::serial_port_base::baud_rate(static_cast<unsigned>(baud)), ec);
  if (!ec) s->port.set_option(asio::serial_port_base::character_size(8), ec);
  if (!ec) {
    s->port.set_option(asio::serial_port_base::parity(asio::serial_port_base::parity::none), ec);
  }
  if (!ec) {
    s->port.set_option(asio::serial_port_base::stop_bits(asio::serial_port_base::stop_bits::one),
                       ec);
  }
  if (!ec) {
    s->port.set_option(
        asio::serial_port_base::flow_control(asio::serial_port_base::flow_control::none), ec);
  }
  if (ec) throw InputError(device + ": cannot open the serial device: " + ec.message());
  return s;
}

// Reads lines from the open serial device until it hangs up (a closed pty master reads as EIO)
// or fails.
void SerialReader(std::string device, std::shared_ptr<SerialPort> serial,
                  std::shared_ptr<EventQueue> queue) {
  std::string error;
  try {
    asio::serial_port& port = serial->port;
    asio::streambuf buf;
    for (;;) {
      asio::error_code ec;
      const size_t n = asio::read_until(port, buf, '\n', ec);
      if (n > 0) {
        std::string line(asio::buffers_begin(buf.data()), asio::buffers_begin(buf.data()) + n);
        buf.consume(n);
        line.pop_back();
        queue->Push({EventType::kOfsLine, std::move(line), Clock::now(), {}});
        continue;
      }
      if (ec) {
        if (ec != asio::error::eof && ec.value() != EIO) error = device + ": " + ec.message();
        break;
      }
    }
    if (buf.size() > 0) {
      std::string rest(asio::buffers_begin(buf.data()), asio::buffers_end(buf.data()));
      queue->Push({EventType::kOfsLine, std::move(rest), Clock::now(), {}});
    }
  } catch (const std::exception& e) {
    error = device + ": " + e.what();
  }
  queue->Push({EventType::kOfsEnd, {}, Clock::now(), error});
}

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(std::ceil(q * v.size())) - 1);
  std::nth_element(v.begin(), v.begin() + static_cast<long>(k), v.end());
  return v[k];
}

class OnlineSession {
 public:
  OnlineSession(const OnlineArgs& args, const Rig& rig, graph::SlidingWindowOptions options,
                bool asynchronous)
      : args_(args),
        rig_(rig),
        smoother_(rig, options, asynchronous, args.before_solve),
        parser_(args.serial.empty() ? (args.ofs == "-" ? "<stdin>" : args.ofs) : args.serial,
                static_cast<int>(rig.sensors.size())) {}

  // --out and --final-out are streams (a FIFO or device is written through): they grow as
  // epochs arrive, so they are not staged like the outputs of the offline commands. The sidecar
  // of a previous run described the file truncated here: it is removed now and rewritten
  // (atomically) at the end.
  void OpenOutputs(asio::io_context& io) {
    out_ = args_.out == "-" ? stdout : std::fopen(args_.out.c_str(), "w");
    if (out_ == nullptr) throw std::runtime_error(args_.out + ": cannot open for writing");
    if (args_.out != "-") {
      struct stat st {};
      const std::string sidecar = io::SidecarPath(args_.out);
      if (::lstat(sidecar.c_str(), &st) == 0 && S_ISREG(st.st_mode)) ::unlink(sidecar.c_str());
    }
    WriteLine(out_, io::TrajectoryCsvHeader(true, true));
    if (!args_.final_out.empty()) {
      final_ = std::fopen(args_.final_out.c_str(), "w");
      if (final_ == nullptr) {
        throw std::runtime_error(args_.final_out + ": cannot open for writing");
      }
      WriteLine(final_, io::TrajectoryCsvHeader(smoother_.options().covariance, true));
    }
    if (!args_.tum.empty()) {  // --tum: the --out poses in TUM format, streamed the same way
      tum_ = std::fopen(args_.tum.c_str(), "w");
      if (tum_ == nullptr) throw std::runtime_error(args_.tum + ": cannot open for writing");
    }
    if (!args_.udp.empty()) {
      const auto [host, port] = SplitHostPort(args_.udp, "--udp");
      asio::ip::udp::resolver resolver(io);
      udp_target_ = *resolver.resolve(asio::ip::udp::v4(), host, port).begin();
      udp_out_ = std::make_unique<asio::ip::udp::socket>(io);
      udp_out_->open(asio::ip::udp::v4());
    }
  }

  void SetCameraFile(std::vector<CameraFix> fixes) {
    file_fixes_ = std::move(fixes);
    std::stable_sort(file_fixes_.begin(), file_fixes_.end(),
                     [](const CameraFix& a, const CameraFix& b) { return a.t < b.t; });
  }

  // One OFS line; returns false when input must stop (a fatal bad line, a solver failure).
  bool OfsLine(std::string_view line, Clock::time_point arrival) {
    const Clock::time_point t_start = Clock::now();
    ++line_no_;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.empty()) return true;
    try {
      if (!parser_.has_header()) {
        const std::string_view first = line.substr(0, line.find(','));
        if (first == "t") {
          parser_.ParseHeader(line, line_no_);
          if (recorder_) recorder_->OfsHeader(line);
          return true;
        }
        const std::string header = io::OfsCsvHeader(static_cast<int>(rig_.sensors.size()), false);
        parser_.ParseHeader(header, 0);
        if (recorder_) recorder_->OfsHeader(header);
      }
      // A time jump backwards (a microcontroller reset, a replayed buffer) is rejected and the
      // stream goes on; the parser's own check would make it a bad line.
      const std::string_view tf = line.substr(0, line.find(','));
      double t = 0.0;
      const auto [ptr, ec] = std::from_chars(tf.data(), tf.data() + tf.size(), t);
      if (ec == std::errc() && ptr == tf.data() + tf.size() && have_last_t_ && t <= last_t_) {
        ++time_jumps_;
        Warn(Name() + ":" + std::to_string(line_no_) + ": t=" + Num(t) +
             " is not after the previous epoch t=" + Num(last_t_) +
             ": time jump backwards, line rejected");
        return true;
      }
      const OfsEpoch epoch = parser_.ParseRow(line, line_no_);
      if (recorder_) recorder_->OfsRow(line);
      if (have_last_t_ && epoch.t - last_t_ > rig_.limits.max_gap_s) {
        Warn(Name() + ":" + std::to_string(line_no_) + ": time gap of " + Num(epoch.t - last_t_) +
             " s (> limits.max_gap_s " + Num(rig_.limits.max_gap_s) +
             "): the interval's readings are left out, the next fix re-anchors the pose");
      }
      last_t_ = epoch.t;
      have_last_t_ = true;
      while (next_file_fix_ < file_fixes_.size() &&
             file_fixes_[next_file_fix_].t + args_.camera_delay_s <= epoch.t) {
        AddFix(file_fixes_[next_file_fix_++]);
      }
      const TrajectoryPoint p = smoother_.AddEpoch(epoch);
      // Start-up: a pose before the first fix aligned the window is the start prior dead
      // reckoned (metres off): not published unless asked for (docs/live.md).
      if (smoother_.aligned() || args_.publish_unaligned) {
        const std::string row = io::FormatTrajectoryRow(p, true, true);
        WriteLine(out_, row);
        if (tum_ != nullptr) WriteLine(tum_, io::FormatTumRow(p));
        if (udp_out_) {
          asio::error_code ec_udp;
          udp_out_->send_to(asio::buffer(row), udp_target_, 0, ec_udp);
          if (ec_udp) ++udp_errors_;
        }
        ++published_;
        if (!smoother_.aligned()) ++published_unaligned_;
      } else {
        ++withheld_;
      }
      const Clock::time_point t_written = Clock::now();
      latency_s_.Add(std::chrono::duration<double>(t_written - t_start).count());
      if (arrival != Clock::time_point()) {
        arrival_latency_s_.Add(std::chrono::duration<double>(t_written - arrival).count());
      }
      smoother_.AfterPublish();
      WriteFinal();
    } catch (const SolverError& e) {  // the epoch is written; Finish() writes the final rest
      Failed(e);
      return false;
    } catch (const InputError& e) {
      ++bad_lines_;
      if (args_.skip_bad_lines) {
        Warn(std::string(e.what()) + " (line skipped)");
        return true;
      }
      fatal_ = std::string(e.what());
      return false;
    }
    return true;
  }

  // One camera row; returns false when input must stop (a solver failure).
  // arrival: when the fix's frame was captured (live camera) or its datagram arrived (UDP);
  // the time from there to the fix in the window goes into fix_latency_ms.
  bool CameraLine(std::string_view line, Clock::time_point arrival = Clock::time_point()) {
    while (!line.empty() && (line.back() == '\n' || line.back() == '\r')) line.remove_suffix(1);
    if (line.empty()) return true;
    ++camera_lines_;
    try {
      if (line.substr(0, line.find(',')) == "t") {
        camera_header_ = std::string(line);
        return true;
      }
      // One parser per row: fixes may arrive in any order (no increasing-t check across rows).
      io::PoseCsvParser parser("camera", false);
      std::string header = camera_header_;
      if (header.empty()) {
        const size_t fields = std::count(line.begin(), line.end(), ',') + 1;
        header = io::CameraCsvHeader(fields == 10);
      }
      parser.ParseHeader(header, 1);
      const TrajectoryPoint p = parser.ParseRow(line, camera_lines_ + 1);
      AddFix(io::ToCameraFix(p, parser.has_cov()));
      if (arrival != Clock::time_point()) {
        fix_latency_s_.Add(std::chrono::duration<double>(Clock::now() - arrival).count());
      }
    } catch (const InputError& e) {
      ++bad_camera_lines_;
      Warn(std::string("camera: ") + e.what() + " (fix skipped)");
    }
    return solver_error_.empty();
  }

  void Finish() {
    while (solver_error_.empty() && next_file_fix_ < file_fixes_.size()) {
      AddFix(file_fixes_[next_file_fix_++]);
    }
    try {
      smoother_.Finish();
    } catch (const SolverError& e) {
      Failed(e);
    }
    const graph::OnlineStats& st = smoother_.stats();
    const double td_sigma = smoother_.options().batch.time_offset_sigma_s;
    if (st.time_offset_estimated && !(st.time_offset_sd_s <= 0.5 * td_sigma)) {
      // As the batch's: the fixes did not show td (the robot at rest at the fixes, or too few).
      Warn("camera time offset barely observable: " + std::to_string(1e3 * st.time_offset_s) +
           " +- " + std::to_string(1e3 * st.time_offset_sd_s) + " ms against its prior sigma " +
           std::to_string(1e3 * td_sigma) + " ms (the robot must move at the fixes)");
    }
    if (smoother_.stats().readings_out_of_range > 0) {
      Warn(std::to_string(smoother_.stats().readings_out_of_range) +
           " OFS readings beyond the sensor's range (rig max_count, limits.max_speed_m_s) left "
           "out");
    }
    WriteFinal();
    if (recorder_) recorder_->Finish();
    if (out_ != nullptr && out_ != stdout) std::fclose(out_);
    if (out_ == stdout) std::fflush(stdout);
    if (final_ != nullptr) std::fclose(final_);
    if (tum_ != nullptr) std::fclose(tum_);
    out_ = final_ = tum_ = nullptr;
  }

  nlohmann::json Summary() const {
    const graph::OnlineStats& s = smoother_.stats();
    std::vector<double> solve_ms;
    for (const graph::SolveReport& r : smoother_.solves()) {
      solve_ms.push_back(1e3 * (r.marginalize_time_s + r.solve_time_s + r.covariance_time_s));
    }
    auto ms = [](const LatencyHistogram& h, double q) { return 1e3 * h.Percentile(q); };
    nlohmann::json j = {{"epochs", s.epochs},
            {"published", published_},
            {"withheld_unaligned", withheld_},
            {"published_unaligned", published_unaligned_},
            {"lines", line_no_},
            {"bad_lines", bad_lines_},
            {"time_jumps_rejected", time_jumps_},
            {"camera_lines", camera_lines_},
            {"bad_camera_lines", bad_camera_lines_},
            {"fixes_used", s.fixes_used},
            {"fixes_rejected_old", s.fixes_rejected_old},
            {"fixes_rejected_outside", s.fixes_rejected_outside},
            {"fixes_rejected_first", s.fixes_rejected_first},
            {"readings_used", s.readings_used},
            {"readings_empty", s.readings_empty},
            {"readings_saturated", s.readings_saturated},
            {"readings_across_gap", s.readings_across_gap},
            {"readings_out_of_range", s.readings_out_of_range},
            {"time_gaps", s.time_gaps},
            {"readings_low_squal", s.readings_squal},
            {"solves", s.solves},
            {"asynchronous", smoother_.asynchronous()},
            {"solutions_applied", smoother_.solutions_applied()},
            {"repropagated_epochs", smoother_.repropagated_epochs()},
            {"marginalized_epochs", s.marginalized_epochs},
            {"udp_send_errors", udp_errors_},
            {"publish_latency_ms",
             {{"p50", ms(latency_s_, 0.5)}, {"p99", ms(latency_s_, 0.99)},
              {"max", ms(latency_s_, 1.0)}}},
            {"fix_latency_ms",
             {{"p50", ms(fix_latency_s_, 0.5)}, {"p99", ms(fix_latency_s_, 0.99)},
              {"max", ms(fix_latency_s_, 1.0)}}},
            {"arrival_latency_ms",
             {{"p50", ms(arrival_latency_s_, 0.5)}, {"p99", ms(arrival_latency_s_, 0.99)},
              {"max", ms(arrival_latency_s_, 1.0)}}},
            {"solve_ms",
             {{"p50", Percentile(solve_ms, 0.5)}, {"p99", Percentile(solve_ms, 0.99)},
              {"max", Percentile(solve_ms, 1.0)}}},
            {"interrupted", interrupted_},
            {"error", !solver_error_.empty() ? nlohmann::json("solver failed: " + solver_error_)
                      : !fatal_.empty()      ? nlohmann::json(fatal_)
                                             : nlohmann::json(nullptr)}};
    if (s.time_offset_estimated) {
      j["time_offset_s"] = JsonNumber(s.time_offset_s);
      j["time_offset_sd_s"] = JsonNumber(s.time_offset_sd_s);
    }
    return j;
  }

  // --record DIR: from now on every accepted OFS line and every fix goes there too.
  void Record(std::unique_ptr<RunRecorder> recorder) { recorder_ = std::move(recorder); }
  const RunRecorder* recorder() const { return recorder_.get(); }

  const std::string& fatal() const { return fatal_; }
  const std::string& solver_error() const { return solver_error_; }
  void set_interrupted() { interrupted_ = true; }

 private:
  std::string Name() const {
    return args_.serial.empty() ? (args_.ofs == "-" ? "<stdin>" : args_.ofs) : args_.serial;
  }
  static std::string Num(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.9g", v);
    return buf;
  }
  static void Warn(const std::string& s) { std::fprintf(stderr, "online: %s\n", s.c_str()); }
  static void WriteLine(FILE* f, const std::string& s) {
    std::fwrite(s.data(), 1, s.size(), f);
    std::fputc('\n', f);
    std::fflush(f);
  }
  // A solver failure here is recorded, not thrown: the epoch in hand is still published.
  void AddFix(const CameraFix& f) {
    if (recorder_) recorder_->Fix(f);
    try {
      if (smoother_.AddFix(f) == graph::FixStatus::kRejectedOld) {
        Warn("camera fix at t=" + Num(f.t) + " is older than the window (or outside the OFS " +
             "stream): rejected");
      }
    } catch (const SolverError& e) {
      Failed(e);
    }
  }
  void Failed(const SolverError& e) {
    if (solver_error_.empty()) solver_error_ = e.what();
  }
  void WriteFinal() {
    for (const std::string& w : smoother_.TakeWarnings()) Warn(w);
    for (const TrajectoryPoint& p : smoother_.TakeFinal()) {
      if (final_ != nullptr) {
        WriteLine(final_, io::FormatTrajectoryRow(p, smoother_.options().covariance, true));
      }
    }
  }

  const OnlineArgs& args_;
  Rig rig_;
  OnlineEstimator smoother_;
  io::OfsCsvParser parser_;
  std::vector<CameraFix> file_fixes_;
  size_t next_file_fix_ = 0;
  std::string camera_header_;
  FILE* out_ = nullptr;
  FILE* final_ = nullptr;
  FILE* tum_ = nullptr;
  std::unique_ptr<asio::ip::udp::socket> udp_out_;
  asio::ip::udp::endpoint udp_target_;
  int line_no_ = 0, bad_lines_ = 0, time_jumps_ = 0, camera_lines_ = 0, bad_camera_lines_ = 0;
  int udp_errors_ = 0;
  long published_ = 0, withheld_ = 0, published_unaligned_ = 0;
  bool have_last_t_ = false, interrupted_ = false;
  double last_t_ = 0.0;
  std::string fatal_;
  std::string solver_error_;  // the first solver failure; input stops
  LatencyHistogram latency_s_, arrival_latency_s_, fix_latency_s_;
  std::unique_ptr<RunRecorder> recorder_;
};

// Receives camera rows, one per datagram, into the queue.
class UdpCameraReceiver {
 public:
  UdpCameraReceiver(asio::io_context& io, const std::string& spec,
                    std::shared_ptr<EventQueue> queue)
      : socket_(io), queue_(std::move(queue)) {
    const auto [host, port] = SplitHostPort(spec, "--camera udp:");
    asio::ip::udp::resolver resolver(io);
    const asio::ip::udp::endpoint ep = *resolver.resolve(asio::ip::udp::v4(), host, port).begin();
    socket_.open(ep.protocol());
    socket_.bind(ep);
    Receive();
  }

 private:
  void Receive() {
    socket_.async_receive_from(asio::buffer(buf_), sender_,
                               [this](const asio::error_code& ec, size_t n) {
                                 if (ec == asio::error::operation_aborted) return;
                                 if (!ec) {
                                   queue_->Push({EventType::kCameraLine, std::string(buf_, n),
                                                 Clock::now(), {}});
                                 }
                                 Receive();
                               });
  }
  asio::ip::udp::socket socket_;
  asio::ip::udp::endpoint sender_;
  char buf_[2048];
  std::shared_ptr<EventQueue> queue_;
};

// The run in words on stderr (issue 18: one human paragraph per command); every number is also
// in the sidecar (OUT.json), or, with --out - (no sidecar), in the JSON line that follows.
std::string OnlineSummaryText(const nlohmann::json& s, const std::string& out) {
  auto num = [&](const char* k) { return s.value(k, 0); };
  auto plural = [](long n, const char* one, const char* many) {
    return std::to_string(n) + " " + (n == 1 ? one : many);
  };
  std::ostringstream w;
  w.precision(3);
  w << "online: " << plural(num("epochs"), "epoch", "epochs") << ", "
    << plural(num("published"), "pose", "poses") << " published";
  if (num("withheld_unaligned") > 0) {
    w << " (" << num("withheld_unaligned")
      << " withheld before the first fix aligned the run; --publish-unaligned shows them)";
  }
  w << "; " << plural(num("fixes_used"), "camera fix", "camera fixes") << " used";
  const long rejected = num("fixes_rejected_first") + num("fixes_rejected_old") +
                        num("fixes_rejected_outside");
  if (rejected > 0) w << ", " << rejected << " rejected";
  w << "; " << plural(num("solves"), "solve", "solves")
    << (s.value("asynchronous", false) ? " on a worker thread"
                                       : " in line (--deterministic)");
  if (s.contains("solve_ms")) {
    w << " (p50 " << s["solve_ms"].value("p50", 0.0) << " ms, p99 "
      << s["solve_ms"].value("p99", 0.0) << " ms)";
  }
  if (s.contains("publish_latency_ms")) {
    w << ", publish latency p99 " << s["publish_latency_ms"].value("p99", 0.0) << " ms";
  }
  if (s.contains("fix_latency_ms") && s["fix_latency_ms"].value("max", 0.0) > 0.0) {
    w << ", fix latency p99 " << s["fix_latency_ms"].value("p99", 0.0) << " ms";
  }
  const long bad = num("bad_lines") + num("bad_camera_lines");
  if (bad > 0) w << "; " << plural(bad, "malformed line", "malformed lines") << " skipped";
  if (num("time_gaps") > 0) w << "; " << plural(num("time_gaps"), "time gap", "time gaps");
  if (s.contains("time_offset_s") && s["time_offset_s"].is_number()) {
    w << "; camera time offset td " << 1e3 * s["time_offset_s"].get<double>() << " +- "
      << 1e3 * s.value("time_offset_sd_s", 0.0) << " ms";
  }
  if (s.value("interrupted", false)) w << "; interrupted by a signal (everything received written)";
  w << ".\n";
  if (out != "-") {
    w << "online: summary in " << io::SidecarPath(out) << "\n";
  } else {
    w << "online: summary " << s.dump() << "\n";
  }
  return w.str();
}

}  // namespace

int RunOnline(const OnlineConfig& args) {
  const std::optional<double> rate = ParseReplayRate(args.rate, "--rate");
  // Every address is checked before any output is opened.
  if (!args.udp.empty()) SplitHostPort(args.udp, "--udp");
  if (args.camera.rfind("udp:", 0) == 0) SplitHostPort(args.camera.substr(4), "--camera udp:");
  graph::SlidingWindowOptions options;
  options.window_s = args.window_s;
  options.solve_rate_hz = args.solve_rate_hz;
  options.max_iterations_per_solve = args.max_iterations_per_solve;
  options.covariance = !args.no_covariance;
  if (!args.config.empty()) {
    graph::ApplySmootherYaml(io::ReadFile(args.config), args.config, &options.batch);
  }
  graph::ApplySmootherSettings(args.set, "online --set", &options.batch);
  if (!args.bias_model.empty()) options.batch.bias_model = ParseBiasModel(args.bias_model);
  if (args.estimate_time_offset) options.batch.estimate_time_offset = true;
  if (!args.serial.empty() && !args.ofs.empty() && args.serial != args.ofs) {
    throw InputError("online: --serial is another name for --ofs DEVICE: give one of them");
  }
  const std::string ofs_arg = args.ofs.empty() ? args.serial : args.ofs;
  if (ofs_arg.empty()) throw InputError("online: --ofs FILE|-|DEVICE is required");
  // --camera live:SOURCE: the live detector in this process (pipeline/live_detector.h).
  const bool camera_live = args.camera.rfind("live:", 0) == 0;
  LiveCameraConfig live = args.live;
  if (camera_live) {
    live.source = args.camera.substr(5);
    live.rate = args.rate;
    ResolveLiveCameraFiles(&live, "online ");
  }
  if (args.ofs == "-" && args.camera == "-") {
    throw InputError("online: --ofs - and --camera - cannot both read stdin");
  }
  {
    // Before anything is opened: --out truncates its file when the stream starts, so it must
    // not be the OFS log it is about to read (io/output_set.h).
    const bool camera_is_file =
        args.camera != "-" && args.camera.rfind("udp:", 0) != 0 && !camera_live;
    io::OutputSet paths("online");
    paths.AddInput("--rig", args.rig);
    paths.AddInput("--ofs", ofs_arg);
    if (camera_is_file) paths.AddInput("--camera", args.camera);
    if (camera_live) {
      if (live.source.rfind("/dev/", 0) != 0) paths.AddInput("--camera live:", live.source);
      paths.AddInput("--intrinsics", live.intrinsics);
      paths.AddInput("--markers", live.markers);
      paths.AddInput("--times", live.source_options.times);
    }
    paths.AddInput("--config", args.config);
    if (!args.record.empty()) {
      const std::vector<std::string> rec = RunRecorder::Files(args.record);
      paths.AddOutput("--record (ofs.csv)", rec[0]);
      paths.AddOutput("--record (camera.csv)", rec[1]);
    }
    paths.AddOutput("--out", args.out);
    if (args.out != "-") paths.AddOutput("--out (sidecar)", io::SidecarPath(args.out));
    paths.AddOutput("--final-out", args.final_out);
    paths.AddOutput("--tum", args.tum);
    paths.CheckPaths();
  }
  const Rig rig = io::ReadRigYaml(args.rig);
  // The OFS source: a serial device (a character device named by --ofs, or --serial), stdin
  // read live as lines arrive, or replayed at --rate (a file, or stdin with a rate other than
  // max: the rows' own timing), the same paced loop for both.
  const bool ofs_stdin = ofs_arg == "-";
  const std::string serial = !ofs_stdin && IsCharDevice(ofs_arg) ? ofs_arg : std::string();
  const bool ofs_live = !serial.empty() || (ofs_stdin && !rate);
  std::ifstream ofs_file;
  if (!ofs_live && !ofs_stdin) {
    if (ofs_arg.rfind("/dev/", 0) == 0 && !std::filesystem::exists(ofs_arg)) {
      throw InputError(ofs_arg + ": cannot open the serial device: No such file or directory");
    }
    errno = 0;
    ofs_file.open(ofs_arg);
    if (!ofs_file) {
      throw InputError(ofs_arg + ": cannot open" +
                       (errno != 0 ? std::string(": ") + std::strerror(errno) : std::string()));
    }
  }
  std::shared_ptr<SerialPort> serial_port;
  if (!serial.empty()) serial_port = OpenSerial(serial, args.baud);
  if (camera_live && !ofs_live && !rate) {
    throw InputError("online: --camera live:" + live.source + " with a replayed --ofs needs "
                     "--rate realtime or a factor: at max the OFS replay outruns the detector");
  }
  std::unique_ptr<FrameSource> live_source;
  auto anchor = std::make_shared<PaceAnchor>();
  if (camera_live) {
    // camera.yaml and markers.yaml checked before --out is truncated (OpenOutputs below).
    CheckLiveDetectorInputs(live.intrinsics, live.markers, live.detector);
    if (!ofs_live) live.source_options.anchor = anchor;  // frames on the OFS replay's clock
    live_source = OpenFrameSource(live.source, live.source_options);
  }
  OnlineArgs effective = args;
  effective.ofs = ofs_arg;
  effective.serial = serial;
  const bool asynchronous = !args.deterministic && (args.async || ofs_live);
  // Before the session: the session's UDP socket must be destroyed before the io_context whose
  // services it uses (ASan: heap-use-after-free in ~basic_socket otherwise).
  asio::io_context io;
  OnlineSession session(effective, rig, options, asynchronous);
  const bool camera_udp = args.camera.rfind("udp:", 0) == 0;
  if (!args.camera.empty() && args.camera != "-" && !camera_udp && !camera_live) {
    session.SetCameraFile(io::ReadCameraCsv(args.camera));
  }

  auto queue = std::make_shared<EventQueue>();
  std::atomic<bool> stop{false};
  auto work = asio::make_work_guard(io);
  asio::signal_set signals(io, SIGINT, SIGTERM);
  signals.async_wait([&](const asio::error_code& ec, int) {
    if (ec) return;
    stop = true;
    RequestStop();  // a solve or marginalization in progress returns at once (core/stop.h)
    queue->Push({EventType::kStop, {}, Clock::now(), {}});
  });
  std::unique_ptr<UdpCameraReceiver> udp_camera;
  if (camera_udp) udp_camera = std::make_unique<UdpCameraReceiver>(io, args.camera.substr(4), queue);
  if (!args.record.empty()) session.Record(std::make_unique<RunRecorder>(args.record, args.rig));
  session.OpenOutputs(io);
  std::thread io_thread([&] { io.run(); });

  // The live detector's fixes enter the queue as camera.csv rows, like UDP datagrams.
  std::atomic<bool> camera_stop{false};
  LiveStats live_stats;
  std::string live_error;
  bool live_input_error = false;
  std::thread live_thread;
  if (camera_live) {
    live_thread = std::thread([&] {
      try {
        live_stats = RunLiveDetector(
            *live_source, live.intrinsics, live.markers, live.detector,
            [&](const LiveResult& r) {
              if (r.has_fix) {
                // Stamped with the frame's capture: fix_latency_ms is frame to fix in window.
                const Clock::time_point captured =
                    Clock::now() - std::chrono::duration_cast<Clock::duration>(
                                       std::chrono::duration<double>(r.latency_s));
                queue->Push({EventType::kCameraLine, io::FormatCameraRow(r.fix, true), captured,
                             {}});
              }
            },
            camera_stop);
      } catch (const InputError& e) {
        live_error = e.what();
        live_input_error = true;
      } catch (const std::exception& e) {
        live_error = e.what();
      }
      if (!live_error.empty()) {
        std::fprintf(stderr, "online: live camera stopped: %s (the OFS stream goes on)\n",
                     live_error.c_str());
      }
    });
  }

  // Reader threads block in read(): detached, they end with the process.
  // stdin (live, or paced from the queue so that a signal stops an idle pipe too).
  if (ofs_stdin) std::thread(FdReader, 0, EventType::kOfsLine, queue).detach();
  if (!serial.empty()) std::thread(SerialReader, serial, serial_port, queue).detach();
  if (args.camera == "-") std::thread(FdReader, 0, EventType::kCameraLine, queue).detach();

  std::string source_error;
  bool ofs_replayed = false;
  double t_last = 0.0;
  auto handle = [&](Event& e) -> bool {  // false: stop reading
    switch (e.type) {
      case EventType::kOfsLine: return session.OfsLine(e.text, e.arrival);
      case EventType::kCameraLine:
        return !e.error.empty() || session.CameraLine(e.text, e.arrival);
      case EventType::kOfsEnd:
        source_error = e.error;
        return false;
      case EventType::kStop:
        session.set_interrupted();
        return false;
    }
    return true;
  };

  if (!ofs_live) {
    std::string line;
    const Clock::time_point wall0 = Clock::now();
    bool have_t0 = false;
    double t0 = 0.0;
    bool go = true;
    ofs_replayed = true;
    // The next OFS line: from the file, or (stdin) from the reader thread through the queue,
    // handling the camera lines, the end and a signal met on the way.
    auto next_line = [&](std::string* out) -> bool {
      if (!ofs_stdin) return static_cast<bool>(std::getline(ofs_file, *out));
      for (;;) {
        Event e = queue->Pop();
        if (e.type == EventType::kOfsLine) {
          *out = std::move(e.text);
          return true;
        }
        if (!handle(e)) return false;
      }
    };
    while (go && !stop && next_line(&line)) {
      Event e;
      while (!ofs_stdin && go && queue->TryPop(&e)) go = handle(e);
      if (!go) break;
      if (rate) {
        // Pace by the row's t (its first field); a row without a number is not delayed.
        double t = 0.0;
        const auto [ptr, ec] = std::from_chars(line.data(), line.data() + line.size(), t);
        if (ec == std::errc() && ptr != line.data()) {
          if (!have_t0) {
            t0 = t;
            have_t0 = true;
            anchor->Set(wall0, t0);
          }
          t_last = t;
          const auto due = wall0 + std::chrono::duration_cast<Clock::duration>(
                                       std::chrono::duration<double>((t - t0) / *rate));
          while (!stop && Clock::now() < due) {
            std::this_thread::sleep_for(std::min<Clock::duration>(
                due - Clock::now(), std::chrono::milliseconds(20)));
          }
          if (stop) break;  // the line was not yet received by the replayed sensor
        }
      }
      go = session.OfsLine(line, Clock::time_point());
    }
  } else {
    for (;;) {
      Event e = queue->Pop();
      if (!handle(e)) break;
    }
  }
  if (stop) session.set_interrupted();
  // The live detector finishes the frames it has taken; their fixes are drained below. At the
  // end of a replayed log it first takes the frames up to the log's last epoch.
  const bool live_file = camera_live && live.source.rfind("/dev/", 0) != 0 && !IsCharDevice(live.source);
  if (stop || !ofs_replayed || !live_file || !session.fatal().empty() ||
      !session.solver_error().empty()) {
    camera_stop = true;
  }
  anchor->End(t_last);
  if (live_thread.joinable()) live_thread.join();
  // Everything already received is processed before the end (nothing lost on SIGINT).
  if (session.fatal().empty() && session.solver_error().empty()) {
    Event e;
    while (queue->TryPop(&e)) {
      if (e.type == EventType::kOfsLine) {
        if (!session.OfsLine(e.text, e.arrival)) break;
      } else if (e.type == EventType::kCameraLine && e.error.empty()) {
        if (!session.CameraLine(e.text, e.arrival)) break;
      }
    }
  }
  session.Finish();
  signals.cancel();
  work.reset();
  io.stop();
  io_thread.join();

  nlohmann::json summary = session.Summary();
  if (camera_live) {
    summary["live_camera"] = {
        {"frames", live_stats.frames},
        {"fixes", live_stats.fixes},
        {"rejected", live_stats.rejected},
        {"dropped", live_stats.dropped},
        {"latency_ms",
         {{"p50", 1e3 * live_stats.latency_p50_s}, {"p99", 1e3 * live_stats.latency_p99_s},
          {"max", 1e3 * live_stats.latency_max_s}}},
        {"error", live_error.empty() ? nlohmann::json(nullptr) : nlohmann::json(live_error)}};
  }
  if (session.recorder() != nullptr) {
    summary["record"] = {{"dir", session.recorder()->dir()},
                         {"ofs_rows", session.recorder()->ofs_rows()},
                         {"fixes", session.recorder()->fixes()}};
  }
  if (args.out != "-") {
    const nlohmann::json config = {{"command", "online"},
                                   {"estimator", "sliding_window_smoother"},
                                   {"rig", args.rig},
                                   {"ofs", ofs_arg},
                                   {"record", args.record},
                                   {"camera", args.camera},
                                   {"window_s", options.window_s},
                                   {"solve_rate_hz", options.solve_rate_hz},
                                   {"max_iterations_per_solve", options.max_iterations_per_solve},
                                   {"bias_model", ToString(options.batch.bias_model)},
                                   {"covariance", options.covariance},
                                   {"rate", args.rate},
                                   {"camera_delay_s", args.camera_delay_s},
                                   {"skip_bad_lines", args.skip_bad_lines},
                                   {"deterministic", !asynchronous},
                                   {"config", args.config.empty() ? nlohmann::json() : nlohmann::json(args.config)},
                                   {"smoother", SmootherOptionsJson(options.batch)}};
    io::WriteSidecarJson(args.out, config, summary);
  }
  if (!args.quiet) std::fprintf(stderr, "%s", OnlineSummaryText(summary, args.out).c_str());
  if (!session.solver_error().empty()) {
    std::fprintf(stderr, "online: solver failed: %s\n", session.solver_error().c_str());
  }
  if (!source_error.empty()) std::fprintf(stderr, "error: %s\n", source_error.c_str());
  if (!session.solver_error().empty() || !source_error.empty()) return 1;
  if (!session.fatal().empty()) {
    std::fprintf(stderr, "error: %s\n", session.fatal().c_str());
    return 2;
  }
  if (!live_error.empty()) {
    std::fprintf(stderr, "error: live camera: %s\n", live_error.c_str());
    return live_input_error ? 2 : 1;
  }
  return 0;
}

}  // namespace ofsfuse::pipeline
