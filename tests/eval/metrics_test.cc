#include "eval/metrics.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <random>

#include "core/error.h"

namespace ofsfuse::eval {
namespace {

constexpr double kRadToDeg = 180.0 / kPi;

Trajectory FromPoses(const std::vector<double>& t, const std::vector<SE2d>& poses) {
  Trajectory traj;
  for (size_t i = 0; i < t.size(); ++i) {
    TrajectoryPoint p;
    p.t = t[i];
    p.T_GB = poses[i];
    traj.points.push_back(p);
  }
  return traj;
}

// Constant body twist (v_x, v_y, w) from T0: T(t) = T0 Exp(t xi).
SE2d Arc(double t) {
  const SE2d T0(0.3, -0.2, 0.4);
  return T0 * SE2d::Exp(Eigen::Vector3d(0.12, 0.03, 0.7) * t);
}

TEST(Metrics, HandComputedRmseAndMax) {
  // Truth at rest; errors (1, 0, 0), (0, 2, 0), (0, 0, 0.1), (-2, 2, -0.2) in mm / rad.
  const std::vector<double> t = {0, 1, 2, 3};
  const Trajectory truth =
      FromPoses(t, {SE2d(1, 1, 0), SE2d(1, 1, 0), SE2d(1, 1, 0), SE2d(1, 1, 0)});
  const Trajectory est = FromPoses(
      t, {SE2d(1.001, 1, 0), SE2d(1, 1.002, 0), SE2d(1, 1, 0.1), SE2d(0.998, 1.002, -0.2)});
  const Metrics m = Evaluate(truth, est);
  EXPECT_EQ(m.num_evaluated, 4);
  EXPECT_DOUBLE_EQ(m.coverage, 1.0);
  // x: (1 + 0 + 0 + 4) / 4 mm^2; y: (0 + 4 + 0 + 4) / 4; pos: (5 + 8) / 4.
  EXPECT_NEAR(m.rmse_x_m, 1e-3 * std::sqrt(5.0 / 4), 1e-12);
  EXPECT_NEAR(m.rmse_y_m, 1e-3 * std::sqrt(8.0 / 4), 1e-12);
  EXPECT_NEAR(m.rmse_pos_m, 1e-3 * std::sqrt(13.0 / 4), 1e-12);
  EXPECT_NEAR(m.rmse_yaw_deg, std::sqrt((0.01 + 0.04) / 4) * kRadToDeg, 1e-10);
  EXPECT_NEAR(m.max_pos_m, 1e-3 * std::sqrt(8.0), 1e-12);
  EXPECT_NEAR(m.max_yaw_deg, 0.2 * kRadToDeg, 1e-10);
  EXPECT_TRUE(std::isnan(m.mean_nees));  // no covariance
  // The truth never moves: no RPE segment.
  EXPECT_EQ(m.num_rpe_trans_segments, 0);
  EXPECT_TRUE(std::isnan(m.rpe_trans_per_m));
}

TEST(Metrics, InterpolatesOffsetStampsOnTheManifold) {
  // Truth at 100 Hz; the estimate samples the same constant-twist arc at offset, irregular times.
  std::vector<double> tt, te;
  std::vector<SE2d> pt, pe;
  for (int i = 0; i <= 1000; ++i) {
    tt.push_back(0.01 * i);
    pt.push_back(Arc(0.01 * i));
  }
  for (double t = -0.013; t < 10.05; t += 0.037 + 0.02 * std::sin(7 * t)) {
    te.push_back(t);
    pe.push_back(Arc(t));
  }
  const Metrics m = Evaluate(FromPoses(tt, pt), FromPoses(te, pe));
  EXPECT_DOUBLE_EQ(m.coverage, 1.0);
  EXPECT_LT(m.max_pos_m, 1e-12);
  EXPECT_LT(m.max_yaw_deg, 1e-10);
  // The arc turns 7 rad and travels 1.24 m: RPE segments exist and are ~0.
  EXPECT_GT(m.num_rpe_trans_segments, 0);
  EXPECT_GT(m.num_rpe_rot_segments, 0);
  EXPECT_LT(m.rpe_trans_per_m, 1e-11);
  EXPECT_LT(m.rpe_rot_per_rad, 1e-11);
}

TEST(Metrics, CoverageOfTruncatedEstimate) {
  std::vector<double> t;
  std::vector<SE2d> p;
  for (int i = 0; i < 100; ++i) {
    t.push_back(i);
    p.push_back(SE2d(0.01 * i, 0, 0));
  }
  const Trajectory truth = FromPoses(t, p);
  // Estimate spans [20.5, 59.5]: truth epochs 21..59 inside = 39 of 100.
  Trajectory est;
  for (int i = 0; i < 2; ++i) {
    TrajectoryPoint q;
    q.t = i == 0 ? 20.5 : 59.5;
    q.T_GB = SE2d(0.01 * q.t, 0, 0);
    est.points.push_back(q);
  }
  const Metrics m = Evaluate(truth, est);
  EXPECT_EQ(m.num_evaluated, 39);
  EXPECT_DOUBLE_EQ(m.coverage, 0.39);
  EXPECT_LT(m.max_pos_m, 1e-15);

  Trajectory outside;
  outside.points.push_back(est.points[0]);
  outside.points[0].t = 200;
  const Metrics none = Evaluate(truth, outside);
  EXPECT_EQ(none.num_evaluated, 0);
  EXPECT_EQ(none.coverage, 0.0);
  EXPECT_TRUE(std::isnan(none.rmse_pos_m));
  EXPECT_THROW(Evaluate(truth, Trajectory{}), InputError);
}

TEST(Metrics, YawErrorWrapsAcrossPi) {
  const Trajectory truth = FromPoses({0, 1}, {SE2d(0, 0, kPi - 0.01), SE2d(0, 0, -kPi + 0.02)});
  const Trajectory est = FromPoses({0, 1}, {SE2d(0, 0, -kPi + 0.01), SE2d(0, 0, kPi - 0.01)});
  const AlignedErrors a = Align(truth, est);
  ASSERT_EQ(a.error.size(), 2u);
  EXPECT_NEAR(a.error[0].z(), 0.02, 1e-12);
  EXPECT_NEAR(a.error[1].z(), -0.03, 1e-12);
  EXPECT_NEAR(Evaluate(truth, est).max_yaw_deg, 0.03 * kRadToDeg, 1e-9);
}

TEST(Metrics, NeesOfGaussianPerturbationIsThree) {
  // e ~ N(0, Sigma) with a correlated Sigma, independent per epoch. mean NEES over n epochs has
  // mean 3 and sd sqrt(2 * 3 / n); n = 20000 -> sd 0.0173, test at 5 sd = 0.087.
  const int n = 20000;
  Cov3 sigma;
  sigma << 4e-6, 1e-6, 2e-6, 1e-6, 1e-6, 0.0, 2e-6, 0.0, 1e-4;
  const Eigen::Matrix3d L = sigma.llt().matrixL();
  std::mt19937_64 rng(42);
  std::normal_distribution<double> g(0.0, 1.0);
  Trajectory truth, est;
  est.has_cov = true;
  for (int i = 0; i < n; ++i) {
    TrajectoryPoint p;
    p.t = 0.01 * i;
    p.T_GB = Arc(p.t);
    truth.points.push_back(p);
    const Eigen::Vector3d e = L * Eigen::Vector3d(g(rng), g(rng), g(rng));
    p.T_GB = SE2d(p.T_GB.x() + e.x(), p.T_GB.y() + e.y(), p.T_GB.yaw() + e.z());
    p.cov = sigma;
    est.points.push_back(p);
  }
  const Metrics m = Evaluate(truth, est);
  EXPECT_EQ(m.num_nees, n);
  EXPECT_NEAR(m.mean_nees, 3.0, 5 * std::sqrt(6.0 / n));
  // An overconfident covariance (Sigma / 4) gives 4x the NEES.
  for (auto& p : est.points) p.cov = sigma / 4.0;
  EXPECT_NEAR(Evaluate(truth, est).mean_nees, 12.0, 4 * 5 * std::sqrt(6.0 / n));
}

TEST(ChiSquare, QuantilesMatchTables) {
  // Standard table values (e.g. NIST/SEMATECH e-Handbook, 1.3.6.7.4), 3 decimals.
  EXPECT_NEAR(ChiSquareQuantile(0.975, 30), 46.979, 1e-3);
  EXPECT_NEAR(ChiSquareQuantile(0.025, 30), 16.791, 1e-3);
  EXPECT_NEAR(ChiSquareQuantile(0.95, 3), 7.815, 1e-3);
  EXPECT_NEAR(ChiSquareQuantile(0.05, 3), 0.352, 1e-3);
  EXPECT_NEAR(ChiSquareQuantile(0.99, 1), 6.635, 1e-3);
  EXPECT_NEAR(ChiSquareQuantile(0.5, 2), 2.0 * std::log(2.0), 1e-12);  // exp. with mean 2
  EXPECT_NEAR(ChiSquareQuantile(0.975, 300), 349.874, 1e-3);
  for (int dof : {1, 3, 9, 30, 150}) {
    for (double p : {0.001, 0.025, 0.5, 0.975, 0.999}) {
      EXPECT_NEAR(ChiSquareCdf(ChiSquareQuantile(p, dof), dof), p, 1e-12);
    }
  }
  EXPECT_NEAR(NormalQuantile(0.975), 1.959963984540054, 1e-14);
}

TEST(NeesConsistency, ConsistentAndOverconfidentEstimators) {
  // M = 10 seeds of exact chi2(3) NEES samples, 2000 epochs: the seed average lies in the
  // chi2(30)/10 band with probability 0.95; fraction sd = sqrt(.95 .05 / 2000) = 0.005.
  const int M = 10, K = 2000;
  std::mt19937_64 rng(7);
  std::chi_squared_distribution<double> chi2(3.0);
  std::vector<std::vector<double>> nees(M, std::vector<double>(K));
  for (auto& run : nees)
    for (double& v : run) v = chi2(rng);
  const NeesConsistency c = EvaluateNeesConsistency(nees);
  EXPECT_NEAR(c.band_lo, 16.791 / M, 1e-3);
  EXPECT_NEAR(c.band_hi, 46.979 / M, 1e-3);
  EXPECT_NEAR(c.fraction_inside, 0.95, 5 * 0.005);
  EXPECT_NEAR(c.fraction_above, 0.025, 5 * 0.0035);
  EXPECT_NEAR(c.mean_nees, 3.0, 5 * std::sqrt(6.0 / (M * K)));
  // Three times overconfident in variance: the average is 3 chi2(30)/10, inside the band only
  // when chi2(30) < 46.979 / 3 = 15.66, probability 0.016.
  for (auto& run : nees)
    for (double& v : run) v *= 3.0;
  const NeesConsistency over = EvaluateNeesConsistency(nees);
  EXPECT_LT(over.fraction_inside, 0.05);
  EXPECT_GT(over.fraction_above, 0.95);
  nees[3].pop_back();
  EXPECT_THROW(EvaluateNeesConsistency(nees), InputError);
}

}  // namespace
}  // namespace ofsfuse::eval
