// Continuous body trajectories of the simulator: T_GB(t) and the body twist rate (vx, vy, wz) in
// B, both in closed form, so that OFS counts can be integrated from the exact motion and camera
// fixes taken at any time (not only at OFS epochs).
#pragma once

#include <Eigen/Core>
#include <memory>
#include <random>
#include <vector>

#include "core/se2.h"
#include "sim/simulator.h"

namespace ofsfuse::sim {

struct MotionState {
  SE2d T_GB;
  Eigen::Vector3d vel_B = Eigen::Vector3d::Zero();  // (vx, vy) m/s in B, wz rad/s
};

class BodyMotion {
 public:
  virtual ~BodyMotion() = default;
  virtual MotionState At(double t) const = 0;
  // Time the scenario needs (phase1: all steps and pauses; phase2: the requested duration).
  virtual double Duration() const = 0;
};

// Minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1]: zero velocity and acceleration at
// both ends, as a slide driven smoothly; s(1) = 1 exactly, peak ds/du = 1.875.
double MinJerk(double u);
double MinJerkRate(double u);  // ds/du

// Phase1: a list of slide steps (translation along a body axis, or rotation about B's origin)
// separated by pauses. The steps of thesis tabs. 5.2 and 5.3.
class SlideMotionPlan : public BodyMotion {
 public:
  struct Step {
    Eigen::Vector2d d_B = Eigen::Vector2d::Zero();  // translation in B at the step start, m
    double dyaw_rad = 0.0;                          // rotation about B's origin (d_B zero)
  };
  // Average slide speeds set each step's duration (min 2 s); pause_s between steps.
  SlideMotionPlan(const SE2d& T_start, const std::vector<Step>& steps, double pause_s,
                  double speed_m_per_s, double yaw_rate_rad_per_s);

  MotionState At(double t) const override;
  double Duration() const override { return duration_; }
  const std::vector<SlideMotion>& motions() const { return motions_; }
  // Camera fix times of the scenario: the start and the middle of each pause after a step.
  const std::vector<double>& pause_midpoints() const { return pause_mid_; }

 private:
  struct Segment {
    double t0, t1;
    SE2d T_start;
    Step step;
  };
  std::vector<Segment> segments_;
  std::vector<SlideMotion> motions_;
  std::vector<double> pause_mid_;
  SE2d T_end_;
  double duration_ = 0.0;
};

// Phase2: manual-like combined roto-translation. x, y, yaw in G are each a sum of three
// sinusoids of low, random frequencies and phases; a time warp w(t) with w'(0) = 0 starts the
// motion from rest: q(t) = S(w(t)). Bounded by construction (|x| <= 0.53 m, |y| <= 0.31 m around
// the origin: inside the 1.56 x 0.88 m camera view of phase 2), speeds up to ~0.14 m/s, yaw
// rates up to ~20 deg/s, yaw within ~50 deg of its mean.
class ManualMotion : public BodyMotion {
 public:
  ManualMotion(double duration_s, std::mt19937_64& rng);
  MotionState At(double t) const override;
  double Duration() const override { return duration_; }

 private:
  struct Sines {
    double offset = 0.0;
    double amp[3], omega[3], phase[3];
    double Value(double w) const;
    double Rate(double w) const;  // d/dw
  };
  Sines x_, y_, yaw_;
  double duration_;
  double ramp_s_ = 3.0;
};

}  // namespace ofsfuse::sim
