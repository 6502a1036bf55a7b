// io::OutputSet and io::CheckOutputPaths (issue 17): temps never through a link, FIFO written
// through, the whole set or none on an exception, a failed rename or a signal, and the path
// check (same path, "..", symlink, hard link, output twice).
#include "io/output_set.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/error.h"
#include "io/files.h"
#include "tests/io/io_test_util.h"

namespace ofsfuse::io {
namespace {

using ::testing::HasSubstr;

using testutil::Leftovers;
using testutil::Put;
using testutil::Slurp;

bool IsFifo(const fs::path& p) {
  struct stat st {};
  return ::lstat(p.c_str(), &st) == 0 && S_ISFIFO(st.st_mode);
}

TEST(OutputSet, CommitWritesEveryFileAndLeavesNoTemp) {
  const fs::path dir = TempDir();
  Put(dir / "a.csv", "old a\n");
  OutputSet set;
  set.Stage((dir / "a.csv").string(), "new a\n");
  set.Stage((dir / "b.csv").string(), "new b\n");
  EXPECT_EQ(set.TempPaths().size(), 2u);
  EXPECT_EQ(Slurp(dir / "a.csv"), "old a\n");  // nothing visible before the commit
  EXPECT_FALSE(fs::exists(dir / "b.csv"));
  set.Commit();
  EXPECT_EQ(Slurp(dir / "a.csv"), "new a\n");
  EXPECT_EQ(Slurp(dir / "b.csv"), "new b\n");
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

TEST(OutputSet, NewFileGetsUmaskModeAndAReplacedFileKeepsItsMode) {
  const fs::path dir = TempDir();
  const mode_t mask = ::umask(022);
  ::umask(mask);
  WriteFileAtomic((dir / "new.csv").string(), "x");
  struct stat st {};
  ASSERT_EQ(::stat((dir / "new.csv").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0666 & ~mask);
  Put(dir / "kept.csv", "x");
  ::chmod((dir / "kept.csv").c_str(), 0640);
  WriteFileAtomic((dir / "kept.csv").string(), "y");
  ASSERT_EQ(::stat((dir / "kept.csv").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0640u);
  fs::remove_all(dir);
}

// Issue 17, item 3: an existing OUT.tmp that is a symlink had its target overwritten.
TEST(OutputSet, AnExistingTmpSymlinkIsNeitherFollowedNorTouched) {
  const fs::path dir = TempDir();
  Put(dir / "victim", "secret\n");
  fs::create_symlink(dir / "victim", dir / "s.csv.tmp");
  WriteFileAtomic((dir / "s.csv").string(), "t,x,y,yaw\n");
  EXPECT_EQ(Slurp(dir / "victim"), "secret\n");
  EXPECT_TRUE(fs::is_symlink(dir / "s.csv.tmp"));
  EXPECT_FALSE(fs::is_symlink(dir / "s.csv"));
  EXPECT_EQ(Slurp(dir / "s.csv"), "t,x,y,yaw\n");
  fs::remove(dir / "s.csv.tmp");
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

TEST(OutputSet, ASymlinkAtTheOutputPathIsReplacedAndItsTargetKept) {
  const fs::path dir = TempDir();
  Put(dir / "victim", "secret\n");
  fs::create_symlink(dir / "victim", dir / "s.csv");
  WriteFileAtomic((dir / "s.csv").string(), "new\n");
  EXPECT_EQ(Slurp(dir / "victim"), "secret\n");
  EXPECT_FALSE(fs::is_symlink(dir / "s.csv"));
  EXPECT_EQ(Slurp(dir / "s.csv"), "new\n");
  fs::remove_all(dir);
}

TEST(OutputSet, AFifoIsWrittenThroughAndStaysAFifo) {
  const fs::path dir = TempDir();
  const fs::path fifo = dir / "out.csv";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  std::string received;
  std::thread reader([&] { received = Slurp(fifo); });  // blocks until the writer opens it
  // The writer's non-blocking open fails while the reader has not opened yet: retry briefly.
  bool written = false;
  for (int i = 0; i < 100 && !written; ++i) {
    try {
      WriteFileAtomic(fifo.string(), "t,x,y,yaw\n1,2,3,0\n");
      written = true;
    } catch (const std::runtime_error&) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  reader.join();
  EXPECT_TRUE(written);
  EXPECT_EQ(received, "t,x,y,yaw\n1,2,3,0\n");
  EXPECT_TRUE(IsFifo(fifo));
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

TEST(OutputSet, AFifoWithoutAReaderStopsTheCommitBeforeAnyFileIsReplaced) {
  const fs::path dir = TempDir();
  Put(dir / "a.csv", "old a\n");
  const fs::path fifo = dir / "b.csv";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0644), 0);
  OutputSet set;
  set.Stage((dir / "a.csv").string(), "new a\n");
  set.Stage(fifo.string(), "new b\n");
  try {
    set.Commit();
    ADD_FAILURE() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("b.csv: is a FIFO that no process is reading"));
  }
  EXPECT_EQ(Slurp(dir / "a.csv"), "old a\n");
  EXPECT_TRUE(IsFifo(fifo));
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

TEST(OutputSet, CharacterDeviceIsWrittenThroughNotReplaced) {
  WriteFileAtomic("/dev/null", "discarded\n");
  struct stat st {};
  ASSERT_EQ(::lstat("/dev/null", &st), 0);
  EXPECT_TRUE(S_ISCHR(st.st_mode));
  OutputSet set;  // the same device twice is allowed
  set.Stage("/dev/null", "a");
  set.Stage("/dev/null", "b");
  set.Commit();
}

TEST(OutputSet, DirectoryIsRefusedAsAnInputError) {
  const fs::path dir = TempDir();
  fs::create_directories(dir / "out");
  try {
    WriteFileAtomic((dir / "out").string(), "x");
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("out: is a directory"));
  }
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

// CheckKinds refuses before any work what Stage would refuse after it, and only that: a
// directory (named with its flag), not a symlink to one (Stage replaces the link), a new
// file, an existing file or a character device.
TEST(OutputSet, CheckKindsRefusesADirectoryAndOnlyWhatStageRefuses) {
  const fs::path dir = TempDir();
  fs::create_directories(dir / "out");
  Put(dir / "file.csv", "x");
  fs::create_directory_symlink(dir / "out", dir / "link");
  OutputSet ok("cmd");
  ok.AddOutput("--a", (dir / "new.csv").string());
  ok.AddOutput("--b", (dir / "file.csv").string());
  ok.AddOutput("--c", (dir / "link").string());
  ok.AddOutput("--d", "/dev/null");
  ok.AddOutput("--e", "-");
  EXPECT_NO_THROW(ok.CheckKinds());
  OutputSet bad("cmd");
  bad.AddOutput("--a", (dir / "new.csv").string());
  bad.AddOutput("--out (sidecar)", (dir / "out").string());
  try {
    bad.CheckKinds();
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cmd: --out (sidecar) '" + (dir / "out").string() +
                                    "' is a directory, expected a file to write"));
  }
  EXPECT_THROW(bad.Stage((dir / "out").string(), "x"), InputError);  // Stage agrees
  ok.Stage((dir / "link").string(), "replaced\n");
  ok.Commit();
  EXPECT_FALSE(fs::is_symlink(dir / "link"));
  EXPECT_EQ(Slurp(dir / "link"), "replaced\n");
  EXPECT_TRUE(fs::is_directory(dir / "out"));
  fs::remove_all(dir);
}

// CheckPaths checks the kinds too (every command calls it before reading an input), so a
// directory --out is refused before any work, not at the commit.
TEST(OutputSet, CheckPathsAlsoRefusesADirectoryOutput) {
  const fs::path dir = TempDir();
  fs::create_directories(dir / "out");
  OutputSet bad("cmd");
  bad.AddInput("--in", (dir / "in.csv").string());
  bad.AddOutput("--out", (dir / "out").string());
  try {
    bad.CheckPaths();
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cmd: --out '" + (dir / "out").string() + "' is a directory"));
  }
  fs::remove_all(dir);
}

// Output folders (simulate, drift, run --out DIR): a missing folder (made later), a folder or a
// link to one are fine; a file there is refused.
TEST(CheckOutputDirectory, RefusesAFileWhereAFolderIsToBeMade) {
  const fs::path dir = TempDir();
  fs::create_directories(dir / "d");
  Put(dir / "f", "x");
  fs::create_directory_symlink(dir / "d", dir / "link");
  for (const fs::path& ok : {dir / "d", dir / "link", dir / "new", dir / "d" / "new" / "deeper"}) {
    EXPECT_NO_THROW(CheckOutputDirectory("cmd", "--out", ok.string())) << ok;
  }
  EXPECT_NO_THROW(CheckOutputDirectory("cmd", "--out", ""));
  const std::string f = (dir / "f").string();
  try {
    CheckOutputDirectory("cmd", "--out", f);
    ADD_FAILURE() << "no throw";
  } catch (const InputError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cmd: --out '" + f + "' is not a directory"));
  }
  // A folder that cannot be made is unwritable (exit 1 when it is made), not the wrong kind.
  EXPECT_NO_THROW(CheckOutputDirectory("cmd", "--out", f + "/sub/x"));
  EXPECT_EQ(Slurp(dir / "f"), "x");
  fs::remove_all(dir);
}

TEST(OutputSet, AnExceptionBeforeTheCommitLeavesTheOldSetAndNoTemp) {
  const fs::path dir = TempDir();
  Put(dir / "a.csv", "old a\n");
  Put(dir / "a.csv.json", "old json\n");
  try {
    OutputSet set;
    set.Stage((dir / "a.csv").string(), "new a\n");
    set.Stage((dir / "a.csv.json").string(), "new json\n");
    throw std::runtime_error("solver failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_EQ(Slurp(dir / "a.csv"), "old a\n");
  EXPECT_EQ(Slurp(dir / "a.csv.json"), "old json\n");
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

TEST(OutputSet, AFailedRenameRestoresThePreviousSet) {
  const fs::path dir = TempDir();
  Put(dir / "a.csv", "old a\n");
  OutputSet set;
  set.Stage((dir / "a.csv").string(), "new a\n");
  set.Stage((dir / "b.csv").string(), "new b\n");
  set.Stage((dir / "c.csv").string(), "new c\n");
  // c.csv becomes a non-empty directory after staging: its rename fails, a and b are undone.
  fs::create_directories(dir / "c.csv" / "inside");
  try {
    set.Commit();
    ADD_FAILURE() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("c.csv: cannot rename"));
    EXPECT_THAT(e.what(), HasSubstr("previous outputs are restored"));
  }
  EXPECT_EQ(Slurp(dir / "a.csv"), "old a\n");
  EXPECT_FALSE(fs::exists(dir / "b.csv"));
  EXPECT_TRUE(fs::is_directory(dir / "c.csv" / "inside"));
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

// A signal with the default disposition while outputs are staged: the handler removes the
// temps and the process still dies of the signal, leaving the old set.
TEST(OutputSet, SigtermWhileStagedRemovesTheTempsAndKeepsTheOldSet) {
  for (const int sig : {SIGTERM, SIGINT, SIGHUP}) {
    const fs::path dir = TempDir();
    Put(dir / "a.csv", "old a\n");
    Put(dir / "a.csv.json", "old json\n");
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      ::signal(sig, SIG_DFL);
      OutputSet set;
      set.Stage((dir / "a.csv").string(), "new a\n");
      set.Stage((dir / "a.csv.json").string(), "new json\n");
      set.Stage((dir / "b.tum").string(), "new tum\n");
      ::kill(::getpid(), sig);
      ::_exit(3);  // not reached
    }
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(WIFSIGNALED(status)) << "signal " << sig;
    if (WIFSIGNALED(status)) {
      EXPECT_EQ(WTERMSIG(status), sig);
    }
    EXPECT_EQ(Slurp(dir / "a.csv"), "old a\n");
    EXPECT_EQ(Slurp(dir / "a.csv.json"), "old json\n");
    EXPECT_FALSE(fs::exists(dir / "b.tum"));
    EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty()) << "signal " << sig;
    fs::remove_all(dir);
  }
}

std::atomic<int> g_stop_requests{0};
extern "C" void CountStop(int) { ++g_stop_requests; }

// A program that handles SIGTERM itself (a stop flag) keeps control: its handler is called,
// the temps stay until it aborts, then none is left.
TEST(OutputSet, ACooperativeHandlerIsCalledAndTheProgramAborts) {
  const fs::path dir = TempDir();
  Put(dir / "a.csv", "old a\n");
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::signal(SIGTERM, &CountStop);
    int code = 0;
    {
      OutputSet set;
      set.Stage((dir / "a.csv").string(), "new a\n");
      ::kill(::getpid(), SIGTERM);
      if (g_stop_requests != 1) code |= 1;
      if (set.TempPaths().size() != 1 || !fs::exists(set.TempPaths()[0])) code |= 2;
    }  // ~OutputSet: the program decided to stop
    struct sigaction sa {};
    ::sigaction(SIGTERM, nullptr, &sa);
    if (sa.sa_handler != &CountStop) code |= 4;  // the program's handler is back
    ::_exit(code);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_EQ(Slurp(dir / "a.csv"), "old a\n");
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

TEST(OutputSet, RemoveStagedTempsNowUnlinksEveryTemp) {
  const fs::path dir = TempDir();
  OutputSet a, b;
  a.Stage((dir / "a.csv").string(), "1");
  b.Stage((dir / "b.csv").string(), "2");
  EXPECT_EQ(Leftovers(dir).size(), 2u);
  RemoveStagedTempsNow();
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

TEST(OutputSet, StagingOnePathTwiceIsALogicError) {
  const fs::path dir = TempDir();
  OutputSet set;
  set.Stage((dir / "a.csv").string(), "1");
  EXPECT_THROW(set.Stage((dir / "a.csv").string(), "2"), std::logic_error);
  set.Abort();
  EXPECT_THAT(Leftovers(dir), ::testing::IsEmpty());
  fs::remove_all(dir);
}

// ------------------------------------------------------------------ CheckOutputPaths

std::string CheckMessage(const std::vector<NamedPath>& in, const std::vector<NamedPath>& out) {
  try {
    CheckOutputPaths("smooth", in, out);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

TEST(CheckOutputPaths, OutputThatIsAnInputIsRefusedNamingBothFlags) {
  const fs::path dir = TempDir();
  Put(dir / "ofs.csv", "t,dx0,dy0\n");
  const std::string ofs = (dir / "ofs.csv").string();
  const std::string other = (dir / "sub" / ".." / "ofs.csv").string();
  fs::create_directories(dir / "sub");
  fs::create_symlink(dir / "ofs.csv", dir / "link.csv");
  fs::create_hard_link(dir / "ofs.csv", dir / "hard.csv");
  for (const std::string& out :
       {ofs, other, (dir / "link.csv").string(), (dir / "hard.csv").string()}) {
    const std::string msg = CheckMessage({{"--rig", "rig.yaml"}, {"--ofs", ofs}}, {{"--out", out}});
    EXPECT_THAT(msg, HasSubstr("smooth: --out '" + out + "' is the same file as --ofs '" + ofs))
        << out;
    EXPECT_THAT(msg, HasSubstr("refusing to overwrite an input"));
  }
  EXPECT_EQ(CheckMessage({{"--ofs", ofs}}, {{"--out", (dir / "s.csv").string()}}), "");
  fs::remove_all(dir);
}

TEST(CheckOutputPaths, TwoOutputsAtOnePathAreRefused) {
  const fs::path dir = TempDir();
  const std::string s = (dir / "s.csv").string();
  const std::string msg =
      CheckMessage({}, {{"--out", s}, {"--out (sidecar)", s + ".json"}, {"--tum", s + ".json"}});
  EXPECT_THAT(msg, HasSubstr("--tum '" + s + ".json' and --out (sidecar) '" + s + ".json'"));
  EXPECT_THAT(msg, HasSubstr("one output would overwrite the other"));
  fs::remove_all(dir);
}

TEST(CheckOutputPaths, StdioUdpEmptyAndDevNullTwiceAreAccepted) {
  EXPECT_EQ(CheckMessage({{"--ofs", "-"}, {"--camera", "udp:0.0.0.0:5600"}, {"--config", ""}},
                         {{"--out", "-"}, {"--final-out", "/dev/null"}, {"--udp", "/dev/null"}}),
            "");
  EXPECT_THAT(CheckMessage({{"--ofs", "/dev/null"}}, {{"--out", "/dev/null"}}),
              HasSubstr("is the same file as --ofs"));
}

}  // namespace
}  // namespace ofsfuse::io
