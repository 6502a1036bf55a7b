#include "io/output_set.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <stdexcept>
#include <system_error>

#include "core/error.h"
#include "io/files.h"

namespace ofsfuse::io {
namespace fs = std::filesystem;
namespace {

// ------------------------------------------------------------ signal-cleanup registry
// Fixed storage: the handler may only read memory and call async-signal-safe functions
// (unlink, sigaction, raise).

constexpr int kMaxTemps = 256;
constexpr size_t kMaxTempPath = 4096;
constexpr int kSignals[] = {SIGINT, SIGTERM, SIGHUP};
constexpr int kNumSignals = sizeof(kSignals) / sizeof(kSignals[0]);

struct TempSlot {
  std::atomic<bool> used{false};
  char path[kMaxTempPath];
};
TempSlot g_slots[kMaxTemps];
struct sigaction g_previous[kNumSignals];
std::mutex g_registry_mutex;
int g_registered = 0;  // under g_registry_mutex

}  // namespace

void RemoveStagedTempsNow() noexcept {
  for (TempSlot& s : g_slots) {
    if (s.used.load(std::memory_order_acquire)) ::unlink(s.path);
  }
}

namespace {

extern "C" void RemoveTempsOnSignal(int sig, siginfo_t* info, void* context) {
  int i = 0;
  while (i < kNumSignals && kSignals[i] != sig) ++i;
  if (i == kNumSignals) return;
  const struct sigaction& prev = g_previous[i];
  if (prev.sa_flags & SA_SIGINFO) {
    if (prev.sa_sigaction != nullptr) {
      prev.sa_sigaction(sig, info, context);
      return;
    }
  } else if (prev.sa_handler == SIG_IGN) {
    return;
  } else if (prev.sa_handler != SIG_DFL) {
    prev.sa_handler(sig);
    return;
  }
  // The default action would end the process: remove the temps first, then end it.
  RemoveStagedTempsNow();
  struct sigaction dfl {};
  dfl.sa_handler = SIG_DFL;
  sigemptyset(&dfl.sa_mask);
  ::sigaction(sig, &dfl, nullptr);
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, sig);
  ::pthread_sigmask(SIG_UNBLOCK, &set, nullptr);
  ::raise(sig);
}

sigset_t CleanupSignals() {
  sigset_t set;
  sigemptyset(&set);
  for (int s : kSignals) sigaddset(&set, s);
  return set;
}

// Blocks SIGINT/SIGTERM/SIGHUP in this thread for its lifetime.
class SignalBlock {
 public:
  SignalBlock() {
    const sigset_t set = CleanupSignals();
    ::pthread_sigmask(SIG_BLOCK, &set, &old_);
  }
  ~SignalBlock() { ::pthread_sigmask(SIG_SETMASK, &old_, nullptr); }
  SignalBlock(const SignalBlock&) = delete;
  SignalBlock& operator=(const SignalBlock&) = delete;

 private:
  sigset_t old_;
};

// Returns the slot, or -1 when the registry is full or the path too long (the temp is then
// still removed by ~OutputSet on an exception, not by a signal).
int RegisterTemp(const std::string& path) {
  std::lock_guard<std::mutex> lock(g_registry_mutex);
  if (path.size() >= kMaxTempPath) return -1;
  int slot = -1;
  for (int i = 0; i < kMaxTemps && slot < 0; ++i) {
    if (!g_slots[i].used.load(std::memory_order_relaxed)) slot = i;
  }
  if (slot < 0) return -1;
  std::memcpy(g_slots[slot].path, path.c_str(), path.size() + 1);
  g_slots[slot].used.store(true, std::memory_order_release);
  if (g_registered++ == 0) {
    struct sigaction sa {};
    sa.sa_sigaction = &RemoveTempsOnSignal;
    sa.sa_flags = SA_SIGINFO | SA_RESTART;
    sigemptyset(&sa.sa_mask);
    for (int i = 0; i < kNumSignals; ++i) {
      ::sigaction(kSignals[i], nullptr, &g_previous[i]);
      // A signal that is ignored stays ignored (nohup, a shell's background job).
      if (!(g_previous[i].sa_flags & SA_SIGINFO) && g_previous[i].sa_handler == SIG_IGN) continue;
      ::sigaction(kSignals[i], &sa, nullptr);
    }
  }
  return slot;
}

void UnregisterTemp(int slot) {
  if (slot < 0) return;
  std::lock_guard<std::mutex> lock(g_registry_mutex);
  g_slots[slot].used.store(false, std::memory_order_release);
  if (--g_registered == 0) {
    for (int i = 0; i < kNumSignals; ++i) {
      struct sigaction current {};
      ::sigaction(kSignals[i], nullptr, &current);
      // Put the previous handler back unless someone installed another one since.
      if ((current.sa_flags & SA_SIGINFO) && current.sa_sigaction == &RemoveTempsOnSignal) {
        ::sigaction(kSignals[i], &g_previous[i], nullptr);
      }
    }
  }
}

// ------------------------------------------------------------ paths

std::string Errno(int err) { return std::strerror(err); }

mode_t DefaultMode() {
  static const mode_t mode = [] {
    const mode_t mask = ::umask(022);
    ::umask(mask);
    return static_cast<mode_t>(0666 & ~mask);
  }();
  return mode;
}

bool IsSpecialPath(const std::string& path) {
  return path.empty() || path == "-" || path.rfind("udp:", 0) == 0;
}

struct Resolved {
  std::string canonical;
  bool exists = false;
  bool is_char_device = false;
  dev_t dev = 0;
  ino_t ino = 0;
};

Resolved Resolve(const std::string& path) {
  Resolved r;
  std::error_code ec;
  fs::path p = fs::absolute(path, ec);
  if (ec) p = path;
  fs::path c = fs::weakly_canonical(p, ec);
  r.canonical = (ec ? p.lexically_normal() : c).string();
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0) {
    r.exists = true;
    r.is_char_device = S_ISCHR(st.st_mode);
    r.dev = st.st_dev;
    r.ino = st.st_ino;
  }
  return r;
}

bool SameFile(const Resolved& a, const Resolved& b) {
  if (a.canonical == b.canonical) return true;
  return a.exists && b.exists && a.dev == b.dev && a.ino == b.ino;
}

std::string Prefix(const std::string& command) { return command.empty() ? "" : command + ": "; }

// Temp and backup names: ".NAME.XXXXXX.tmp" beside path; NAME cut so the whole fits NAME_MAX.
std::string TempTemplate(const std::string& path) {
  const fs::path p(path);
  std::string base = p.filename().string();
  if (base.size() > 200) base.resize(200);
  const fs::path dir = p.parent_path();
  return (dir / ("." + base + ".XXXXXX.tmp")).string();
}

void WriteAll(int fd, std::string_view text, const std::string& what) {
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw std::runtime_error(what + ": write failed (" + Errno(errno) + ")");
    done += static_cast<size_t>(n);
  }
}

}  // namespace

void CheckOutputPaths(const std::string& command, const std::vector<NamedPath>& inputs,
                      const std::vector<NamedPath>& outputs) {
  std::vector<Resolved> in, out;
  for (const NamedPath& p : inputs)
    in.push_back(IsSpecialPath(p.path) ? Resolved{} : Resolve(p.path));
  for (const NamedPath& p : outputs) {
    out.push_back(IsSpecialPath(p.path) ? Resolved{} : Resolve(p.path));
  }
  for (size_t k = 0; k < outputs.size(); ++k) {
    if (IsSpecialPath(outputs[k].path)) continue;
    for (size_t i = 0; i < inputs.size(); ++i) {
      if (IsSpecialPath(inputs[i].path) || !SameFile(out[k], in[i])) continue;
      throw InputError(Prefix(command) + outputs[k].flag + " '" + outputs[k].path +
                       "' is the same file as " + inputs[i].flag + " '" + inputs[i].path + "' (" +
                       in[i].canonical + "): refusing to overwrite an input");
    }
    for (size_t j = 0; j < k; ++j) {
      if (IsSpecialPath(outputs[j].path) || !SameFile(out[k], out[j])) continue;
      if (out[k].is_char_device && out[j].is_char_device) continue;  // /dev/null twice
      throw InputError(Prefix(command) + outputs[k].flag + " '" + outputs[k].path + "' and " +
                       outputs[j].flag + " '" + outputs[j].path + "' are the same file (" +
                       out[j].canonical + "): one output would overwrite the other");
    }
  }
}

void CheckOutputKinds(const std::string& command, const std::vector<NamedPath>& outputs) {
  for (const NamedPath& p : outputs) {
    if (IsSpecialPath(p.path)) continue;
    // As Stage: a symlink to a directory is replaced, not refused; a device behind one is not.
    struct stat st {};
    if (::lstat(p.path.c_str(), &st) != 0) continue;  // a new file
    struct stat target = st;
    if (S_ISLNK(st.st_mode) && ::stat(p.path.c_str(), &target) != 0) continue;  // dangling
    const char* kind = S_ISDIR(st.st_mode)        ? "a directory"
                       : S_ISBLK(target.st_mode)  ? "a block device"
                       : S_ISSOCK(target.st_mode) ? "a socket"
                                                  : nullptr;
    if (kind) {
      throw InputError(Prefix(command) + p.flag + " '" + p.path + "' is " + kind +
                       ", expected a file to write");
    }
  }
}

void CheckOutputDirectory(const std::string& command, const std::string& flag,
                          const std::string& dir) {
  if (dir.empty()) return;
  // An existing file (or link to one) where the folder goes is the wrong kind, as a directory
  // where a file goes (CheckOutputKinds): refused before any work. A folder that cannot be made
  // (a file on the way to it, no permission) fails when it is made: exit 1, unwritable.
  struct stat st {};
  if (::stat(dir.c_str(), &st) == 0 && !S_ISDIR(st.st_mode)) {
    throw InputError(Prefix(command) + flag + " '" + dir +
                     "' is not a directory, expected a directory for the outputs");
  }
}

OutputSet::OutputSet(std::string command) : command_(std::move(command)) {}

OutputSet::~OutputSet() {
  if (!committed_) Abort();
}

void OutputSet::AddInput(const std::string& flag, const std::string& path) {
  if (!path.empty()) inputs_.push_back({flag, path});
}

void OutputSet::AddOutput(const std::string& flag, const std::string& path) {
  if (!path.empty()) outputs_.push_back({flag, path});
}

void OutputSet::AddEstimatorPaths(const std::string& rig, const std::string& ofs,
                                  const std::string& camera, const std::string& out,
                                  const std::string& tum) {
  AddInput("--rig", rig);
  AddInput("--ofs", ofs);
  AddInput("--camera", camera);
  AddOutput("--out", out);
  AddOutput("--out (sidecar)", SidecarPath(out));
  AddOutput("--tum", tum);
}

void OutputSet::CheckPaths() const {
  CheckOutputPaths(command_, inputs_, outputs_);
  CheckOutputKinds(command_, outputs_);
}

void OutputSet::CheckKinds() const { CheckOutputKinds(command_, outputs_); }

void OutputSet::Stage(const std::string& path, std::string_view text) {
  if (committed_) throw std::logic_error("OutputSet::Stage after Commit: " + path);
  Staged s;
  s.path = path;
  mode_t mode = DefaultMode();
  struct stat st {};
  if (::lstat(path.c_str(), &st) == 0) {
    struct stat target = st;
    if (S_ISLNK(st.st_mode) && ::stat(path.c_str(), &target) != 0) target = st;  // dangling
    if (S_ISFIFO(target.st_mode) || S_ISCHR(target.st_mode)) {
      s.write_through = true;
    } else if (S_ISDIR(target.st_mode) && !S_ISLNK(st.st_mode)) {
      throw InputError(path + ": is a directory, expected a file to write");
    } else if (S_ISBLK(target.st_mode) || S_ISSOCK(target.st_mode)) {
      throw InputError(path + ": is a " + (S_ISBLK(target.st_mode) ? "block device" : "socket") +
                       ": refusing to write an output there");
    } else if (S_ISREG(st.st_mode)) {
      mode = st.st_mode & 07777;
    }
  } else if (errno != ENOENT) {
    throw std::runtime_error(path + ": cannot write (" + Errno(errno) + ")");
  }
  for (const Staged& other : staged_) {
    // Two streams into one device (/dev/null twice) are fine; two files at one path are not.
    if (other.path == path && !(s.write_through && other.write_through)) {
      throw std::logic_error("OutputSet: " + path + " staged twice");
    }
  }
  if (s.write_through) {
    s.text.assign(text.data(), text.size());
    staged_.push_back(std::move(s));
    return;
  }

  std::string tmpl = TempTemplate(path);
  int fd = -1;
  {
    // Created and registered with the signals blocked: no temp exists unregistered.
    SignalBlock block;
    fd = ::mkostemps(tmpl.data(), 4, O_CLOEXEC);
    if (fd < 0) {
      const int err = errno;
      throw std::runtime_error(path + ": cannot create a temp file in '" +
                               fs::path(tmpl).parent_path().string() + "' (" + Errno(err) + ")");
    }
    s.tmp = tmpl;
    s.slot = RegisterTemp(s.tmp);
  }
  staged_.push_back(s);
  try {
    if (::fchmod(fd, mode) != 0) {
      throw std::runtime_error(path + ": cannot set the mode of " + s.tmp + " (" + Errno(errno) +
                               ")");
    }
    WriteAll(fd, text, path + " (temp " + s.tmp + ")");
  } catch (...) {
    ::close(fd);
    ::unlink(s.tmp.c_str());
    UnregisterTemp(s.slot);
    staged_.pop_back();
    throw;
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(s.tmp.c_str());
    UnregisterTemp(s.slot);
    staged_.pop_back();
    throw std::runtime_error(path + ": write to " + s.tmp + " failed (" + Errno(err) + ")");
  }
}

void OutputSet::Commit() {
  if (committed_) throw std::logic_error("OutputSet::Commit twice");
  // 1. Open the write-through outputs first: a FIFO without a reader stops here, before any
  // file is replaced.
  std::vector<int> fds(staged_.size(), -1);
  auto close_all = [&fds] {
    for (int& fd : fds) {
      if (fd >= 0) ::close(fd);
      fd = -1;
    }
  };
  for (size_t k = 0; k < staged_.size(); ++k) {
    if (!staged_[k].write_through) continue;
    const std::string path = staged_[k].path;  // a copy: Abort() below clears staged_
    const int fd = ::open(path.c_str(), O_WRONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
    if (fd < 0) {
      const int err = errno;
      close_all();
      Abort();
      throw std::runtime_error(
          path + (err == ENXIO ? ": is a FIFO that no process is reading: start the reader first"
                               : ": cannot open for writing (" + Errno(err) + ")"));
    }
    fds[k] = fd;
    struct stat st {};
    if (::fstat(fd, &st) != 0 || !(S_ISFIFO(st.st_mode) || S_ISCHR(st.st_mode))) {
      close_all();
      Abort();
      throw std::runtime_error(path +
                               ": changed while the outputs were written (expected a FIFO "
                               "or a character device)");
    }
    ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
  }

  // 2. Rename the temps, signals blocked; keep a hard link of each replaced file to roll back.
  {
    SignalBlock block;
    std::vector<std::string> backups(staged_.size());
    std::vector<bool> existed(staged_.size(), false);
    for (size_t k = 0; k < staged_.size(); ++k) {
      const Staged& s = staged_[k];
      if (s.write_through) continue;
      struct stat st {};
      existed[k] = ::lstat(s.path.c_str(), &st) == 0;
      const std::string backup = s.tmp.substr(0, s.tmp.size() - 4) + ".old";
      if (existed[k] && ::link(s.path.c_str(), backup.c_str()) == 0) backups[k] = backup;
      // No link (a file system without hard links): that file cannot be rolled back.
    }
    auto remove_backups = [&] {
      for (const std::string& b : backups) {
        if (!b.empty()) ::unlink(b.c_str());
      }
    };
    for (size_t k = 0; k < staged_.size(); ++k) {
      Staged& s = staged_[k];
      if (s.write_through) continue;
      if (::rename(s.tmp.c_str(), s.path.c_str()) == 0) {
        UnregisterTemp(s.slot);
        s.slot = -1;
        s.tmp.clear();
        continue;
      }
      const int err = errno;
      // Roll back the files already renamed.
      for (size_t j = 0; j < k; ++j) {
        if (staged_[j].write_through) continue;
        if (!backups[j].empty()) {
          if (::rename(backups[j].c_str(), staged_[j].path.c_str()) == 0) backups[j].clear();
        } else if (!existed[j]) {
          ::unlink(staged_[j].path.c_str());
        }
      }
      remove_backups();
      const std::string path = s.path;
      close_all();
      Abort();
      throw std::runtime_error(path + ": cannot rename the temp file over it (" + Errno(err) +
                               "); the previous outputs are restored");
    }
    remove_backups();
  }
  committed_ = true;

  // 3. Stream the write-through outputs, signals as usual.
  std::string error;
  for (size_t k = 0; k < staged_.size(); ++k) {
    if (fds[k] < 0) continue;
    try {
      WriteAll(fds[k], staged_[k].text, staged_[k].path);
    } catch (const std::exception& e) {
      if (error.empty()) error = e.what();
    }
    ::close(fds[k]);
    fds[k] = -1;
  }
  staged_.clear();
  if (!error.empty()) throw std::runtime_error(error);
}

void OutputSet::Abort() {
  for (Staged& s : staged_) {
    if (!s.tmp.empty()) ::unlink(s.tmp.c_str());
    UnregisterTemp(s.slot);
    s.slot = -1;
    s.tmp.clear();
  }
  staged_.clear();
}

std::vector<std::string> OutputSet::TempPaths() const {
  std::vector<std::string> paths;
  for (const Staged& s : staged_) {
    if (!s.tmp.empty()) paths.push_back(s.tmp);
  }
  return paths;
}

}  // namespace ofsfuse::io
