#include "sim/motion.h"

#include <algorithm>
#include <cmath>

namespace ofsfuse::sim {

double MinJerk(double u) {
  u = std::clamp(u, 0.0, 1.0);
  return u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
}

double MinJerkRate(double u) {
  if (u <= 0.0 || u >= 1.0) return 0.0;
  const double v = u * (1.0 - u);
  return 30.0 * v * v;
}

SlideMotionPlan::SlideMotionPlan(const SE2d& T_start, const std::vector<Step>& steps,
                                 double pause_s, double speed_m_per_s, double yaw_rate_rad_per_s) {
  constexpr double kMinStepS = 2.0;
  double t = pause_s;  // an initial pause: the robot rests while the first fix is taken
  SE2d T = T_start;
  for (const Step& s : steps) {
    const double len = s.d_B.norm();
    const double dur = std::max(
        kMinStepS, len > 0.0 ? len / speed_m_per_s : std::abs(s.dyaw_rad) / yaw_rate_rad_per_s);
    const SE2d delta(s.d_B, s.dyaw_rad);
    segments_.push_back({t, t + dur, T, s});
    motions_.push_back({t, t + dur, delta});
    T = T * delta;
    pause_mid_.push_back(t + dur + 0.5 * pause_s);
    t += dur + pause_s;
  }
  T_end_ = T;
  duration_ = t;
  if (segments_.empty()) T_end_ = T_start;
  if (segments_.empty()) segments_.push_back({0.0, 0.0, T_start, Step{}});
}

MotionState SlideMotionPlan::At(double t) const {
  // The last segment starting at or before t (segments are sorted by t0).
  auto it = std::upper_bound(segments_.begin(), segments_.end(), t,
                             [](double tt, const Segment& s) { return tt < s.t0; });
  MotionState m;
  if (it == segments_.begin()) {
    m.T_GB = segments_.front().T_start;
    return m;
  }
  const Segment& seg = *(it - 1);
  const double dur = seg.t1 - seg.t0;
  if (t >= seg.t1) {  // pausing after the step: the step's exact end pose
    m.T_GB = seg.T_start * SE2d(seg.step.d_B, seg.step.dyaw_rad);
    return m;
  }
  const double u = (t - seg.t0) / dur;
  const double s = MinJerk(u), s_dot = MinJerkRate(u) / dur;
  // Translation at constant yaw: p_G = p_start + R(yaw_start) s d_B, hence v_B = d_B ds/dt.
  // Rotation about B's origin: yaw = yaw_start + s dyaw, v_B = 0.
  m.T_GB = seg.T_start * SE2d(s * seg.step.d_B, s * seg.step.dyaw_rad);
  m.vel_B << s_dot * seg.step.d_B, s_dot * seg.step.dyaw_rad;
  return m;
}

double ManualMotion::Sines::Value(double w) const {
  double v = offset;
  for (int i = 0; i < 3; ++i) v += amp[i] * std::sin(omega[i] * w + phase[i]);
  return v;
}

double ManualMotion::Sines::Rate(double w) const {
  double v = 0.0;
  for (int i = 0; i < 3; ++i) v += amp[i] * omega[i] * std::cos(omega[i] * w + phase[i]);
  return v;
}

ManualMotion::ManualMotion(double duration_s, std::mt19937_64& rng) : duration_(duration_s) {
  std::uniform_real_distribution<double> jitter(0.8, 1.2), phase(-kPi, kPi);
  auto make = [&](const double(&a)[3], const double(&f_hz)[3], double offset) {
    Sines s;
    s.offset = offset;
    for (int i = 0; i < 3; ++i) {
      s.amp[i] = a[i];
      s.omega[i] = 2.0 * kPi * f_hz[i] * jitter(rng);
      s.phase[i] = phase(rng);
    }
    return s;
  };
  // Amplitudes (m, rad) and base frequencies (Hz): an operator pushing the module around the
  // table in slow sweeps, with faster corrections on top.
  x_ = make({0.30, 0.15, 0.08}, {0.021, 0.047, 0.11}, 0.0);
  y_ = make({0.17, 0.09, 0.05}, {0.029, 0.061, 0.13}, 0.0);
  yaw_ = make({0.5, 0.3, 0.12}, {0.03, 0.06, 0.13}, phase(rng));
}

MotionState ManualMotion::At(double t) const {
  // Warp: w'(t) = smoothstep(t / ramp) for t < ramp, then 1; w(t) = ramp (u^3 - u^4/2).
  double w, w_dot;
  if (t <= 0.0) {
    w = 0.0;
    w_dot = 0.0;
  } else if (t < ramp_s_) {
    const double u = t / ramp_s_;
    w = ramp_s_ * (u * u * u - 0.5 * u * u * u * u);
    w_dot = u * u * (3.0 - 2.0 * u);
  } else {
    w = t - 0.5 * ramp_s_;
    w_dot = 1.0;
  }
  MotionState m;
  const double yaw = yaw_.Value(w);
  m.T_GB = SE2d(x_.Value(w), y_.Value(w), yaw);
  const Eigen::Vector2d v_G(x_.Rate(w) * w_dot, y_.Rate(w) * w_dot);
  m.vel_B << Rotation2(-yaw) * v_G, yaw_.Rate(w) * w_dot;
  return m;
}

}  // namespace ofsfuse::sim
