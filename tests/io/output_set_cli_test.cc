// The outputs of ofsfuse smooth, kf, ekf and online as a hostile user tries them (issue 17, items
// 2-4 and the echoed-line rule): an output naming an input or another output, a symlinked tmp, a
// FIFO output, SIGTERM while smooth runs, a 1 MB malformed line. The binary is fork/exec'd
// (OFSFUSE_BINARY); every case checks the exit code, where the message points, that the inputs
// are byte-identical afterwards and that no temp file is left.
#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tests/cli_test_util.h"

namespace ofsfuse {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using ::testing::IsEmpty;
using ::testing::Not;

using testutil::Leftovers;
using testutil::Put;
using testutil::Slurp;

pid_t Start(const std::vector<std::string>& args, const fs::path& err) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int devnull = ::open("/dev/null", O_RDWR);
    ::dup2(devnull, 0);
    ::dup2(devnull, 1);
    const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(e, 2);
    testutil::ExecOfsfuse(args);
  }
  return pid;
}

// Exit code, or 128 + signal, or -2 after 120 s (killed).
int Wait(pid_t pid) {
  int status = 0;
  for (int i = 0; i < 12000; ++i) {
    if (::waitpid(pid, &status, WNOHANG) == pid) {
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ::kill(pid, SIGKILL);
  ::waitpid(pid, &status, 0);
  return -2;
}

class OutputSetCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    data_ = fs::temp_directory_path() / ("ofsfuse_output_set_cli_" + std::to_string(::getpid()));
    fs::remove_all(data_);
    const int rc = Wait(Start({"simulate", "--scenario", "phase2", "--seed", "5", "--duration",
                               "20", "--out", (data_ / "run").string()},
                              data_.string() + ".simulate.err"));
    ASSERT_EQ(rc, 0) << Slurp(data_.string() + ".simulate.err");
  }
  static void TearDownTestSuite() {
    fs::remove_all(data_);
    fs::remove(data_.string() + ".simulate.err");
  }

  void SetUp() override {
    dir_ = data_ / ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    for (const char* f : {"rig.yaml", "ofs.csv", "camera.csv"}) {
      fs::copy_file(data_ / "run" / f, dir_ / f);
      inputs_[f] = Slurp(dir_ / f);
    }
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  std::string P(const std::string& name) const { return (dir_ / name).string(); }

  // Runs ofsfuse CMD --rig --ofs --camera (this test's copies) + extra; stderr in err_.
  int Run(const std::string& cmd, const std::vector<std::string>& extra) {
    std::vector<std::string> args{cmd,          "--rig",    P("rig.yaml"),  "--ofs",
                                  P("ofs.csv"), "--camera", P("camera.csv")};
    if (cmd == "smooth") args.push_back("--quiet");
    args.insert(args.end(), extra.begin(), extra.end());
    const int rc = Wait(Start(args, dir_ / "stderr.txt"));
    err_ = Slurp(dir_ / "stderr.txt");
    return rc;
  }

  void ExpectInputsUnchanged() const {
    for (const auto& [name, text] : inputs_) {
      EXPECT_EQ(Slurp(dir_ / name), text) << name << " was changed";
    }
  }

  static fs::path data_;
  fs::path dir_;
  std::map<std::string, std::string> inputs_;
  std::string err_;
};

fs::path OutputSetCli::data_;

// Issue 17, item 2: --out equal to --ofs, --camera or --rig overwrote the input (online truncated
// the OFS log before reading it).
TEST_F(OutputSetCli, OutputThatIsAnInputIsRefusedAndTheInputKept) {
  const std::map<std::string, std::string> flag_of = {
      {"ofs.csv", "--ofs"}, {"camera.csv", "--camera"}, {"rig.yaml", "--rig"}};
  for (const std::string cmd : {"smooth", "kf", "ekf", "online"}) {
    for (const auto& [name, flag] : flag_of) {
      SCOPED_TRACE(cmd + " --out " + name);
      EXPECT_EQ(Run(cmd, {"--out", P(name)}), 2) << err_;
      EXPECT_THAT(err_, HasSubstr("error: " + cmd + ": --out '" + P(name) +
                                  "' is the same file as " + flag + " '" + P(name) + "'"));
      EXPECT_THAT(err_, HasSubstr("refusing to overwrite an input"));
      ExpectInputsUnchanged();
      EXPECT_FALSE(fs::exists(P(name) + ".json"));
      EXPECT_THAT(Leftovers(dir_), IsEmpty());
    }
  }
  // Another spelling of the same file, and a hard link to it.
  fs::create_directories(dir_ / "sub");
  fs::create_hard_link(dir_ / "ofs.csv", dir_ / "hard.csv");
  for (const std::string& out : {P("sub/../ofs.csv"), P("hard.csv")}) {
    EXPECT_EQ(Run("online", {"--out", out}), 2) << err_;
    EXPECT_THAT(err_, HasSubstr("online: --out '" + out + "' is the same file as --ofs"));
    ExpectInputsUnchanged();
  }
}

// The same check in the other commands that write files.
TEST_F(OutputSetCli, OtherCommandsRefuseAnOutputThatIsAnInput) {
  auto run = [&](const std::vector<std::string>& args) {
    const int rc = Wait(Start(args, dir_ / "stderr.txt"));
    err_ = Slurp(dir_ / "stderr.txt");
    return rc;
  };
  EXPECT_EQ(run({"detect", "--intrinsics", P("rig.yaml"), "--markers", P("rig.yaml"), "--frames",
                 P("camera.csv"), "--out", P("camera.csv")}),
            2);
  EXPECT_THAT(err_, HasSubstr("detect: --out '" + P("camera.csv") + "' is the same file as --frames"));
  fs::copy_file(dir_ / "camera.csv", dir_ / "models.csv");
  inputs_["models.csv"] = Slurp(dir_ / "models.csv");
  EXPECT_EQ(run({"drift", "--rig", P("rig.yaml"), "--ofs", P("ofs.csv"), "--camera", P("models.csv"),
                 "--out", dir_.string(), "--no-plots"}),
            2);
  EXPECT_THAT(err_, HasSubstr("drift: --out (models.csv) '" + dir_.string() +
                              "/models.csv' is the same file as --camera"));
  EXPECT_EQ(run({"calibrate-ofs", "--method", "self", "--rig-guess", P("rig.yaml"), "--ofs",
                 P("ofs.csv"), "--camera", P("camera.csv"), "--out", P("rig.yaml")}),
            2);
  EXPECT_THAT(err_, HasSubstr("calibrate-ofs: --out '" + P("rig.yaml") +
                              "' is the same file as --rig-guess"));
  EXPECT_EQ(run({"simulate", "--scenario", "phase2", "--out", dir_.string(), "--markers",
                 P("markers.yaml")}),
            2);
  EXPECT_THAT(err_, HasSubstr("simulate: --out (markers.yaml) '" + dir_.string() +
                              "/markers.yaml' is the same file as --markers"));
  // A run folder whose out/smooth.csv is a hard link to its ofs.csv.
  fs::create_directories(dir_ / "out");
  fs::create_hard_link(dir_ / "ofs.csv", dir_ / "out" / "smooth.csv");
  EXPECT_EQ(run({"run", dir_.string()}), 2) << err_;
  EXPECT_THAT(err_, HasSubstr("run: --out (smooth.csv) '"));
  EXPECT_THAT(err_, HasSubstr("is the same file as the run folder's '"));
  ExpectInputsUnchanged();
  EXPECT_THAT(Leftovers(dir_), IsEmpty());
}

TEST_F(OutputSetCli, TwoOutputsAtOnePathAreRefused) {
  for (const std::string cmd : {"smooth", "kf", "ekf"}) {
    SCOPED_TRACE(cmd);
    EXPECT_EQ(Run(cmd, {"--out", P("s.csv"), "--tum", P("s.csv")}), 2) << err_;
    EXPECT_THAT(err_, HasSubstr(cmd + ": --tum '" + P("s.csv") + "' and --out '" + P("s.csv") +
                                "' are the same file"));
    EXPECT_FALSE(fs::exists(P("s.csv")));
  }
  EXPECT_EQ(Run("smooth", {"--out", P("s.csv"), "--tum", P("s.csv.json")}), 2) << err_;
  EXPECT_THAT(err_, HasSubstr("--tum '" + P("s.csv.json") + "' and --out (sidecar)"));
  EXPECT_EQ(Run("smooth", {"--out", P("s.csv"), "--bias-out", P("b.csv"), "--tum", P("b.csv")}), 2);
  EXPECT_THAT(err_, HasSubstr("--bias-out '" + P("b.csv") + "' and --tum '" + P("b.csv") + "'"));
  EXPECT_EQ(Run("online", {"--out", P("o.csv"), "--final-out", P("o.csv")}), 2) << err_;
  EXPECT_THAT(err_, HasSubstr("online: --final-out '" + P("o.csv") + "' and --out '" + P("o.csv") +
                              "' are the same file"));
  EXPECT_FALSE(fs::exists(P("o.csv")));
  ExpectInputsUnchanged();
  EXPECT_THAT(Leftovers(dir_), IsEmpty());
}

// Issue 17, item 3: an existing s.csv.tmp symlink had its target overwritten.
TEST_F(OutputSetCli, ASymlinkedTmpIsNotFollowed) {
  Put(dir_ / "victim", "secret\n");
  fs::create_symlink(dir_ / "victim", dir_ / "s.csv.tmp");
  fs::create_symlink(dir_ / "victim", dir_ / "s.tum.tmp");
  EXPECT_EQ(Run("smooth", {"--out", P("s.csv"), "--tum", P("s.tum")}), 0) << err_;
  EXPECT_EQ(Slurp(dir_ / "victim"), "secret\n");
  EXPECT_TRUE(fs::is_symlink(dir_ / "s.csv.tmp"));
  EXPECT_FALSE(fs::is_symlink(dir_ / "s.csv"));
  EXPECT_THAT(Slurp(dir_ / "s.csv"), ::testing::StartsWith("t,x,y,yaw"));
  ExpectInputsUnchanged();
  fs::remove(dir_ / "s.csv.tmp");
  fs::remove(dir_ / "s.tum.tmp");
  EXPECT_THAT(Leftovers(dir_), IsEmpty());
}

// Issue 17, item 3: --out naming a FIFO replaced the node with a regular file. Now it is
// written through when a reader has it open, refused (exit 1, nothing of the set written)
// when none has.
TEST_F(OutputSetCli, AFifoOutputIsWrittenThroughOrRefusedAndStaysAFifo) {
  const fs::path fifo = dir_ / "k.csv";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  auto is_fifo = [&] {
    struct stat st {};
    return ::lstat(fifo.c_str(), &st) == 0 && S_ISFIFO(st.st_mode);
  };
  EXPECT_EQ(Run("kf", {"--out", fifo.string(), "--tum", P("k.tum")}), 1) << err_;
  EXPECT_THAT(err_,
              HasSubstr("error: " + fifo.string() + ": is a FIFO that no process is reading"));
  EXPECT_TRUE(is_fifo());
  EXPECT_FALSE(fs::exists(P("k.tum")));  // the set stopped before any file was renamed
  EXPECT_FALSE(fs::exists(P("k.csv.json")));
  EXPECT_THAT(Leftovers(dir_), IsEmpty());

  std::string received;
  std::thread reader([&] { received = Slurp(fifo); });  // holds the FIFO open for reading
  const int rc = Run("kf", {"--out", fifo.string(), "--tum", P("k.tum")});
  if (rc != 0) {  // the reader was not yet in open(2): let it finish, then fail
    const int w = ::open(fifo.c_str(), O_WRONLY);
    ::close(w);
  }
  reader.join();
  EXPECT_EQ(rc, 0) << err_;
  EXPECT_THAT(received, ::testing::StartsWith("t,x,y,yaw"));
  EXPECT_GT(std::count(received.begin(), received.end(), '\n'), 1000);
  EXPECT_TRUE(is_fifo());
  EXPECT_TRUE(fs::exists(P("k.tum")));
  EXPECT_TRUE(fs::exists(P("k.csv.json")));
  ExpectInputsUnchanged();
  EXPECT_THAT(Leftovers(dir_), IsEmpty());
}

// Issue 17, item 4: SIGTERM during smooth's output left s.csv.tmp and a new s.csv beside the old
// sidecar, bias file and .tum. At every moment of the run the files are now the whole old set or
// the whole new set. The delays sweep the run from reading to the end of the writes.
TEST_F(OutputSetCli, SigtermDuringSmoothLeavesTheOldSetOrTheNewSet) {
  const int sim = Wait(Start(
      {"simulate", "--scenario", "phase2", "--seed", "6", "--duration", "120", "--out", P("big")},
      dir_ / "sim.err"));
  ASSERT_EQ(sim, 0) << Slurp(dir_ / "sim.err");
  const std::vector<std::string> names = {"s.csv", "s.csv.json", "s.tum", "b.csv", "b.csv.json"};
  auto args = [&](const std::string& out_dir) {
    return std::vector<std::string>{
        "smooth",           "--rig",      P("big/rig.yaml"),   "--ofs",
        P("big/ofs.csv"),   "--camera",   P("big/camera.csv"), "--covariance",
        "--quiet",          "--out",      out_dir + "/s.csv",  "--tum",
        out_dir + "/s.tum", "--bias-out", out_dir + "/b.csv"};
  };
  fs::create_directories(dir_ / "ref");
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(Wait(Start(args(P("ref")), dir_ / "ref.err")), 0) << Slurp(dir_ / "ref.err");
  const double run_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::map<std::string, std::string> inputs;
  for (const char* f : {"rig.yaml", "ofs.csv", "camera.csv"}) inputs[f] = Slurp(dir_ / "big" / f);

  int old_sets = 0, new_sets = 0;
  const fs::path out = dir_ / "out";
  fs::create_directories(out);
  // 0.1 .. 1.4 of a run, and finer over its last 15 % where the outputs are formatted and written.
  std::vector<double> fractions;
  for (int k = 1; k <= 14; ++k) fractions.push_back(0.1 * k);
  for (int k = 0; k < 8; ++k) fractions.push_back(0.86 + 0.02 * k);
  for (const double fraction : fractions) {
    const double delay_s = run_s * fraction;
    SCOPED_TRACE("SIGTERM after " + std::to_string(delay_s) + " s");
    for (const std::string& n : names) Put(out / n, "old " + n + "\n");
    const pid_t pid = Start(args(out.string()), dir_ / "run.err");
    std::this_thread::sleep_for(std::chrono::duration<double>(delay_s));
    ::kill(pid, SIGTERM);
    const int rc = Wait(pid);
    EXPECT_TRUE(rc == 0 || rc == 128 + SIGTERM) << rc << " " << Slurp(dir_ / "run.err");
    int old_files = 0, new_files = 0;
    for (const std::string& n : names) {
      const std::string text = Slurp(out / n);
      if (text == "old " + n + "\n") {
        ++old_files;
      } else if (n.find(".json") != std::string::npos) {
        new_files += text.find("\"program\": \"ofsfuse\"") != std::string::npos;
      } else {
        new_files += text == Slurp(dir_ / "ref" / n);
      }
    }
    EXPECT_TRUE(old_files == 5 || new_files == 5) << old_files << " old, " << new_files << " new";
    old_sets += old_files == 5;
    new_sets += new_files == 5;
    EXPECT_THAT(Leftovers(out), IsEmpty());
    for (const auto& [name, text] : inputs) EXPECT_EQ(Slurp(dir_ / "big" / name), text);
  }
  std::printf("smooth run %.2f s; SIGTERM left the old set %d times, the new set %d times\n", run_s,
              old_sets, new_sets);
  EXPECT_GT(old_sets, 0);  // the first delays fall in the reading and the solve
}

// Issue 17, item 7: a malformed line is echoed cut to 200 characters with its length, NUL shown
// escaped; the message still names file:line:column; nothing is written.
TEST_F(OutputSetCli, AMegabyteMalformedLineGivesAShortMessageWithItsLocation) {
  std::string ofs = inputs_["ofs.csv"];
  const size_t line2_end = ofs.find('\n', ofs.find('\n') + 1);
  const size_t line3_end = ofs.find('\n', line2_end + 1);
  std::string bad = ofs.substr(line2_end + 1, line3_end - line2_end - 1);
  bad.insert(bad.find(',') + 1, std::string(1'000'000, '9') + "z");
  Put(dir_ / "ofs.csv", ofs.substr(0, line2_end + 1) + bad + ofs.substr(line3_end));
  inputs_["ofs.csv"] = Slurp(dir_ / "ofs.csv");
  for (const std::string cmd : {"smooth", "kf", "ekf", "online"}) {
    SCOPED_TRACE(cmd);
    EXPECT_EQ(Run(cmd, {"--out", P("s.csv")}), 2) << err_.substr(0, 500);
    EXPECT_LT(err_.size(), 2000u);
    EXPECT_THAT(err_, HasSubstr(P("ofs.csv") + ":3:"));
    EXPECT_THAT(err_, HasSubstr("characters)"));
    EXPECT_THAT(err_, Not(HasSubstr(std::string(300, '9'))));
    ExpectInputsUnchanged();
    EXPECT_THAT(Leftovers(dir_), IsEmpty());
    // online streams what it received before the bad line (docs/live.md); the others write none.
    if (cmd != "online") {
      EXPECT_FALSE(fs::exists(P("s.csv")));
    }
  }
  fs::remove(P("s.csv"));
  fs::remove(P("s.csv.json"));

  // A NUL byte in a field.
  std::string nul = ofs.substr(line2_end + 1, line3_end - line2_end - 1);
  nul.insert(nul.find(',') + 2, std::string(1, '\0'));
  Put(dir_ / "ofs.csv", ofs.substr(0, line2_end + 1) + nul + ofs.substr(line3_end));
  inputs_["ofs.csv"] = Slurp(dir_ / "ofs.csv");
  EXPECT_EQ(Run("smooth", {"--out", P("s.csv")}), 2) << err_;
  EXPECT_THAT(err_, HasSubstr(P("ofs.csv") + ":3:"));
  EXPECT_THAT(err_, HasSubstr("\\0"));
  EXPECT_EQ(err_.find('\0'), std::string::npos);
  ExpectInputsUnchanged();
  EXPECT_FALSE(fs::exists(P("s.csv")));
}

}  // namespace
}  // namespace ofsfuse
