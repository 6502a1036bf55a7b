// Multi-robot smoother (graph/multi_robot_smoother.h) on formation runs (sim/formation.h):
// without shared frames it is each robot's batch smoother; with them the relative pose beats
// the difference of independent smoothers, the frame corrections follow their truth, and the
// relative covariance is consistent.
#include "graph/multi_robot_smoother.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>

#include "core/error.h"
#include "graph/batch_smoother.h"
#include "sim/formation.h"

namespace ofsfuse::graph {
namespace {

struct Case {
  sim::FormationRun run;
  std::vector<RobotInput> robots;
  std::vector<FrameCovariance> frames;
};

// frame_scale, own_scale: the per-frame shared error (1: 1.5 mm / 0.1 deg) and the fixes' own
// error (1: tab. 5.4) of sim::FormationConfig, scaled.
Case MakeCase(int n, double duration, std::uint64_t seed, double frame_scale = 1.0,
              double own_scale = 1.0) {
  sim::FormationConfig c;
  c.frame_sigma_xy_m *= frame_scale;
  c.frame_sigma_yaw_rad *= frame_scale;
  c.own_sigma_scale = own_scale;
  c.base.seed = seed;
  c.base.duration_s = duration;
  c.base.camera_rate_hz = 1.0;
  c.robots = n;
  Case k;
  k.run = sim::SimulateFormation(c);
  for (int r = 0; r < n; ++r) {
    k.robots.push_back({k.run.names[r], k.run.robots[r].rig, k.run.robots[r].ofs,
                        k.run.robots[r].camera});
  }
  for (const sim::SharedFrame& f : k.run.frames) k.frames.push_back({f.t, f.cov});
  return k;
}

double RelErrXy(const SE2d& est, const SE2d& truth) {
  return (est.translation() - truth.translation()).norm();
}

TEST(MultiRobotSmoother, WithoutFramesItIsEachRobotsBatchSmoother) {
  const Case k = MakeCase(2, 20.0, 2);
  BatchSmootherOptions o;
  o.function_tolerance = 1e-14;  // both solves to their minimum, not to LM's stopping point
  o.max_iterations = 100;
  const MultiRobotResult joint = SolveMultiRobot(k.robots, {}, o);
  EXPECT_EQ(joint.fixes_shared, 0);
  EXPECT_EQ(joint.fixes_independent, 2 * static_cast<int>(k.run.frames.size()));
  for (int r = 0; r < 2; ++r) {
    const BatchSmootherResult alone =
        BatchSmoother(o).Solve(k.robots[r].rig, k.robots[r].log, k.robots[r].fixes);
    double worst = 0.0;
    for (size_t e = 0; e < alone.trajectory.points.size(); ++e) {
      worst = std::max(worst, RelErrXy(joint.trajectories[r].points[e].T_GB,
                                       alone.trajectory.points[e].T_GB));
    }
    // Same graphs, same minimum: at the default tolerance the two stopping points differed by
    // 7e-6 m; solved to 1e-14 they agree to 5.2e-9 m; bound 1e-8 m.
    EXPECT_LT(worst, 1e-8) << "robot " << r << " worst " << worst;
  }
}

// Where the per-frame shared error dominates the fixes' own (shared 3 mm / 0.2 deg, own 0.3 of
// tab. 5.4) the joint relative pose beats the difference of the independent smoothers. (With
// the defaults, shared 1.5 mm / 0.1 deg against own 2.5 / 1.0 mm / 0.35 deg, the two are equal
// within a few percent: docs/multi_robot.md.)
TEST(MultiRobotSmoother, JointRelativeBeatsIndependentAndCorrectionsFollowTruth) {
  const Case k = MakeCase(3, 60.0, 4, 2.0, 0.3);
  BatchSmootherOptions o;
  o.covariance = true;
  const MultiRobotResult joint = SolveMultiRobot(k.robots, k.frames, o);
  ASSERT_TRUE(joint.solver.usable);
  ASSERT_TRUE(joint.relative_has_cov);
  EXPECT_EQ(joint.fixes_shared, 3 * static_cast<int>(k.run.frames.size()));
  std::vector<BatchSmootherResult> alone;
  BatchSmootherOptions oa;
  for (int r = 0; r < 3; ++r) {
    alone.push_back(BatchSmoother(oa).Solve(k.robots[r].rig, k.robots[r].log, k.robots[r].fixes));
  }
  double sj = 0.0, si = 0.0, nees = 0.0;
  int n = 0;
  for (const RelativePose& rel : joint.relative) {
    const int e = static_cast<int>(std::lround(rel.t * 100.0));
    const SE2d truth = k.run.robots[rel.from].truth.points[e].T_GB.Between(
        k.run.robots[rel.to].truth.points[e].T_GB);
    const SE2d ind = alone[rel.from].trajectory.points[e].T_GB.Between(
        alone[rel.to].trajectory.points[e].T_GB);
    sj += std::pow(RelErrXy(rel.T, truth), 2);
    si += std::pow(RelErrXy(ind, truth), 2);
    const Eigen::Vector3d err(rel.T.x() - truth.x(), rel.T.y() - truth.y(),
                              WrapAngle(rel.T.yaw() - truth.yaw()));
    nees += err.dot(rel.cov.ldlt().solve(err));
    ++n;
  }
  const double rmse_joint = std::sqrt(sj / n), rmse_ind = std::sqrt(si / n);
  // Measured on this seed: joint 1.41 mm, independent 1.59 mm (ratio 0.88). The bound is the
  // ordering with a margin: the joint solve without its frame states is the independent one
  // (the test above), ratio 1.
  EXPECT_LT(rmse_joint, 0.95 * rmse_ind) << rmse_joint << " vs " << rmse_ind;
  // One run's NEES is correlated in time (DESIGN.md): only a gross check here (measured 0.98;
  // a covariance 4x too small or large fails), the band over seeds is in bench_multi_robot.
  EXPECT_GT(nees / n, 3.0 / 4) << nees / n;
  EXPECT_LT(nees / n, 3.0 * 4) << nees / n;
  // The frame corrections: the estimate explains part of the drawn per-frame error.
  double s_err = 0.0, s_true = 0.0;
  ASSERT_EQ(joint.corrections.points.size(), k.run.frames.size());
  for (size_t j = 0; j < k.run.frames.size(); ++j) {
    const SE2d& d = joint.corrections.points[j].T_GB;
    const Eigen::Vector3d& t = k.run.frames[j].delta;
    s_err += std::pow(d.yaw() - t(2), 2);
    s_true += t(2) * t(2);
  }
  // Measured: the yaw correction's error is 0.52 of the drawn corrections' RMS (0 for a perfect
  // estimate, 1 for none); bound 0.8.
  EXPECT_LT(std::sqrt(s_err / s_true), 0.8);
}

TEST(MultiRobotSmoother, RelativeCovarianceIsTheFirstOrderPropagation) {
  const SE2d a(0.3, -0.2, 0.7), b(-0.5, 0.4, -2.0);
  Eigen::Matrix<double, 6, 6> L = Eigen::Matrix<double, 6, 6>::Random() * 1e-3;
  const Eigen::Matrix<double, 6, 6> cov = L * L.transpose();
  const RelativePose rel = Relative(a, b, cov);
  // Numeric Jacobian of Between in the additive coordinates.
  Eigen::Matrix<double, 3, 6> J;
  const double h = 1e-7;
  for (int i = 0; i < 6; ++i) {
    double pa[3] = {a.x(), a.y(), a.yaw()}, pb[3] = {b.x(), b.y(), b.yaw()};
    (i < 3 ? pa : pb)[i % 3] += h;
    const SE2d m = SE2d::FromArray(pa).Between(SE2d::FromArray(pb));
    J.col(i) << (m.x() - rel.T.x()) / h, (m.y() - rel.T.y()) / h,
        WrapAngle(m.yaw() - rel.T.yaw()) / h;
  }
  EXPECT_LT((J * cov * J.transpose() - rel.cov).norm(), 1e-6 * cov.norm());
}

TEST(MultiRobotSmoother, RejectsBadInputs) {
  Case k = MakeCase(2, 5.0, 1);
  BatchSmootherOptions o;
  EXPECT_THROW(SolveMultiRobot({k.robots[0]}, k.frames, o), InputError);
  // A frame whose shared part exceeds the fixes' covariance.
  std::vector<FrameCovariance> big = k.frames;
  big[2].cov *= 100.0;
  try {
    SolveMultiRobot(k.robots, big, o);
    FAIL() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("camera fix 2"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace ofsfuse::graph
