#include "io/csv.h"

#include <charconv>
#include <cmath>
#include <stdexcept>
#include <system_error>

#include "core/error.h"

namespace ofsfuse::io::csv {
namespace {

bool IsSpace(char c) { return c == ' ' || c == '\t'; }

std::string_view Trim(std::string_view s, size_t* lead) {
  size_t b = 0, e = s.size();
  while (b < e && IsSpace(s[b])) ++b;
  while (e > b && IsSpace(s[e - 1])) --e;
  *lead = b;
  return s.substr(b, e - b);
}

// from_chars accepts neither a leading '+' nor (for doubles) rejects "nan"/"inf": both are
// handled here. Counts above 2^53 would not survive the trip through double.
constexpr int64_t kMaxExactInt = int64_t{1} << 53;

std::string_view SkipPlus(std::string_view s) {
  if (s.size() >= 2 && s[0] == '+' && s[1] != '-' && s[1] != '+') return s.substr(1);
  return s;
}

}  // namespace

std::string_view StripCr(std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  return line;
}

bool IsBlank(std::string_view line) {
  for (char c : line) {
    if (!IsSpace(c) && c != '\r') return false;
  }
  return true;
}

void SplitFields(std::string_view line, std::vector<Field>* fields) {
  fields->clear();
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    const size_t end = comma == std::string_view::npos ? line.size() : comma;
    size_t lead = 0;
    const std::string_view t = Trim(line.substr(start, end - start), &lead);
    fields->push_back(Field{t, static_cast<int>(start + lead) + 1});
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
}

std::string Echo(std::string_view text) {
  const bool cut = text.size() > kEchoMaxChars;
  size_t n = cut ? kEchoMaxChars : text.size();
  // Do not cut a UTF-8 sequence in two (continuation bytes are 10xxxxxx).
  while (cut && n > 0 && (static_cast<unsigned char>(text[n]) & 0xC0) == 0x80) --n;
  const std::string_view shown = text.substr(0, n);
  std::string out = "'";
  for (const char ch : shown) {
    const auto c = static_cast<unsigned char>(ch);
    if (c >= 0x20 && c != 0x7f) {
      out += ch;
    } else if (c == 0) {
      out += "\\0";
    } else if (c == '\t') {
      out += "\\t";
    } else if (c == '\r') {
      out += "\\r";
    } else if (c == '\n') {
      out += "\\n";
    } else {
      static const char kHex[] = "0123456789abcdef";
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 15];
    }
  }
  if (cut) out += "...";
  out += "'";
  if (cut) out += " (" + std::to_string(text.size()) + " characters)";
  return out;
}

void Fail(const std::string& name, int line, int column, const std::string& what,
          std::string_view got) {
  throw InputError(name + ":" + std::to_string(line) + ":" + std::to_string(column) + ": " + what +
                   ", got " + Echo(got));
}

bool ToDouble(std::string_view s, double* v) {
  s = SkipPlus(s);
  if (s.empty()) return false;
  const char* end = s.data() + s.size();
  const auto r = std::from_chars(s.data(), end, *v, std::chars_format::general);
  return r.ec == std::errc() && r.ptr == end && std::isfinite(*v);
}

bool ToInt(std::string_view s, int64_t* v) {
  s = SkipPlus(s);
  if (s.empty()) return false;
  const char* end = s.data() + s.size();
  const auto r = std::from_chars(s.data(), end, *v, 10);
  return r.ec == std::errc() && r.ptr == end && *v <= kMaxExactInt && *v >= -kMaxExactInt;
}

double ParseDouble(const std::string& name, int line, const Field& f, std::string_view field_name) {
  double v = 0.0;
  if (ToDouble(f.text, &v)) return v;
  const std::string prefix = "field '" + std::string(field_name) + "': ";
  // Tell "nan"/"inf"/overflow apart from text that is no number at all.
  double any = 0.0;
  const std::string_view s = SkipPlus(f.text);
  const auto r = std::from_chars(s.data(), s.data() + s.size(), any, std::chars_format::general);
  if (!s.empty() && r.ptr == s.data() + s.size() &&
      (r.ec == std::errc::result_out_of_range || (r.ec == std::errc() && !std::isfinite(any)))) {
    Fail(name, line, f.column, prefix + "expected a finite number", f.text);
  }
  Fail(name, line, f.column, prefix + "expected a number", f.text);
}

int64_t ParseInt(const std::string& name, int line, const Field& f, std::string_view field_name,
                 const char* what_int) {
  int64_t v = 0;
  if (ToInt(f.text, &v)) return v;
  Fail(name, line, f.column, "field '" + std::string(field_name) + "': expected " + what_int,
       f.text);
}

void AppendDouble(std::string* out, double v) {
  if (!std::isfinite(v)) {
    throw std::invalid_argument("io: refusing to write a non-finite number");
  }
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, r.ptr);
}

std::string FormatDouble(double v) {
  std::string s;
  AppendDouble(&s, v);
  return s;
}

void AppendInt(std::string* out, int64_t v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, r.ptr);
}

LineReader::LineReader(std::string_view text) : text_(text) {}

bool LineReader::Next(std::string_view* line, int* line_no) {
  if (pos_ >= text_.size()) return false;
  // Only blank lines left: the end (trailing newlines and blank lines are tolerated).
  if (text_.find_first_not_of(" \t\r\n", pos_) == std::string_view::npos) {
    pos_ = text_.size();
    return false;
  }
  size_t nl = text_.find('\n', pos_);
  if (nl == std::string_view::npos) nl = text_.size();
  *line = StripCr(text_.substr(pos_, nl - pos_));
  pos_ = nl + 1;
  *line_no = ++line_no_;
  return true;
}

int Header::Find(std::string_view name) const {
  for (size_t i = 0; i < fields.size(); ++i) {
    if (fields[i].text == name) return static_cast<int>(i);
  }
  return -1;
}

void SplitRow(const std::string& name, int line_no, int num_columns, std::string_view* line,
              std::vector<Field>* fields) {
  *line = StripCr(*line);
  const std::string n = std::to_string(num_columns);
  if (IsBlank(*line)) {
    Fail(name, line_no, 1, "expected a data row of " + n + " fields, found an empty line", *line);
  }
  fields->reserve(num_columns);
  SplitFields(*line, fields);
  const int n_fields = static_cast<int>(fields->size());
  if (n_fields != num_columns) {
    const int column = n_fields < num_columns ? static_cast<int>(line->size()) + 1
                                              : (*fields)[num_columns].column;
    Fail(name, line_no, column,
         "expected " + n + " fields as in the header, found " + std::to_string(n_fields), *line);
  }
}

Header ParseHeader(std::string_view line, const std::string& name, int line_no) {
  // Columns count characters after a UTF-8 BOM, as editors show them.
  if (line.substr(0, 3) == "\xEF\xBB\xBF") line.remove_prefix(3);
  Header h;
  SplitFields(line, &h.fields);
  for (size_t i = 0; i < h.fields.size(); ++i) {
    const Field& f = h.fields[i];
    if (f.text.empty()) Fail(name, line_no, f.column, "header: expected a column name", f.text);
    for (size_t j = 0; j < i; ++j) {
      if (h.fields[j].text == f.text) {
        Fail(name, line_no, f.column,
             "header: expected each column once, column " + std::to_string(j + 1) +
                 " has the same name",
             f.text);
      }
    }
  }
  return h;
}

}  // namespace ofsfuse::io::csv
