// The outputs of one command, written as a set: never over an input, never through a link, and
// after an interruption either the previous set or the new one, never a mix (issue 17).
//
//   io::OutputSet out("smooth");
//   out.AddInput("--ofs", args.ofs);                  // every file the command reads
//   out.AddOutput("--out", args.out);                 // every file it writes, derived ones too:
//   out.AddOutput("--out (sidecar)", io::SidecarPath(args.out));
//   out.CheckPaths();                                 // before any input is read (and kinds)
//   ... compute ...
//   out.Stage(args.out, io::TrajectoryCsvText(args.out, traj));   // to a temp file
//   out.Stage(io::SidecarPath(args.out), io::SidecarJsonText(config, summary));
//   out.Commit();                                     // all renamed together
//
// Paths. CheckPaths() refuses (InputError, exit code 2) an output that resolves to an input or
// to another output: same path after std::filesystem::weakly_canonical (symlinks, "..", "./"),
// or, for files that exist, the same st_dev/st_ino (hard links, bind mounts). "-" (stdin or
// stdout) and "udp:..." are not paths and are skipped; two outputs naming the same character
// device (/dev/null twice) are allowed.
//
// Staging. A regular output is written to a temp file created exclusively (mkostemps: O_CREAT |
// O_EXCL, mode 0600, a random name ".NAME.XXXXXX.tmp") in the target's own directory, so no
// existing file or link is ever opened and the rename stays on one file system. Its mode becomes
// the replaced file's, or 0666 & ~umask for a new file. A symlink at the output path is replaced
// by the new file (rename(2) does not follow it): the file it pointed to is not touched.
// A FIFO or a character device at the output path (or a symlink to one) is written through:
// opened for writing (no O_CREAT, no O_TRUNC, O_NONBLOCK for the open only, so a FIFO without a
// reader is an error instead of a hang) and streamed at commit; the node is never replaced. A
// directory, block device or socket at the output path is refused (InputError).
//
// Commit. SIGINT, SIGTERM and SIGHUP are blocked while the temps are renamed, so a signal takes
// effect before the first or after the last rename. Each replaced file is first hard-linked to
// a backup name; if a rename fails, the files already renamed are put back and the new files
// removed, so the previous set is restored. Write-through outputs are opened before the renames
// (a FIFO without a reader stops the commit before any file is replaced) and written after
// them, with signals unblocked (a slow reader can still be interrupted); they are streams, not
// part of the atomic set.
//
// Interruption. Until Commit() every temp is in a process-wide registry. On SIGINT, SIGTERM or
// SIGHUP whose previous disposition was the default (terminate), the handler unlinks every
// registered temp, restores the default and re-raises: the process ends as before, leaving the
// previous set. When another handler was installed (a cooperative stop flag, asio::signal_set
// in `ofsfuse online`) that handler is called instead and the program stays in control: its
// exception unwinds to ~OutputSet, which removes the temps (a handler that ends the process
// itself calls RemoveStagedTempsNow() first). Not covered: SIGKILL and power loss
// (a temp may remain; its name starts with '.' and ends in ".tmp"). No fsync: the set is atomic
// against interruption, not durable against a crash of the machine.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace ofsfuse::io {

// A path a command reads or writes and the flag that named it, for messages ("--ofs",
// "--out (sidecar)").
struct NamedPath {
  std::string flag;
  std::string path;
};

// Throws InputError("COMMAND: --out 'P' is the same file as --ofs 'Q' (/abs/Q): refusing to
// overwrite an input") or ("COMMAND: --tum 'P' and --out 'Q' are the same file (...): one
// output would overwrite the other"). Empty paths, "-" and "udp:..." are skipped.
void CheckOutputPaths(const std::string& command, const std::vector<NamedPath>& inputs,
                      const std::vector<NamedPath>& outputs);

// Throws InputError("COMMAND: --out 'P' is a directory, expected a file to write") for an output
// path that is an existing directory (not a symlink to one: Stage replaces the link), block
// device or socket: what OutputSet::Stage refuses, found before the command computes anything.
void CheckOutputKinds(const std::string& command, const std::vector<NamedPath>& outputs);

// Throws InputError("COMMAND: --out 'DIR' is not a directory, expected a directory for the
// outputs") when DIR exists and is not a directory (or a link to one): for the commands whose
// --out is a folder (simulate, drift, run), before any work. A DIR that cannot be made (a file
// on the way to it) is not checked: making it fails later, exit 1 (unwritable), as for files.
void CheckOutputDirectory(const std::string& command, const std::string& flag,
                          const std::string& dir);

// Unlinks every staged temp of every OutputSet in the process; async-signal-safe. For a signal
// handler that ends the process itself (_exit on a second SIGINT): call this first.
void RemoveStagedTempsNow() noexcept;

class OutputSet {
 public:
  explicit OutputSet(std::string command = "");
  ~OutputSet();  // Abort() unless committed
  OutputSet(const OutputSet&) = delete;
  OutputSet& operator=(const OutputSet&) = delete;

  // Declares a path for CheckPaths(); empty paths are ignored.
  void AddInput(const std::string& flag, const std::string& path);
  void AddOutput(const std::string& flag, const std::string& path);
  // CheckOutputPaths(command, inputs, outputs), then CheckOutputKinds(command, outputs): every
  // command calls it before it reads an input, so a directory --out is refused before any work.
  void CheckPaths() const;
  void CheckKinds() const;  // CheckOutputKinds(command, outputs) alone
  // The paths every estimator command has: inputs --rig, --ofs, --camera; outputs --out with
  // its sidecar (OUT.json) and --tum.
  void AddEstimatorPaths(const std::string& rig, const std::string& ofs,
                         const std::string& camera, const std::string& out,
                         const std::string& tum);

  // Writes text to a new temp file beside path (or keeps it for a write-through output).
  // A path staged twice in one set is a std::logic_error. Throws std::runtime_error when the
  // temp cannot be written (the temp is removed), InputError when path cannot be an output.
  void Stage(const std::string& path, std::string_view text);
  // Renames every staged temp over its path, then writes the write-through outputs. Throws
  // std::runtime_error on failure, with the previous files restored and no temp left.
  void Commit();
  // Removes every temp not yet committed. Safe to call twice.
  void Abort();

  // Temp files staged and not yet committed or aborted (for tests).
  std::vector<std::string> TempPaths() const;

 private:
  struct Staged {
    std::string path;
    std::string tmp;   // regular output: the temp file; empty for write-through
    std::string text;  // write-through output: the bytes to stream at commit
    bool write_through = false;
    int slot = -1;  // index in the signal-cleanup registry
  };
  std::string command_;
  std::vector<NamedPath> inputs_, outputs_;
  std::vector<Staged> staged_;
  bool committed_ = false;
};

}  // namespace ofsfuse::io
