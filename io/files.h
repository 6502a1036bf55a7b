// Readers and writers of the file formats of DESIGN.md ("Files"). Every reader validates and
// throws InputError("FILE:LINE:COLUMN: what was expected, what was found") on bad input; every
// writer writes FILE.tmp and renames it over FILE, so a failed run never leaves half a file.
// Parse* take the whole text (for tests and fuzzers); Read* open the file and call Parse*.
// Writers throw std::invalid_argument for values their format cannot hold or that its reader
// would reject (non-finite numbers, non-integer counts, non-increasing t, a covariance that is
// not positive definite), and std::runtime_error when the file cannot be written.
// A header without data rows is an error for ofs.csv and trajectories, valid for camera.csv
// (the camera never saw the robot) and bias.csv.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::io {

// rig.yaml. Unknown keys, a negative or zero scale, a bad handedness, a position that is not two
// numbers, or no sensors are errors; missing optional keys take the defaults of core/rig.h.
Rig ParseRigYaml(const std::string& text, const std::string& name);
Rig ReadRigYaml(const std::string& path);
void WriteRigYaml(const std::string& path, const Rig& rig);
std::string RigYamlText(const std::string& path, const Rig& rig);  // path: for messages

// ofs.csv: t,dx0,dy0[,squal0][,br0],dx1,... expected_sensors < 0 accepts any count, otherwise
// the header must have exactly that many sensors (the rig's).
OfsLog ParseOfsCsv(std::string_view text, const std::string& name, int expected_sensors = -1);
OfsLog ReadOfsCsv(const std::string& path, int expected_sensors = -1);
void WriteOfsCsv(const std::string& path, const OfsLog& log);
std::string OfsCsvText(const std::string& path, const OfsLog& log);
// The header WriteOfsCsv writes ("t,dx0,dy0[,squal0],dx1,..."; no newline), e.g. the rig's
// default columns for a live stream without a header line.
std::string OfsCsvHeader(int num_sensors, bool has_squal);
// One data row as WriteOfsCsv writes it (no newline): integer counts, empty fields for an
// invalid reading or a squal of -1. Throws std::invalid_argument for a non-integer count.
std::string FormatOfsRow(const OfsEpoch& epoch, bool has_squal);

// Row-at-a-time parser of ofs.csv, shared by ParseOfsCsv and the live (streaming) mode.
class OfsCsvParser {
 public:
  OfsCsvParser(std::string name, int expected_sensors);
  // Parses the header line (line_no counts from 1).
  void ParseHeader(std::string_view line, int line_no);
  // Parses one data row; checks t against the previous row's t. A trailing '\r' is ignored.
  // After an InputError the parser is unchanged, so a live stream may report and go on.
  OfsEpoch ParseRow(std::string_view line, int line_no);
  int num_sensors() const { return num_sensors_; }
  bool has_squal() const { return has_squal_; }
  bool has_header() const { return num_columns_ > 0; }

 private:
  std::string name_;
  int expected_sensors_;
  int num_sensors_ = 0;
  bool has_squal_ = false;
  int num_columns_ = 0;
  // column index of (dx, dy, squal) for each sensor; -1 when absent
  std::vector<int> dx_col_, dy_col_, squal_col_;
  std::vector<int> br_col_;                // brightness columns: checked to be numbers, ignored
  std::vector<std::string> column_names_;  // for messages, by column index
  bool have_last_t_ = false;
  double last_t_ = 0.0;
};

// Row-at-a-time parser of camera.csv (allow_velocity = false; the live mode gets one row per
// UDP datagram) and trajectory CSV (allow_velocity = true) rows. Columns after t may come in any
// order; the covariance columns are all six or none, velocity all three or none.
class PoseCsvParser {
 public:
  PoseCsvParser(std::string name, bool allow_velocity);
  void ParseHeader(std::string_view line, int line_no);
  // cov (checked positive definite) and vel_B are zero when the file has no such columns.
  TrajectoryPoint ParseRow(std::string_view line, int line_no);
  bool has_cov() const { return has_cov_; }
  bool has_vel() const { return has_vel_; }
  bool has_header() const { return num_columns_ > 0; }

 private:
  std::string name_;
  bool allow_velocity_;
  bool has_cov_ = false, has_vel_ = false;
  int num_columns_ = 0;
  // column of t, x, y, yaw, the six covariance entries and vx, vy, wz; -1 when absent
  int col_[13] = {-1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1};
  bool have_last_t_ = false;
  double last_t_ = 0.0;
};

// camera.csv: t,x,y,yaw[,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw].
std::vector<CameraFix> ParseCameraCsv(std::string_view text, const std::string& name);
std::vector<CameraFix> ReadCameraCsv(const std::string& path);
// Writes the covariance columns when every fix has_cov.
void WriteCameraCsv(const std::string& path, const std::vector<CameraFix>& fixes);
std::string CameraCsvText(const std::string& path, const std::vector<CameraFix>& fixes);
// Header and one row (no newline) as WriteCameraCsv writes them, e.g. for UDP datagrams.
std::string CameraCsvHeader(bool has_cov);
std::string FormatCameraRow(const CameraFix& fix, bool with_cov);
CameraFix ToCameraFix(const TrajectoryPoint& p, bool has_cov);

// Trajectory CSV: t,x,y,yaw[,cov columns][,vx,vy,wz].
Trajectory ParseTrajectoryCsv(std::string_view text, const std::string& name);
Trajectory ReadTrajectoryCsv(const std::string& path);
void WriteTrajectoryCsv(const std::string& path, const Trajectory& traj);
std::string TrajectoryCsvText(const std::string& path, const Trajectory& traj);
// Header and one row (no newline) as WriteTrajectoryCsv writes them: the live mode's --out -
// and --udp lines.
std::string TrajectoryCsvHeader(bool has_cov, bool has_vel);
std::string FormatTrajectoryRow(const TrajectoryPoint& p, bool has_cov, bool has_vel);
// TUM: "t x y z qx qy qz qw" with z = 0, space separated, no header line.
void WriteTum(const std::string& path, const Trajectory& traj);
std::string TumText(const Trajectory& traj);
// One TUM line as TumText writes it (no newline), e.g. for a streamed output.
std::string FormatTumRow(const TrajectoryPoint& p);
// Reads TUM (what evo and TumText write): 8 numbers per line separated by blanks, lines starting
// with '#' and blank lines ignored, t strictly increasing, a unit quaternion (|q| within 1e-3 of
// 1, normalised on reading) of a rotation about z only (roll and pitch within 0.01 rad: this is a
// planar estimator; z is ignored). yaw = atan2(2 (qw qz + qx qy), 1 - 2 (qy^2 + qz^2)). No
// covariance or velocity. InputError names the file, line, column and field.
Trajectory ParseTum(std::string_view text, const std::string& name);
Trajectory ReadTum(const std::string& path);
// A trajectory file in either format: `format` "csv", "tum" or "auto" (TUM when the file name
// ends in .tum, CSV otherwise). InputError for another format name.
enum class TrajectoryFormat { kCsv, kTum };
TrajectoryFormat TrajectoryFormatOf(const std::string& path, const std::string& format);
Trajectory ReadTrajectory(const std::string& path, const std::string& format = "auto");

// bias.csv: t,sensor,bx,by,sx,sy[,sd_bx,sd_by,sd_sx,sd_sy]; unused model fields empty.
std::vector<BiasSample> ParseBiasCsv(std::string_view text, const std::string& name);
std::vector<BiasSample> ReadBiasCsv(const std::string& path);
void WriteBiasCsv(const std::string& path, const std::vector<BiasSample>& samples);
std::string BiasCsvText(const std::string& path, const std::vector<BiasSample>& samples);

// Sidecar OUTPUT.json: {"program": "ofsfuse", "version": ..., "config": config, "summary":
// summary}.
void WriteSidecarJson(const std::string& output_path, const nlohmann::json& config,
                      const nlohmann::json& summary);
// The sidecar's path (OUTPUT.json) and text.
std::string SidecarPath(const std::string& output_path);
std::string SidecarJsonText(const nlohmann::json& config, const nlohmann::json& summary);

// Writes text to path as a one-file io::OutputSet (io/output_set.h): an exclusive temp file in
// path's directory, renamed over path; a FIFO or character device is written through. Throws
// std::runtime_error on failure (InputError for a path that cannot be an output: a directory,
// a block device, a socket), and leaves no temp file.
void WriteFileAtomic(const std::string& path, std::string_view text);
// Reads a whole file; InputError("PATH: cannot open") when it does not exist.
std::string ReadFile(const std::string& path);

}  // namespace ofsfuse::io
