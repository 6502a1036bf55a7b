#include "sim/simulator.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>

#include "core/error.h"
#include "sim/motion.h"

namespace ofsfuse::sim {
namespace {

constexpr double kDeg = kPi / 180.0;

// Independent random streams, so that e.g. the motion of a seed does not change with the drift
// model (the lost-count and no-drift runs of one seed see the same trajectory and camera noise).
enum Stream : std::uint64_t { kMotionStream = 1, kDriftStream, kCameraStream, kSqualStream };

std::mt19937_64 MakeRng(std::uint64_t seed, Stream stream) {
  std::seed_seq seq{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32),
                    static_cast<std::uint32_t>(stream), 0x0f5f05eu};
  return std::mt19937_64(seq);
}

// Sensor velocity over the table in S_i, in counts per second:
//   c_dot = (1/k) H R(-beta) (v_B + wz J p_B),  J p = (-py, px).
// This is the instantaneous kinematics of a point of the body, not the estimators' per-epoch
// constant-twist model: the simulator integrates it over the true (non constant-twist) motion.
Eigen::Vector2d CountRate(const OfsSensor& s, const Eigen::Vector3d& vel_B) {
  const Eigen::Vector2d v_point(vel_B.x() - vel_B.z() * s.p_B.y(),
                                vel_B.y() + vel_B.z() * s.p_B.x());
  Eigen::Vector2d c = Rotation2(-s.mount_angle_rad) * v_point / s.scale_m_per_count;
  c.y() *= s.handedness;
  return c;
}

bool InDropout(const std::vector<Dropout>& dropouts, int sensor, double t) {
  for (const Dropout& d : dropouts) {
    if (d.sensor == sensor && t >= d.t_start && t < d.t_end) return true;
  }
  return false;
}

void Validate(const SimConfig& c, int num_sensors) {
  if (c.motion && c.scenario != Scenario::kPhase2) {
    throw InputError("simulate: a given body motion (several robots) needs --scenario phase2");
  }
  if (c.ofs_rate_hz > 0.0 && c.ofs_rate_hz < 1.0) {
    throw InputError("simulate: --ofs-rate must be at least 1 Hz, got " +
                     std::to_string(c.ofs_rate_hz));
  }
  if (!(std::abs(c.camera_time_offset_s) <= 1.0)) {
    throw InputError("simulate: --camera-time-offset must be within [-1, 1] s, got " +
                     std::to_string(c.camera_time_offset_s));
  }
  if (c.camera_outlier_fraction < 0.0 || c.camera_outlier_fraction > 1.0) {
    throw InputError("simulate: --camera-outliers must be a fraction in [0, 1], got " +
                     std::to_string(c.camera_outlier_fraction));
  }
  if (c.substeps < 1) throw InputError("simulate: substeps must be >= 1");
  if (!(c.drift_strength >= 0.0) || !std::isfinite(c.drift_strength)) {
    throw InputError("simulate: --drift-strength must be a finite number >= 0, got " +
                     std::to_string(c.drift_strength));
  }
  if (c.left_handed_sensor >= num_sensors) {
    throw InputError("simulate: left-handed sensor " + std::to_string(c.left_handed_sensor) +
                     " does not exist (the rig has " + std::to_string(num_sensors) + ")");
  }
  for (const Dropout& d : c.dropouts) {
    if (d.sensor < 0 || d.sensor >= num_sensors) {
      throw InputError("simulate: dropout sensor " + std::to_string(d.sensor) +
                       " does not exist (the rig has " + std::to_string(num_sensors) + ")");
    }
    if (!(d.t_end > d.t_start)) {
      throw InputError("simulate: dropout of sensor " + std::to_string(d.sensor) +
                       " needs T0 < T1");
    }
  }
}

// Per-sensor drift and tracking state.
struct SensorState {
  Eigen::Vector2d acc = Eigen::Vector2d::Zero();  // sub-count remainder, counts
  double z = 0.0;                                 // log-susceptibility (lost counts)
  double burst_left_s = 0.0;
  Eigen::Vector2d scale_err = Eigen::Vector2d::Zero();
  Eigen::Vector2d bias = Eigen::Vector2d::Zero();  // counts/s
  Eigen::Vector2d asym = Eigen::Vector2d::Zero();  // direction asymmetry of the loss
  double squal_base = 50.0;
};

std::vector<SlideMotionPlan::Step> ThesisSlideSteps() {
  using Step = SlideMotionPlan::Step;
  std::vector<Step> steps;
  // Test 1 (tab. 5.2): +20 cm along Y_B, -20 cm along Y_B, +10 cm along X_B, three times.
  for (int rep = 0; rep < 3; ++rep) {
    steps.push_back({Eigen::Vector2d(0.0, 0.20), 0.0});
    steps.push_back({Eigen::Vector2d(0.0, -0.20), 0.0});
    steps.push_back({Eigen::Vector2d(0.10, 0.0), 0.0});
  }
  // Test 2 (tab. 5.3): +4 deg, +2 cm along X_B, -4 deg, -2 cm along X_B.
  steps.push_back({Eigen::Vector2d::Zero(), 4.0 * kDeg});
  steps.push_back({Eigen::Vector2d(0.02, 0.0), 0.0});
  steps.push_back({Eigen::Vector2d::Zero(), -4.0 * kDeg});
  steps.push_back({Eigen::Vector2d(-0.02, 0.0), 0.0});
  return steps;
}

}  // namespace

Scenario ParseScenario(const std::string& s) {
  if (s == "phase1") return Scenario::kPhase1;
  if (s == "phase2") return Scenario::kPhase2;
  throw InputError("--scenario: expected phase1 or phase2, got '" + s + "'");
}

Drift ParseDrift(const std::string& s) {
  if (s == "lostcount") return Drift::kLostCount;
  if (s == "additive") return Drift::kAdditive;
  if (s == "scale") return Drift::kScale;
  if (s == "none") return Drift::kNone;
  throw InputError("--drift: expected lostcount, additive, scale or none, got '" + s + "'");
}

Rig TrueRig(int left_handed_sensor) {
  Rig rig;
  const double r_m[3] = {0.259, 0.261, 0.257};
  const double bearing_deg[3] = {90.0, 211.0, -28.0};
  const double mount_rad[3] = {0.0, kPi / 2.0, -2.5};
  const double scale[3] = {0.500e-3, 0.515e-3, 0.490e-3};
  for (int i = 0; i < 3; ++i) {
    OfsSensor s;
    s.name = "ofs" + std::to_string(i);
    s.p_B =
        r_m[i] * Eigen::Vector2d(std::cos(bearing_deg[i] * kDeg), std::sin(bearing_deg[i] * kDeg));
    s.mount_angle_rad = mount_rad[i];
    s.scale_m_per_count = scale[i];
    s.handedness = (i == left_handed_sensor) ? -1 : +1;
    rig.sensors.push_back(s);
  }
  rig.count_sigma = 0.5;
  rig.camera_sigma_x = 0.0025;
  rig.camera_sigma_y = 0.0010;
  rig.camera_sigma_yaw = 0.35 * kDeg;
  return rig;
}

SimRun Simulate(const SimConfig& config) {
  SimRun run;
  run.rig = config.rig ? *config.rig : TrueRig(config.left_handed_sensor);
  const int n_sensors = static_cast<int>(run.rig.sensors.size());
  Validate(config, n_sensors);

  std::mt19937_64 motion_rng = MakeRng(config.seed, kMotionStream);
  std::mt19937_64 drift_rng = MakeRng(config.seed, kDriftStream);
  std::mt19937_64 camera_rng = MakeRng(config.seed, kCameraStream);
  std::mt19937_64 squal_rng = MakeRng(config.seed, kSqualStream);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);

  // --- Motion and timing.
  const bool phase1 = config.scenario == Scenario::kPhase1;
  std::shared_ptr<const BodyMotion> motion;
  std::vector<double> step_fix_times;
  double duration_s;
  if (phase1) {
    // The slides start at an arbitrary pose of B in G.
    const SE2d T_start((uniform(motion_rng) - 0.5) * 0.1, (uniform(motion_rng) - 0.5) * 0.1,
                       (2.0 * uniform(motion_rng) - 1.0) * kPi);
    // Slides at 2.5 cm/s and 1.5 deg/s on average, 3 s pauses (a fix mid-pause).
    auto plan =
        std::make_unique<SlideMotionPlan>(T_start, ThesisSlideSteps(), 3.0, 0.025, 1.5 * kDeg);
    run.motions = plan->motions();
    step_fix_times = plan->pause_midpoints();
    duration_s = plan->Duration();
    if (config.duration_s > 0.0) duration_s = std::min(duration_s, config.duration_s);
    motion = std::move(plan);
  } else {
    duration_s = config.duration_s > 0.0 ? config.duration_s : 120.0;
    if (config.motion) {
      if (config.duration_s <= 0.0) duration_s = config.motion->Duration();
      motion = config.motion;
    } else {
      motion = std::make_unique<ManualMotion>(duration_s, motion_rng);
    }
  }
  const double rate_hz = config.ofs_rate_hz > 0.0 ? config.ofs_rate_hz : (phase1 ? 10.0 : 100.0);
  const double dt = 1.0 / rate_hz;
  const int n_epochs = static_cast<int>(std::floor(duration_s * rate_hz + 1e-9)) + 1;
  if (n_epochs < 2) throw InputError("simulate: --duration gives fewer than two OFS epochs");
  auto epoch_time = [&](int k) { return k / rate_hz; };  // k / rate: 19.99, not 19.990000000000002
  const double t_last = epoch_time(n_epochs - 1);
  if (phase1) {
    run.motions.erase(std::remove_if(run.motions.begin(), run.motions.end(),
                                     [&](const SlideMotion& m) { return m.t_end > t_last; }),
                      run.motions.end());
  }

  // --- Truth at every epoch.
  run.truth.has_vel = true;
  run.truth.points.reserve(n_epochs);
  for (int k = 0; k < n_epochs; ++k) {
    const MotionState m = motion->At(epoch_time(k));
    TrajectoryPoint p;
    p.t = epoch_time(k);
    p.T_GB = m.T_GB;
    p.vel_B = m.vel_B.array() + 0.0;  // no -0 in files
    run.truth.points.push_back(p);
  }

  // --- OFS readings.
  std::vector<SensorState> state(n_sensors);
  const LostCountParams& lp = config.lost;
  const double strength = config.drift_strength;
  run.exact_counts.assign(n_epochs,
                          std::vector<Eigen::Vector2d>(n_sensors, Eigen::Vector2d::Zero()));
  run.drifted_counts = run.exact_counts;
  std::gamma_distribution<double> gamma2(2.0, 0.5);  // mean 1, sd 0.71
  for (SensorState& s : state) {
    s.z = lp.susceptibility_sd * normal(drift_rng);
    s.scale_err << strength * config.scale.initial_sd * normal(drift_rng),
        strength * config.scale.initial_sd * normal(drift_rng);
    s.bias << strength * config.additive.initial_sd * normal(drift_rng),
        strength * config.additive.initial_sd * normal(drift_rng);
    for (int a = 0; a < 2; ++a) {
      s.asym[a] = std::clamp(lp.direction_asymmetry_sd * normal(drift_rng), -0.9, 0.9);
    }
    s.squal_base = 45.0 + 10.0 * uniform(squal_rng);
  }
  const double ou_a = std::exp(-dt / lp.susceptibility_tau_s);
  const double ou_b = lp.susceptibility_sd * std::sqrt(1.0 - ou_a * ou_a);

  run.ofs.num_sensors = n_sensors;
  run.ofs.has_squal = true;
  run.ofs.epochs.resize(n_epochs);
  for (int k = 0; k < n_epochs; ++k) {
    OfsEpoch& e = run.ofs.epochs[k];
    e.t = epoch_time(k);
    e.readings.resize(n_sensors);
    for (int i = 0; i < n_sensors; ++i) {
      e.readings[i].valid = !InDropout(config.dropouts, i, e.t);
      e.readings[i].squal =
          e.readings[i].valid ? static_cast<int>(std::lround(state[i].squal_base)) : 0;
    }
  }
  const int m_sub = config.substeps;
  std::vector<Eigen::Vector3d> vel(2 * m_sub + 1);
  for (int k = 1; k < n_epochs; ++k) {
    const double t0 = epoch_time(k - 1), t1 = epoch_time(k);
    const double h = (t1 - t0) / m_sub;
    for (int j = 0; j <= 2 * m_sub; ++j) vel[j] = motion->At(t0 + 0.5 * h * j).vel_B;
    const double dyaw =
        std::abs(WrapAngle(run.truth.points[k].T_GB.yaw() - run.truth.points[k - 1].T_GB.yaw()));
    const double yaw_rate = dyaw / dt;
    for (int i = 0; i < n_sensors; ++i) {
      const OfsSensor& sensor = run.rig.sensors[i];
      SensorState& st = state[i];
      // Simpson's rule per sub-step on the exact count rate (error ~h^4, far below a count).
      Eigen::Vector2d inc = Eigen::Vector2d::Zero();
      for (int j = 0; j < m_sub; ++j) {
        inc +=
            (h / 6.0) * (CountRate(sensor, vel[2 * j]) + 4.0 * CountRate(sensor, vel[2 * j + 1]) +
                         CountRate(sensor, vel[2 * j + 2]));
      }
      run.exact_counts[k][i] = inc;
      const double dist_m = inc.norm() * sensor.scale_m_per_count;  // norm is frame-invariant
      const double speed = dist_m / dt;
      double loss_mean = 0.0;
      switch (config.drift) {
        case Drift::kLostCount: {
          st.z = ou_a * st.z + ou_b * normal(drift_rng);
          const double f_mean = strength * (lp.base + lp.per_speed * speed +
                                            lp.per_yaw_rate * yaw_rate +
                                            lp.per_speed_yaw_rate * speed * yaw_rate);
          const double m = std::exp(st.z);
          const double u_common = gamma2(drift_rng);
          Eigen::Vector2d f;
          for (int a = 0; a < 2; ++a) {
            const double u = 0.5 * (u_common + gamma2(drift_rng));
            const double dir = inc[a] > 0.0 ? 1.0 : (inc[a] < 0.0 ? -1.0 : 0.0);
            f[a] = std::min(lp.f_max, f_mean * m * u * (1.0 + st.asym[a] * dir));
          }
          // Bursts of bad tracking (hazard per metre and per radian of motion).
          const double hazard =
              strength * (lp.burst_rate_per_m * dist_m + lp.burst_rate_per_rad * dyaw);
          const double p_start = 1.0 - std::exp(-hazard);
          const double u_burst = uniform(drift_rng);
          const double u_len = uniform(drift_rng);
          if (st.burst_left_s > 0.0) {
            f = f.cwiseMax(lp.burst_loss);
            st.burst_left_s -= dt;
          } else if (u_burst < p_start) {
            st.burst_left_s = -lp.burst_duration_s * std::log(1.0 - u_len);
          }
          inc = inc.cwiseProduct(Eigen::Vector2d::Ones() - f);  // lost before the accumulator
          loss_mean = 0.5 * (f[0] + f[1]);
          break;
        }
        case Drift::kScale: {
          const double sd = strength * config.scale.random_walk_per_sqrt_s * std::sqrt(dt);
          st.scale_err += sd * Eigen::Vector2d(normal(drift_rng), normal(drift_rng));
          inc = inc.cwiseProduct(Eigen::Vector2d::Ones() + st.scale_err);
          break;
        }
        case Drift::kAdditive: {
          const double sd = strength * config.additive.random_walk_per_sqrt_s * std::sqrt(dt);
          st.bias += sd * Eigen::Vector2d(normal(drift_rng), normal(drift_rng));
          inc += st.bias * dt;
          break;
        }
        case Drift::kNone:
          break;
      }
      run.drifted_counts[k][i] = inc;
      // SQUAL: the chip's count of surface features; lower when it tracks badly.
      const double squal = st.squal_base - (config.squal_uninformative ? 0.0 : 200.0 * loss_mean) +
                           2.0 * normal(squal_rng);
      OfsReading& r = run.ofs.epochs[k].readings[i];
      if (!r.valid) {
        st.acc.setZero();  // no reading: the motion of this interval is lost, remainder too
        r.squal = 0;
        continue;
      }
      r.squal = static_cast<int>(std::lround(std::clamp(squal, 5.0, 255.0)));
      // Quantisation: the reading is the accumulator rounded to nearest (|remainder| <= 0.5),
      // the remainder carried. The 8-bit delta registers saturate at -128/+127: the excess is
      // lost (does not happen at the default rates: ~3 counts per reading at 100 Hz).
      st.acc += inc;
      for (int a = 0; a < 2; ++a) {
        const double q = std::round(st.acc[a]);
        const double reading = std::clamp(q, -128.0, 127.0);
        st.acc[a] -= q;
        if (a == 0)
          r.dx = reading;
        else
          r.dy = reading;
      }
    }
  }
  // The first row covers an unknown interval; consumers ignore it (DESIGN.md): zeros.
  for (OfsReading& r : run.ofs.epochs[0].readings) r.dx = r.dy = 0.0;

  // --- Camera fixes: truth at the fix time from the continuous trajectory, plus noise.
  std::vector<double> fix_times;
  std::uniform_real_distribution<double> off_grid(0.05, 0.95);
  if (config.camera_rate_hz > 0.0 || !phase1) {
    const double period = 1.0 / (config.camera_rate_hz > 0.0 ? config.camera_rate_hz : 0.2);
    // Not on the OFS grid: each fix lands a random fraction of an OFS period after an epoch.
    for (int j = 0;; ++j) {
      const double t = j * period + off_grid(camera_rng) * dt;
      if (t > t_last) break;
      fix_times.push_back(t);
    }
  } else {
    fix_times.push_back(0.0);  // at the start, at rest
    for (double t : step_fix_times) {
      const double tf = t + off_grid(camera_rng) * dt;
      if (tf <= t_last) fix_times.push_back(tf);
    }
  }
  const Rig& rig = run.rig;
  Cov3 cov = Cov3::Zero();
  cov.diagonal() << rig.camera_sigma_x * rig.camera_sigma_x,
      rig.camera_sigma_y * rig.camera_sigma_y, rig.camera_sigma_yaw * rig.camera_sigma_yaw;
  const double td = config.camera_time_offset_s;
  for (double t : fix_times) {
    if (t + td < 0.0 || t + td > t_last) continue;
    const SE2d T_true = motion->At(t + td).T_GB;
    double ex = rig.camera_sigma_x * normal(camera_rng);
    double ey = rig.camera_sigma_y * normal(camera_rng);
    double eyaw = rig.camera_sigma_yaw * normal(camera_rng);
    // Gross outliers (a mis-detected tag, a wrong PnP branch): 5-20 cm, 5-20 deg; the reported
    // covariance does not know.
    const double u_out = uniform(camera_rng);
    const double out_dir = 2.0 * kPi * uniform(camera_rng);
    const double out_len = 0.05 + 0.15 * uniform(camera_rng);
    const double out_yaw = (5.0 + 15.0 * uniform(camera_rng)) * kDeg;
    const double out_sign = uniform(camera_rng) < 0.5 ? -1.0 : 1.0;
    const bool outlier = u_out < config.camera_outlier_fraction;
    if (outlier) {
      ex += out_len * std::cos(out_dir);
      ey += out_len * std::sin(out_dir);
      eyaw += out_sign * out_yaw;
    }
    CameraFix fix;
    fix.t = t;
    fix.T_GB = SE2d(T_true.x() + ex, T_true.y() + ey, T_true.yaw() + eyaw);
    fix.has_cov = true;
    fix.cov = cov;
    run.camera.push_back(fix);
    run.camera_truth.push_back(T_true);
    run.camera_outlier.push_back(outlier);
  }
  return run;
}

Trajectory DeadReckon(const Rig& rig, const OfsLog& ofs, const SE2d& T0) {
  Trajectory traj;
  if (ofs.epochs.empty()) return traj;
  const int n = static_cast<int>(rig.sensors.size());
  if (ofs.num_sensors != n) {
    throw InputError("DeadReckon: the log has " + std::to_string(ofs.num_sensors) +
                     " sensors, the rig " + std::to_string(n));
  }
  // A^+ of the rig reduced to the valid sensors, one per validity mask.
  std::vector<Eigen::MatrixXd> pinv_by_mask(std::size_t(1) << n);
  std::vector<bool> have(pinv_by_mask.size(), false);
  SE2d T = T0;
  traj.points.reserve(ofs.epochs.size());
  TrajectoryPoint p0;
  p0.t = ofs.epochs[0].t;
  p0.T_GB = T0;
  traj.points.push_back(p0);
  for (std::size_t k = 1; k < ofs.epochs.size(); ++k) {
    const OfsEpoch& e = ofs.epochs[k];
    unsigned mask = 0;
    int n_valid = 0;
    for (int i = 0; i < n; ++i) {
      if (e.readings[i].valid) {
        mask |= 1u << i;
        ++n_valid;
      }
    }
    if (n_valid > 0) {
      if (!have[mask]) {
        Rig sub = rig;
        sub.sensors.clear();
        for (int i = 0; i < n; ++i) {
          if (mask & (1u << i)) sub.sensors.push_back(rig.sensors[i]);
        }
        pinv_by_mask[mask] = ThesisAPseudoInverse(sub);
        have[mask] = true;
      }
      Eigen::VectorXd z(2 * n_valid);
      int row = 0;
      for (int i = 0; i < n; ++i) {
        if (!e.readings[i].valid) continue;
        z[row++] = e.readings[i].dx;
        z[row++] = e.readings[i].dy;
      }
      const Eigen::Vector3d xi = pinv_by_mask[mask] * z;
      T = T * SE2d::Exp(xi);
    }
    TrajectoryPoint p;
    p.t = e.t;
    p.T_GB = T;
    traj.points.push_back(p);
  }
  return traj;
}

namespace {
std::size_t NearestIndex(const Trajectory& traj, double t) {
  auto it = std::lower_bound(traj.points.begin(), traj.points.end(), t,
                             [](const TrajectoryPoint& p, double tt) { return p.t < tt; });
  if (it == traj.points.end()) return traj.points.size() - 1;
  std::size_t i = static_cast<std::size_t>(it - traj.points.begin());
  if (i > 0 && t - traj.points[i - 1].t < it->t - t) --i;
  return i;
}
}  // namespace

PoseError ErrorAt(const Trajectory& truth, const Trajectory& est, double t) {
  if (truth.points.empty() || est.points.empty()) throw InputError("ErrorAt: empty trajectory");
  const SE2d& a = truth.points[NearestIndex(truth, t)].T_GB;
  const SE2d& b = est.points[NearestIndex(est, t)].T_GB;
  PoseError err;
  err.position_m = (a.translation() - b.translation()).norm();
  err.yaw_rad = std::abs(WrapAngle(a.yaw() - b.yaw()));
  return err;
}

}  // namespace ofsfuse::sim
