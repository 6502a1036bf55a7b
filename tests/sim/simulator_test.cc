#include "sim/simulator.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/se2.h"
#include "io/files.h"

namespace ofsfuse::sim {
namespace {

constexpr double kDeg = kPi / 180.0;

SimConfig Config(Scenario scenario, std::uint64_t seed, Drift drift) {
  SimConfig c;
  c.scenario = scenario;
  c.seed = seed;
  c.drift = drift;
  return c;
}

// Exact counts of a rigid slide step in S_i, in closed form (independent of the simulator's
// numerical integration): a translation d_B at constant yaw moves the sensor by d_B; a rotation
// by dyaw about B's origin moves it along an arc whose body-frame integral is dyaw J p.
Eigen::Vector2d StepCounts(const OfsSensor& s, const SE2d& delta) {
  const Eigen::Vector2d d_B =
      delta.translation() + delta.yaw() * Eigen::Vector2d(-s.p_B.y(), s.p_B.x());
  Eigen::Vector2d c = Rotation2(-s.mount_angle_rad) * d_B / s.scale_m_per_count;
  c.y() *= s.handedness;
  return c;
}

// Sum of sensor i's counts over the epochs with t in (t0, t1].
Eigen::Vector2d SumCounts(const OfsLog& log, int i, double t0, double t1) {
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  for (std::size_t k = 1; k < log.epochs.size(); ++k) {
    const OfsEpoch& e = log.epochs[k];
    if (e.t > t0 && e.t <= t1 && e.readings[i].valid)
      sum += Eigen::Vector2d(e.readings[i].dx, e.readings[i].dy);
  }
  return sum;
}

// The thesis' step list (tabs. 5.2 and 5.3), written out independently of the simulator.
std::vector<SE2d> ThesisSteps() {
  std::vector<SE2d> steps;
  for (int rep = 0; rep < 3; ++rep) {
    steps.emplace_back(0.0, 0.20, 0.0);
    steps.emplace_back(0.0, -0.20, 0.0);
    steps.emplace_back(0.10, 0.0, 0.0);
  }
  steps.emplace_back(0.0, 0.0, 4.0 * kDeg);
  steps.emplace_back(0.02, 0.0, 0.0);
  steps.emplace_back(0.0, 0.0, -4.0 * kDeg);
  steps.emplace_back(-0.02, 0.0, 0.0);
  return steps;
}

// Windows of each slide step, padded into the pauses (1 s of the 3 s on each side): the motion
// of every sensor axis is monotonic within one.
struct Window {
  double t0, t1;
  SE2d delta;
};
std::vector<Window> StepWindows(const SimRun& run) {
  std::vector<Window> w;
  for (const SlideMotion& m : run.motions) w.push_back({m.t_start - 1.0, m.t_end + 1.0, m.delta});
  return w;
}

TEST(Simulator, ParsersRejectUnknownNames) {
  EXPECT_EQ(ParseScenario("phase1"), Scenario::kPhase1);
  EXPECT_EQ(ParseDrift("scale"), Drift::kScale);
  EXPECT_THROW(ParseScenario("phase3"), InputError);
  EXPECT_THROW(ParseDrift("lost"), InputError);
  SimConfig bad = Config(Scenario::kPhase2, 1, Drift::kNone);
  bad.dropouts.push_back({3, 1.0, 2.0});
  EXPECT_THROW(Simulate(bad), InputError);
}

TEST(Simulator, TrueRigMatchesTheThesis) {
  const Rig rig = TrueRig();
  ASSERT_EQ(rig.sensors.size(), 3u);
  const double r_mm[3] = {259, 261, 257};
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(rig.sensors[i].p_B.norm(), r_mm[i] * 1e-3, 1e-12);
    EXPECT_EQ(rig.sensors[i].handedness, 1);
    EXPECT_NEAR(rig.sensors[i].scale_m_per_count, 5e-4, 0.05 * 5e-4);
  }
  EXPECT_DOUBLE_EQ(rig.camera_sigma_x, 0.0025);
  EXPECT_DOUBLE_EQ(rig.camera_sigma_y, 0.0010);
  EXPECT_NEAR(rig.camera_sigma_yaw, 0.35 * kDeg, 1e-15);
  EXPECT_EQ(TrueRig(2).sensors[2].handedness, -1);
}

TEST(Simulator, PhaseOneTruthReproducesTheStepList) {
  const SimRun run = Simulate(Config(Scenario::kPhase1, 4, Drift::kLostCount));
  const std::vector<SE2d> table = ThesisSteps();
  ASSERT_EQ(run.motions.size(), table.size());
  const std::vector<TrajectoryPoint>& pts = run.truth.points;
  for (std::size_t s = 0; s < table.size(); ++s) {
    const SlideMotion& m = run.motions[s];
    // Truth at the last epoch before the step and the first after it (both in pauses).
    std::size_t a = 0, b = pts.size() - 1;
    for (std::size_t k = 0; k < pts.size(); ++k) {
      if (pts[k].t < m.t_start) a = k;
      if (pts[k].t > m.t_end) {
        b = k;
        break;
      }
    }
    const SE2d delta = pts[a].T_GB.Between(pts[b].T_GB);
    EXPECT_NEAR(delta.x(), table[s].x(), 1e-9) << "step " << s;
    EXPECT_NEAR(delta.y(), table[s].y(), 1e-9) << "step " << s;
    EXPECT_NEAR(WrapAngle(delta.yaw() - table[s].yaw()), 0.0, 1e-9) << "step " << s;
    // Slides at a few cm/s: peak speed 1.875 * distance / duration.
    double v_max = 0.0;
    for (const TrajectoryPoint& p : pts) v_max = std::max(v_max, p.vel_B.head<2>().norm());
    EXPECT_LT(v_max, 0.05);
  }
  // OFS at 10 Hz; a fix at the start and one in the pause after each step.
  EXPECT_NEAR(run.ofs.epochs[1].t - run.ofs.epochs[0].t, 0.1, 1e-12);
  EXPECT_EQ(run.camera.size(), table.size() + 1);
  for (std::size_t j = 1; j < run.camera.size(); ++j) {
    EXPECT_GT(run.camera[j].t, run.motions[j - 1].t_end);
    if (j < run.motions.size()) {
      EXPECT_LT(run.camera[j].t, run.motions[j].t_start);
    }
  }
}

TEST(Simulator, QuantisationOnlyWithoutDrift) {
  // Readings are the accumulator rounded to nearest with the remainder carried: the sum over a
  // window differs from the exact displacement / scale by the difference of two remainders
  // (|r| <= 0.5), and from the start of the run by one remainder.
  const SimRun run = Simulate(Config(Scenario::kPhase1, 2, Drift::kNone));
  for (int i = 0; i < 3; ++i) {
    const OfsSensor& s = run.rig.sensors[i];
    Eigen::Vector2d total_exact = Eigen::Vector2d::Zero();
    for (const Window& w : StepWindows(run)) {
      const Eigen::Vector2d exact = StepCounts(s, w.delta);
      total_exact += exact;
      const Eigen::Vector2d sum = SumCounts(run.ofs, i, w.t0, w.t1);
      EXPECT_LE((sum - exact).cwiseAbs().maxCoeff(), 1.0 + 1e-6) << "sensor " << i;
    }
    const Eigen::Vector2d total = SumCounts(run.ofs, i, -1.0, 1e9);
    EXPECT_LE((total - total_exact).cwiseAbs().maxCoeff(), 0.5 + 1e-6) << "sensor " << i;
  }
  // The first row's counts are zero (consumers ignore them).
  for (const OfsReading& r : run.ofs.epochs[0].readings) {
    EXPECT_EQ(r.dx, 0.0);
    EXPECT_EQ(r.dy, 0.0);
  }
}

TEST(Simulator, LostCountsAreOneSided) {
  double rel_loss_sum = 0.0;
  int n = 0;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const SimRun lost = Simulate(Config(Scenario::kPhase1, seed, Drift::kLostCount));
    const SimRun none = Simulate(Config(Scenario::kPhase1, seed, Drift::kNone));
    for (int i = 0; i < 3; ++i) {
      for (const Window& w : StepWindows(lost)) {
        const Eigen::Vector2d exact = StepCounts(lost.rig.sensors[i], w.delta);
        const Eigen::Vector2d l = SumCounts(lost.ofs, i, w.t0, w.t1);
        const Eigen::Vector2d z = SumCounts(none.ofs, i, w.t0, w.t1);
        for (int a = 0; a < 2; ++a) {
          // Never more than the motion: |lost| <= |exact| + (two remainders) <= |none| + 2.
          EXPECT_LE(std::abs(l[a]), std::abs(exact[a]) + 1.0 + 1e-6);
          EXPECT_LE(std::abs(l[a]), std::abs(z[a]) + 2.0);
          if (std::abs(exact[a]) > 20.0) {
            EXPECT_GT(l[a] * exact[a], 0.0);  // same sign: a loss, never a reversal
            rel_loss_sum += (std::abs(z[a]) - std::abs(l[a])) / std::abs(exact[a]);
            ++n;
          }
        }
      }
    }
  }
  // On average the slides lose a fraction of a percent to a few percent (a few mm per 20 cm).
  const double mean_loss = rel_loss_sum / n;
  std::printf("phase1 mean relative loss per step axis: %.4f over %d\n", mean_loss, n);
  EXPECT_GT(mean_loss, 0.002);
  EXPECT_LT(mean_loss, 0.05);
}

TEST(Simulator, DeadReckoningDriftGrowsLikeTheThesis) {
  double pos30 = 0, pos120 = 0, yaw30 = 0, yaw120 = 0;
  const int n_seeds = 5;
  for (int seed = 1; seed <= n_seeds; ++seed) {
    const SimRun run = Simulate(Config(Scenario::kPhase2, seed, Drift::kLostCount));
    const Trajectory dr = DeadReckon(run.rig, run.ofs, run.truth.points.front().T_GB);
    ASSERT_EQ(dr.points.size(), run.truth.points.size());
    const PoseError e30 = ErrorAt(run.truth, dr, 30.0), e120 = ErrorAt(run.truth, dr, 120.0);
    std::printf("seed %d: DR error at 30 s %.1f mm %.2f deg, at 120 s %.1f mm %.2f deg\n", seed,
                e30.position_m * 1e3, e30.yaw_rad / kDeg, e120.position_m * 1e3,
                e120.yaw_rad / kDeg);
    pos30 += e30.position_m / n_seeds;
    pos120 += e120.position_m / n_seeds;
    yaw30 += e30.yaw_rad / n_seeds;
    yaw120 += e120.yaw_rad / n_seeds;
    EXPECT_LT(e120.position_m, 0.25);
    EXPECT_LT(e120.yaw_rad, 30.0 * kDeg);
  }
  EXPECT_GT(pos120, pos30);
  EXPECT_GT(yaw120, yaw30);
  // The thesis (sec. 5.5.3): up to 10 cm and 20 deg after a phase-2 run.
  EXPECT_GT(pos120, 0.02);
  EXPECT_LT(pos120, 0.15);
  EXPECT_GT(yaw120, 2.0 * kDeg);
  EXPECT_LT(yaw120, 20.0 * kDeg);
}

TEST(Simulator, NoDriftDeadReckoningFollowsTheTruth) {
  // Without drift only quantisation and the constant-twist approximation remain; a wrong count
  // integration (frame, sign, scale, handedness) would show as cm and degrees here.
  for (int lh : {-1, 1}) {
    SimConfig c = Config(Scenario::kPhase2, 7, Drift::kNone);
    c.left_handed_sensor = lh;
    const SimRun run = Simulate(c);
    EXPECT_EQ(run.rig.sensors[1].handedness, lh == 1 ? -1 : 1);
    const Trajectory dr = DeadReckon(run.rig, run.ofs, run.truth.points.front().T_GB);
    const PoseError e = ErrorAt(run.truth, dr, 120.0);
    EXPECT_LT(e.position_m, 0.002);
    EXPECT_LT(e.yaw_rad, 0.2 * kDeg);
  }
}

TEST(Simulator, PhaseTwoMotionIsManualLike) {
  const SimRun run = Simulate(Config(Scenario::kPhase2, 3, Drift::kNone));
  ASSERT_EQ(run.ofs.epochs.size(), 12001u);  // 120 s at 100 Hz
  double v_max = 0, w_max = 0, x_max = 0, y_max = 0;
  for (const TrajectoryPoint& p : run.truth.points) {
    v_max = std::max(v_max, p.vel_B.head<2>().norm());
    w_max = std::max(w_max, std::abs(p.vel_B.z()));
    x_max = std::max(x_max, std::abs(p.T_GB.x()));
    y_max = std::max(y_max, std::abs(p.T_GB.y()));
  }
  EXPECT_TRUE(run.truth.has_vel);
  EXPECT_GT(v_max, 0.08);
  EXPECT_LT(v_max, 0.2);
  EXPECT_GT(w_max, 10.0 * kDeg);
  EXPECT_LT(w_max, 30.0 * kDeg);
  EXPECT_LT(x_max, 0.7);
  EXPECT_LT(y_max, 0.4);
  // Truth velocity agrees with the finite difference of the truth poses (central, 100 Hz).
  for (std::size_t k = 1000; k + 1 < run.truth.points.size(); k += 997) {
    const auto& p = run.truth.points;
    const Eigen::Vector3d xi = p[k - 1].T_GB.Between(p[k + 1].T_GB).Log() / 0.02;
    EXPECT_NEAR((xi - p[k].vel_B).norm(), 0.0, 1e-4);
  }
}

TEST(Simulator, CameraErrorsMatchTheConfiguredSigmas) {
  SimConfig c = Config(Scenario::kPhase2, 11, Drift::kNone);
  c.duration_s = 400.0;
  c.ofs_rate_hz = 20.0;
  c.camera_rate_hz = 5.0;
  const SimRun run = Simulate(c);
  const int n = static_cast<int>(run.camera.size());
  ASSERT_GE(n, 1990);
  ASSERT_EQ(run.camera_truth.size(), run.camera.size());
  const double sigma[3] = {run.rig.camera_sigma_x, run.rig.camera_sigma_y,
                           run.rig.camera_sigma_yaw};
  Eigen::Vector3d sum = Eigen::Vector3d::Zero(), sum2 = Eigen::Vector3d::Zero();
  for (int j = 0; j < n; ++j) {
    const CameraFix& f = run.camera[j];
    const SE2d& T = run.camera_truth[j];
    ASSERT_TRUE(f.has_cov);
    for (int a = 0; a < 3; ++a) EXPECT_DOUBLE_EQ(f.cov(a, a), sigma[a] * sigma[a]);
    EXPECT_EQ(f.cov(0, 1), 0.0);
    const Eigen::Vector3d e(f.T_GB.x() - T.x(), f.T_GB.y() - T.y(),
                            WrapAngle(f.T_GB.yaw() - T.yaw()));
    sum += e;
    sum2 += e.cwiseProduct(e);
  }
  // 99.9% bands: mean within 3.29 sigma / sqrt(n); (n-1) s^2 / sigma^2 ~ chi2(n-1), whose
  // quantiles follow Wilson-Hilferty: k (1 - 2/(9k) +- z sqrt(2/(9k)))^3.
  const double z = 3.29, k = n - 1;
  const double lo = k * std::pow(1.0 - 2.0 / (9 * k) - z * std::sqrt(2.0 / (9 * k)), 3);
  const double hi = k * std::pow(1.0 - 2.0 / (9 * k) + z * std::sqrt(2.0 / (9 * k)), 3);
  for (int a = 0; a < 3; ++a) {
    const double mean = sum[a] / n;
    const double var = (sum2[a] - n * mean * mean) / (n - 1);
    EXPECT_LT(std::abs(mean), z * sigma[a] / std::sqrt(double(n))) << "axis " << a;
    const double stat = k * var / (sigma[a] * sigma[a]);
    EXPECT_GT(stat, lo) << "axis " << a;
    EXPECT_LT(stat, hi) << "axis " << a;
  }
}

TEST(Simulator, CameraTruthIsTheContinuousTrajectoryBetweenEpochs) {
  const SimRun run = Simulate(Config(Scenario::kPhase2, 5, Drift::kLostCount));
  const auto& pts = run.truth.points;
  const double dt = pts[1].t - pts[0].t;
  int off_grid = 0;
  for (std::size_t j = 0; j < run.camera.size(); ++j) {
    const double t = run.camera[j].t;
    ASSERT_GE(t, pts.front().t);
    ASSERT_LE(t, pts.back().t);
    const std::size_t k = static_cast<std::size_t>(std::floor(t / dt));
    const double s = (t - pts[k].t) / dt;
    if (s > 1e-6 && s < 1.0 - 1e-6) ++off_grid;
    // Constant-twist interpolation of the 100 Hz truth is within ~a*dt^2/8 of the real pose.
    const SE2d T_interp = Interpolate(pts[k].T_GB, pts[std::min(k + 1, pts.size() - 1)].T_GB, s);
    const SE2d& T = run.camera_truth[j];
    EXPECT_LT((T_interp.translation() - T.translation()).norm(), 1e-5);
    EXPECT_LT(std::abs(WrapAngle(T_interp.yaw() - T.yaw())), 1e-5);
  }
  EXPECT_EQ(run.camera.size(), 24u);  // 0.2 Hz over 120 s
  EXPECT_EQ(off_grid, static_cast<int>(run.camera.size()));
}

TEST(Simulator, OutliersAreGrossAndCounted) {
  SimConfig c = Config(Scenario::kPhase2, 9, Drift::kNone);
  c.duration_s = 200.0;
  c.ofs_rate_hz = 10.0;
  c.camera_rate_hz = 10.0;
  c.camera_outlier_fraction = 0.2;
  const SimRun run = Simulate(c);
  int n_out = 0;
  for (std::size_t j = 0; j < run.camera.size(); ++j) {
    const double e_pos =
        (run.camera[j].T_GB.translation() - run.camera_truth[j].translation()).norm();
    const double e_yaw = std::abs(WrapAngle(run.camera[j].T_GB.yaw() - run.camera_truth[j].yaw()));
    if (run.camera_outlier[j]) {
      ++n_out;
      EXPECT_GT(e_pos, 0.05 - 4 * 0.0027);
      EXPECT_GT(e_yaw, 5.0 * kDeg - 4 * run.rig.camera_sigma_yaw);
    } else {
      EXPECT_LT(e_pos, 5 * 0.0027);
    }
  }
  const double n = run.camera.size(), p = 0.2;
  EXPECT_NEAR(n_out, n * p, 4 * std::sqrt(n * p * (1 - p)));
}

TEST(Simulator, DropoutsGiveEmptyReadingsAndNothingElseChanges) {
  SimConfig c = Config(Scenario::kPhase2, 6, Drift::kNone);
  const SimRun ref = Simulate(c);
  c.dropouts.push_back({1, 20.0, 25.0});
  const SimRun run = Simulate(c);
  int n_invalid = 0;
  for (std::size_t k = 0; k < run.ofs.epochs.size(); ++k) {
    const OfsEpoch& e = run.ofs.epochs[k];
    const bool in = e.t >= 20.0 && e.t < 25.0;
    EXPECT_EQ(e.readings[1].valid, !in);
    n_invalid += e.readings[1].valid ? 0 : 1;
    for (int i : {0, 2}) {
      EXPECT_TRUE(e.readings[i].valid);
      EXPECT_EQ(e.readings[i].dx, ref.ofs.epochs[k].readings[i].dx);
      EXPECT_EQ(e.readings[i].dy, ref.ofs.epochs[k].readings[i].dy);
    }
  }
  EXPECT_EQ(n_invalid, 500);
  // Two sensors still give the twist: dead reckoning across the dropout stays on the truth.
  const Trajectory dr = DeadReckon(run.rig, run.ofs, run.truth.points.front().T_GB);
  EXPECT_LT(ErrorAt(run.truth, dr, 120.0).position_m, 0.003);
}

TEST(Simulator, SqualDropsWhenLosingCounts) {
  const SimRun run = Simulate(Config(Scenario::kPhase2, 2, Drift::kLostCount));
  double still = 0, fast = 0;
  int n_still = 0, n_fast = 0;
  for (std::size_t k = 1; k < run.ofs.epochs.size(); ++k) {
    const Eigen::Vector3d& v = run.truth.points[k].vel_B;
    const double speed = v.head<2>().norm() + 0.26 * std::abs(v.z());
    for (const OfsReading& r : run.ofs.epochs[k].readings) {
      ASSERT_GE(r.squal, 0);
      ASSERT_LE(r.squal, 255);
      if (speed < 0.01) {
        still += r.squal;
        ++n_still;
      } else if (speed > 0.15) {
        fast += r.squal;
        ++n_fast;
      }
    }
  }
  ASSERT_GT(n_still, 50);
  ASSERT_GT(n_fast, 50);
  EXPECT_GT(still / n_still, 40.0);
  EXPECT_LT(fast / n_fast, still / n_still - 3.0);
}

TEST(Simulator, DeterministicPerSeed) {
  for (Drift d : {Drift::kLostCount, Drift::kScale, Drift::kAdditive}) {
    SimConfig c = Config(Scenario::kPhase2, 42, d);
    c.duration_s = 40.0;
    const SimRun a = Simulate(c);
    const SimRun b = Simulate(c);
    c.seed = 43;
    const SimRun other = Simulate(c);
    ASSERT_EQ(a.ofs.epochs.size(), b.ofs.epochs.size());
    int n_diff_same = 0, n_diff_other = 0;
    for (std::size_t k = 0; k < a.ofs.epochs.size(); ++k) {
      for (int i = 0; i < 3; ++i) {
        const OfsReading &ra = a.ofs.epochs[k].readings[i], &rb = b.ofs.epochs[k].readings[i],
                         &ro = other.ofs.epochs[k].readings[i];
        n_diff_same += (ra.dx != rb.dx || ra.dy != rb.dy || ra.squal != rb.squal);
        n_diff_other += (ra.dx != ro.dx || ra.dy != ro.dy);
      }
    }
    EXPECT_EQ(n_diff_same, 0);
    EXPECT_GT(n_diff_other, 1000);
    ASSERT_EQ(a.camera.size(), b.camera.size());
    for (std::size_t j = 0; j < a.camera.size(); ++j) {
      EXPECT_EQ(a.camera[j].t, b.camera[j].t);
      EXPECT_EQ(a.camera[j].T_GB.x(), b.camera[j].T_GB.x());
    }
    EXPECT_NE(a.camera[1].T_GB.x(), other.camera[1].T_GB.x());
  }
}

TEST(Simulator, ScaleAndAdditiveDrift) {
  // Additive bias: counts while the robot stands still (phase1's pauses); scale: none there.
  const SimRun add = Simulate(Config(Scenario::kPhase1, 3, Drift::kAdditive));
  const SimRun scl = Simulate(Config(Scenario::kPhase1, 3, Drift::kScale));
  double add_still = 0, scl_still = 0;
  for (std::size_t k = 1; k < add.ofs.epochs.size(); ++k) {
    if (add.truth.points[k].vel_B.norm() != 0.0 || add.truth.points[k - 1].vel_B.norm() != 0.0)
      continue;
    for (int i = 0; i < 3; ++i) {
      add_still +=
          std::abs(add.ofs.epochs[k].readings[i].dx) + std::abs(add.ofs.epochs[k].readings[i].dy);
      scl_still +=
          std::abs(scl.ofs.epochs[k].readings[i].dx) + std::abs(scl.ofs.epochs[k].readings[i].dy);
    }
  }
  EXPECT_GT(add_still, 10.0);
  EXPECT_EQ(scl_still, 0.0);
}

TEST(SimulateCli, WritesARunThatTheCheckerAccepts) {
  namespace fs = std::filesystem;
  const std::string bin = OFSFUSE_BINARY;
  const std::string checker = std::string(OFSFUSE_SOURCE_DIR) + "/../shared/tools/check_run.py";
  if (!fs::exists(bin)) GTEST_SKIP() << "no CLI at " << bin;
  for (const char* scenario : {"phase1", "phase2"}) {
    const fs::path dir = fs::temp_directory_path() / (std::string("ofsfuse_sim_cli_") + scenario +
                                                      "_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    const std::string cmd = bin + " simulate --scenario " + scenario + " --seed 5 --duration 30" +
                            " --camera-outliers 0.1 --dropout 2:5:6 --out " + dir.string() +
                            " 2>/dev/null";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    for (const char* f : {"rig.yaml", "ofs.csv", "camera.csv", "truth.csv", "truth.csv.json"}) {
      EXPECT_TRUE(fs::exists(dir / f)) << f;
    }
    if (fs::exists(checker) && fs::exists("/usr/bin/python3")) {
      const std::string check = "/usr/bin/python3 " + checker + " " + dir.string() + " >/dev/null";
      EXPECT_EQ(std::system(check.c_str()), 0) << check;
    }
    // What the files hold is what the library simulated.
    SimConfig c = Config(std::string(scenario) == "phase1" ? Scenario::kPhase1 : Scenario::kPhase2,
                         5, Drift::kLostCount);
    c.duration_s = 30.0;
    c.camera_outlier_fraction = 0.1;
    c.dropouts.push_back({2, 5.0, 6.0});
    const SimRun run = Simulate(c);
    const OfsLog ofs = io::ReadOfsCsv((dir / "ofs.csv").string(), 3);
    ASSERT_EQ(ofs.epochs.size(), run.ofs.epochs.size());
    for (std::size_t k = 0; k < ofs.epochs.size(); ++k) {
      for (int i = 0; i < 3; ++i) {
        ASSERT_EQ(ofs.epochs[k].readings[i].valid, run.ofs.epochs[k].readings[i].valid);
        ASSERT_EQ(ofs.epochs[k].readings[i].dx, run.ofs.epochs[k].readings[i].dx);
        ASSERT_EQ(ofs.epochs[k].readings[i].dy, run.ofs.epochs[k].readings[i].dy);
      }
    }
    const std::vector<CameraFix> cam = io::ReadCameraCsv((dir / "camera.csv").string());
    ASSERT_EQ(cam.size(), run.camera.size());
    EXPECT_NEAR(cam.back().T_GB.x(), run.camera.back().T_GB.x(), 1e-12);
    fs::remove_all(dir);
  }
  // Bad input exits with 2.
  const std::string bad = bin + " simulate --scenario phase7 --out /tmp/x 2>/dev/null";
  const int rc = std::system(bad.c_str());
  EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 2);
}

}  // namespace
}  // namespace ofsfuse::sim
