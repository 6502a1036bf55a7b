// Whole-file reading, atomic writing (io/output_set.h) and the JSON sidecar of every output.
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/error.h"
#include "io/files.h"
#include "io/output_set.h"

#ifndef OFSFUSE_VERSION
#define OFSFUSE_VERSION "0.1.0"
#endif

namespace ofsfuse::io {

void WriteFileAtomic(const std::string& path, std::string_view text) {
  OutputSet set;
  set.Stage(path, text);
  set.Commit();
}

std::string ReadFile(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    throw InputError(path + ": cannot open (is a directory)");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open (" + std::strerror(errno) + ")");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw InputError(path + ": read error");
  return ss.str();
}

std::string SidecarPath(const std::string& output_path) { return output_path + ".json"; }

std::string SidecarJsonText(const nlohmann::json& config, const nlohmann::json& summary) {
  nlohmann::json j;
  j["program"] = "ofsfuse";
  j["version"] = OFSFUSE_VERSION;
  j["config"] = config;
  j["summary"] = summary;
  return j.dump(2) + "\n";
}

void WriteSidecarJson(const std::string& output_path, const nlohmann::json& config,
                      const nlohmann::json& summary) {
  WriteFileAtomic(SidecarPath(output_path), SidecarJsonText(config, summary));
}

}  // namespace ofsfuse::io
