// Multi-robot files (docs/file_formats.md "Several robots"; docs/run_folder.md): camera.csv with
// a `robot` column (the last one) and camera_frames.csv, the covariance of each frame's error
// shared by every robot seen in it. One-robot files keep their readers (io/files.h): a camera.csv
// without a `robot` column is read by ReadCameraCsv as before.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "core/types.h"

namespace ofsfuse::io {

// A robot's name: 1-32 characters of [A-Za-z0-9_-] (it becomes part of file names,
// ofs_<robot>.csv). Returns false otherwise.
bool IsValidRobotName(std::string_view name);

struct RobotFix {
  std::string robot;
  CameraFix fix;
};

// camera.csv with a robot column: the columns of camera.csv (t,x,y,yaw[,6 covariance]) and
// `robot` as the last column. Rows of one frame share t; per robot, t is strictly increasing
// (each robot's rows are checked as a camera.csv of their own). InputError "NAME:LINE:COLUMN:"
// for a missing robot column, a robot column that is not last, a bad robot name, and every
// error of camera.csv. Rows in file order. With `robots` non-empty (the run folder's robots,
// rig_<robot>.yaml), a row of another robot is an InputError at its robot field too.
std::vector<RobotFix> ParseRobotCameraCsv(std::string_view text, const std::string& name,
                                          const std::vector<std::string>& robots = {});
std::vector<RobotFix> ReadRobotCameraCsv(const std::string& path,
                                         const std::vector<std::string>& robots = {});
// Rows in the order given; covariance columns when every fix has one. Throws
// std::invalid_argument for a bad robot name or per-robot t not increasing.
std::string RobotCameraCsvText(const std::string& path, const std::vector<RobotFix>& fixes);
// Whether the header line of a camera.csv text names a `robot` column.
bool CameraCsvHasRobotColumn(std::string_view text);

// camera_frames.csv: t,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw. Per camera frame, the
// covariance of the frame's shared error delta = (dx, dy, dyaw): every fix z_r of that frame is
// Exp_G(delta) applied to the robot's pose (x' = R(dyaw) x + (dx, dy), yaw' = yaw + dyaw) plus
// its own error (the covariance in camera.csv). t strictly increasing; the covariance positive
// definite.
struct FrameError {
  double t = 0.0;
  Cov3 cov = Cov3::Zero();
};
std::vector<FrameError> ParseCameraFramesCsv(std::string_view text, const std::string& name);
std::vector<FrameError> ReadCameraFramesCsv(const std::string& path);
std::string CameraFramesCsvText(const std::string& path, const std::vector<FrameError>& frames);

// relative.csv: t,from,to,x,y,yaw[,var_x,cov_xy,cov_xyaw,var_y,cov_yyaw,var_yaw]: the pose of
// robot `to` in robot `from`'s body frame (T_from^-1 T_to) and the covariance of its additive
// (x, y, yaw) errors, as trajectory CSVs have it. Rows as given (writers: time-major).
struct RelativeRow {
  double t = 0.0;
  std::string from, to;
  SE2d T;
  Cov3 cov = Cov3::Zero();
};
std::string RelativeCsvText(const std::string& path, const std::vector<RelativeRow>& rows,
                            bool with_cov);

// The cross-covariance of two fixes of one frame: J_a Cov J_b^T, J_r = d(Exp_G(delta) T_r) /
// d delta at delta = 0 = [1 0 -y_r; 0 1 x_r; 0 0 1] (x_r, y_r the robot's position in G).
Cov3 SharedJacobian(const SE2d& T_GB);

}  // namespace ofsfuse::io
