// graph::BatchSmoother on degenerate inputs: no camera fix, a single fix, and all sensors but one
// lost for a span. Behaviour: no InputError, a warning when no fix or one fix anchors the
// frame; the solve is usable. Without fixes nothing anchors G and the pose covariance is the
// first-pose prior's; with bias_model none the track is dead reckoning. With the default scale
// bias, zero or one fix leaves the scale nodes unobservable: the earlier strong motion factor
// (1 m/s/sqrt(s)) drove them to s ~ +0.6 and shrank the track; with the held-out-chosen one
// (10, docs/model_study.md) the scale stays at its prior and the track is dead reckoning. One
// sensor left plus the constant-twist motion factor carries a 3 s gap between fixes.
#include "graph/batch_smoother.h"

#include <cmath>
#include <cstdio>
#include <string>

#include <gtest/gtest.h>

#include "sim/simulator.h"

namespace ofsfuse::graph {
namespace {

constexpr double kDuration = 20.0;  // s of phase2 (100 Hz OFS, fixes at 0, 5, 10, 15, 20 s)

sim::SimRun Simulate20s(std::vector<sim::Dropout> dropouts = {}) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.seed = 3;
  c.duration_s = kDuration;
  c.dropouts = std::move(dropouts);
  return sim::Simulate(c);
}

BatchSmootherOptions Options() {
  BatchSmootherOptions o;
  o.covariance = true;
  return o;
}

// Relative pose error of est against truth between epochs 0 and k: (T0^-1 Tk) compared.
sim::PoseError RelativeError(const Trajectory& truth, const Trajectory& est, size_t k) {
  const SE2d rt = truth.points[0].T_GB.Inverse() * truth.points[k].T_GB;
  const SE2d re = est.points[0].T_GB.Inverse() * est.points[k].T_GB;
  return {(rt.translation() - re.translation()).norm(), std::abs(WrapAngle(rt.yaw() - re.yaw()))};
}

double RmsePos(const Trajectory& truth, const Trajectory& est) {
  double s = 0.0;
  for (size_t k = 0; k < truth.points.size(); ++k) {
    s += (truth.points[k].T_GB.translation() - est.points[k].T_GB.translation()).squaredNorm();
  }
  return std::sqrt(s / truth.points.size());
}

// No fix: no InputError, the solve is usable, nothing anchors G, and the pose covariance says
// so: every pose's sd is at least the first-pose prior's (1 m, pi rad; the OFS add only relative
// information). Measured: 1.00-1.26 m, pi rad.
TEST(BatchSmootherDegenerateTest, NoFixesSolvesWithThePriorsUncertainty) {
  const sim::SimRun run = Simulate20s();
  const BatchSmootherOptions o = Options();
  const BatchSmootherResult r = BatchSmoother(o).Solve(run.rig, run.ofs, {});
  ASSERT_TRUE(r.solver.usable) << r.solver.termination;
  EXPECT_EQ(r.fixes_used, 0);
  ASSERT_EQ(r.trajectory.points.size(), run.truth.points.size());
  ASSERT_TRUE(r.covariance_ok);
  for (size_t k : {size_t{0}, r.trajectory.points.size() / 2, r.trajectory.points.size() - 1}) {
    const Cov3& P = r.trajectory.points[k].cov;
    std::printf("no fixes: epoch %zu sd x %.3f m, y %.3f m, yaw %.3f rad\n", k, std::sqrt(P(0, 0)),
                std::sqrt(P(1, 1)), std::sqrt(P(2, 2)));
    // >= the prior's sd (0.98: the Schur inverse's rounding, nothing more).
    EXPECT_GT(std::sqrt(P(0, 0)), 0.98 * o.prior_sigma_xy) << k;
    EXPECT_GT(std::sqrt(P(1, 1)), 0.98 * o.prior_sigma_xy) << k;
    EXPECT_GT(std::sqrt(P(2, 2)), 0.98 * o.prior_sigma_yaw) << k;
  }
}

// With no fix the result must say that nothing anchors the frame (graph/batch_diagnostics.cc),
// or `ofsfuse smooth` writes a trajectory in an arbitrary frame without a hint. The old test
// asserted warnings.empty(), i.e. the bug.
TEST(BatchSmootherDegenerateTest, NoFixesWarnsThatNothingAnchorsTheFrame) {
  const sim::SimRun run = Simulate20s();
  const BatchSmootherResult r = BatchSmoother(Options()).Solve(run.rig, run.ofs, {});
  ASSERT_TRUE(r.solver.usable) << r.solver.termination;
  bool warned = false;
  for (const std::string& w : r.warnings) warned |= w.find("fix") != std::string::npos;
  EXPECT_TRUE(warned) << "no warning names the missing camera fixes";
}

// Without bias states the no-fix solution is the dead-reckoned track: relative to the start it
// matches sim::DeadReckon (same A^+ twists; only the count noise and the weak motion factor
// differ) to well under its own 20 s drift.
TEST(BatchSmootherDegenerateTest, NoFixesNoBiasIsDeadReckoning) {
  const sim::SimRun run = Simulate20s();
  BatchSmootherOptions o = Options();
  o.bias_model = BiasModel::kNone;
  const BatchSmootherResult r = BatchSmoother(o).Solve(run.rig, run.ofs, {});
  ASSERT_TRUE(r.solver.usable);
  const Trajectory dr = sim::DeadReckon(run.rig, run.ofs, SE2d());
  const size_t last = run.truth.points.size() - 1;
  const sim::PoseError e = RelativeError(run.truth, r.trajectory, last);
  const sim::PoseError e_dr = RelativeError(run.truth, dr, last);
  std::printf("no fixes, no bias: end error %.1f mm %.2f deg (DeadReckon %.1f mm %.2f deg)\n",
              1e3 * e.position_m, e.yaw_rad * 180 / kPi, 1e3 * e_dr.position_m,
              e_dr.yaw_rad * 180 / kPi);
  const sim::PoseError d = RelativeError(dr, r.trajectory, last);
  EXPECT_LT(d.position_m, 0.2 * e_dr.position_m + 1e-3);
  EXPECT_LT(d.yaw_rad, 0.2 * e_dr.yaw_rad + 1e-3);
}

// With the issue-13 defaults the scale nodes were driven to s ~ +0.6 here (3 sigma of the 0.2
// prior; the strong motion factor preferred less motion), shrinking the track by ~1/1.6: seed 3,
// 20 s: relative end error 89 mm / 5.4 deg against DeadReckon's 5.1 mm / 3.9 deg. Passes since
// the motion factor is weak where three sensors report (issue 14).
TEST(BatchSmootherDegenerateTest, NoFixesDefaultBiasIsNoWorseThanDeadReckoning) {
  const sim::SimRun run = Simulate20s();
  const BatchSmootherResult r = BatchSmoother(Options()).Solve(run.rig, run.ofs, {});
  const Trajectory dr = sim::DeadReckon(run.rig, run.ofs, SE2d());
  const size_t last = run.truth.points.size() - 1;
  const sim::PoseError e = RelativeError(run.truth, r.trajectory, last);
  const sim::PoseError e_dr = RelativeError(run.truth, dr, last);
  EXPECT_LT(e.position_m, 2 * e_dr.position_m + 0.01);
}

TEST(BatchSmootherDegenerateTest, SingleFixAnchorsTheFrameThere) {
  const sim::SimRun run = Simulate20s();
  ASSERT_GE(run.camera.size(), 3u);
  const size_t j = run.camera.size() / 2;  // the fix at 10 s
  const CameraFix fix = run.camera[j];
  const BatchSmootherResult r = BatchSmoother(Options()).Solve(run.rig, run.ofs, {fix});
  ASSERT_TRUE(r.solver.usable) << r.solver.termination;
  EXPECT_EQ(r.fixes_used, 1);
  // At the fix the error is the camera's (x 2.5 mm, y 1 mm, yaw 0.35 deg): 4 sigma bounds.
  const sim::PoseError at = sim::ErrorAt(run.truth, r.trajectory, fix.t);
  std::printf("single fix: error at fix %.2f mm, %.3f deg\n", 1e3 * at.position_m,
              at.yaw_rad * 180 / kPi);
  EXPECT_LT(at.position_m, 4 * std::hypot(run.rig.camera_sigma_x, run.rig.camera_sigma_y));
  EXPECT_LT(at.yaw_rad, 4 * run.rig.camera_sigma_yaw);
  // Elsewhere the error is the camera's plus the dead-reckoning drift over <= 10 s.
  const double rmse = RmsePos(run.truth, r.trajectory);
  const sim::PoseError e0 = sim::ErrorAt(run.truth, r.trajectory, 0.0);
  const sim::PoseError e1 = sim::ErrorAt(run.truth, r.trajectory, kDuration);
  std::printf("single fix: RMSE %.2f mm; error at 0 s %.1f mm %.2f deg, at 20 s %.1f mm %.2f deg\n",
              1e3 * rmse, 1e3 * e0.position_m, e0.yaw_rad * 180 / kPi, 1e3 * e1.position_m,
              e1.yaw_rad * 180 / kPi);
  // The covariance at the fix epoch is the fix's (the OFS add no absolute information) to within
  // the OFS' relative information at the neighbouring epochs; it grows away from the fix.
  ASSERT_TRUE(r.covariance_ok);
  size_t k_fix = 0;
  while (k_fix + 1 < r.trajectory.points.size() && r.trajectory.points[k_fix].t < fix.t) ++k_fix;
  const double sd_fix = std::sqrt(r.trajectory.points[k_fix].cov(0, 0));
  const double sd_end = std::sqrt(r.trajectory.points.back().cov(0, 0));
  std::printf("single fix: sd x at fix %.2f mm, at end %.2f mm\n", 1e3 * sd_fix, 1e3 * sd_end);
  EXPECT_GT(sd_fix, 0.7 * run.rig.camera_sigma_x);
  EXPECT_LT(sd_fix, 1.1 * run.rig.camera_sigma_x);
  EXPECT_GT(sd_end, sd_fix);
}

// Same cause as above with the issue-13 defaults: 10 s from the single fix the error was ~0.2 m /
// 3-8 deg while the reported sd was 12 mm (seed 3: RMSE 126 mm). The expectation: no worse than
// dead reckoning from the fix, and a covariance that covers the error; met since issue 14's
// defaults.
TEST(BatchSmootherDegenerateTest, SingleFixAwayFromTheFixIsDeadReckoning) {
  const sim::SimRun run = Simulate20s();
  const CameraFix fix = run.camera[run.camera.size() / 2];
  const BatchSmootherResult r = BatchSmoother(Options()).Solve(run.rig, run.ofs, {fix});
  EXPECT_LT(RmsePos(run.truth, r.trajectory), 0.05);
  const sim::PoseError e1 = sim::ErrorAt(run.truth, r.trajectory, kDuration);
  EXPECT_LT(e1.position_m, 4 * std::sqrt(r.trajectory.points.back().cov(0, 0) +
                                         r.trajectory.points.back().cov(1, 1)));
}

TEST(BatchSmootherDegenerateTest, OneSensorLeftForASpan) {
  // Sensors 0 and 1 give no reading in [6, 9) s: between the fixes at 5 and 10 s only sensor 2
  // reports (2 equations for 3 DoF per epoch; the motion factor closes the rank).
  const sim::SimRun clean = Simulate20s();
  const sim::SimRun run = Simulate20s({{0, 6.0, 9.0}, {1, 6.0, 9.0}});
  const BatchSmoother smoother(Options());
  const BatchSmootherResult rc = smoother.Solve(clean.rig, clean.ofs, clean.camera);
  const BatchSmootherResult r = smoother.Solve(run.rig, run.ofs, run.camera);
  ASSERT_TRUE(r.solver.usable) << r.solver.termination;
  EXPECT_GT(r.readings_empty, 2 * 250);  // 2 sensors x 300 epochs (minus edge effects)
  for (const auto& p : r.trajectory.points) {
    ASSERT_TRUE(std::isfinite(p.T_GB.x()) && std::isfinite(p.T_GB.y()) &&
                std::isfinite(p.T_GB.yaw()));
  }
  const double rmse_clean = RmsePos(clean.truth, rc.trajectory);
  const double rmse = RmsePos(run.truth, r.trajectory);
  std::printf("one sensor left: RMSE %.2f mm (clean %.2f mm)\n", 1e3 * rmse, 1e3 * rmse_clean);
  // Bounded by the fixes at 5 and 10 s: worse than clean but not diverging.
  EXPECT_LT(rmse, 0.03);
  // The covariance sees the gap: the pose sd mid-gap exceeds the clean run's at the same epoch.
  ASSERT_TRUE(r.covariance_ok);
  ASSERT_TRUE(rc.covariance_ok);
  size_t k = 0;
  while (k + 1 < r.trajectory.points.size() && r.trajectory.points[k].t < 7.5) ++k;
  const double sd = std::sqrt(r.trajectory.points[k].cov(0, 0) + r.trajectory.points[k].cov(1, 1));
  const double sd_c =
      std::sqrt(rc.trajectory.points[k].cov(0, 0) + rc.trajectory.points[k].cov(1, 1));
  std::printf("one sensor left: sd at 7.5 s %.2f mm (clean %.2f mm)\n", 1e3 * sd, 1e3 * sd_c);
  EXPECT_GT(sd, sd_c);
}

}  // namespace
}  // namespace ofsfuse::graph
