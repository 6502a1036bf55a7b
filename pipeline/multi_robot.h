// Several robots under one camera (issue 16; docs/run_folder.md "Several robots",
// docs/multi_robot.md): the multi-robot run folder, the simulator's files for it, and the run
// `ofsfuse run DIR` does on it (the joint smoother, each robot's own batch smoother, the metrics
// against truth).
//
//   rig_<robot>.yaml      required, one per robot (their names define the robots)
//   ofs_<robot>.csv       required, one per rig
//   camera.csv            one of    with a `robot` column (io/robots.h)
//   frames.csv            one of    (+ camera.yaml, markers.yaml with `robots`): detection, one
//                                   fix per visible robot per frame from the frame's one T_CG
//                                   (pipeline/detect.h); camera.csv wins when both are there
//   camera_frames.csv     optional  each frame's shared error covariance; without it every fix
//                                   is independent (the joint solve then equals the per-robot
//                                   ones)
//   truth_<robot>.csv     optional  ground truth per robot: OUT/metrics.json
//   markers.yaml          optional  with a `robots:` map of body tags (frontend/markers.h)
// A folder with rig.yaml is a one-robot folder (pipeline/run_folder.h); both is an error.
#pragma once

#include <nlohmann/json.hpp>
#include <ostream>
#include <string>
#include <vector>

#include "graph/batch_smoother.h"
#include "graph/multi_robot_smoother.h"
#include "io/output_set.h"
#include "io/robots.h"
#include "pipeline/detect.h"
#include "sim/formation.h"

namespace ofsfuse::pipeline {

struct MultiRobotFolder {
  std::string dir;
  std::vector<std::string> names;  // sorted
  std::vector<std::string> rig, ofs, truth;  // per robot; truth empty when absent
  std::string camera_csv, camera_frames;      // camera_frames empty when absent
  // Without camera.csv: the frames to detect (camera_csv and camera_frames empty).
  std::string frames_csv, camera_yaml, markers_yaml;
  std::vector<std::string> notes;  // "camera.csv present: frames.csv ignored"
  bool detects() const { return camera_csv.empty(); }
};

// Whether DIR holds rig_<robot>.yaml files.
bool IsMultiRobotFolder(const std::string& dir);
// InputError naming the missing file: "DIR/ofs_r1.csv: missing (rig_r1.yaml is there; see
// docs/run_folder.md)", a bad robot name in a file name, rig.yaml beside rig_*.yaml, one robot.
MultiRobotFolder ScanMultiRobotFolder(const std::string& dir);

// The simulator's formation run as files: every path it writes (for OutputSet::AddOutput) and
// their staging.
std::vector<std::string> FormationRunPaths(const std::string& dir, int robots);
void StageFormationRun(const std::string& dir, const sim::FormationRun& run,
                       io::OutputSet* out);

struct MultiRobotRun {
  MultiRobotFolder folder;
  graph::MultiRobotResult joint;
  std::vector<graph::BatchSmootherResult> independent;  // each robot alone (its fixes' marginal
                                                        // covariance, camera.csv's)
  // The baselines, each robot alone on the same fixes: the thesis KF and EKF+RTS (the EKF with
  // the smoother's shared model, as `ofsfuse run` on one robot). RunMultiRobot refuses a robot
  // without a fix inside its log (InputError: nothing anchors it in G).
  std::vector<Trajectory> kf, ekf;
  bool has_truth = false;
  nlohmann::json metrics;  // metrics.json (with truth)
  // folder.detects(): the detected fixes and frames (OUT/camera.csv, OUT/camera_frames.csv).
  std::vector<io::RobotFix> detected;
  std::vector<io::FrameError> detected_frames;
};

// Reads the folder (errors name file:line:column), detects when the folder has frames and no
// camera.csv, solves jointly and per robot, evaluates against the truth when every robot has
// one. options.covariance: the relative covariance (and the relative NEES in the metrics).
MultiRobotRun RunMultiRobot(const MultiRobotFolder& folder,
                            const graph::BatchSmootherOptions& options, std::ostream* log,
                            const DetectOptions& detect = DetectOptions());

// The whole command (`ofsfuse run DIR` and `ofsfuse smooth --folder DIR` on a multi-robot
// folder): reads, solves, stages every output of MultiRobotOutputPaths through one OutputSet
// (outputs never overwrite inputs; nothing half-written), prints the table to *table.
MultiRobotRun WriteMultiRobotRun(const MultiRobotFolder& folder, const std::string& out_dir,
                                 const graph::BatchSmootherOptions& options,
                                 const DetectOptions& detect, std::ostream* log,
                                 std::ostream* table);

// OUT/traj_<robot>.csv (joint) with its sidecar traj_<robot>.csv.json (the readings left out
// and counted: readings_out_of_range, time_gaps, ...), OUT/independent_<robot>.csv, OUT/kf_<robot>.csv and
// OUT/ekf_<robot>.csv (the baselines; not staged for a robot without a fix), OUT/relative.csv,
// OUT/camera_correction.csv (t,x,y,yaw = dx,dy,dyaw [,covariance]), OUT/metrics.json (truth);
// folder.detects(): OUT/camera.csv, OUT/camera_frames.csv (and OUT/camera.csv.json).
std::vector<std::string> MultiRobotOutputPaths(const std::string& out_dir,
                                               const MultiRobotFolder& folder);
void StageMultiRobotOutputs(const std::string& out_dir, const MultiRobotRun& run,
                            io::OutputSet* out);

// The report of `ofsfuse run` on a multi-robot folder: scripts/plot_formation.py
// (pipeline::FindScript, $OFSFUSE_FORMATION_SCRIPT) run by `python` writes the figures into
// OUT/figures (every robot in one XY figure, the relative pose errors against truth over time,
// the formation's shape over time) and OUT/report.html (metrics.json's tables and the figures,
// docs/multi_robot.md "Report"). Returns the report's path; std::runtime_error when the script
// is missing or fails (the CSV outputs are complete then).
std::string WriteMultiRobotReport(const MultiRobotRun& run, const std::string& out_dir,
                                   const std::string& python);

// The metrics table printed by `ofsfuse run` (per pair, then per robot).
std::string MultiRobotTable(const MultiRobotRun& run);

}  // namespace ofsfuse::pipeline
