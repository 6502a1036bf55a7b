// camera.csv and trajectory CSV (DESIGN.md "Files"): t,x,y,yaw[,6 covariance][,vx,vy,wz],
// and the TUM export. Both share PoseCsvParser; numbers are written shortest-round-trip so a
// write -> read trip is bitwise exact.
#include <Eigen/Cholesky>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "core/error.h"
#include "io/csv.h"
#include "io/files.h"

namespace ofsfuse::io {
namespace {

// Column slots of PoseCsvParser::col_.
constexpr int kT = 0, kX = 1, kY = 2, kYaw = 3, kCov0 = 4, kVel0 = 10, kNumSlots = 13;
const char* const kSlotNames[kNumSlots] = {"t",      "x",        "y",     "yaw",      "var_x",
                                           "cov_xy", "cov_xyaw", "var_y", "cov_yyaw", "var_yaw",
                                           "vx",     "vy",       "wz"};
// (row, col) of the six unique entries, in the column order of the files.
const int kCovIndex[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};

Cov3 CovFromEntries(const double v[6]) {
  Cov3 c;
  for (int k = 0; k < 6; ++k) {
    c(kCovIndex[k][0], kCovIndex[k][1]) = v[k];
    c(kCovIndex[k][1], kCovIndex[k][0]) = v[k];
  }
  return c;
}

bool IsPositiveDefinite(const Cov3& c) {
  if (!c.allFinite()) return false;
  Eigen::LLT<Cov3> llt(c);
  return llt.info() == Eigen::Success;
}

void CheckGroup(const std::string& name, int line_no, const csv::Header& h, const int* col,
                int first, int count, const char* what) {
  int present = 0, some = -1, missing = -1;
  for (int k = first; k < first + count; ++k) {
    if (col[k] >= 0) {
      ++present;
      if (some < 0) some = k;
    } else if (missing < 0) {
      missing = k;
    }
  }
  if (present != 0 && present != count) {
    csv::Fail(name, line_no, h.fields[col[some]].column,
              std::string("header: expected all ") + what + " columns or none, missing '" +
                  kSlotNames[missing] + "'",
              h.fields[col[some]].text);
  }
}

void AppendPoseRow(std::string* out, double t, const SE2d& T_GB, const Cov3* cov,
                   const Eigen::Vector3d* vel) {
  csv::AppendDouble(out, t);
  *out += ',';
  csv::AppendDouble(out, T_GB.x());
  *out += ',';
  csv::AppendDouble(out, T_GB.y());
  *out += ',';
  csv::AppendDouble(out, WrapAngle(T_GB.yaw()));
  if (cov) {
    for (int k = 0; k < 6; ++k) {
      *out += ',';
      csv::AppendDouble(out, (*cov)(kCovIndex[k][0], kCovIndex[k][1]));
    }
  }
  if (vel) {
    for (int k = 0; k < 3; ++k) {
      *out += ',';
      csv::AppendDouble(out, (*vel)(k));
    }
  }
}

std::string PoseHeader(bool has_cov, bool has_vel) {
  std::string h = "t,x,y,yaw";
  if (has_cov) h += ",var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw";
  if (has_vel) h += ",vx,vy,wz";
  return h;
}

void CheckCovForWriting(const std::string& who, const std::string& path, size_t k, const Cov3& c) {
  if (!IsPositiveDefinite(c)) {
    throw std::invalid_argument(who + ": " + path + ": covariance of row " + std::to_string(k) +
                                " is not positive definite");
  }
}

void CheckTimeForWriting(const std::string& who, const std::string& path, size_t k, double t,
                         double prev) {
  if (k > 0 && !(t > prev)) {
    throw std::invalid_argument(who + ": " + path + ": t does not increase at row " +
                                std::to_string(k));
  }
}

}  // namespace

PoseCsvParser::PoseCsvParser(std::string name, bool allow_velocity)
    : name_(std::move(name)), allow_velocity_(allow_velocity) {}

void PoseCsvParser::ParseHeader(std::string_view line, int line_no) {
  line = csv::StripCr(line);
  const csv::Header h = csv::ParseHeader(line, name_, line_no);
  if (h.fields[0].text != "t") {
    csv::Fail(name_, line_no, h.fields[0].column, "header: expected 't' as the first column",
              h.fields[0].text);
  }
  const int n_slots = allow_velocity_ ? kNumSlots : kVel0;
  int col[kNumSlots];
  for (int& c : col) c = -1;
  for (int c = 0; c < static_cast<int>(h.fields.size()); ++c) {
    int slot = -1;
    for (int k = 0; k < n_slots; ++k) {
      if (h.fields[c].text == kSlotNames[k]) slot = k;
    }
    if (slot < 0) {
      csv::Fail(name_, line_no, h.fields[c].column,
                allow_velocity_
                    ? "header: unknown column; expected t,x,y,yaw, var_x,cov_xy,cov_xyaw,var_y,"
                      "cov_yyaw,var_yaw, vx,vy,wz"
                    : "header: unknown column; expected t,x,y,yaw, var_x,cov_xy,cov_xyaw,var_y,"
                      "cov_yyaw,var_yaw",
                h.fields[c].text);
    }
    col[slot] = c;
  }
  for (int k = kX; k <= kYaw; ++k) {
    if (col[k] < 0) {
      csv::Fail(name_, line_no, static_cast<int>(line.size()) + 1,
                std::string("header: missing column '") + kSlotNames[k] + "' (expected t,x,y,yaw)",
                line);
    }
  }
  CheckGroup(name_, line_no, h, col, kCov0, 6, "six covariance");
  if (allow_velocity_) CheckGroup(name_, line_no, h, col, kVel0, 3, "three velocity (vx,vy,wz)");
  for (int k = 0; k < kNumSlots; ++k) col_[k] = col[k];
  has_cov_ = col[kCov0] >= 0;
  has_vel_ = allow_velocity_ && col[kVel0] >= 0;
  num_columns_ = static_cast<int>(h.fields.size());
  have_last_t_ = false;
}

TrajectoryPoint PoseCsvParser::ParseRow(std::string_view line, int line_no) {
  if (num_columns_ == 0) throw std::logic_error("PoseCsvParser::ParseRow before ParseHeader");
  std::vector<csv::Field> f;
  csv::SplitRow(name_, line_no, num_columns_, &line, &f);
  auto get = [&](int slot) {
    return csv::ParseDouble(name_, line_no, f[col_[slot]], kSlotNames[slot]);
  };
  TrajectoryPoint p;
  p.t = get(kT);
  if (have_last_t_ && !(p.t > last_t_)) {
    csv::Fail(name_, line_no, f[col_[kT]].column,
              "field 't': expected a time after the previous row's " + csv::FormatDouble(last_t_) +
                  " (strictly increasing)",
              f[col_[kT]].text);
  }
  const double x = get(kX), y = get(kY), yaw = get(kYaw);
  if (!allow_velocity_) {
    // A camera fix off any table (core/rig.h kMaxFixCoordinateM): a detector's garbage, which
    // the solver would otherwise report without a location.
    for (int slot : {kX, kY}) {
      const double v = slot == kX ? x : y;
      if (std::abs(v) > kMaxFixCoordinateM) {
        csv::Fail(name_, line_no, f[col_[slot]].column,
                  std::string("field '") + kSlotNames[slot] + "': expected a position on the table (|" +
                      kSlotNames[slot] + "| <= " + csv::FormatDouble(kMaxFixCoordinateM) + " m)",
                  f[col_[slot]].text);
      }
    }
  }
  // SE2d wraps yaw to (-pi, pi] with yaw - 2 pi floor((yaw + pi) / 2 pi), which loses the angle
  // once 2 pi n is rounded to ulp(yaw) (|yaw| > ~1e16: the result is far outside (-pi, pi] and
  // wraps to another value when written and read again). std::remainder is exact: reduce first.
  p.T_GB = SE2d(x, y, std::remainder(yaw, 2.0 * kPi));
  if (has_cov_) {
    double v[6];
    for (int k = 0; k < 6; ++k) v[k] = get(kCov0 + k);
    p.cov = CovFromEntries(v);
    if (!IsPositiveDefinite(p.cov)) {
      std::string got;
      for (int k = 0; k < 6; ++k) {
        if (k) got += ',';
        got += f[col_[kCov0 + k]].text;
      }
      csv::Fail(name_, line_no, f[col_[kCov0]].column,
                "fields 'var_x'..'var_yaw': expected a positive definite covariance (Cholesky "
                "fails)",
                got);
    }
  }
  if (has_vel_) {
    for (int k = 0; k < 3; ++k) p.vel_B(k) = get(kVel0 + k);
  }
  last_t_ = p.t;
  have_last_t_ = true;
  return p;
}

CameraFix ToCameraFix(const TrajectoryPoint& p, bool has_cov) {
  CameraFix fix;
  fix.t = p.t;
  fix.T_GB = p.T_GB;
  fix.has_cov = has_cov;
  if (has_cov) fix.cov = p.cov;
  return fix;
}

// ---------------------------------------------------------------- camera.csv

std::vector<CameraFix> ParseCameraCsv(std::string_view text, const std::string& name) {
  csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    csv::Fail(name, 1, 1, "expected a header line 't,x,y,yaw,...', the file is empty", "");
  }
  PoseCsvParser parser(name, /*allow_velocity=*/false);
  parser.ParseHeader(line, line_no);
  // A run in which the camera never saw the robot has no fixes: a header alone is valid.
  std::vector<CameraFix> fixes;
  while (lines.Next(&line, &line_no)) {
    fixes.push_back(ToCameraFix(parser.ParseRow(line, line_no), parser.has_cov()));
  }
  return fixes;
}

std::vector<CameraFix> ReadCameraCsv(const std::string& path) {
  return ParseCameraCsv(ReadFile(path), path);
}

std::string CameraCsvHeader(bool has_cov) { return PoseHeader(has_cov, false); }

std::string FormatCameraRow(const CameraFix& fix, bool with_cov) {
  std::string s;
  AppendPoseRow(&s, fix.t, fix.T_GB, with_cov ? &fix.cov : nullptr, nullptr);
  return s;
}

std::string CameraCsvText(const std::string& path, const std::vector<CameraFix>& fixes) {
  bool with_cov = !fixes.empty();
  for (const CameraFix& f : fixes) with_cov = with_cov && f.has_cov;
  std::string out = CameraCsvHeader(with_cov) + "\n";
  out.reserve(out.size() + fixes.size() * (with_cov ? 220 : 90));
  for (size_t k = 0; k < fixes.size(); ++k) {
    CheckTimeForWriting("WriteCameraCsv", path, k, fixes[k].t, k ? fixes[k - 1].t : 0.0);
    if (with_cov) CheckCovForWriting("WriteCameraCsv", path, k, fixes[k].cov);
    AppendPoseRow(&out, fixes[k].t, fixes[k].T_GB, with_cov ? &fixes[k].cov : nullptr, nullptr);
    out += '\n';
  }
  return out;
}

void WriteCameraCsv(const std::string& path, const std::vector<CameraFix>& fixes) {
  WriteFileAtomic(path, CameraCsvText(path, fixes));
}

// ---------------------------------------------------------------- trajectory CSV

Trajectory ParseTrajectoryCsv(std::string_view text, const std::string& name) {
  csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    csv::Fail(name, 1, 1, "expected a header line 't,x,y,yaw,...', the file is empty", "");
  }
  PoseCsvParser parser(name, /*allow_velocity=*/true);
  parser.ParseHeader(line, line_no);
  Trajectory traj;
  traj.has_cov = parser.has_cov();
  traj.has_vel = parser.has_vel();
  traj.points.reserve(std::count(text.begin(), text.end(), '\n'));
  while (lines.Next(&line, &line_no)) traj.points.push_back(parser.ParseRow(line, line_no));
  if (traj.points.empty()) {
    csv::Fail(name, line_no + 1, 1, "expected at least one data row after the header", "");
  }
  return traj;
}

Trajectory ReadTrajectoryCsv(const std::string& path) {
  return ParseTrajectoryCsv(ReadFile(path), path);
}

std::string TrajectoryCsvHeader(bool has_cov, bool has_vel) { return PoseHeader(has_cov, has_vel); }

std::string FormatTrajectoryRow(const TrajectoryPoint& p, bool has_cov, bool has_vel) {
  std::string s;
  AppendPoseRow(&s, p.t, p.T_GB, has_cov ? &p.cov : nullptr, has_vel ? &p.vel_B : nullptr);
  return s;
}

std::string TrajectoryCsvText(const std::string& path, const Trajectory& traj) {
  std::string out = TrajectoryCsvHeader(traj.has_cov, traj.has_vel) + "\n";
  out.reserve(out.size() +
              traj.points.size() * (90 + (traj.has_cov ? 130 : 0) + (traj.has_vel ? 70 : 0)));
  for (size_t k = 0; k < traj.points.size(); ++k) {
    const TrajectoryPoint& p = traj.points[k];
    CheckTimeForWriting("WriteTrajectoryCsv", path, k, p.t, k ? traj.points[k - 1].t : 0.0);
    if (traj.has_cov) CheckCovForWriting("WriteTrajectoryCsv", path, k, p.cov);
    AppendPoseRow(&out, p.t, p.T_GB, traj.has_cov ? &p.cov : nullptr,
                  traj.has_vel ? &p.vel_B : nullptr);
    out += '\n';
  }
  return out;
}

void WriteTrajectoryCsv(const std::string& path, const Trajectory& traj) {
  WriteFileAtomic(path, TrajectoryCsvText(path, traj));
}

std::string FormatTumRow(const TrajectoryPoint& p) {
  // Rotation about +z by yaw: q = (0, 0, sin(yaw/2), cos(yaw/2)), scalar last as TUM wants.
  std::string out;
  const double half = 0.5 * p.T_GB.yaw();
  csv::AppendDouble(&out, p.t);
  out += ' ';
  csv::AppendDouble(&out, p.T_GB.x());
  out += ' ';
  csv::AppendDouble(&out, p.T_GB.y());
  out += " 0 0 0 ";
  csv::AppendDouble(&out, std::sin(half));
  out += ' ';
  csv::AppendDouble(&out, std::cos(half));
  return out;
}

std::string TumText(const Trajectory& traj) {
  std::string out;
  out.reserve(traj.points.size() * 120);
  for (const TrajectoryPoint& p : traj.points) {
    out += FormatTumRow(p);
    out += '\n';
  }
  return out;
}

// ---------------------------------------------------------------- TUM reader

namespace {

// Splits a TUM line on blanks (space, tab), remembering each field's 1-based column.
void SplitBlanks(std::string_view line, std::vector<csv::Field>* fields) {
  fields->clear();
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    if (i >= line.size()) break;
    const size_t start = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
    fields->push_back({line.substr(start, i - start), static_cast<int>(start) + 1});
  }
}

}  // namespace

Trajectory ParseTum(std::string_view text, const std::string& name) {
  static const char* const kTumNames[8] = {"t", "x", "y", "z", "qx", "qy", "qz", "qw"};
  Trajectory traj;
  traj.points.reserve(std::count(text.begin(), text.end(), '\n'));
  std::vector<csv::Field> f;
  int line_no = 0;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = csv::StripCr(text.substr(pos, end - pos));
    pos = end + 1;
    ++line_no;
    SplitBlanks(line, &f);
    if (f.empty() || f[0].text[0] == '#') continue;
    if (f.size() != 8) {
      csv::Fail(name, line_no, f.size() > 8 ? f[8].column : static_cast<int>(line.size()) + 1,
                "expected 8 blank-separated numbers 't x y z qx qy qz qw' (TUM), found " +
                    std::to_string(f.size()),
                line);
    }
    double v[8];
    for (int k = 0; k < 8; ++k) v[k] = csv::ParseDouble(name, line_no, f[k], kTumNames[k]);
    TrajectoryPoint p;
    p.t = v[0];
    if (!traj.points.empty() && !(p.t > traj.points.back().t)) {
      csv::Fail(name, line_no, f[0].column,
                "field 't': expected a time after the previous row's " +
                    csv::FormatDouble(traj.points.back().t) + " (strictly increasing)",
                f[0].text);
    }
    const double qn = std::sqrt(v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]);
    if (!(std::abs(qn - 1.0) <= 1e-3)) {
      csv::Fail(name, line_no, f[4].column,
                "fields 'qx'..'qw': expected a unit quaternion (|q| = " + csv::FormatDouble(qn) +
                    ")",
                line.substr(f[4].column - 1));
    }
    const double qx = v[4] / qn, qy = v[5] / qn, qz = v[6] / qn, qw = v[7] / qn;
    // Tilt of the body z axis from the table normal: 2 asin(sqrt(qx^2 + qy^2)).
    const double tilt = 2.0 * std::asin(std::min(1.0, std::sqrt(qx * qx + qy * qy)));
    if (tilt > 0.01) {
      csv::Fail(name, line_no, f[4].column,
                "fields 'qx'..'qw': expected a rotation about z (a planar pose), the body is "
                "tilted by " + csv::FormatDouble(tilt) + " rad",
                line.substr(f[4].column - 1));
    }
    const double yaw = std::atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz));
    p.T_GB = SE2d(v[1], v[2], yaw);
    traj.points.push_back(p);
  }
  if (traj.points.empty()) {
    csv::Fail(name, line_no + 1, 1, "expected at least one pose line (TUM)", "");
  }
  return traj;
}

Trajectory ReadTum(const std::string& path) { return ParseTum(ReadFile(path), path); }

TrajectoryFormat TrajectoryFormatOf(const std::string& path, const std::string& format) {
  if (format == "csv") return TrajectoryFormat::kCsv;
  if (format == "tum") return TrajectoryFormat::kTum;
  if (format != "auto") {
    throw InputError("trajectory format '" + format + "': expected csv, tum or auto");
  }
  const std::string ext = ".tum";
  const bool tum = path.size() >= ext.size() &&
                   std::equal(ext.rbegin(), ext.rend(), path.rbegin(), [](char a, char b) {
                     return a == std::tolower(static_cast<unsigned char>(b));
                   });
  return tum ? TrajectoryFormat::kTum : TrajectoryFormat::kCsv;
}

Trajectory ReadTrajectory(const std::string& path, const std::string& format) {
  return TrajectoryFormatOf(path, format) == TrajectoryFormat::kTum ? ReadTum(path)
                                                                     : ReadTrajectoryCsv(path);
}

void WriteTum(const std::string& path, const Trajectory& traj) {
  WriteFileAtomic(path, TumText(traj));
}

}  // namespace ofsfuse::io
