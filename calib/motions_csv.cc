#include "calib/motions_csv.h"

#include <array>
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "core/rig.h"
#include "io/csv.h"

namespace ofsfuse::calib {
namespace {

constexpr std::array<const char*, 5> kColumns = {"t_start", "t_end", "dx", "dy", "dyaw"};

struct Field {
  std::string_view text;
  int column;  // 1-based character column
};

std::vector<Field> Split(std::string_view line) {
  std::vector<Field> fields;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    const size_t end = comma == std::string_view::npos ? line.size() : comma;
    size_t a = start, b = end;
    while (a < b && (line[a] == ' ' || line[a] == '\t')) ++a;
    while (b > a && (line[b - 1] == ' ' || line[b - 1] == '\t')) --b;
    fields.push_back({line.substr(a, b - a), static_cast<int>(a) + 1});
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return fields;
}

[[noreturn]] void Fail(const std::string& name, int line, int column, const std::string& what) {
  throw InputError(name + ":" + std::to_string(line) + ":" + std::to_string(column) + ": " + what);
}

double ParseNumber(const std::string& name, int line, const Field& f, const char* column_name) {
  std::string_view s = f.text;
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  double v = 0.0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (s.empty() || ec != std::errc() || ptr != s.data() + s.size() || !std::isfinite(v)) {
    Fail(name, line, f.column,
         std::string("field '") + column_name + "': expected a finite number, got " +
             io::csv::Echo(f.text));
  }
  return v;
}

}  // namespace

std::vector<SlideStep> ParseMotionsCsv(std::string_view text, const std::string& name) {
  std::vector<SlideStep> steps;
  std::array<int, 5> col;
  col.fill(-1);
  int n_columns = 0;
  int line_no = 0;
  size_t pos = 0;
  if (text.substr(0, 3) == "\xEF\xBB\xBF") pos = 3;
  bool blank_seen = false;
  int blank_line = 0;
  while (pos < text.size()) {
    size_t nl = text.find('\n', pos);
    if (nl == std::string_view::npos) nl = text.size();
    std::string_view line = text.substr(pos, nl - pos);
    pos = nl + 1;
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.find_first_not_of(" \t") == std::string_view::npos) {
      if (!blank_seen) blank_line = line_no;
      blank_seen = true;
      continue;
    }
    if (blank_seen) Fail(name, blank_line, 1, "blank line before more data");
    const std::vector<Field> fields = Split(line);
    if (n_columns == 0) {
      for (size_t j = 0; j < fields.size(); ++j) {
        int which = -1;
        for (size_t c = 0; c < kColumns.size(); ++c) {
          if (fields[j].text == kColumns[c]) which = static_cast<int>(c);
        }
        if (which < 0) {
          Fail(name, line_no, fields[j].column,
               "unknown column '" + std::string(fields[j].text) +
                   "' (expected t_start,t_end,dx,dy,dyaw)");
        }
        if (col[which] >= 0) {
          Fail(name, line_no, fields[j].column,
               "duplicate column '" + std::string(fields[j].text) + "'");
        }
        col[which] = static_cast<int>(j);
      }
      for (size_t c = 0; c < kColumns.size(); ++c) {
        if (col[c] < 0) {
          Fail(name, line_no, 1, std::string("missing column '") + kColumns[c] +
                                     "' (expected t_start,t_end,dx,dy,dyaw)");
        }
      }
      n_columns = static_cast<int>(fields.size());
      continue;
    }
    if (static_cast<int>(fields.size()) != n_columns) {
      const int column = static_cast<int>(fields.size()) > n_columns
                             ? fields[n_columns].column
                             : static_cast<int>(line.size()) + 1;
      Fail(name, line_no, column,
           "expected " + std::to_string(n_columns) + " fields, got " +
               std::to_string(fields.size()));
    }
    double v[5];
    for (size_t c = 0; c < kColumns.size(); ++c) {
      v[c] = ParseNumber(name, line_no, fields[col[c]], kColumns[c]);
    }
    // A slide is a motion on the table: beyond core/rig.h kMaxFixCoordinateM it is garbage (a
    // dy of 1e155 overflowed the covariance SVD of the slide calibration into a SIGSEGV).
    for (size_t c = 2; c <= 3; ++c) {
      if (std::abs(v[c]) > kMaxFixCoordinateM) {
        Fail(name, line_no, fields[col[c]].column,
             std::string("field '") + kColumns[c] + "': expected a displacement on the table (|" +
                 kColumns[c] + "| <= " + std::to_string(static_cast<int>(kMaxFixCoordinateM)) +
                 " m), got '" + std::string(fields[col[c]].text) + "'");
      }
    }
    if (!(v[1] > v[0])) {
      Fail(name, line_no, fields[col[1]].column,
           "t_end must be after t_start (" + io::csv::Echo(fields[col[0]].text) + "), got " +
               io::csv::Echo(fields[col[1]].text));
    }
    if (!steps.empty() && v[0] < steps.back().t_end) {
      Fail(name, line_no, fields[col[0]].column,
           "step overlaps the previous one (which ends at " +
               std::to_string(steps.back().t_end) + "), got t_start '" +
               std::string(fields[col[0]].text) + "'");
    }
    SlideStep s;
    s.t_start = v[0];
    s.t_end = v[1];
    s.delta = SE2d(v[2], v[3], std::remainder(v[4], 2.0 * kPi));  // exact for any finite yaw
    steps.push_back(s);
  }
  if (n_columns == 0) Fail(name, 1, 1, "empty file: expected the header t_start,t_end,dx,dy,dyaw");
  if (steps.empty()) Fail(name, line_no + 1, 1, "no steps after the header");
  return steps;
}

std::vector<SlideStep> ReadMotionsCsv(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ParseMotionsCsv(ss.str(), path);
}

std::string FormatMotionsCsv(const std::vector<SlideStep>& steps) {
  std::ostringstream out;
  out.precision(17);
  out << "t_start,t_end,dx,dy,dyaw\n";
  for (const SlideStep& s : steps) {
    out << s.t_start << ',' << s.t_end << ',' << s.delta.x() << ',' << s.delta.y() << ','
        << s.delta.yaw() << '\n';
  }
  return out.str();
}

}  // namespace ofsfuse::calib
