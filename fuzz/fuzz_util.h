// Shared pieces of the libFuzzer targets (fuzz/*_fuzz.cc). Every target feeds its input to one
// reader; the reader may reject it only with ofsfuse::InputError, which the target catches. Any
// other exception escapes to libFuzzer (a crash), as do sanitizer reports, leaks and timeouts.
// Some targets also check a property of an accepted input (write -> read gives the same values,
// a streaming parser is unchanged by a rejected row); a broken property aborts via FUZZ_CHECK.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cmath>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#define FUZZ_CHECK(cond)                                                          \
  do {                                                                            \
    if (!(cond)) {                                                                \
      std::fprintf(stderr, "%s:%d: FUZZ_CHECK failed: %s\n", __FILE__, __LINE__, \
                   #cond);                                                        \
      std::abort();                                                               \
    }                                                                             \
  } while (false)

namespace ofsfuse::fuzz {

inline std::string ToText(const uint8_t* data, size_t size) {
  return std::string(reinterpret_cast<const char*>(data), size);
}

// The lines of text split at '\n' (the '\r' of CRLF is left for the parser to strip); a final
// line without '\n' is kept, an empty text gives no lines.
inline std::vector<std::string_view> SplitLines(std::string_view text) {
  std::vector<std::string_view> lines;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t nl = text.find('\n', pos);
    if (nl == std::string_view::npos) nl = text.size();
    lines.push_back(text.substr(pos, nl - pos));
    pos = nl + 1;
  }
  return lines;
}

// Bitwise equality of doubles (distinguishes -0 from 0; NaN never reaches here).
inline bool Same(double a, double b) { return a == b && std::signbit(a) == std::signbit(b); }

}  // namespace ofsfuse::fuzz
