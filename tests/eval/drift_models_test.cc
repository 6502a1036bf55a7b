#include "eval/drift_models.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/error.h"

namespace ofsfuse::eval {
namespace {

TEST(DriftModels, FoldsInterleavedAndContiguous) {
  EXPECT_EQ(AssignFolds(7, 3, FoldScheme::kInterleaved), (std::vector<int>{0, 1, 2, 0, 1, 2, 0}));
  EXPECT_EQ(AssignFolds(7, 3, FoldScheme::kContiguous), (std::vector<int>{0, 0, 0, 1, 1, 2, 2}));
  EXPECT_THROW(AssignFolds(3, 4, FoldScheme::kInterleaved), InputError);
  EXPECT_THROW(AssignFolds(3, 1, FoldScheme::kInterleaved), InputError);
  EXPECT_EQ(ParseFoldScheme("contiguous"), FoldScheme::kContiguous);
  EXPECT_THROW(ParseFoldScheme("random"), InputError);
}

// Hand-computed: a diagonal S, the estimate interpolated half way between two epochs.
TEST(DriftModels, PredictFixNllAndNees) {
  Trajectory est;
  est.has_cov = true;
  TrajectoryPoint a, b;
  a.t = 0.0;
  a.T_GB = SE2d(0.0, 0.0, 0.0);
  a.cov = Eigen::Vector3d(1e-6, 2e-6, 1e-5).asDiagonal();
  b = a;
  b.t = 1.0;
  b.T_GB = SE2d(0.02, 0.0, 0.0);
  b.cov = Eigen::Vector3d(3e-6, 2e-6, 1e-5).asDiagonal();
  est.points = {a, b};
  CameraFix fix;
  fix.t = 0.5;
  fix.T_GB = SE2d(0.008, 0.001, 0.002);
  const Eigen::Matrix3d R = Eigen::Vector3d(2e-6, 2e-6, 1e-5).asDiagonal();
  const HeldOutResidual r = PredictFix(est, fix, R);
  EXPECT_NEAR(r.error(0), 0.002, 1e-12);
  EXPECT_NEAR(r.error(1), -0.001, 1e-12);
  EXPECT_NEAR(r.error(2), -0.002, 1e-12);
  const Eigen::Vector3d s(4e-6, 4e-6, 2e-5);  // (1+3)/2 + 2, 2 + 2, 1 + 1
  const double nees = 0.002 * 0.002 / s(0) + 0.001 * 0.001 / s(1) + 0.002 * 0.002 / s(2);
  EXPECT_NEAR(r.nees, nees, 1e-9);
  const double nll = 0.5 * (nees + std::log(s.prod()) + 3 * std::log(2 * kPi));
  EXPECT_NEAR(r.nll, nll, 1e-9);
  const HeldOutScore sc = ScoreHeldOut({r});
  EXPECT_NEAR(sc.rmse_pos_m, std::sqrt(5e-6), 1e-12);
  EXPECT_NEAR(sc.excess_rms_pos_m, std::sqrt(5e-6 - 4e-6), 1e-12);
  EXPECT_NEAR(sc.predicted_rms_pos_m, std::sqrt(4e-6), 1e-12);
  fix.t = 1.5;
  EXPECT_THROW(PredictFix(est, fix, R), InputError);
}

TEST(DriftModels, RankByNllPutsNanLast) {
  EXPECT_EQ(RankByNll({3.0, NAN, -1.0, 2.0}), (std::vector<int>{3, 4, 1, 2}));
}

// A random walk of known density: the pooled increment sd recovers it within 4 standard errors
// (sd of a sample sd ~ sigma / sqrt(2 n)).
TEST(DriftModels, EmpiricalBiasIncrementsRecoverTheDensity) {
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  const double q = 0.3, dt = 0.5;
  std::vector<BiasSample> bias;
  for (int i = 0; i < 3; ++i) {
    Eigen::Vector2d s = Eigen::Vector2d::Zero();
    for (int j = 0; j < 400; ++j) {
      BiasSample b;
      b.t = j * dt;
      b.sensor = i;
      b.has_scale = true;
      b.s = s;
      bias.push_back(b);
      s += q * std::sqrt(dt) * Eigen::Vector2d(n01(rng), n01(rng));
    }
  }
  const BiasIncrementStats st = EmpiricalBiasIncrements(bias);
  EXPECT_EQ(st.n_scale, 3 * 399 * 2);
  EXPECT_EQ(st.n_additive, 0);
  EXPECT_TRUE(std::isnan(st.additive_sd_per_sqrt_s));
  EXPECT_NEAR(st.scale_sd_per_sqrt_s, q, 4 * q / std::sqrt(2.0 * st.n_scale));
}

}  // namespace
}  // namespace ofsfuse::eval
