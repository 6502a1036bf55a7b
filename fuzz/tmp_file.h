// A per-process scratch file for the targets whose writer only writes to a path.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

namespace ofsfuse::fuzz {

inline const std::string& ScratchPath(const char* stem) {
  static const std::string path =
      (std::filesystem::temp_directory_path() /
       (std::string("ofsfuse_fuzz_") + stem + "_" + std::to_string(::getpid())))
          .string();
  return path;
}

}  // namespace ofsfuse::fuzz
