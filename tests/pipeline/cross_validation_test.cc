#include "pipeline/cross_validation.h"

#include <gtest/gtest.h>

#include <cmath>

#include "graph/batch_smoother.h"
#include "sim/simulator.h"

namespace ofsfuse::pipeline {
namespace {

std::vector<CameraFix> SomeFixes(int n) {
  std::vector<CameraFix> f(n);
  for (int j = 0; j < n; ++j) {
    f[j].t = 1.0 + j;
    f[j].T_GB = SE2d(0.01 * j, -0.02 * j, 0.1 * j);
    f[j].has_cov = true;
    f[j].cov = Eigen::Vector3d(1e-4, 4e-4, 1e-2).asDiagonal();
  }
  return f;
}

// A constant estimate P0 over [0, 100] with covariance C: the error at fix j is P0 - fix_j.
Trajectory Constant(const SE2d& P0, const Cov3& C) {
  Trajectory t;
  t.has_cov = true;
  for (double s : {0.0, 100.0}) t.points.push_back({s, P0, C, Eigen::Vector3d::Zero()});
  return t;
}

TEST(CrossValidate, LeaveOneOutHoldsOutExactlyTheComparedFix) {
  const std::vector<CameraFix> fixes = SomeFixes(5);
  const SE2d P0(0.05, 0.01, 0.2);
  const Cov3 C = Eigen::Vector3d(3e-4, 2e-4, 1e-2).asDiagonal();
  std::vector<std::vector<double>> calls;
  const CrossValidationResult r = CrossValidate(
      Rig(), fixes, 0, [&](const std::vector<CameraFix>& train) {
        std::vector<double> ts;
        for (const CameraFix& f : train) ts.push_back(f.t);
        calls.push_back(ts);
        return Constant(P0, C);
      });
  EXPECT_EQ(r.folds, 5);
  ASSERT_EQ(calls.size(), 5u);
  for (int j = 0; j < 5; ++j) {
    ASSERT_EQ(calls[j].size(), 4u);
    for (double t : calls[j]) EXPECT_NE(t, fixes[j].t);  // fold j leaves fix j out
  }
  ASSERT_EQ(r.aligned.t.size(), 5u);
  double sx = 0.0;
  for (int j = 0; j < 5; ++j) {
    EXPECT_EQ(r.aligned.truth_index[j], j);
    const Eigen::Vector3d e(P0.x() - fixes[j].T_GB.x(), P0.y() - fixes[j].T_GB.y(),
                            WrapAngle(P0.yaw() - fixes[j].T_GB.yaw()));
    EXPECT_NEAR((r.aligned.error[j] - e).norm(), 0.0, 1e-12);
    // Held-out NIS: e^T (C + R_j)^-1 e, both diagonal here.
    const Eigen::Vector3d s = C.diagonal() + fixes[j].cov.diagonal();
    EXPECT_NEAR(r.aligned.nees[j], (e.array().square() / s.array()).sum(), 1e-9);
    sx += e.x() * e.x();
  }
  EXPECT_NEAR(r.metrics.rmse_x_m, std::sqrt(sx / 5), 1e-12);
  EXPECT_DOUBLE_EQ(r.metrics.coverage, 1.0);
}

TEST(CrossValidate, KFoldAssignsFixJToFoldJModK) {
  const std::vector<CameraFix> fixes = SomeFixes(7);
  int calls = 0;
  const CrossValidationResult r =
      CrossValidate(Rig(), fixes, 3, [&](const std::vector<CameraFix>& train) {
        const int fold = calls++;
        int held = 0;
        for (int j = 0; j < 7; ++j) held += j % 3 == fold ? 1 : 0;
        EXPECT_EQ(static_cast<int>(train.size()), 7 - held);
        for (const CameraFix& f : train) {
          EXPECT_NE(static_cast<int>(std::lround(f.t - 1.0)) % 3, fold);
        }
        return Constant(SE2d(), Cov3::Identity());
      });
  EXPECT_EQ(calls, 3);
  EXPECT_EQ(r.aligned.t.size(), 7u);
  for (size_t i = 1; i < r.aligned.t.size(); ++i) EXPECT_GT(r.aligned.t[i], r.aligned.t[i - 1]);
}

TEST(CrossValidate, FailedFoldsLowerCoverage) {
  const std::vector<CameraFix> fixes = SomeFixes(4);
  int calls = 0;
  const CrossValidationResult r = CrossValidate(Rig(), fixes, 0, [&](const std::vector<CameraFix>&) {
    if (calls++ == 0) throw InputError("no fix inside the log");
    return Constant(SE2d(), Cov3::Identity());
  });
  EXPECT_EQ(r.failed_folds, 1);
  EXPECT_DOUBLE_EQ(r.metrics.coverage, 0.75);
  EXPECT_THROW(CrossValidate(Rig(), SomeFixes(1), 0, nullptr), InputError);
}

// With the real smoother: the held-out error at fix j is the smoother run without fix j,
// interpolated at t_j; its RMS is at least the camera noise (the error includes the fix's).
TEST(CrossValidate, SmootherLeaveOneOutOnSimulatedRun) {
  sim::SimConfig c;
  c.scenario = sim::Scenario::kPhase2;
  c.duration_s = 25.0;
  c.camera_rate_hz = 0.5;
  c.seed = 7;
  const sim::SimRun run = sim::Simulate(c);
  const graph::BatchSmoother smoother{graph::BatchSmootherOptions()};
  const FixEstimator est = [&](const std::vector<CameraFix>& f) {
    return smoother.Solve(run.rig, run.ofs, f).trajectory;
  };
  const CrossValidationResult r = CrossValidate(run.rig, run.camera, 4, est);
  const int n = static_cast<int>(run.camera.size());
  ASSERT_EQ(static_cast<int>(r.aligned.t.size()), n);
  // Fix 5 is in fold 1: solve by hand without that fold and compare at t_5.
  std::vector<CameraFix> train;
  for (int j = 0; j < n; ++j) {
    if (j % 4 != 1) train.push_back(run.camera[j]);
  }
  const Trajectory t = est(train);
  const eval::AlignedErrors a =
      eval::Align(FixesAsTrajectory({run.camera[5]}, run.rig), t);
  ASSERT_EQ(a.error.size(), 1u);
  EXPECT_NEAR((r.aligned.error[5] - a.error[0]).norm(), 0.0, 1e-12);
  // Camera noise of the simulator: sigma x 2.5 mm, y 1.0 mm, yaw 0.35 deg (tab. 5.4). With n
  // ~ 13 samples, the RMS of the held-out error is above ~0.6 sigma with high probability, and
  // the smoother between fixes 4 s apart stays within a few mm: below 4 sigma + 10 mm.
  EXPECT_GT(r.metrics.rmse_x_m, 0.6 * 2.5e-3);
  EXPECT_LT(r.metrics.rmse_x_m, 4 * 2.5e-3 + 10e-3);
  EXPECT_GT(r.metrics.rmse_yaw_deg, 0.6 * 0.35);
  EXPECT_LT(r.metrics.rmse_yaw_deg, 4 * 0.35 + 1.0);
}

}  // namespace
}  // namespace ofsfuse::pipeline
