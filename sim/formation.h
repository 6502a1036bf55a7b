// Several robots under one camera (issue 16, docs/multi_robot.md): a formation manoeuvre, each
// robot with its own rig, drift and OFS log, and camera fixes whose error has three parts:
//   z_r,j = Exp_G(delta_s) Exp_G(delta_j) T_r(t_j)  (+) n_r,j
//   delta_s ~ N(0, diag(survey_xy^2, survey_xy^2, survey_yaw^2))  once per run: the ground tags'
//             surveyed positions are off by it (the "shared T_GC error", 3 mm / 0.2 deg)
//   delta_j ~ N(0, diag(frame_xy^2, frame_xy^2, frame_yaw^2))     per frame: the frame's
//             ground-tag fit of the camera pose (pipeline/detect.cc estimates T_CG per frame and
//             every body fix of the frame goes through it), shared by every robot of frame j
//   n_r,j   ~ N(0, rig camera sigmas)                              per robot: its body-tag fit
// Exp_G(d) T = (R(d_yaw) p + (d_x, d_y), yaw + d_yaw), a rigid motion of the table frame.
// camera.csv gets each fix's marginal covariance without the survey part (what a one-robot
// detector reports: own + J_r Sigma_f J_r^T, J_r of io/robots.h SharedJacobian), camera_frames.csv
// Sigma_f per frame. The survey part is constant over the run: it cancels exactly in every
// relative pose (joint or independent) and is unobservable in the absolute ones.
#pragma once

#include <string>
#include <vector>

#include "core/se2.h"
#include "core/types.h"
#include "sim/motion.h"
#include "sim/simulator.h"

namespace ofsfuse::sim {

struct FormationConfig {
  SimConfig base;  // scenario phase2; seed, duration, rates, drift of every robot
  int robots = 3;  // 2-4
  // Robots on a circle of this radius about the formation centre (equal spacing); <= 0: the
  // radius that puts neighbours 0.78 m apart (2 robots 0.39 m, 3 0.45 m, 4 0.55 m), above the
  // 0.6 m of two 0.3 m-radius bodies plus the individual motions.
  double formation_radius_m = 0.0;
  double centre_scale = 0.5;  // the formation centre's manoeuvre: a phase2 motion scaled by this
  double own_scale = 0.06;    // each robot's own manoeuvre about its slot: phase2 motion scaled
  double frame_sigma_xy_m = 0.0015, frame_sigma_yaw_rad = 0.1 * kPi / 180.0;
  // Each robot's own fix error: the rig's camera sigmas (tab. 5.4: x 2.5 mm, y 1.0 mm, yaw
  // 0.35 deg) times this.
  double own_sigma_scale = 1.0;
  double survey_sigma_xy_m = 0.003, survey_sigma_yaw_rad = 0.2 * kPi / 180.0;
};

// One frame's shared error: its covariance (as camera_frames.csv) and the true value drawn.
struct SharedFrame {
  double t = 0.0;
  Cov3 cov = Cov3::Zero();
  Eigen::Vector3d delta = Eigen::Vector3d::Zero();
};

struct FormationRun {
  std::vector<std::string> names;  // "r0", "r1", ...
  std::vector<SimRun> robots;      // per robot: true rig, OFS log, truth; camera = its fixes
  std::vector<SharedFrame> frames;
  Eigen::Vector3d survey_delta = Eigen::Vector3d::Zero();
  double min_distance_m = 0.0;     // closest approach of two robot centres over the run
};

// The true rig of robot r: TrueRig() with the scales off by 2 % (sd), positions by 2 mm and
// mount angles by 0.5 deg, drawn from (seed, r).
Rig RobotRig(std::uint64_t seed, int r);

// A robot's body motion in the formation: T_F(t) O_r T_own(t), T_F and T_own scaled phase2
// motions, O_r the robot's slot (at formation_radius_m, facing outwards).
class FormationMotion : public BodyMotion {
 public:
  FormationMotion(const FormationConfig& c, int r);
  MotionState At(double t) const override;
  double Duration() const override { return duration_; }

 private:
  std::unique_ptr<ManualMotion> centre_, own_;
  double centre_scale_, own_scale_;
  SE2d slot_;
  double duration_;
};

// InputError for robots outside 2-4, a phase1 scenario, or a negative sigma.
FormationRun SimulateFormation(const FormationConfig& config);

}  // namespace ofsfuse::sim
