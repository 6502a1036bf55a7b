#include "frontend/internal.h"

#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/error.h"

namespace ofsfuse::frontend::internal {

std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void WriteFileAtomic(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error(tmp + ": cannot open for writing");
    out << text;
    out.flush();
    if (!out) throw std::runtime_error(tmp + ": write failed");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw std::runtime_error(path + ": cannot rename " + tmp + " over it");
  }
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
