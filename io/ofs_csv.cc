// ofs.csv (DESIGN.md "Files"): t,dx0,dy0[,squal0][,br0],dx1,... row by row.
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "core/error.h"
#include "io/csv.h"
#include "io/files.h"

namespace ofsfuse::io {
namespace {

enum class OfsColumn { kDx, kDy, kSqual, kBr };

// "dx12" -> (kDx, 12). The index is decimal without leading zeros, so "dx01" is unknown.
bool ParseOfsColumnName(std::string_view s, OfsColumn* kind, int* index) {
  static const struct {
    const char* prefix;
    OfsColumn kind;
  } kPrefixes[] = {{"dx", OfsColumn::kDx},
                   {"dy", OfsColumn::kDy},
                   {"squal", OfsColumn::kSqual},
                   {"br", OfsColumn::kBr}};
  for (const auto& p : kPrefixes) {
    const std::string_view prefix(p.prefix);
    if (s.substr(0, prefix.size()) != prefix) continue;
    const std::string_view digits = s.substr(prefix.size());
    if (digits.empty() || digits.size() > 6 || (digits.size() > 1 && digits[0] == '0')) {
      return false;
    }
    int v = 0;
    for (char c : digits) {
      if (c < '0' || c > '9') return false;
      v = 10 * v + (c - '0');
    }
    *kind = p.kind;
    *index = v;
    return true;
  }
  return false;
}

constexpr double kMaxExactCount = 9007199254740992.0;  // 2^53

void AppendCount(std::string* out, double v) {
  if (!(std::abs(v) <= kMaxExactCount) || v != std::floor(v)) {
    throw std::invalid_argument("WriteOfsCsv: count " + std::to_string(v) +
                                " is not an integer (ofs.csv stores integer counts)");
  }
  csv::AppendInt(out, static_cast<int64_t>(v));
}

}  // namespace

OfsCsvParser::OfsCsvParser(std::string name, int expected_sensors)
    : name_(std::move(name)), expected_sensors_(expected_sensors) {}

void OfsCsvParser::ParseHeader(std::string_view line, int line_no) {
  line = csv::StripCr(line);
  const csv::Header h = csv::ParseHeader(line, name_, line_no);
  if (h.fields[0].text != "t") {
    csv::Fail(name_, line_no, h.fields[0].column, "header: expected 't' as the first column",
              h.fields[0].text);
  }
  // First pass: kind and index of every column, and the sensor count N = 1 + max index.
  const int n_cols = static_cast<int>(h.fields.size());
  std::vector<OfsColumn> kinds(n_cols);
  std::vector<int> index(n_cols, -1);
  int n = 0;
  for (int c = 1; c < n_cols; ++c) {
    const csv::Field& f = h.fields[c];
    if (!ParseOfsColumnName(f.text, &kinds[c], &index[c])) {
      csv::Fail(name_, line_no, f.column,
                "header: unknown column; expected t, dx<i>, dy<i>, squal<i> or br<i>", f.text);
    }
    if (kinds[c] == OfsColumn::kDx || kinds[c] == OfsColumn::kDy) n = std::max(n, index[c] + 1);
  }
  if (n == 0) {
    csv::Fail(name_, line_no, 1, "header: expected columns dx0,dy0 (at least one sensor)", line);
  }
  std::vector<int> dx(n, -1), dy(n, -1), squal(n, -1), br;
  for (int c = 1; c < n_cols; ++c) {
    const csv::Field& f = h.fields[c];
    if (index[c] >= n) {
      csv::Fail(name_, line_no, f.column,
                "header: column of sensor " + std::to_string(index[c]) + " but no dx" +
                    std::to_string(index[c]) + ",dy" + std::to_string(index[c]) + " columns",
                f.text);
    }
    switch (kinds[c]) {
      case OfsColumn::kDx:
        dx[index[c]] = c;
        break;
      case OfsColumn::kDy:
        dy[index[c]] = c;
        break;
      case OfsColumn::kSqual:
        squal[index[c]] = c;
        break;
      case OfsColumn::kBr:
        br.push_back(c);
        break;
    }
  }
  for (int i = 0; i < n; ++i) {
    const std::string si = std::to_string(i);
    if (dx[i] < 0 || dy[i] < 0) {
      // Point at the column that has no partner, or at the last sensor's when both are missing.
      int at = dx[i] >= 0 ? dx[i] : dy[i];
      if (at < 0) at = dx[n - 1] >= 0 ? dx[n - 1] : dy[n - 1];
      csv::Fail(name_, line_no, h.fields[at].column,
                "header: missing column '" + std::string(dx[i] < 0 ? "dx" : "dy") + si +
                    "' (expected dx<i>,dy<i> for every sensor i = 0.." + std::to_string(n - 1) +
                    ")",
                h.fields[at].text);
    }
  }
  if (expected_sensors_ >= 0 && n != expected_sensors_) {
    csv::Fail(name_, line_no, 1,
              "header: expected " + std::to_string(expected_sensors_) +
                  " sensors (as in the rig), found " + std::to_string(n),
              line);
  }
  num_sensors_ = n;
  num_columns_ = n_cols;
  dx_col_ = std::move(dx);
  dy_col_ = std::move(dy);
  has_squal_ = false;
  for (int c : squal) has_squal_ = has_squal_ || c >= 0;
  squal_col_ = std::move(squal);
  br_col_ = std::move(br);
  column_names_.clear();
  for (const csv::Field& f : h.fields) column_names_.emplace_back(f.text);
  have_last_t_ = false;
}

OfsEpoch OfsCsvParser::ParseRow(std::string_view line, int line_no) {
  if (num_columns_ == 0) throw std::logic_error("OfsCsvParser::ParseRow before ParseHeader");
  std::vector<csv::Field> f;
  csv::SplitRow(name_, line_no, num_columns_, &line, &f);
  OfsEpoch e;
  e.t = csv::ParseDouble(name_, line_no, f[0], "t");
  if (have_last_t_ && !(e.t > last_t_)) {
    csv::Fail(name_, line_no, f[0].column,
              "field 't': expected a time after the previous row's " + csv::FormatDouble(last_t_) +
                  " (strictly increasing)",
              f[0].text);
  }
  e.readings.resize(num_sensors_);
  for (int i = 0; i < num_sensors_; ++i) {
    OfsReading& r = e.readings[i];
    const csv::Field& fx = f[dx_col_[i]];
    const csv::Field& fy = f[dy_col_[i]];
    if (fx.text.empty() != fy.text.empty()) {
      const bool x_empty = fx.text.empty();
      const csv::Field& bad = x_empty ? fx : fy;
      const std::string& bad_name = column_names_[x_empty ? dx_col_[i] : dy_col_[i]];
      const std::string& other = column_names_[x_empty ? dy_col_[i] : dx_col_[i]];
      csv::Fail(name_, line_no, bad.column,
                "field '" + bad_name + "': expected an integer count because '" + other +
                    "' has one (both empty = no reading)",
                bad.text);
    }
    if (!fx.text.empty()) {
      r.valid = true;
      r.dx = static_cast<double>(
          csv::ParseInt(name_, line_no, fx, column_names_[dx_col_[i]], "an integer count"));
      r.dy = static_cast<double>(
          csv::ParseInt(name_, line_no, fy, column_names_[dy_col_[i]], "an integer count"));
    }
    if (squal_col_[i] >= 0 && !f[squal_col_[i]].text.empty()) {
      const csv::Field& fq = f[squal_col_[i]];
      const int64_t q =
          csv::ParseInt(name_, line_no, fq, column_names_[squal_col_[i]], "an integer 0..255");
      if (q < 0 || q > 255) {
        csv::Fail(name_, line_no, fq.column,
                  "field '" + column_names_[squal_col_[i]] + "': expected an integer 0..255",
                  fq.text);
      }
      r.squal = static_cast<int>(q);
    }
  }
  for (int c : br_col_) {
    if (!f[c].text.empty()) csv::ParseDouble(name_, line_no, f[c], column_names_[c]);
  }
  last_t_ = e.t;
  have_last_t_ = true;
  return e;
}

OfsLog ParseOfsCsv(std::string_view text, const std::string& name, int expected_sensors) {
  csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    csv::Fail(name, 1, 1, "expected a header line 't,dx0,dy0,...', the file is empty", "");
  }
  OfsCsvParser parser(name, expected_sensors);
  parser.ParseHeader(line, line_no);
  OfsLog log;
  log.num_sensors = parser.num_sensors();
  log.has_squal = parser.has_squal();
  log.epochs.reserve(std::count(text.begin(), text.end(), '\n'));
  while (lines.Next(&line, &line_no)) log.epochs.push_back(parser.ParseRow(line, line_no));
  if (log.epochs.empty()) {
    csv::Fail(name, line_no + 1, 1, "expected at least one data row after the header", "");
  }
  return log;
}

OfsLog ReadOfsCsv(const std::string& path, int expected_sensors) {
  return ParseOfsCsv(ReadFile(path), path, expected_sensors);
}

std::string OfsCsvHeader(int num_sensors, bool has_squal) {
  std::string h = "t";
  for (int i = 0; i < num_sensors; ++i) {
    const std::string si = std::to_string(i);
    h += ",dx" + si + ",dy" + si;
    if (has_squal) h += ",squal" + si;
  }
  return h;
}

namespace {

void AppendOfsRow(std::string* out, const OfsEpoch& e, bool has_squal) {
  csv::AppendDouble(out, e.t);
  for (const OfsReading& r : e.readings) {
    *out += ',';
    if (r.valid) {
      AppendCount(out, r.dx);
      *out += ',';
      AppendCount(out, r.dy);
    } else {
      *out += ',';
    }
    if (has_squal) {
      *out += ',';
      if (r.squal > 255) throw std::invalid_argument("WriteOfsCsv: squal above 255");
      if (r.squal >= 0) csv::AppendInt(out, r.squal);
    }
  }
}

}  // namespace

std::string FormatOfsRow(const OfsEpoch& epoch, bool has_squal) {
  std::string s;
  AppendOfsRow(&s, epoch, has_squal);
  return s;
}

std::string OfsCsvText(const std::string& path, const OfsLog& log) {
  if (log.num_sensors < 1) throw std::invalid_argument("WriteOfsCsv: " + path + ": no sensors");
  std::string out = OfsCsvHeader(log.num_sensors, log.has_squal);
  out += '\n';
  out.reserve(out.size() + log.epochs.size() * (20 + 14 * log.num_sensors));
  for (size_t k = 0; k < log.epochs.size(); ++k) {
    const OfsEpoch& e = log.epochs[k];
    if (static_cast<int>(e.readings.size()) != log.num_sensors) {
      throw std::invalid_argument("WriteOfsCsv: " + path + ": epoch " + std::to_string(k) +
                                  " has " + std::to_string(e.readings.size()) +
                                  " readings, the log " + std::to_string(log.num_sensors) +
                                  " sensors");
    }
    if (k > 0 && !(e.t > log.epochs[k - 1].t)) {
      throw std::invalid_argument("WriteOfsCsv: " + path + ": t does not increase at epoch " +
                                  std::to_string(k));
    }
    AppendOfsRow(&out, e, log.has_squal);
    out += '\n';
  }
  return out;
}

void WriteOfsCsv(const std::string& path, const OfsLog& log) {
  WriteFileAtomic(path, OfsCsvText(path, log));
}

}  // namespace ofsfuse::io
