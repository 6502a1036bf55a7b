#include "pipeline/stage_cache.h"

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "io/files.h"

namespace ofsfuse::pipeline {
namespace fs = std::filesystem;

namespace {
constexpr std::uint64_t kFnvPrime = 1099511628211ull;

std::uint64_t Mix(const char* data, size_t n, std::uint64_t h) {
  for (size_t i = 0; i < n; ++i) {
    h ^= static_cast<unsigned char>(data[i]);
    h *= kFnvPrime;
  }
  return h;
}

std::string Hex(std::uint64_t h) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(h));
  return buf;
}
}  // namespace

std::uint64_t Fnv1a64(const std::string& bytes, std::uint64_t h) {
  return Mix(bytes.data(), bytes.size(), h);
}

std::uint64_t HashFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  std::uint64_t h = 14695981039346656037ull;
  std::vector<char> buf(1 << 16);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    h = Mix(buf.data(), static_cast<size_t>(in.gcount()), h);
  }
  return h;
}

StageCache::StageCache(std::string out_dir)
    : out_dir_(std::move(out_dir)), path_((fs::path(out_dir_) / "stages.json").string()) {
  std::error_code ec;
  if (!fs::is_regular_file(path_, ec)) return;
  try {
    const nlohmann::json j = nlohmann::json::parse(io::ReadFile(path_));
    if (j.value("version", 0) == 1 && j.contains("stages") && j["stages"].is_object()) {
      stages_ = j["stages"];
    }
  } catch (const std::exception&) {
    stages_ = nlohmann::json::object();  // corrupt: rerun everything
  }
}

std::string StageCache::Key(const nlohmann::json& options, const std::vector<std::string>& inputs) {
  std::uint64_t h = Fnv1a64(options.dump());
  for (const std::string& in : inputs) {
    h = Fnv1a64(fs::path(in).filename().string(), h);
    const std::uint64_t fh = HashFile(in);
    h = Mix(reinterpret_cast<const char*>(&fh), sizeof(fh), h);
  }
  return Hex(h);
}

bool StageCache::UpToDate(const std::string& name, const std::string& key) const {
  if (!stages_.contains(name)) return false;
  const nlohmann::json& s = stages_[name];
  if (!s.is_object() || s.value("key", std::string()) != key) return false;
  if (!s.contains("outputs") || !s["outputs"].is_array()) return false;
  for (const auto& o : s["outputs"]) {
    if (!o.is_string()) return false;
    fs::path p(o.get<std::string>());
    if (p.is_relative()) p = fs::path(out_dir_) / p;
    std::error_code ec;
    if (!fs::exists(p, ec)) return false;
  }
  return true;
}

void StageCache::Record(const std::string& name, const std::string& key,
                        const std::vector<std::string>& outputs) {
  nlohmann::json outs = nlohmann::json::array();
  for (const std::string& o : outputs) {
    const fs::path p(o);
    const fs::path rel = p.lexically_relative(out_dir_);
    outs.push_back(!rel.empty() && rel.native()[0] != '.' ? rel.string() : p.string());
  }
  stages_[name] = {{"key", key}, {"outputs", outs}};
  Save();
}

void StageCache::Invalidate(const std::string& name) {
  if (stages_.erase(name) > 0) Save();
}

void StageCache::Save() const {
  const nlohmann::json j = {{"version", 1}, {"stages", stages_}};
  io::WriteFileAtomic(path_, j.dump(2) + "\n");
}

}  // namespace ofsfuse::pipeline
