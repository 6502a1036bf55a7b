// ofsfuse online as a user runs it: stdin pipe, SIGINT mid-stream, a pty as the serial port, a
// malformed line and a time jump. The binary is fork/exec'd (OFSFUSE_BINARY); outputs are checked
// with our reader and with shared/tools/check_run.py (an independent reader of the formats).
#include <fcntl.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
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

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;

struct Child {
  pid_t pid = -1;
  int stdin_fd = -1;  // write end of the child's stdin pipe, or -1
};

// Starts OFSFUSE_BINARY with args; stdin from a pipe when pipe_stdin; stderr to err_path.
Child Start(const std::vector<std::string>& args, bool pipe_stdin, const std::string& err_path) {
  int fds[2] = {-1, -1};
  if (pipe_stdin && pipe(fds) != 0) return {};
  const pid_t pid = fork();
  if (pid == 0) {
    if (pipe_stdin) {
      dup2(fds[0], 0);
      close(fds[0]);
      close(fds[1]);
    } else {
      const int devnull = open("/dev/null", O_RDONLY);
      dup2(devnull, 0);
    }
    const int err = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(err, 2);
    std::vector<char*> argv;
    std::string bin = OFSFUSE_BINARY;
    argv.push_back(bin.data());
    std::vector<std::string> copy = args;
    for (std::string& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(bin.c_str(), argv.data());
    _exit(127);
  }
  Child c;
  c.pid = pid;
  if (pipe_stdin) {
    close(fds[0]);
    c.stdin_fd = fds[1];
  }
  return c;
}

int Wait(pid_t pid) {
  int status = 0;
  for (int i = 0; i < 600; ++i) {  // 60 s
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -2;
}

void WriteAll(int fd, const std::string& s) {
  size_t done = 0;
  while (done < s.size()) {
    const ssize_t n = write(fd, s.data() + done, s.size() - done);
    if (n <= 0) return;
    done += static_cast<size_t>(n);
  }
}

std::string Slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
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
  const std::string script = std::string(OFSFUSE_SOURCE_DIR) + "/../shared/tools/check_run.py";
  if (!std::filesystem::exists(script)) {
    std::fprintf(stderr, "note: %s absent, check_run.py part skipped\n", script.c_str());
    return true;
  }
  const std::string cmd = "/usr/bin/python3 " + script + " --kind traj " + path + " > /dev/null";
  return std::system(cmd.c_str()) == 0;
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
            "--final-out", P("final.csv"), "--window", "3"};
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

}  // namespace
}  // namespace ofsfuse
