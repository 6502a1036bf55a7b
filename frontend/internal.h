// Small helpers shared by the frontend's .cc files (frontend/ does not link io/).
#pragma once

#include <string>

namespace ofsfuse::frontend::internal {

// Whole file as text; InputError("PATH: cannot open") when it cannot be read.
std::string ReadWholeFile(const std::string& path);
// Writes PATH.tmp and renames it over PATH; std::runtime_error on failure.
void WriteFileAtomic(const std::string& path, const std::string& text);
// 1-based line of the first line of text whose first non-blank characters are `key:`; 0 if none.
int LineOfKey(const std::string& text, const std::string& key);

}  // namespace ofsfuse::frontend::internal
