// Whole-file reading, atomic writing and the JSON sidecar of every output.
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/error.h"
#include "io/files.h"

#ifndef OFSFUSE_VERSION
#define OFSFUSE_VERSION "0.1.0"
#endif

namespace ofsfuse::io {

void WriteFileAtomic(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) {
      throw std::runtime_error(path + ": cannot write " + tmp + " (" + std::strerror(errno) + ")");
    }
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.flush();
    if (!out) {
      out.close();
      std::remove(tmp.c_str());
      throw std::runtime_error(path + ": write to " + tmp + " failed");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    std::remove(tmp.c_str());
    throw std::runtime_error(path + ": cannot rename " + tmp + " (" + std::strerror(err) + ")");
  }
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

void WriteSidecarJson(const std::string& output_path, const nlohmann::json& config,
                      const nlohmann::json& summary) {
  nlohmann::json j;
  j["program"] = "ofsfuse";
  j["version"] = OFSFUSE_VERSION;
  j["config"] = config;
  j["summary"] = summary;
  WriteFileAtomic(output_path + ".json", j.dump(2) + "\n");
}

}  // namespace ofsfuse::io
