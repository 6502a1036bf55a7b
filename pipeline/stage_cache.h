// Re-running `ofsfuse run` skips the stages whose inputs did not change. A stage's key is a hash
// of the program version, the stage's options (a canonical JSON dump) and the full content of
// every input file (FNV-1a 64 over the bytes; inputs are small compared with a solve: a 1-hour
// 100 Hz ofs.csv is ~15 MB). Outputs of one stage are inputs of the next, so a change anywhere
// cascades downstream. The keys live in OUT/stages.json:
//   {"version": 1, "stages": {"smooth": {"key": "...", "outputs": ["smooth.csv", ...]}, ...}}
// A stage is up to date when its stored key equals the new one and every listed output exists.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace ofsfuse::pipeline {

// FNV-1a 64 of a byte string, continuing from `h` (default: the offset basis).
std::uint64_t Fnv1a64(const std::string& bytes, std::uint64_t h = 14695981039346656037ull);
// Hash of a file's content, streamed; InputError("PATH: cannot open") when it cannot be read.
std::uint64_t HashFile(const std::string& path);

class StageCache {
 public:
  // Reads OUT/stages.json when it exists (a corrupt file is treated as empty: everything reruns).
  explicit StageCache(std::string out_dir);

  // The key of a stage: hex of the hash of options.dump() and each input's name and content.
  static std::string Key(const nlohmann::json& options, const std::vector<std::string>& inputs);

  // True when stage `name` was recorded with this key and all its outputs exist.
  bool UpToDate(const std::string& name, const std::string& key) const;
  // Records the stage (outputs relative to out_dir or absolute) and rewrites stages.json
  // atomically, so an interrupted run keeps the stages that finished.
  void Record(const std::string& name, const std::string& key,
              const std::vector<std::string>& outputs);
  // Forgets a stage (it will rerun), e.g. before running it.
  void Invalidate(const std::string& name);

  const std::string& path() const { return path_; }

 private:
  void Save() const;
  std::string out_dir_, path_;
  nlohmann::json stages_ = nlohmann::json::object();
};

}  // namespace ofsfuse::pipeline
