// Readers and writers of the file formats of DESIGN.md ("Files"). Every reader validates and
// throws InputError("FILE:LINE:COLUMN: what was expected, what was found") on bad input; every
// writer writes FILE.tmp and renames it over FILE, so a failed run never leaves half a file.
// Parse* take the whole text (for tests and fuzzers); Read* open the file and call Parse*.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/rig.h"
#include "core/types.h"

namespace ofsfuse::io {

// rig.yaml. Unknown keys, a negative or zero scale, a bad handedness, a position that is not two
// numbers, or no sensors are errors; missing optional keys take the defaults of core/rig.h.
Rig ParseRigYaml(const std::string& text, const std::string& name);
Rig ReadRigYaml(const std::string& path);
void WriteRigYaml(const std::string& path, const Rig& rig);

// ofs.csv: t,dx0,dy0[,squal0][,br0],dx1,... expected_sensors < 0 accepts any count, otherwise
// the header must have exactly that many sensors (the rig's).
OfsLog ParseOfsCsv(std::string_view text, const std::string& name, int expected_sensors = -1);
OfsLog ReadOfsCsv(const std::string& path, int expected_sensors = -1);
void WriteOfsCsv(const std::string& path, const OfsLog& log);

// Row-at-a-time parser of ofs.csv, shared by ParseOfsCsv and the live (streaming) mode.
class OfsCsvParser {
 public:
  OfsCsvParser(std::string name, int expected_sensors);
  // Parses the header line (line_no counts from 1).
  void ParseHeader(std::string_view line, int line_no);
  // Parses one data row; checks t against the previous row's t.
  OfsEpoch ParseRow(std::string_view line, int line_no);
  int num_sensors() const { return num_sensors_; }
  bool has_squal() const { return has_squal_; }

 private:
  std::string name_;
  int expected_sensors_;
  int num_sensors_ = 0;
  bool has_squal_ = false;
  int num_columns_ = 0;
  // column index of (dx, dy, squal) for each sensor; -1 when absent
  std::vector<int> dx_col_, dy_col_, squal_col_;
  bool have_last_t_ = false;
  double last_t_ = 0.0;
};

// camera.csv: t,x,y,yaw[,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw].
std::vector<CameraFix> ParseCameraCsv(std::string_view text, const std::string& name);
std::vector<CameraFix> ReadCameraCsv(const std::string& path);
// Writes the covariance columns when every fix has_cov.
void WriteCameraCsv(const std::string& path, const std::vector<CameraFix>& fixes);

// Trajectory CSV: t,x,y,yaw[,cov columns][,vx,vy,wz].
Trajectory ParseTrajectoryCsv(std::string_view text, const std::string& name);
Trajectory ReadTrajectoryCsv(const std::string& path);
void WriteTrajectoryCsv(const std::string& path, const Trajectory& traj);
// TUM: "t x y z qx qy qz qw" with z = 0, space separated, no header line.
void WriteTum(const std::string& path, const Trajectory& traj);

// bias.csv: t,sensor,bx,by,sx,sy[,sd_bx,sd_by,sd_sx,sd_sy]; unused model fields empty.
std::vector<BiasSample> ParseBiasCsv(std::string_view text, const std::string& name);
std::vector<BiasSample> ReadBiasCsv(const std::string& path);
void WriteBiasCsv(const std::string& path, const std::vector<BiasSample>& samples);

// Sidecar OUTPUT.json: {"program": "ofsfuse", "version": ..., "config": config, "summary": summary}.
void WriteSidecarJson(const std::string& output_path, const nlohmann::json& config,
                      const nlohmann::json& summary);

// Writes text to path atomically (path.tmp, then rename). Throws std::runtime_error on failure.
void WriteFileAtomic(const std::string& path, const std::string& text);
// Reads a whole file; InputError("PATH: cannot open") when it does not exist.
std::string ReadFile(const std::string& path);

}  // namespace ofsfuse::io
