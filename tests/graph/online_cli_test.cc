// ofsfuse online as a user runs it: stdin pipe, SIGINT mid-stream, a pty as the serial port, a
// malformed line and a time jump. The binary is fork/exec'd (OFSFUSE_BINARY); outputs are checked
// with our reader and with shared/tools/check_run.py (an independent reader of the formats).
#include <arpa/inet.h>
#include <cmath>
#include <cstdlib>
#include <fcntl.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "io/files.h"
#include "sim/simulator.h"
#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;

// The child-process helpers: tests/cli_test_util.h.
using Child = testutil::ChildProcess;
using testutil::Slurp;
Child Start(const std::vector<std::string>& args, bool pipe_stdin, const std::string& err_path) {
  return testutil::StartOfsfuse(args, pipe_stdin, err_path);
}
int Wait(pid_t pid) { return testutil::WaitChild(pid, 60); }

void WriteAll(int fd, const std::string& s) {
  size_t done = 0;
  while (done < s.size()) {
    const ssize_t n = write(fd, s.data() + done, s.size() - done);
    if (n <= 0) return;
    done += static_cast<size_t>(n);
  }
}

int CountLines(const std::string& path) {
  const std::string s = Slurp(path);
  return static_cast<int>(std::count(s.begin(), s.end(), '\n'));
}

// Waits until path has at least n complete lines (true) or 30 s pass.
bool WaitForLines(const std::string& path, int n) {
  for (int i = 0; i < 300; ++i) {
    if (fs::exists(path) && CountLines(path) >= n) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return false;
}

// The outside reader lives in ../shared beside the repo; where that folder is absent (a bare
// clone) this part of the check is skipped with a message and our own reader's checks remain.
bool CheckRun(const std::string& path) {
  if (!testutil::CheckRunAvailable()) {
    std::fprintf(stderr, "note: %s absent, check_run.py part skipped\n",
                 testutil::CheckRunScript().c_str());
    return true;
  }
  return testutil::CheckRun("traj", path) == 0;
}

class OnlineCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("ofsfuse_online_cli_" + std::to_string(getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    sim::SimConfig config;
    config.scenario = sim::Scenario::kPhase2;
    config.duration_s = 12.0;
    config.seed = 3;
    run_ = sim::Simulate(config);
    io::WriteRigYaml(P("rig.yaml"), run_.rig);
    io::WriteOfsCsv(P("ofs.csv"), run_.ofs);
    io::WriteCameraCsv(P("camera.csv"), run_.camera);
    std::istringstream in(Slurp(P("ofs.csv")));
    std::string line;
    while (std::getline(in, line)) lines_.push_back(line);  // [0] is the header
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string P(const std::string& name) const { return (dir_ / name).string(); }
  std::vector<std::string> Base() const {
    return {"online", "--rig", P("rig.yaml"), "--camera", P("camera.csv"), "--out", P("out.csv"),
            "--final-out", P("final.csv"), "--window", "3", "--publish-unaligned"};
  }
  std::string Rows(size_t from, size_t to) const {  // lines_[from, to) joined
    std::string s;
    for (size_t i = from; i < to && i < lines_.size(); ++i) s += lines_[i] + "\n";
    return s;
  }

  fs::path dir_;
  sim::SimRun run_;
  std::vector<std::string> lines_;
};

TEST_F(OnlineCli, StdinPipeGivesOneLinePerEpochAndFinalEstimates) {
  std::vector<std::string> args = Base();
  args.insert(args.end(), {"--ofs", "-"});
  Child c = Start(args, true, P("err.txt"));
  ASSERT_GT(c.pid, 0);
  WriteAll(c.stdin_fd, Rows(0, lines_.size()));
  close(c.stdin_fd);
  ASSERT_EQ(Wait(c.pid), 0) << Slurp(P("err.txt"));
  const Trajectory out = io::ReadTrajectoryCsv(P("out.csv"));
  const Trajectory fin = io::ReadTrajectoryCsv(P("final.csv"));
  ASSERT_EQ(out.points.size(), run_.ofs.epochs.size());
  ASSERT_EQ(fin.points.size(), run_.ofs.epochs.size());
  EXPECT_TRUE(out.has_cov && out.has_vel);
  for (size_t k = 0; k < out.points.size(); ++k) ASSERT_EQ(out.points[k].t, run_.ofs.epochs[k].t);
  EXPECT_TRUE(CheckRun(P("out.csv")));
  EXPECT_TRUE(CheckRun(P("final.csv")));
  EXPECT_TRUE(fs::exists(P("out.csv.json")));
  // Not trivially wrong: the lagged estimate is within the simulator's camera noise scale of the
  // truth after the first fix (phase2: sigma 2.5 mm / 1 mm, OFS drift a few cm per minute).
  double worst = 0.0;
  for (size_t k = 600; k < fin.points.size(); ++k) {
    worst = std::max(worst, (fin.points[k].T_GB.translation() -
                             run_.truth.points[k].T_GB.translation()).norm());
  }
  EXPECT_LT(worst, 0.02);
}

TEST_F(OnlineCli, SigintMidStreamKeepsEveryReceivedEpoch) {
  std::vector<std::string> args = Base();
  args.insert(args.end(), {"--ofs", "-"});
  Child c = Start(args, true, P("err.txt"));
  ASSERT_GT(c.pid, 0);
  const size_t sent = 700;  // header + 699 epochs; the pipe stays open (a live sensor)
  WriteAll(c.stdin_fd, Rows(0, sent));
  ASSERT_TRUE(WaitForLines(P("out.csv"), static_cast<int>(sent))) << Slurp(P("err.txt"));
  kill(c.pid, SIGINT);
  ASSERT_EQ(Wait(c.pid), 0) << Slurp(P("err.txt"));
  close(c.stdin_fd);
  const Trajectory out = io::ReadTrajectoryCsv(P("out.csv"));
  const Trajectory fin = io::ReadTrajectoryCsv(P("final.csv"));
  EXPECT_EQ(out.points.size(), sent - 1);
  EXPECT_EQ(fin.points.size(), sent - 1);  // the window was flushed as final on SIGINT
  EXPECT_TRUE(CheckRun(P("out.csv")));
  EXPECT_TRUE(CheckRun(P("final.csv")));
  EXPECT_NE(Slurp(P("out.csv.json")).find("\"interrupted\": true"), std::string::npos);
}

TEST_F(OnlineCli, SerialPortThroughAPseudoTerminal) {
  const int master = posix_openpt(O_RDWR | O_NOCTTY);
  ASSERT_GE(master, 0);
  // Not inherited by the child: the hang-up on close() needs the last master fd gone.
  ASSERT_EQ(fcntl(master, F_SETFD, FD_CLOEXEC), 0);
  ASSERT_EQ(grantpt(master), 0);
  ASSERT_EQ(unlockpt(master), 0);
  const std::string slave = ptsname(master);
  std::vector<std::string> args = Base();
  args.insert(args.end(), {"--serial", slave, "--baud", "115200"});
  Child c = Start(args, false, P("err.txt"));
  ASSERT_GT(c.pid, 0);
  // Give the reader time to open the port (it puts it in raw mode) before writing.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const size_t sent = 400;
  // The microcontroller sends no header (and no SQUAL): the rig's default columns apply.
  OfsLog plain = run_.ofs;
  plain.has_squal = false;
  io::WriteOfsCsv(P("plain.csv"), plain);
  std::istringstream in(Slurp(P("plain.csv")));
  std::string line, body;
  for (size_t i = 0; i < sent && std::getline(in, line); ++i) {
    if (i > 0) body += line + "\n";
  }
  WriteAll(master, body);
  ASSERT_TRUE(WaitForLines(P("out.csv"), static_cast<int>(sent))) << Slurp(P("err.txt"));
  close(master);  // hang-up: the reader sees EIO, the run ends normally
  ASSERT_EQ(Wait(c.pid), 0) << Slurp(P("err.txt"));
  const Trajectory out = io::ReadTrajectoryCsv(P("out.csv"));
  ASSERT_EQ(out.points.size(), sent - 1);
  EXPECT_EQ(out.points.back().t, run_.ofs.epochs[sent - 2].t);
  EXPECT_TRUE(CheckRun(P("out.csv")));
}

TEST_F(OnlineCli, MalformedLineStopsWithExitTwoUnlessSkipped) {
  std::vector<std::string> bad = lines_;
  bad[100] = bad[100].substr(0, bad[100].find(',')) + ",x1,2,3,4,5,6";  // line 101 of the file
  std::ofstream(P("bad.csv")) << [&] {
    std::string s;
    for (const std::string& l : bad) s += l + "\n";
    return s;
  }();
  std::vector<std::string> args = Base();
  args.insert(args.end(), {"--ofs", P("bad.csv"), "--rate", "max"});
  Child c = Start(args, false, P("err.txt"));
  ASSERT_EQ(Wait(c.pid), 2);
  EXPECT_NE(Slurp(P("err.txt")).find(":101:"), std::string::npos) << Slurp(P("err.txt"));
  Trajectory out = io::ReadTrajectoryCsv(P("out.csv"));
  EXPECT_EQ(out.points.size(), 99u);  // lines 2..100: everything before the bad line
  EXPECT_TRUE(CheckRun(P("out.csv")));

  args.push_back("--skip-bad-lines");
  c = Start(args, false, P("err.txt"));
  ASSERT_EQ(Wait(c.pid), 0) << Slurp(P("err.txt"));
  EXPECT_NE(Slurp(P("err.txt")).find(":101:"), std::string::npos);
  out = io::ReadTrajectoryCsv(P("out.csv"));
  EXPECT_EQ(out.points.size(), run_.ofs.epochs.size() - 1);
  EXPECT_TRUE(CheckRun(P("out.csv")));
}

TEST_F(OnlineCli, TimeJumpBackwardsIsRejectedWithAMessage) {
  std::vector<std::string> jump = lines_;
  jump.insert(jump.begin() + 200, lines_[50]);  // an old row replayed at line 201
  std::ofstream(P("jump.csv")) << [&] {
    std::string s;
    for (const std::string& l : jump) s += l + "\n";
    return s;
  }();
  std::vector<std::string> args = Base();
  args.insert(args.end(), {"--ofs", P("jump.csv")});
  Child c = Start(args, false, P("err.txt"));
  ASSERT_EQ(Wait(c.pid), 0) << Slurp(P("err.txt"));
  EXPECT_NE(Slurp(P("err.txt")).find(":201: t="), std::string::npos) << Slurp(P("err.txt"));
  EXPECT_NE(Slurp(P("err.txt")).find("time jump backwards"), std::string::npos);
  const Trajectory out = io::ReadTrajectoryCsv(P("out.csv"));
  EXPECT_EQ(out.points.size(), run_.ofs.epochs.size());
  EXPECT_TRUE(CheckRun(P("out.csv")));
}

// --udp: one datagram per epoch, each the CSV row written to --out for that epoch (the control
// loop reads the same bytes as the file). A local socket on an ephemeral port, read by a thread
// while the replay runs; a file replay (synchronous solves) and a stdin stream (solves on the
// worker thread) both.
TEST_F(OnlineCli, UdpOutputSendsEachPoseRowAsOneDatagram) {
  for (const bool live : {false, true}) {
    const int sock = socket(AF_INET, SOCK_DGRAM, 0);
    ASSERT_GE(sock, 0);
    int rcvbuf = 8 << 20;
    setsockopt(sock, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
    timeval tv{0, 200000};  // recv gives up 0.2 s after the last datagram once the child ended
    setsockopt(sock, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    ASSERT_EQ(bind(sock, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    socklen_t len = sizeof addr;
    ASSERT_EQ(getsockname(sock, reinterpret_cast<sockaddr*>(&addr), &len), 0);
    const int port = ntohs(addr.sin_port);

    std::vector<std::string> received;
    std::atomic<bool> child_done{false};
    std::thread reader([&] {
      char buf[4096];
      for (;;) {
        const ssize_t n = recv(sock, buf, sizeof buf, 0);
        if (n > 0) {
          received.emplace_back(buf, static_cast<size_t>(n));
        } else if (child_done) {
          break;
        }
      }
    });
    std::vector<std::string> args = Base();
    args.insert(args.end(), {"--udp", "127.0.0.1:" + std::to_string(port), "--ofs",
                             live ? "-" : P("ofs.csv")});
    Child c = Start(args, live, P("err.txt"));
    ASSERT_GT(c.pid, 0);
    if (live) {
      WriteAll(c.stdin_fd, Rows(0, lines_.size()));
      close(c.stdin_fd);
    }
    const int code = Wait(c.pid);
    child_done = true;
    reader.join();
    close(sock);
    ASSERT_EQ(code, 0) << Slurp(P("err.txt"));

    std::istringstream out(Slurp(P("out.csv")));
    std::string line;
    std::getline(out, line);  // header: not sent
    std::vector<std::string> rows;
    while (std::getline(out, line)) rows.push_back(line);
    ASSERT_EQ(rows.size(), run_.ofs.epochs.size());
    ASSERT_EQ(received.size(), rows.size()) << (live ? "stdin" : "file");
    for (size_t k = 0; k < rows.size(); ++k) ASSERT_EQ(received[k], rows[k]) << k;
  }
}

// --async on a file replay: every epoch published once, in order, and the final estimates equal
// to the --deterministic run (the worker sees the same sequence; summation order aside).
TEST_F(OnlineCli, AsyncFileReplayMatchesDeterministicFinal) {
  Trajectory fin[2];
  for (int mode = 0; mode < 2; ++mode) {
    std::vector<std::string> args = Base();
    args.insert(args.end(), {"--ofs", P("ofs.csv"), mode == 0 ? "--deterministic" : "--async"});
    Child c = Start(args, false, P("err.txt"));
    ASSERT_GT(c.pid, 0);
    ASSERT_EQ(Wait(c.pid), 0) << Slurp(P("err.txt"));
    const Trajectory out = io::ReadTrajectoryCsv(P("out.csv"));
    ASSERT_EQ(out.points.size(), run_.ofs.epochs.size());
    for (size_t k = 0; k < out.points.size(); ++k) {
      ASSERT_EQ(out.points[k].t, run_.ofs.epochs[k].t);
    }
    // The mode in the sidecar's summary and in words on stderr.
    const std::string sidecar = Slurp(P("out.csv.json"));
    EXPECT_NE(sidecar.find(mode == 0 ? "\"asynchronous\": false" : "\"asynchronous\": true"),
              std::string::npos)
        << sidecar.substr(0, 400);
    EXPECT_NE(Slurp(P("err.txt")).find(mode == 0 ? "in line (--deterministic)"
                                                 : "on a worker thread"),
              std::string::npos);
    fin[mode] = io::ReadTrajectoryCsv(P("final.csv"));
  }
  ASSERT_EQ(fin[0].points.size(), run_.ofs.epochs.size());
  ASSERT_EQ(fin[1].points.size(), fin[0].points.size());
  for (size_t k = 0; k < fin[0].points.size(); ++k) {
    EXPECT_NEAR(fin[0].points[k].T_GB.x(), fin[1].points[k].T_GB.x(), 1e-6) << k;
    EXPECT_NEAR(fin[0].points[k].T_GB.y(), fin[1].points[k].T_GB.y(), 1e-6) << k;
  }
}

// --estimate-time-offset: td a window state; its estimate and sd in the sidecar's summary and in
// the paragraph on stderr. 12 s at 0.2 Hz: a few fixes, so only that it is there, finite, with
// an sd below its prior (0.1 s: the fixes carry information on it) and not absurd.
TEST_F(OnlineCli, EstimateTimeOffsetReportsTdInTheSidecar) {
  std::vector<std::string> args = Base();
  args.insert(args.end(), {"--ofs", P("ofs.csv"), "--deterministic", "--estimate-time-offset"});
  Child c = Start(args, false, P("err.txt"));
  ASSERT_GT(c.pid, 0);
  ASSERT_EQ(Wait(c.pid), 0) << Slurp(P("err.txt"));
  const std::string sidecar = Slurp(P("out.csv.json"));
  auto number_after = [&sidecar](const std::string& key) {
    const size_t at = sidecar.find("\"" + key + "\": ");
    return at == std::string::npos ? std::nan("") : std::atof(sidecar.c_str() + at + key.size() + 4);
  };
  const double td = number_after("time_offset_s"), sd = number_after("time_offset_sd_s");
  EXPECT_TRUE(std::isfinite(td)) << sidecar.substr(0, 600);
  EXPECT_GT(sd, 0.0);
  EXPECT_LT(sd, 0.1);
  EXPECT_LT(std::abs(td), 5.0 * sd);
  EXPECT_NE(sidecar.find("\"estimate_time_offset\": true"), std::string::npos);
  EXPECT_NE(Slurp(P("err.txt")).find("camera time offset td"), std::string::npos)
      << Slurp(P("err.txt"));
  EXPECT_EQ(io::ReadTrajectoryCsv(P("final.csv")).points.size(), run_.ofs.epochs.size());
}

}  // namespace
}  // namespace ofsfuse
