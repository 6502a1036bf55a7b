// Multi-robot smoother (issue 16, docs/multi_robot.md): several robots under one camera in one
// graph store. Each robot's poses, bias nodes and OFS, motion, gap and prior factors come from
// its own GraphBuilder (its rig, the shared BatchSmootherOptions), exactly as the batch smoother
// builds one robot; on top, one camera-correction state per camera frame (3-vector, prior
// N(0, Sigma_frame) from camera_frames.csv) through which every fix of that frame is taken
// (factors/shared_camera_fix_factor.h), so the fixes of one frame are correlated as the
// detector made them. The fixes' own covariance is camera.csv's (the marginal a one-robot
// detector reports) minus the frame's shared part J_r Sigma_frame J_r^T (io/robots.h).
// Elimination order: every robot's poses interleaved by time, each bias node after the last pose
// reading it, each frame's correction before the first pose after it: the factor stays banded
// and keeps the cross blocks of the robots' poses at one time in the pattern of L, so relative
// covariances come from the sparse inverse. Solved by graph/solver/sparse_lm.h.
// Not here (the batch smoother has them, one robot): camera gate, end-fix check, time offset.
#pragma once

#include <string>
#include <vector>

#include "core/rig.h"
#include "core/types.h"
#include "graph/batch_smoother.h"
#include "graph/smoother_options.h"

namespace ofsfuse::graph {

struct RobotInput {
  std::string name;
  Rig rig;
  OfsLog log;                    // t strictly increasing
  std::vector<CameraFix> fixes;  // this robot's fixes (marginal covariance, as camera.csv)
};

// One camera frame's shared error covariance (camera_frames.csv).
struct FrameCovariance {
  double t = 0.0;
  Cov3 cov = Cov3::Zero();
};

// `to` in `from`'s body frame: T = T_from^-1 T_to; cov of its additive (x, y, yaw) errors.
struct RelativePose {
  double t = 0.0;
  int from = 0, to = 0;
  SE2d T;
  Cov3 cov = Cov3::Zero();
};

struct MultiRobotResult {
  std::vector<Trajectory> trajectories;  // per robot, every epoch (cov when options.covariance)
  // Every ordered pair (from != to) at every time where both robots have an epoch; time-major,
  // then from, then to.
  std::vector<RelativePose> relative;
  bool relative_has_cov = false;
  // Per frame: the estimated correction (x, y, yaw fields = dx, dy, dyaw) with its covariance.
  Trajectory corrections;
  SolverStats solver;
  int fixes_shared = 0;       // through a frame's correction
  int fixes_independent = 0;  // no frame in camera_frames.csv at their t: plain camera factors
  int fixes_rejected = 0;     // outside the robot's log
  std::vector<std::string> warnings;
};

// Throws InputError for fewer than two robots, a robot without epochs, an own covariance that
// is not positive definite (the frame's shared part larger than the fix's), frames not
// increasing in t.
MultiRobotResult SolveMultiRobot(const std::vector<RobotInput>& robots,
                                 const std::vector<FrameCovariance>& frames,
                                 const BatchSmootherOptions& options);

// The relative pose of b in a's body frame and its covariance from the joint 6x6 covariance of
// (a, b) (additive errors in G, a first).
RelativePose Relative(const SE2d& T_a, const SE2d& T_b, const Eigen::Matrix<double, 6, 6>& cov);

}  // namespace ofsfuse::graph
