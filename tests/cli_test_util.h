// One child-process helper for every test that runs the ofsfuse binary as a user does
// (OFSFUSE_BINARY, from the repo root), and for the independent format checker
// shared/tools/check_run.py (an outside reader of what the tools write).
//   RunOfsfuse({"smooth", "--rig", ...})  fork/exec, no shell: exit code, stdout, stderr
//   StartOfsfuse / WaitChild              the same without waiting (live mode: stdin pipe, signals)
//   Sh("cmd ...", &out, &err)             through /bin/sh, for pipelines and redirections
//   ScratchDir("name")                    a fresh folder per test and process
//   CheckRun("traj", file) / CheckRunDir(dir)  0 when the checker accepts (skip: CheckRunAvailable)
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace ofsfuse::testutil {

namespace fs = std::filesystem;

inline std::string Slurp(const fs::path& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// RFC 4648 base64 (the data: URIs of the reports) decoded; stops at the first '=' or non-alphabet
// character.
inline std::string Base64Decode(const std::string& in) {
  auto value = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  };
  std::string out;
  unsigned bits = 0;
  int n = 0;
  for (const char c : in) {
    const int v = value(c);
    if (v < 0) break;
    bits = (bits << 6) | static_cast<unsigned>(v);
    n += 6;
    if (n >= 8) {
      n -= 8;
      out.push_back(static_cast<char>((bits >> n) & 0xFFu));
    }
  }
  return out;
}

inline void Put(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
}

// Every entry below dir whose name contains ".tmp" or ".old": the output sets' temps
// (".NAME.XXXXXX.tmp"), their rollback links (".old") and the old scheme's NAME.tmp.
inline std::vector<std::string> Leftovers(const fs::path& dir) {
  std::vector<std::string> found;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.find(".tmp") != std::string::npos || name.find(".old") != std::string::npos) {
      found.push_back(name);
    }
  }
  return found;
}

// In a forked child: execs OFSFUSE_BINARY with args (never returns; 127 when exec fails).
[[noreturn]] inline void ExecOfsfuse(const std::vector<std::string>& args) {
  std::string bin = OFSFUSE_BINARY;
  std::vector<std::string> copy = args;
  std::vector<char*> argv{bin.data()};
  for (std::string& a : copy) argv.push_back(a.data());
  argv.push_back(nullptr);
  execv(bin.c_str(), argv.data());
  _exit(127);
}

// A fresh, empty folder named after the running test and the process (tests run in parallel).
inline fs::path ScratchDir(const std::string& prefix) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = "ofsfuse_" + prefix + "_" + std::to_string(::getpid());
  if (info != nullptr) name += std::string("_") + info->test_suite_name() + "_" + info->name();
  const fs::path d = fs::temp_directory_path() / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

struct CliResult {
  int rc = -1;  // exit code; -1 killed by a signal, -2 timed out (then killed)
  std::string out, err;
};

// Runs OFSFUSE_BINARY with args, stdin from /dev/null, stdout/stderr captured (through files, so
// a chatty child cannot block on a full pipe). Gives up after timeout_s.
inline CliResult RunOfsfuse(const std::vector<std::string>& args, int timeout_s = 120) {
  static int counter = 0;
  const std::string base = (fs::temp_directory_path() /
                            ("ofsfuse_cli_" + std::to_string(::getpid()) + "_" +
                             std::to_string(counter++)))
                               .string();
  const std::string out_path = base + ".out", err_path = base + ".err";
  CliResult r;
  const pid_t pid = fork();
  if (pid < 0) return r;
  if (pid == 0) {
    const int in = open("/dev/null", O_RDONLY);
    const int out = open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int err = open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(in, 0);
    dup2(out, 1);
    dup2(err, 2);
    ExecOfsfuse(args);
  }
  int status = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(timeout_s);
  bool done = false;
  while (!done) {
    if (waitpid(pid, &status, WNOHANG) == pid) {
      done = true;
      r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    } else if (std::chrono::steady_clock::now() > deadline) {
      kill(pid, SIGKILL);
      waitpid(pid, &status, 0);
      done = true;
      r.rc = -2;
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  r.out = Slurp(out_path);
  r.err = Slurp(err_path);
  fs::remove(out_path);
  fs::remove(err_path);
  return r;
}

struct ChildProcess {
  pid_t pid = -1;
  int stdin_fd = -1;  // write end of the child's stdin pipe, or -1
};

// Starts OFSFUSE_BINARY with args without waiting (live-mode tests: a pipe as stdin when
// pipe_stdin, else /dev/null; stdout inherited; stderr to err_path). Wait with WaitChild.
inline ChildProcess StartOfsfuse(const std::vector<std::string>& args, bool pipe_stdin,
                                 const std::string& err_path) {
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
    ExecOfsfuse(args);
  }
  ChildProcess c;
  c.pid = pid;
  if (pipe_stdin) {
    close(fds[0]);
    c.stdin_fd = fds[1];
  }
  return c;
}

// Waits for a child: its exit code, -1 killed by a signal, -2 timed out (then killed).
inline int WaitChild(pid_t pid, int timeout_s = 60) {
  int status = 0;
  for (int i = 0; i < 10 * timeout_s; ++i) {
    if (waitpid(pid, &status, WNOHANG) == pid) return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  kill(pid, SIGKILL);
  waitpid(pid, &status, 0);
  return -2;
}

// Runs cmd through /bin/sh with stdout/stderr captured; returns the exit code (-1: signal).
inline int Sh(const std::string& cmd, std::string* out = nullptr, std::string* err = nullptr) {
  static int counter = 0;
  const std::string base = (fs::temp_directory_path() /
                            ("ofsfuse_sh_" + std::to_string(::getpid()) + "_" +
                             std::to_string(counter++)))
                               .string();
  const int status = std::system((cmd + " >" + base + ".out 2>" + base + ".err").c_str());
  if (out) *out = Slurp(base + ".out");
  if (err) *err = Slurp(base + ".err");
  fs::remove(base + ".out");
  fs::remove(base + ".err");
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// "OFSFUSE_BINARY args", for Sh.
inline std::string Cli(const std::string& args) { return std::string(OFSFUSE_BINARY) + " " + args; }

inline std::string CheckRunScript() {
  return std::string(OFSFUSE_SOURCE_DIR) + "/../shared/tools/check_run.py";
}
// The checker lives in ../shared beside the repo and needs Debian's python3 with python3-yaml.
inline bool CheckRunAvailable() {
  return fs::exists("/usr/bin/python3") && fs::exists(CheckRunScript()) &&
         std::system("/usr/bin/python3 -c 'import yaml' > /dev/null 2>&1") == 0;
}
// check_run.py --kind KIND FILE; its report in *report. 0 when the file conforms.
inline int CheckRun(const std::string& kind, const fs::path& file, std::string* report = nullptr) {
  std::string out;
  const int rc = Sh("/usr/bin/python3 " + CheckRunScript() + " --kind " + kind + " " +
                        file.string(),
                    &out, report);
  if (report) *report = out + *report;
  return rc;
}
// check_run.py DIR: every known file of a run folder.
inline int CheckRunDir(const fs::path& dir, std::string* report = nullptr) {
  std::string out;
  const int rc = Sh("/usr/bin/python3 " + CheckRunScript() + " " + dir.string(), &out, report);
  if (report) *report = out + *report;
  return rc;
}

}  // namespace ofsfuse::testutil
