// Multi-robot camera files (io/robots.h).
#include "io/robots.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <map>
#include <memory>
#include <stdexcept>

#include "core/error.h"
#include "io/csv.h"
#include "io/files.h"

namespace ofsfuse::io {

bool IsValidRobotName(std::string_view name) {
  if (name.empty() || name.size() > 32) return false;
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

bool CameraCsvHasRobotColumn(std::string_view text) {
  csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) return false;
  std::vector<csv::Field> f;
  csv::SplitFields(line, &f);
  for (const csv::Field& x : f) {
    if (x.text == "robot") return true;
  }
  return false;
}

std::vector<RobotFix> ParseRobotCameraCsv(std::string_view text, const std::string& name,
                                          const std::vector<std::string>& robots) {
  csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    csv::Fail(name, 1, 1, "expected a header line 't,x,y,yaw,...,robot', the file is empty", "");
  }
  const csv::Header h = csv::ParseHeader(line, name, line_no);
  const int robot_col = h.Find("robot");
  if (robot_col < 0) {
    csv::Fail(name, line_no, 1, "header: expected a 'robot' column (a multi-robot camera.csv)",
              line);
  }
  const int n_cols = static_cast<int>(h.fields.size());
  if (robot_col != n_cols - 1) {
    csv::Fail(name, line_no, h.fields[robot_col].column,
              "header: expected 'robot' as the last column", h.fields[robot_col].text);
  }
  // The header without the robot column, for each robot's own camera.csv parser.
  const std::string_view header_line = csv::StripCr(line);
  const std::string pose_header(header_line.substr(0, header_line.rfind(',')));
  {
    PoseCsvParser header_check(name, /*allow_velocity=*/false);  // header errors, rows or not
    header_check.ParseHeader(pose_header, line_no);
  }
  std::map<std::string, std::unique_ptr<PoseCsvParser>> parsers;
  std::vector<RobotFix> out;
  std::vector<csv::Field> f;
  while (lines.Next(&line, &line_no)) {
    std::string_view row = line;
    csv::SplitRow(name, line_no, n_cols, &row, &f);
    const csv::Field& rf = f.back();
    if (!IsValidRobotName(rf.text)) {
      csv::Fail(name, line_no, rf.column,
                "field 'robot': expected a robot name (1-32 characters of A-Z a-z 0-9 _ -)",
                rf.text);
    }
    const std::string robot(rf.text);
    if (!robots.empty() && std::find(robots.begin(), robots.end(), robot) == robots.end()) {
      std::string known;
      for (const std::string& r : robots) known += (known.empty() ? "" : ", ") + r;
      csv::Fail(name, line_no, rf.column,
                "field 'robot': expected a robot of the run (" + known + ": rig_<robot>.yaml)",
                rf.text);
    }
    auto it = parsers.find(robot);
    if (it == parsers.end()) {
      auto p = std::make_unique<PoseCsvParser>(name, /*allow_velocity=*/false);
      p->ParseHeader(pose_header, 1);
      it = parsers.emplace(robot, std::move(p)).first;
    }
    const std::string_view pose_row = row.substr(0, row.rfind(','));
    RobotFix r;
    r.robot = robot;
    r.fix = ToCameraFix(it->second->ParseRow(pose_row, line_no), it->second->has_cov());
    out.push_back(std::move(r));
  }
  return out;
}

std::vector<RobotFix> ReadRobotCameraCsv(const std::string& path,
                                         const std::vector<std::string>& robots) {
  return ParseRobotCameraCsv(ReadFile(path), path, robots);
}

std::string RobotCameraCsvText(const std::string& path, const std::vector<RobotFix>& fixes) {
  bool with_cov = !fixes.empty();
  for (const RobotFix& f : fixes) with_cov = with_cov && f.fix.has_cov;
  std::string out = CameraCsvHeader(with_cov) + ",robot\n";
  std::map<std::string, double> last_t;
  for (size_t k = 0; k < fixes.size(); ++k) {
    const RobotFix& r = fixes[k];
    if (!IsValidRobotName(r.robot)) {
      throw std::invalid_argument("RobotCameraCsvText: " + path + ": row " + std::to_string(k) +
                                  ": bad robot name '" + r.robot + "'");
    }
    auto it = last_t.find(r.robot);
    if (it != last_t.end() && !(r.fix.t > it->second)) {
      throw std::invalid_argument("RobotCameraCsvText: " + path + ": row " + std::to_string(k) +
                                  ": t not after robot " + r.robot + "'s previous fix");
    }
    last_t[r.robot] = r.fix.t;
    out += FormatCameraRow(r.fix, with_cov);
    out += ',';
    out += r.robot;
    out += '\n';
  }
  return out;
}

namespace {
constexpr const char* kFrameColumns[7] = {"t",     "var_x",    "cov_xy", "cov_xyaw",
                                          "var_y", "cov_yyaw", "var_yaw"};
const int kCovIndex[6][2] = {{0, 0}, {0, 1}, {0, 2}, {1, 1}, {1, 2}, {2, 2}};
}  // namespace

std::vector<FrameError> ParseCameraFramesCsv(std::string_view text, const std::string& name) {
  csv::LineReader lines(text);
  std::string_view line;
  int line_no = 0;
  if (!lines.Next(&line, &line_no)) {
    csv::Fail(name, 1, 1,
              "expected a header line 't,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw', the file "
              "is empty",
              "");
  }
  const csv::Header h = csv::ParseHeader(line, name, line_no);
  int col[7];
  for (int k = 0; k < 7; ++k) {
    col[k] = h.Find(kFrameColumns[k]);
    if (col[k] < 0) {
      csv::Fail(name, line_no, 1, std::string("header: missing column '") + kFrameColumns[k] + "'",
                csv::StripCr(line));
    }
  }
  if (h.fields.size() != 7) {
    for (const csv::Field& f : h.fields) {
      bool known = false;
      for (const char* c : kFrameColumns) known = known || f.text == c;
      if (!known) csv::Fail(name, line_no, f.column, "header: unknown column", f.text);
    }
  }
  std::vector<FrameError> out;
  std::vector<csv::Field> f;
  while (lines.Next(&line, &line_no)) {
    csv::SplitRow(name, line_no, 7, &line, &f);
    FrameError e;
    e.t = csv::ParseDouble(name, line_no, f[col[0]], "t");
    if (!out.empty() && !(e.t > out.back().t)) {
      csv::Fail(name, line_no, f[col[0]].column,
                "field 't': expected a time after the previous row's " +
                    csv::FormatDouble(out.back().t) + " (strictly increasing)",
                f[col[0]].text);
    }
    for (int k = 0; k < 6; ++k) {
      const double v = csv::ParseDouble(name, line_no, f[col[k + 1]], kFrameColumns[k + 1]);
      e.cov(kCovIndex[k][0], kCovIndex[k][1]) = v;
      e.cov(kCovIndex[k][1], kCovIndex[k][0]) = v;
    }
    Eigen::LLT<Cov3> llt(e.cov);
    if (llt.info() != Eigen::Success) {
      csv::Fail(name, line_no, f[col[1]].column,
                "fields 'var_x'..'var_yaw': expected a positive definite covariance (Cholesky "
                "fails)",
                line);
    }
    out.push_back(e);
  }
  return out;
}

std::vector<FrameError> ReadCameraFramesCsv(const std::string& path) {
  return ParseCameraFramesCsv(ReadFile(path), path);
}

std::string CameraFramesCsvText(const std::string& path, const std::vector<FrameError>& frames) {
  std::string out = "t,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw\n";
  for (size_t k = 0; k < frames.size(); ++k) {
    if (k > 0 && !(frames[k].t > frames[k - 1].t)) {
      throw std::invalid_argument("CameraFramesCsvText: " + path + ": row " + std::to_string(k) +
                                  ": t not increasing");
    }
    Eigen::LLT<Cov3> llt(frames[k].cov);
    if (llt.info() != Eigen::Success || !frames[k].cov.allFinite()) {
      throw std::invalid_argument("CameraFramesCsvText: " + path + ": row " + std::to_string(k) +
                                  ": covariance not positive definite");
    }
    csv::AppendDouble(&out, frames[k].t);
    for (int c = 0; c < 6; ++c) {
      out += ',';
      csv::AppendDouble(&out, frames[k].cov(kCovIndex[c][0], kCovIndex[c][1]));
    }
    out += '\n';
  }
  return out;
}

std::string RelativeCsvText(const std::string& path, const std::vector<RelativeRow>& rows,
                            bool with_cov) {
  std::string out = with_cov ? "t,from,to,x,y,yaw,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw\n"
                             : "t,from,to,x,y,yaw\n";
  out.reserve(out.size() + rows.size() * (with_cov ? 200 : 70));
  for (size_t k = 0; k < rows.size(); ++k) {
    const RelativeRow& r = rows[k];
    if (!IsValidRobotName(r.from) || !IsValidRobotName(r.to)) {
      throw std::invalid_argument("RelativeCsvText: " + path + ": row " + std::to_string(k) +
                                  ": bad robot name");
    }
    csv::AppendDouble(&out, r.t);
    out += ',';
    out += r.from;
    out += ',';
    out += r.to;
    for (double v : {r.T.x(), r.T.y(), r.T.yaw()}) {
      out += ',';
      csv::AppendDouble(&out, v);
    }
    if (with_cov) {
      for (int c = 0; c < 6; ++c) {
        out += ',';
        csv::AppendDouble(&out, r.cov(kCovIndex[c][0], kCovIndex[c][1]));
      }
    }
    out += '\n';
  }
  return out;
}

Cov3 SharedJacobian(const SE2d& T_GB) {
  Cov3 J = Cov3::Identity();
  J(0, 2) = -T_GB.y();
  J(1, 2) = T_GB.x();
  return J;
}

}  // namespace ofsfuse::io
