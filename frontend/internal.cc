#include "frontend/internal.h"

#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/error.h"
#include "io/files.h"

namespace ofsfuse::frontend::internal {

std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// io/output_set.h: an exclusive temp beside path (never through a link), renamed over it.
void WriteFileAtomic(const std::string& path, const std::string& text) {
  io::WriteFileAtomic(path, text);
}

int LineOfKey(const std::string& text, const std::string& key) {
  std::istringstream in(text);
  std::string line;
  for (int no = 1; std::getline(in, line); ++no) {
    const size_t p = line.find_first_not_of(" \t");
    if (p != std::string::npos && line.compare(p, key.size(), key) == 0 &&
        line.size() > p + key.size() && line[p + key.size()] == ':')
      return no;
  }
  return 0;
}

}  // namespace ofsfuse::frontend::internal
