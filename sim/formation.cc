#include "sim/formation.h"

#include <cmath>
#include <memory>
#include <random>

#include "core/error.h"

namespace ofsfuse::sim {
namespace {

// Streams of the formation's own draws (the robots' OFS, drift and camera streams are
// Simulate's, from each robot's seed).
enum FormationStream : std::uint32_t {
  kCentreStream = 101,
  kOwnStream,
  kRigStream,
  kFrameStream,
  kOwnNoiseStream,
  kSurveyStream
};

std::mt19937_64 Rng(std::uint64_t seed, std::uint32_t stream, std::uint32_t r = 0) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32),
                    stream, r, 0x5eed16u};
  return std::mt19937_64(seq);
}

// A phase2 motion scaled by a about the origin (positions) and its start yaw (yaw):
// x' = a x, y' = a y, yaw' = a WrapAngle(yaw - yaw_0); velocities scaled with it.
MotionState Scaled(const ManualMotion& m, double yaw0, double a, double t) {
  const MotionState s = m.At(t);
  const Eigen::Vector2d v_G = Rotation2(s.T_GB.yaw()) * s.vel_B.head<2>();
  const double yaw = a * WrapAngle(s.T_GB.yaw() - yaw0);
  MotionState o;
  o.T_GB = SE2d(a * s.T_GB.x(), a * s.T_GB.y(), yaw);
  o.vel_B.head<2>() = Rotation2(-yaw) * (a * v_G);
  o.vel_B(2) = a * s.vel_B(2);
  return o;
}

}  // namespace

Rig RobotRig(std::uint64_t seed, int r) {
  Rig rig = TrueRig();
  std::mt19937_64 rng = Rng(seed, kRigStream, static_cast<std::uint32_t>(r));
  std::normal_distribution<double> n(0.0, 1.0);
  for (OfsSensor& s : rig.sensors) {
    s.scale_m_per_count *= 1.0 + 0.02 * n(rng);
    s.p_B += 0.002 * Eigen::Vector2d(n(rng), n(rng));
    s.mount_angle_rad = WrapAngle(s.mount_angle_rad + 0.5 * kPi / 180.0 * n(rng));
  }
  return rig;
}

FormationMotion::FormationMotion(const FormationConfig& c, int r)
    : centre_scale_(c.centre_scale), own_scale_(c.own_scale) {
  duration_ = c.base.duration_s > 0.0 ? c.base.duration_s : 120.0;
  std::mt19937_64 centre_rng = Rng(c.base.seed, kCentreStream);
  std::mt19937_64 own_rng = Rng(c.base.seed, kOwnStream, static_cast<std::uint32_t>(r));
  centre_ = std::make_unique<ManualMotion>(duration_, centre_rng);
  own_ = std::make_unique<ManualMotion>(duration_, own_rng);
  const double phi = 2.0 * kPi * r / c.robots;
  const double radius =
      c.formation_radius_m > 0.0 ? c.formation_radius_m : 0.39 / std::sin(kPi / c.robots);
  slot_ = SE2d(radius * std::cos(phi), radius * std::sin(phi), WrapAngle(phi));
}

// T = A C with C = O W (O constant): body twist v_T = R_C^T (v_A + w_A J p_C) + v_C,
// w_T = w_A + w_C, v_C = v_W.
MotionState FormationMotion::At(double t) const {
  const MotionState A = Scaled(*centre_, centre_->At(0.0).T_GB.yaw(), centre_scale_, t);
  const MotionState W = Scaled(*own_, own_->At(0.0).T_GB.yaw(), own_scale_, t);
  const SE2d C = slot_ * W.T_GB;
  const Eigen::Vector2d Jp(-C.y(), C.x());
  MotionState m;
  m.T_GB = A.T_GB * C;
  m.vel_B.head<2>() = Rotation2(-C.yaw()) * (A.vel_B.head<2>() + A.vel_B(2) * Jp) +
                      W.vel_B.head<2>();
  m.vel_B(2) = A.vel_B(2) + W.vel_B(2);
  return m;
}

FormationRun SimulateFormation(const FormationConfig& c) {
  if (c.robots < 2 || c.robots > 4) {
    throw InputError("simulate: --robots must be 2, 3 or 4, got " + std::to_string(c.robots));
  }
  if (c.base.scenario != Scenario::kPhase2) {
    throw InputError("simulate: --robots needs --scenario phase2");
  }
  if (!(c.own_sigma_scale > 0.0) || !std::isfinite(c.own_sigma_scale)) {
    throw InputError("simulate: --own-sigma-scale must be finite and > 0");
  }
  for (double s : {c.frame_sigma_xy_m, c.frame_sigma_yaw_rad, c.survey_sigma_xy_m,
                   c.survey_sigma_yaw_rad}) {
    if (!(s >= 0.0) || !std::isfinite(s)) {
      throw InputError("simulate: the shared camera error sigmas must be finite and >= 0");
    }
  }
  FormationRun run;
  std::vector<std::shared_ptr<FormationMotion>> motions;
  for (int r = 0; r < c.robots; ++r) {
    run.names.push_back("r" + std::to_string(r));
    SimConfig rc = c.base;
    rc.seed = c.base.seed * 16 + static_cast<std::uint64_t>(r) + 1;  // own drift and noise
    motions.push_back(std::make_shared<FormationMotion>(c, r));
    rc.motion = motions.back();
    rc.duration_s = motions.back()->Duration();
    rc.rig = RobotRig(c.base.seed, r);
    rc.rig->camera_sigma_x *= c.own_sigma_scale;
    rc.rig->camera_sigma_y *= c.own_sigma_scale;
    rc.rig->camera_sigma_yaw *= c.own_sigma_scale;
    run.robots.push_back(Simulate(rc));
  }
  // Closest approach over the OFS epochs.
  run.min_distance_m = 1e9;
  for (size_t k = 0; k < run.robots[0].truth.points.size(); ++k) {
    for (int a = 0; a < c.robots; ++a) {
      for (int b = a + 1; b < c.robots; ++b) {
        const double d = (run.robots[a].truth.points[k].T_GB.translation() -
                          run.robots[b].truth.points[k].T_GB.translation())
                             .norm();
        run.min_distance_m = std::min(run.min_distance_m, d);
      }
    }
  }

  // Camera: one frame at each of robot 0's fix times (Simulate draws them off the OFS grid);
  // every robot is seen in every frame.
  std::mt19937_64 frame_rng = Rng(c.base.seed, kFrameStream);
  std::mt19937_64 own_rng = Rng(c.base.seed, kOwnNoiseStream);
  std::mt19937_64 survey_rng = Rng(c.base.seed, kSurveyStream);
  std::normal_distribution<double> n(0.0, 1.0);
  run.survey_delta << c.survey_sigma_xy_m * n(survey_rng), c.survey_sigma_xy_m * n(survey_rng),
      c.survey_sigma_yaw_rad * n(survey_rng);
  const SE2d D_s(run.survey_delta(0), run.survey_delta(1), run.survey_delta(2));
  Cov3 frame_cov = Cov3::Zero();
  frame_cov.diagonal() << c.frame_sigma_xy_m * c.frame_sigma_xy_m,
      c.frame_sigma_xy_m * c.frame_sigma_xy_m, c.frame_sigma_yaw_rad * c.frame_sigma_yaw_rad;
  const std::vector<CameraFix> times = run.robots[0].camera;
  const double td = c.base.camera_time_offset_s;
  for (SimRun& s : run.robots) {
    s.camera.clear();
    s.camera_truth.clear();
    s.camera_outlier.clear();
  }
  for (const CameraFix& f0 : times) {
    SharedFrame fr;
    fr.t = f0.t;
    fr.cov = frame_cov;
    fr.delta << c.frame_sigma_xy_m * n(frame_rng), c.frame_sigma_xy_m * n(frame_rng),
        c.frame_sigma_yaw_rad * n(frame_rng);
    const SE2d D_j(fr.delta(0), fr.delta(1), fr.delta(2));
    for (int r = 0; r < c.robots; ++r) {
      SimRun& s = run.robots[r];
      const Rig& rig = s.rig;
      const SE2d T_true = motions[r]->At(f0.t + td).T_GB;
      const SE2d T_seen = D_s * D_j * T_true;
      CameraFix fix;
      fix.t = f0.t;
      fix.T_GB = SE2d(T_seen.x() + rig.camera_sigma_x * n(own_rng),
                      T_seen.y() + rig.camera_sigma_y * n(own_rng),
                      T_seen.yaw() + rig.camera_sigma_yaw * n(own_rng));
      Cov3 own = Cov3::Zero();
      own.diagonal() << rig.camera_sigma_x * rig.camera_sigma_x,
          rig.camera_sigma_y * rig.camera_sigma_y, rig.camera_sigma_yaw * rig.camera_sigma_yaw;
      Cov3 J = Cov3::Identity();
      J(0, 2) = -fix.T_GB.y();
      J(1, 2) = fix.T_GB.x();
      fix.has_cov = true;
      fix.cov = own + J * frame_cov * J.transpose();
      s.camera.push_back(fix);
      s.camera_truth.push_back(T_true);
      s.camera_outlier.push_back(false);
    }
    run.frames.push_back(fr);
  }
  return run;
}

}  // namespace ofsfuse::sim
