// bias.csv (DESIGN.md "Files"): t,sensor,bx,by,sx,sy[,sd_bx,sd_by,sd_sx,sd_sy]. Fields of a bias
// model not in use are empty; so are their sd fields. Rows of several sensors share a t, so t
// is only required to be finite.
#include <stdexcept>

#include "core/error.h"
#include "io/csv.h"
#include "io/files.h"

namespace ofsfuse::io {
namespace {

constexpr int kT = 0, kSensor = 1, kBx = 2, kBy = 3, kSx = 4, kSy = 5, kSd0 = 6, kNumSlots = 10;
const char* const kNames[kNumSlots] = {"t",  "sensor", "bx",    "by",    "sx",
                                       "sy", "sd_bx",  "sd_by", "sd_sx", "sd_sy"};

struct BiasColumns {
  int col[kNumSlots];
  bool has_sd = false;
  int num_columns = 0;
};

BiasColumns ParseBiasHeader(std::string_view line, const std::string& name, int line_no) {
  line = csv::StripCr(line);
  const csv::Header h = csv::ParseHeader(line, name, line_no);
  BiasColumns b;
  for (int& c : b.col) c = -1;
  if (h.fields[0].text != "t") {
    csv::Fail(name, line_no, h.fields[0].column, "header: expected 't' as the first column",
              h.fields[0].text);
  }
  for (int c = 0; c < static_cast<int>(h.fields.size()); ++c) {
    int slot = -1;
    for (int k = 0; k < kNumSlots; ++k) {
      if (h.fields[c].text == kNames[k]) slot = k;
    }
    if (slot < 0) {
      csv::Fail(name, line_no, h.fields[c].column,
                "header: unknown column; expected t,sensor,bx,by,sx,sy[,sd_bx,sd_by,sd_sx,sd_sy]",
                h.fields[c].text);
    }
    b.col[slot] = c;
  }
  for (int k = 0; k < kSd0; ++k) {
    if (b.col[k] < 0) {
      csv::Fail(
          name, line_no, static_cast<int>(line.size()) + 1,
          std::string("header: missing column '") + kNames[k] + "' (expected t,sensor,bx,by,sx,sy)",
          line);
    }
  }
  int n_sd = 0, some = -1, missing = -1;
  for (int k = kSd0; k < kNumSlots; ++k) {
    if (b.col[k] >= 0) {
      ++n_sd;
      if (some < 0) some = k;
    } else if (missing < 0) {
      missing = k;
    }
  }
  if (n_sd != 0 && n_sd != 4) {
    csv::Fail(name, line_no, h.fields[b.col[some]].column,
              std::string("header: expected all four sd columns or none, missing '") +
                  kNames[missing] + "'",
              h.fields[b.col[some]].text);
  }
  b.has_sd = n_sd == 4;
  b.num_columns = static_cast<int>(h.fields.size());
  return b;
}

// Parses a (value_x, value_y) pair that is either both empty (false) or both numbers (true).
bool ParsePair(const std::string& name, int line_no, const std::vector<csv::Field>& f,
               const BiasColumns& b, int slot_x, Eigen::Vector2d* v) {
  const csv::Field& fx = f[b.col[slot_x]];
  const csv::Field& fy = f[b.col[slot_x + 1]];
  if (fx.text.empty() != fy.text.empty()) {
    const bool x_empty = fx.text.empty();
    csv::Fail(name, line_no, (x_empty ? fx : fy).column,
              std::string("field '") + kNames[x_empty ? slot_x : slot_x + 1] +
                  "': expected a number because '" + kNames[x_empty ? slot_x + 1 : slot_x] +
                  "' has one (both empty = model not in use)",
              "");
  }
  if (fx.text.empty()) return false;
  (*v)(0) = csv::ParseDouble(name, line_no, fx, kNames[slot_x]);
  (*v)(1) = csv::ParseDouble(name, line_no, fy, kNames[slot_x + 1]);
  return true;
}

BiasSample ParseBiasRow(std::string_view line, int line_no, const std::string& name,
                        const BiasColumns& b) {
  std::vector<csv::Field> f;
  csv::SplitRow(name, line_no, b.num_columns, &line, &f);
  BiasSample s;
  s.t = csv::ParseDouble(name, line_no, f[b.col[kT]], "t");
  const csv::Field& fs = f[b.col[kSensor]];
  const int64_t sensor = csv::ParseInt(name, line_no, fs, "sensor", "a sensor index >= 0");
  if (sensor < 0 || sensor > 1000000) {
    csv::Fail(name, line_no, fs.column, "field 'sensor': expected a sensor index >= 0", fs.text);
  }
  s.sensor = static_cast<int>(sensor);
  s.has_additive = ParsePair(name, line_no, f, b, kBx, &s.b);
  s.has_scale = ParsePair(name, line_no, f, b, kSx, &s.s);
  if (!b.has_sd) return s;
  bool any_sd = false;
  for (int k = kSd0; k < kNumSlots; ++k) any_sd = any_sd || !f[b.col[k]].text.empty();
  if (!any_sd) return s;  // no standard deviations for this row
  s.has_sd = true;
  for (int k = kSd0; k < kNumSlots; ++k) {
    const csv::Field& fd = f[b.col[k]];
    const bool used = k < kSd0 + 2 ? s.has_additive : s.has_scale;
    const char* value_name = kNames[kBx + (k - kSd0)];
    if (!used) {
      if (!fd.text.empty()) {
        csv::Fail(name, line_no, fd.column,
                  std::string("field '") + kNames[k] + "': expected empty because '" + value_name +
                      "' is empty",
                  fd.text);
      }
      continue;
    }
    if (fd.text.empty()) {
      csv::Fail(name, line_no, fd.column,
                std::string("field '") + kNames[k] + "': expected a standard deviation because '" +
                    value_name + "' has a value",
                fd.text);
    }
    const double sd = csv::ParseDouble(name, line_no, fd, kNames[k]);
    if (sd < 0.0) {
      csv::Fail(name, line_no, fd.column,
                std::string("field '") + kNames[k] + "': expected a standard deviation >= 0",
                fd.text);
    }
    s.sd(k - kSd0) = sd;
  }
  return s;
}

}  // namespace

std::vector<BiasSample> ParseBiasCsv(std::string_view text, const std::string& name) {
  csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    csv::Fail(name, 1, 1, "expected a header line 't,sensor,bx,by,sx,sy', the file is empty", "");
  }
  const BiasColumns b = ParseBiasHeader(line, name, line_no);
  std::vector<BiasSample> samples;
  while (lines.Next(&line, &line_no)) samples.push_back(ParseBiasRow(line, line_no, name, b));
  return samples;
}

std::vector<BiasSample> ReadBiasCsv(const std::string& path) {
  return ParseBiasCsv(ReadFile(path), path);
}

std::string BiasCsvText(const std::string& path, const std::vector<BiasSample>& samples) {
  bool with_sd = false;
  for (const BiasSample& s : samples) with_sd = with_sd || s.has_sd;
  std::string out = "t,sensor,bx,by,sx,sy";
  if (with_sd) out += ",sd_bx,sd_by,sd_sx,sd_sy";
  out += '\n';
  for (const BiasSample& s : samples) {
    if (s.sensor < 0) throw std::invalid_argument("WriteBiasCsv: " + path + ": negative sensor");
    csv::AppendDouble(&out, s.t);
    out += ',';
    csv::AppendInt(&out, s.sensor);
    auto pair = [&out](bool used, double a, double b) {
      out += ',';
      if (used) csv::AppendDouble(&out, a);
      out += ',';
      if (used) csv::AppendDouble(&out, b);
    };
    pair(s.has_additive, s.b(0), s.b(1));
    pair(s.has_scale, s.s(0), s.s(1));
    if (with_sd) {
      pair(s.has_sd && s.has_additive, s.sd(0), s.sd(1));
      pair(s.has_sd && s.has_scale, s.sd(2), s.sd(3));
    }
    out += '\n';
  }
  return out;
}

void WriteBiasCsv(const std::string& path, const std::vector<BiasSample>& samples) {
  WriteFileAtomic(path, BiasCsvText(path, samples));
}

}  // namespace ofsfuse::io
