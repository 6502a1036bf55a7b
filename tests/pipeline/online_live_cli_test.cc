// `ofsfuse online` with the live pieces of issues 15 and 18: --camera live:VIDEO (the detector in
// the session) publishes every OFS epoch once and loses none on SIGINT; --record DIR writes a
// run folder that `ofsfuse run DIR` turns into the live run's final estimates; --ofs - honours
// --rate realtime; the serial device's errors carry the system's text with exit code 2.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "io/files.h"
#include "tests/cli_test_util.h"
#include "tests/pipeline/live_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using testutil::RunDir;
using testutil::RunOfsfuse;
using testutil::Slurp;

// The first field of every data row of a CSV (its t column).
std::vector<std::string> TimesOf(const fs::path& csv) {
  std::vector<std::string> t;
  std::istringstream in(Slurp(csv));
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) t.push_back(line.substr(0, line.find(',')));
  return t;
}

std::vector<double> Numbers(const std::vector<std::string>& v) {
  std::vector<double> out;
  for (const std::string& s : v) out.push_back(std::stod(s));
  return out;
}

// Waits until the file has at least n lines (true) or 30 s pass.
bool WaitForLines(const fs::path& path, size_t n) {
  for (int i = 0; i < 3000; ++i) {
    if (fs::exists(path)) {
      const std::string s = Slurp(path);
      if (static_cast<size_t>(std::count(s.begin(), s.end(), '\n')) >= n) return true;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

nlohmann::json Summary(const fs::path& out) {
  return nlohmann::json::parse(Slurp(io::SidecarPath(out.string())))["summary"];
}

std::vector<std::string> OnlineLiveArgs(const fs::path& d, const std::string& rate) {
  return {"online", "--rig", (RunDir() / "rig.yaml").string(), "--ofs",
          (RunDir() / "ofs.csv").string(), "--camera", "live:" + (RunDir() / "video.mkv").string(),
          "--rate", rate, "--out", (d / "live.csv").string(), "--final-out",
          (d / "final.csv").string()};
}

TEST(OnlineLive, LiveVideoCameraPublishesEveryEpochOnce) {
  const fs::path d = testutil::ScratchDir("onlive");
  // At 1x (3 s): the first fix must arrive while the log replays, on a loaded machine or under
  // ASan too (at 2x one loaded run got none in time and withheld every pose).
  const auto r = RunOfsfuse(OnlineLiveArgs(d, "1"));
  ASSERT_EQ(r.rc, 0) << r.err;
  const std::vector<double> ofs_t = Numbers(TimesOf(RunDir() / "ofs.csv"));
  const std::vector<double> out_t = Numbers(TimesOf(d / "live.csv"));
  const nlohmann::json s = Summary(d / "live.csv");
  // One pose per epoch, none twice, none missing, from the first epoch after a fix aligned the
  // run (the ones before are the start prior: withheld and counted).
  const size_t w = s["withheld_unaligned"].get<size_t>();
  ASSERT_EQ(w + out_t.size(), ofs_t.size());
  ASSERT_GT(out_t.size(), 0u);  // (how many were withheld depends on the detection latency)
  for (size_t k = 0; k < out_t.size(); ++k) EXPECT_NEAR(out_t[k], ofs_t[w + k], 1e-9) << k;
  EXPECT_EQ(s["published_unaligned"].get<int>(), 0);
  EXPECT_EQ(TimesOf(d / "final.csv").size(), ofs_t.size());
  const nlohmann::json& cam = s["live_camera"];
  EXPECT_EQ(cam["frames"].get<int>(), 15);
  // Every frame used or counted: a fix, a frame without one, or dropped (fell behind).
  EXPECT_EQ(cam["fixes"].get<int>() + cam["rejected"].get<int>() + cam["dropped"].get<int>(), 15);
  EXPECT_GT(s["fixes_used"].get<int>(), 0);
  EXPECT_EQ(s["fixes_used"].get<int>() + s["fixes_rejected_old"].get<int>() +
                s["fixes_rejected_outside"].get<int>() + s["fixes_rejected_first"].get<int>(),
            cam["fixes"].get<int>());
  if (testutil::CheckRunAvailable()) {
    std::string report;
    EXPECT_EQ(testutil::CheckRun("traj", d / "live.csv", &report), 0) << report;
  }
}

TEST(OnlineLive, SigintMidRunLosesNoEpoch) {
  const fs::path d = testutil::ScratchDir("onlive");
  const testutil::ChildProcess c =
      testutil::StartOfsfuse(OnlineLiveArgs(d, "0.5"), false, (d / "err.txt").string());
  // Mid-run: as soon as the first fix has aligned the run and a pose is published. At half
  // speed the 3 s log takes 6 s, so on a loaded machine (or under ASan) the detector's first
  // fix still arrives mid-run; waiting for a fixed number of published epochs instead failed
  // when the first fix came late, because the poses before it are withheld, never published.
  ASSERT_TRUE(WaitForLines(d / "live.csv", 2));  // header + the first published epoch
  ::kill(c.pid, SIGINT);
  ASSERT_EQ(testutil::WaitChild(c.pid, 60), 0) << Slurp(d / "err.txt");
  const std::vector<std::string> ofs_t = TimesOf(RunDir() / "ofs.csv");
  const std::vector<double> out_t = Numbers(TimesOf(d / "live.csv"));
  const nlohmann::json s = Summary(d / "live.csv");
  EXPECT_TRUE(s["interrupted"].get<bool>());
  const size_t k = s["epochs"].get<size_t>();
  const size_t w = s["withheld_unaligned"].get<size_t>();
  ASSERT_GT(out_t.size(), 0u);
  ASSERT_LT(k, ofs_t.size());  // stopped mid-run
  // Every epoch read before the signal was published (after the start-up ones), in order, once.
  ASSERT_EQ(w + out_t.size(), k);
  for (size_t i = 0; i < out_t.size(); ++i) EXPECT_NEAR(out_t[i], std::stod(ofs_t[w + i]), 1e-9) << i;
  // and left the window as a final estimate.
  EXPECT_EQ(TimesOf(d / "final.csv").size(), k);
}

TEST(OnlineLive, RecordThenRunReproducesTheFinalEstimates) {
  const fs::path d = testutil::ScratchDir("onlive");
  std::vector<std::string> args = OnlineLiveArgs(d, "1");  // 1x: room for the detector under ASan
  args.insert(args.end(), {"--record", (d / "rec").string()});
  const auto r = RunOfsfuse(args);
  ASSERT_EQ(r.rc, 0) << r.err;
  // The recording: the OFS stream as received, every fix the session got.
  EXPECT_EQ(Slurp(d / "rec" / "ofs.csv"), Slurp(RunDir() / "ofs.csv"));
  const nlohmann::json s = Summary(d / "live.csv");
  const std::vector<CameraFix> fixes = io::ReadCameraCsv((d / "rec" / "camera.csv").string());
  EXPECT_EQ(static_cast<int>(fixes.size()), s["live_camera"]["fixes"].get<int>());
  ASSERT_GT(fixes.size(), 5u);

  const auto run = RunOfsfuse({"run", (d / "rec").string()}, 600);
  ASSERT_EQ(run.rc, 0) << run.err;
  const Trajectory batch = io::ReadTrajectoryCsv((d / "rec" / "out" / "smooth.csv").string());
  const Trajectory live = io::ReadTrajectoryCsv((d / "final.csv").string());
  ASSERT_EQ(batch.points.size(), live.points.size());
  ASSERT_TRUE(live.has_cov);
  // The run is shorter than the window (3 s < 10 s), so the final estimates solve the same
  // problem as the batch smoother; they differ only by where the solves stopped (5 iterations
  // per window solve vs the batch's convergence). The same estimate to 5 % of its own
  // posterior standard deviation (observed: under 1 %).
  for (size_t k = 0; k < live.points.size(); ++k) {
    const TrajectoryPoint& a = live.points[k];
    const TrajectoryPoint& b = batch.points[k];
    ASSERT_EQ(a.t, b.t);
    EXPECT_LT(std::abs(a.T_GB.x() - b.T_GB.x()), 0.05 * std::sqrt(a.cov(0, 0))) << k;
    EXPECT_LT(std::abs(a.T_GB.y() - b.T_GB.y()), 0.05 * std::sqrt(a.cov(1, 1))) << k;
    EXPECT_LT(std::abs(a.T_GB.yaw() - b.T_GB.yaw()), 0.05 * std::sqrt(a.cov(2, 2))) << k;
  }
  // A second recording into the same folder is refused: nothing is overwritten.
  const auto again = RunOfsfuse(args);
  EXPECT_EQ(again.rc, 2);
  EXPECT_NE(again.err.find("a recording is never overwritten"), std::string::npos) << again.err;
}

TEST(OnlineLive, RecordKeepsTheFixesReceivedByUdp) {
  const fs::path d = testutil::ScratchDir("onlive");
  // A free UDP port: bind one, read it, close it.
  const int probe = ::socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(probe, reinterpret_cast<sockaddr*>(&a), sizeof a);
  socklen_t len = sizeof a;
  ::getsockname(probe, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(probe);
  const int port = ntohs(a.sin_port);
  const testutil::ChildProcess c = testutil::StartOfsfuse(
      {"online", "--rig", (RunDir() / "rig.yaml").string(), "--ofs",
       (RunDir() / "ofs.csv").string(), "--camera", "udp:127.0.0.1:" + std::to_string(port),
       "--rate", "realtime", "--out", (d / "live.csv").string(), "--record",
       (d / "rec").string()},
      false, (d / "err.txt").string());
  // The receiver is bound before --out is opened: once the stream has its first epochs, send.
  ASSERT_TRUE(WaitForLines(d / "live.csv", 1));
  // The simulator's fixes as a detector would send them, one row per datagram.
  const int tx = ::socket(AF_INET, SOCK_DGRAM, 0);
  std::istringstream in(Slurp(RunDir() / "camera.csv"));
  std::vector<std::string> rows;
  for (std::string line; std::getline(in, line);) rows.push_back(line);
  for (const std::string& row : rows) {
    ::sendto(tx, row.data(), row.size(), 0, reinterpret_cast<sockaddr*>(&a), sizeof a);
  }
  ::close(tx);
  ASSERT_EQ(testutil::WaitChild(c.pid, 60), 0) << Slurp(d / "err.txt");
  const std::vector<CameraFix> sent = io::ReadCameraCsv((RunDir() / "camera.csv").string());
  const std::vector<CameraFix> kept = io::ReadCameraCsv((d / "rec" / "camera.csv").string());
  ASSERT_EQ(kept.size(), sent.size());
  for (size_t k = 0; k < sent.size(); ++k) {
    EXPECT_EQ(kept[k].t, sent[k].t);
    EXPECT_EQ(kept[k].T_GB.x(), sent[k].T_GB.x());
    EXPECT_EQ(kept[k].T_GB.yaw(), sent[k].T_GB.yaw());
  }
}

TEST(OnlineLive, StdinHonoursRateRealtime) {
  const fs::path d = testutil::ScratchDir("onlive");
  // 3 s of data: the rows of the rendered run's OFS log up to t = 3 s.
  const std::string ofs = Slurp(RunDir() / "ofs.csv");
  std::istringstream in(ofs);
  std::string text, line;
  std::getline(in, line);
  text = line + "\n";
  double t0 = -1.0, t = 0.0;
  while (std::getline(in, line)) {
    t = std::stod(line.substr(0, line.find(',')));
    if (t0 < 0) t0 = t;
    text += line + "\n";
    if (t - t0 >= 3.0) break;
  }
  ASSERT_GE(t - t0, 3.0 - 0.011);
  testutil::Put(d / "ofs3.csv", text);
  const auto start = std::chrono::steady_clock::now();
  std::string err;
  const int rc = testutil::Sh(testutil::Cli("online --rig " + (RunDir() / "rig.yaml").string() +
                                            " --ofs - --rate realtime --publish-unaligned --out " +
                                            (d / "out.csv").string() + " < " +
                                            (d / "ofs3.csv").string()),
                              nullptr, &err);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(rc, 0) << err;
  // The replay pacing: the rows' own timing (a duration check of the pacing, not a speed test).
  EXPECT_GE(wall, 0.97 * (t - t0));
  EXPECT_EQ(TimesOf(d / "out.csv").size(), TimesOf(d / "ofs3.csv").size());
}

TEST(OnlineLive, SigintStopsAPacedStdinThatHasGoneQuiet) {
  const fs::path d = testutil::ScratchDir("onlive");
  const testutil::ChildProcess c = testutil::StartOfsfuse(
      {"online", "--rig", (RunDir() / "rig.yaml").string(), "--ofs", "-", "--rate", "realtime",
       "--publish-unaligned", "--out", (d / "out.csv").string()},
      true, (d / "err.txt").string());
  // Ten rows, then the writer keeps the pipe open and sends nothing.
  std::istringstream in(Slurp(RunDir() / "ofs.csv"));
  std::string text, line;
  for (int i = 0; i < 11 && std::getline(in, line); ++i) text += line + "\n";
  ASSERT_EQ(::write(c.stdin_fd, text.data(), text.size()), static_cast<ssize_t>(text.size()));
  ASSERT_TRUE(WaitForLines(d / "out.csv", 11));
  ::kill(c.pid, SIGINT);
  EXPECT_EQ(testutil::WaitChild(c.pid, 20), 0) << Slurp(d / "err.txt");  // not -2 (hung)
  ::close(c.stdin_fd);
  EXPECT_EQ(TimesOf(d / "out.csv").size(), 10u);
  EXPECT_TRUE(Summary(d / "out.csv")["interrupted"].get<bool>());
}

TEST(OnlineStartup, NoPoseIsPublishedBeforeTheFirstFixAlignsTheRun) {
  const fs::path d = testutil::ScratchDir("onlive");
  // The simulator's fixes from t = 1 s on: the first second is dead reckoning from the start
  // prior (the origin), while the robot starts elsewhere.
  std::vector<CameraFix> fixes = io::ReadCameraCsv((RunDir() / "camera.csv").string());
  fixes.erase(std::remove_if(fixes.begin(), fixes.end(), [](const CameraFix& f) { return f.t < 1.0; }),
              fixes.end());
  ASSERT_FALSE(fixes.empty());
  io::WriteCameraCsv((d / "late.csv").string(), fixes);
  const std::vector<std::string> base = {"online", "--rig", (RunDir() / "rig.yaml").string(),
                                         "--ofs", (RunDir() / "ofs.csv").string(), "--camera",
                                         (d / "late.csv").string()};
  std::vector<std::string> held = base, all = base;
  held.insert(held.end(), {"--out", (d / "held.csv").string()});
  all.insert(all.end(), {"--out", (d / "all.csv").string(), "--publish-unaligned"});
  ASSERT_EQ(RunOfsfuse(held).rc, 0);
  ASSERT_EQ(RunOfsfuse(all).rc, 0);
  const Trajectory truth = io::ReadTrajectoryCsv((RunDir() / "truth.csv").string());
  const Trajectory h = io::ReadTrajectoryCsv((d / "held.csv").string());
  const Trajectory a = io::ReadTrajectoryCsv((d / "all.csv").string());
  ASSERT_EQ(a.points.size(), truth.points.size());
  // The first published epoch is the first at or after the first fix (the fix is added when the
  // replay reaches its time, before that epoch is published).
  ASSERT_FALSE(h.points.empty());
  size_t first = 0;
  while (truth.points[first].t < fixes.front().t - 1e-9) ++first;
  EXPECT_NEAR(h.points.front().t, truth.points[first].t, 1e-9);
  ASSERT_EQ(h.points.size(), truth.points.size() - first);
  EXPECT_EQ(Summary(d / "held.csv")["withheld_unaligned"].get<size_t>(), first);
  // What was withheld is far off (the start prior), what is published is on the truth: the
  // robot starts ~0.2 m from the origin, the aligned poses are within a few camera sigmas.
  double worst_withheld = 0.0, worst_published = 0.0;
  for (size_t k = 0; k < a.points.size(); ++k) {
    const double e = std::hypot(a.points[k].T_GB.x() - truth.points[k].T_GB.x(),
                                a.points[k].T_GB.y() - truth.points[k].T_GB.y());
    (k < first ? worst_withheld : worst_published) =
        std::max(k < first ? worst_withheld : worst_published, e);
  }
  EXPECT_GT(worst_withheld, 0.05);
  EXPECT_LT(worst_published, 0.01);
  EXPECT_EQ(Summary(d / "all.csv")["published_unaligned"].get<size_t>(), first);
}

TEST(OnlineLive, DeviceErrorsCarryTheSystemTextAndExitTwo) {
  const fs::path d = testutil::ScratchDir("onlive");
  const std::string rig = (RunDir() / "rig.yaml").string();
  // A missing serial device, by either flag name: the same message.
  for (const char* flag : {"--ofs", "--serial"}) {
    const auto r = RunOfsfuse({"online", "--rig", rig, flag, "/dev/ttyACM97", "--out",
                               (d / "x.csv").string()});
    EXPECT_EQ(r.rc, 2) << flag;
    EXPECT_NE(r.err.find("/dev/ttyACM97: cannot open the serial device: No such file or directory"),
              std::string::npos)
        << r.err;
  }
  // A character device that is no serial port.
  const auto tty = RunOfsfuse({"online", "--rig", rig, "--ofs", "/dev/null", "--out",
                               (d / "x.csv").string()});
  EXPECT_EQ(tty.rc, 2);
  EXPECT_NE(tty.err.find("/dev/null: cannot open the serial device: "), std::string::npos)
      << tty.err;
  // A missing camera device for the detector inside the session.
  const auto cam = RunOfsfuse({"online", "--rig", rig, "--ofs", (RunDir() / "ofs.csv").string(),
                               "--camera", "live:/dev/video97", "--intrinsics",
                               (RunDir() / "camera.yaml").string(), "--markers",
                               (RunDir() / "markers.yaml").string(), "--rate", "realtime",
                               "--out", (d / "x.csv").string()});
  EXPECT_EQ(cam.rc, 2);
  EXPECT_NE(cam.err.find("/dev/video97: cannot open camera device"), std::string::npos) << cam.err;
  // A replayed OFS log at max with a live file camera: refused (the replay would outrun it).
  std::vector<std::string> fast = OnlineLiveArgs(d, "max");
  const auto mx = RunOfsfuse(fast);
  EXPECT_EQ(mx.rc, 2);
  EXPECT_NE(mx.err.find("needs --rate realtime"), std::string::npos) << mx.err;
  EXPECT_FALSE(fs::exists(d / "x.csv"));
  EXPECT_FALSE(fs::exists(d / "live.csv"));
}

}  // namespace
}  // namespace ofsfuse
