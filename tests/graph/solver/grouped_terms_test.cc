// Grouped terms (factors/grouped_cost_function.h) in the solvers: a problem whose OFS readings
// are epoch factors (factors/ofs_epoch_factor.h, the loss per reading) is the same problem as
// one term per reading -- the sparse LM gives the same bits, the Ceres adapter and the
// marginalization the same numbers.
#include <ceres/loss_function.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include "core/se2.h"
#include "factors/ofs_count_factor.h"
#include "factors/ofs_epoch_factor.h"
#include "graph/solver/ceres_adapter.h"
#include "graph/solver/marginalization.h"
#include "graph/solver/sparse_lm.h"
#include "tests/graph/solver/linear_term.h"
#include "tests/test_sensors.h"

namespace ofsfuse::solver {
namespace {

using testutil::Sensor;

// 40 poses on a curve at 100 Hz, 3 sensors with scale biases (one node per 10 epochs), counts
// from the truth with a 3 % scale error, noise of 0.5 counts and every 7th reading 8 counts off
// (beyond the Huber knee of 1: the robust weights matter), some readings missing (epochs with
// 1 or 2 readings); a tight prior on the first pose, weak ones on the biases, and a "camera"
// fix (a linear term) on every 10th pose.
struct Chain {
  static constexpr int kPoses = 40, kSensors = 3, kNodeEvery = 10;
  std::vector<std::array<double, 3>> pose;
  std::vector<std::array<double, 2>> scale;  // node j, sensor i: j * kSensors + i
  std::shared_ptr<const factors::OfsModelTable> table;
  std::vector<std::unique_ptr<ceres::CostFunction>> costs;
  std::vector<std::unique_ptr<LinearTerm>> linear;
  ceres::HuberLoss huber{1.0};
  Problem problem;

  explicit Chain(bool grouped) {
    std::mt19937 rng(7);
    std::normal_distribution<double> n01;
    const OfsSensor sensors[kSensors] = {Sensor(0.17, -0.09, 0.7, -1),
                                         Sensor(-0.22, 0.13, -2.0, +1),
                                         Sensor(0.02, 0.25, 2.9, +1)};
    auto t = std::make_shared<factors::OfsModelTable>();
    for (const OfsSensor& s : sensors) {
      t->push_back({factors::OfsCountFactor::CountsPerTwist(s), Eigen::Matrix2d::Identity() / 0.5});
      t->push_back({factors::OfsCountFactor::CountsPerTwist(s), Eigen::Matrix2d::Identity() / 5.0});
    }
    table = t;
    std::vector<SE2d> truth;
    for (int k = 0; k < kPoses; ++k) {
      truth.push_back(k == 0 ? SE2d(0.1, 0.2, 0.3)
                             : truth.back() * SE2d::Exp(Eigen::Vector3d(0.004, 0.001, 0.02)));
    }
    pose.resize(kPoses);
    for (int k = 0; k < kPoses; ++k) {
      pose[k] = {truth[k].x() + 0.003 * n01(rng), truth[k].y() + 0.003 * n01(rng),
                 WrapAngle(truth[k].yaw() + 0.01 * n01(rng))};
    }
    const int n_nodes = (kPoses - 2) / kNodeEvery + 1;
    scale.assign(n_nodes * kSensors, {0.0, 0.0});
    // Blocks: poses in time, each node after the last pose that reads it.
    std::vector<int> pose_block(kPoses), scale_block(scale.size());
    for (int k = 0; k < kPoses; ++k) {
      pose_block[k] = problem.AddBlock(pose[k].data(), 3, Chart::kSe2);
      const int node = k / kNodeEvery;
      if ((k + 1) % kNodeEvery == 0 || k == kPoses - 1) {
        for (int i = 0; i < kSensors && node < n_nodes; ++i) {
          scale_block[node * kSensors + i] =
              problem.AddBlock(scale[node * kSensors + i].data(), 2, Chart::kEuclidean);
        }
      }
    }
    int reading = 0;
    for (int k = 1; k < kPoses; ++k) {
      const int node = (k - 1) / kNodeEvery;
      const Eigen::Vector3d xi = truth[k - 1].Between(truth[k]).Log();
      std::vector<factors::OfsEpochCost::Reading> used;
      std::vector<int> blocks{pose_block[k - 1], pose_block[k]};
      for (int i = 0; i < kSensors; ++i) {
        if ((k + i) % 11 == 0) continue;  // a missing reading
        const int model = 2 * i + (k % 13 == 0 ? 1 : 0);
        Eigen::Vector2d z = 1.03 * (*table)[model].C * xi;
        z += 0.5 * Eigen::Vector2d(n01(rng), n01(rng));
        if (++reading % 7 == 0) z.x() += 8.0;
        used.push_back({i, model, z});
        blocks.push_back(scale_block[node * kSensors + i]);
        if (!grouped) {
          costs.emplace_back(factors::OfsCountFactor::Create(
              BiasModel::kScale,
              std::shared_ptr<const factors::OfsCountModel>(table, &(*table)[model]), z, 0.01));
          problem.AddTerm(costs.back().get(), &huber,
                          {pose_block[k - 1], pose_block[k], scale_block[node * kSensors + i]});
        }
      }
      if (grouped && !used.empty()) {
        auto* f = factors::CreateOfsEpochFactor(BiasModel::kScale, table, used.data(),
                                                static_cast<int>(used.size()), 0.01);
        costs.emplace_back(f);
        problem.AddGroupedTerm(f, &huber, blocks.data(), static_cast<int>(blocks.size()));
      }
    }
    auto add_linear = [&](int block, int size, double sigma, const Eigen::VectorXd& z) {
      linear.push_back(std::make_unique<LinearTerm>(
          std::vector<Eigen::MatrixXd>{Eigen::MatrixXd::Identity(size, size) / sigma}, z / sigma));
      problem.AddTerm(linear.back().get(), nullptr, {block});
    };
    for (int k = 0; k < kPoses; k += kNodeEvery) {
      add_linear(pose_block[k], 3, k == 0 ? 1e-4 : 2e-3,
                 Eigen::Vector3d(truth[k].x(), truth[k].y(), truth[k].yaw()));
    }
    for (size_t b = 0; b < scale.size(); ++b) add_linear(scale_block[b], 2, 0.1, Eigen::Vector2d::Zero());
  }
};

TEST(GroupedTerms, SparseLmGivesTheSameBitsAsOneTermPerReading) {
  Chain sep(false), grp(true);
  ASSERT_LT(grp.problem.num_terms(), sep.problem.num_terms());
  SparseLmOptions o;
  o.function_tolerance = 1e-12;
  SparseLm lm_sep(sep.problem), lm_grp(grp.problem);
  const SparseLmSummary s_sep = lm_sep.Solve(o), s_grp = lm_grp.Solve(o);
  ASSERT_TRUE(s_sep.usable && s_grp.usable);
  EXPECT_GT(s_sep.initial_cost, 2.0 * s_sep.final_cost);  // a real solve
  EXPECT_EQ(s_sep.iterations, s_grp.iterations);
  EXPECT_EQ(s_sep.initial_cost, s_grp.initial_cost);
  EXPECT_EQ(s_sep.final_cost, s_grp.final_cost);
  for (int k = 0; k < Chain::kPoses; ++k) {
    for (int c = 0; c < 3; ++c) EXPECT_EQ(sep.pose[k][c], grp.pose[k][c]) << k << " " << c;
  }
  for (size_t b = 0; b < sep.scale.size(); ++b) {
    EXPECT_EQ(sep.scale[b][0], grp.scale[b][0]);
    EXPECT_EQ(sep.scale[b][1], grp.scale[b][1]);
  }
  // The scale error is found (3 %, each node's sd ~1 % from ~27 readings of 0.5 counts in ~2
  // counts of motion): the readings drive the biases, so the groups' bias blocks are right.
  double mean = 0.0;
  for (const auto& s : grp.scale) mean += 0.5 * (s[0] + s[1]) / grp.scale.size();
  EXPECT_NEAR(mean, 0.03, 0.015);
  std::vector<Eigen::MatrixXd> c_sep, c_grp;
  ASSERT_TRUE(lm_sep.Marginals(&c_sep));
  ASSERT_TRUE(lm_grp.Marginals(&c_grp));
  for (size_t b = 0; b < c_sep.size(); ++b) EXPECT_EQ((c_sep[b] - c_grp[b]).norm(), 0.0) << b;
}

// Ceres sees each group as its own residual block (with the loss): the same minimum as the
// separate terms (Ceres' own summation order differs: 1e-9), and as the sparse LM (its
// corrector has the curvature term, the LM's not: same stationary point, 1e-6).
TEST(GroupedTerms, CeresAdapterSolvesTheSameProblem) {
  Chain sep(false), grp(true), lm(true);
  CeresOptions co;
  co.function_tolerance = 1e-14;
  co.max_iterations = 100;
  const SparseLmSummary a = SolveWithCeres(sep.problem, co), b = SolveWithCeres(grp.problem, co);
  SparseLmOptions o;
  o.function_tolerance = 1e-14;
  o.max_iterations = 100;
  const SparseLmSummary c = SparseLm(lm.problem).Solve(o);
  ASSERT_TRUE(a.usable && b.usable && c.usable);
  EXPECT_NEAR(a.initial_cost, b.initial_cost, 1e-12 * a.initial_cost);
  EXPECT_NEAR(a.final_cost, b.final_cost, 1e-9 * a.final_cost);
  for (int k = 0; k < Chain::kPoses; ++k) {
    for (int q = 0; q < 3; ++q) {
      EXPECT_NEAR(sep.pose[k][q], grp.pose[k][q], 1e-9);
      EXPECT_NEAR(lm.pose[k][q], grp.pose[k][q], 1e-6);
    }
  }
  std::vector<Eigen::MatrixXd> cov_sep, cov_grp;
  ASSERT_TRUE(CeresCovariance(sep.problem, 1, &cov_sep));
  ASSERT_TRUE(CeresCovariance(grp.problem, 1, &cov_grp));
  for (size_t k = 0; k < cov_sep.size(); ++k) {
    EXPECT_LE((cov_sep[k] - cov_grp[k]).norm(), 1e-9 * cov_sep[k].norm()) << k;
  }
}

// The marginalization applies the loss per group and adds each group as a term of its own: a
// grouped term gives the prior of one term per reading bit for bit (the window's epoch factors
// keep its outputs byte-identical), marginalizing the first 15 poses and the first node, and
// also marginalizing only the first pose (the window's step: the kept poses' readings at x_bar).
TEST(GroupedTerms, MarginalizationGivesTheSameBitsAsOneTermPerReading) {
  Chain sep(false), grp(true);
  for (int n_marg : {18, 1}) {
    std::vector<bool> marg(sep.problem.num_blocks(), false);
    for (int b = 0; b < n_marg; ++b) marg[b] = true;  // 18: poses 0-9, node 0, poses 10-14
    const LinearPrior p_sep = Marginalize(sep.problem, marg, {});
    const LinearPrior p_grp = Marginalize(grp.problem, marg, {});
    ASSERT_EQ(p_sep.blocks, p_grp.blocks);
    ASSERT_FALSE(p_sep.empty());
    ASSERT_EQ(p_sep.L.rows(), p_grp.L.rows());
    ASSERT_EQ(p_sep.L.cols(), p_grp.L.cols());
    EXPECT_EQ((p_sep.L - p_grp.L).cwiseAbs().maxCoeff(), 0.0) << n_marg;
    EXPECT_EQ((p_sep.r0 - p_grp.r0).cwiseAbs().maxCoeff(), 0.0) << n_marg;
    EXPECT_EQ(p_sep.dropped_eigenvalues, p_grp.dropped_eigenvalues);
    // And the information is the problem's (not all zeros): the first pose's prior of 1e-4.
    EXPECT_GT((p_grp.L.transpose() * p_grp.L).norm(), 1.0);
  }
}

// 20 poses, every epoch's 3 readings in one epoch factor without biases (blocks: the two poses
// only), added as a grouped term (the loss per reading) or as a plain term (one loss over all 6
// rows): the same term list, the same pattern of H, another problem.
struct EpochChain {
  static constexpr int kPoses = 20;
  std::vector<std::array<double, 3>> pose;
  std::vector<std::unique_ptr<ceres::CostFunction>> costs;
  std::vector<std::unique_ptr<LinearTerm>> linear;
  ceres::HuberLoss huber{1.0};
  Problem problem;

  explicit EpochChain(bool grouped) {
    std::mt19937 rng(11);
    std::normal_distribution<double> n01;
    const OfsSensor sensors[3] = {Sensor(0.17, -0.09, 0.7, -1), Sensor(-0.22, 0.13, -2.0, +1),
                                  Sensor(0.02, 0.25, 2.9, +1)};
    auto table = std::make_shared<factors::OfsModelTable>();
    for (const OfsSensor& s : sensors) {
      table->push_back(
          {factors::OfsCountFactor::CountsPerTwist(s), Eigen::Matrix2d::Identity() / 0.5});
    }
    std::vector<SE2d> truth;
    for (int k = 0; k < kPoses; ++k) {
      truth.push_back(k == 0 ? SE2d(0.1, 0.2, 0.3)
                             : truth.back() * SE2d::Exp(Eigen::Vector3d(0.004, 0.001, 0.02)));
    }
    pose.resize(kPoses);
    std::vector<int> block(kPoses);
    for (int k = 0; k < kPoses; ++k) {
      pose[k] = {truth[k].x() + 0.003 * n01(rng), truth[k].y() + 0.003 * n01(rng),
                 WrapAngle(truth[k].yaw() + 0.01 * n01(rng))};
      block[k] = problem.AddBlock(pose[k].data(), 3, Chart::kSe2);
    }
    int reading = 0;
    for (int k = 1; k < kPoses; ++k) {
      const Eigen::Vector3d xi = truth[k - 1].Between(truth[k]).Log();
      std::array<factors::OfsEpochCost::Reading, 3> used;
      for (int i = 0; i < 3; ++i) {
        Eigen::Vector2d z = (*table)[i].C * xi + 0.5 * Eigen::Vector2d(n01(rng), n01(rng));
        if (++reading % 7 == 0) z.x() += 8.0;
        used[i] = {i, i, z};
      }
      auto* f = factors::CreateOfsEpochFactor(BiasModel::kNone, table, used.data(), 3, 0.01);
      costs.emplace_back(f);
      const int b[2] = {block[k - 1], block[k]};
      if (grouped) {
        problem.AddGroupedTerm(f, &huber, b, 2);
      } else {
        problem.AddTerm(f, &huber, b, 2);
      }
    }
    for (int k = 0; k < kPoses; k += 5) {
      linear.push_back(std::make_unique<LinearTerm>(
          std::vector<Eigen::MatrixXd>{Eigen::MatrixXd::Identity(3, 3) / (k == 0 ? 1e-4 : 2e-3)},
          Eigen::Vector3d(truth[k].x(), truth[k].y(), truth[k].yaw()) / (k == 0 ? 1e-4 : 2e-3)));
      problem.AddTerm(linear.back().get(), nullptr, {block[k]});
    }
  }
};

// SparseLm::Reset keys its scatter map on the grouping too: a grouped term has one entry per
// group's block pair (here 3x those of the plain term on the same blocks). Reset between the
// two keeps the symbolic analysis (same pattern of H), builds a new scatter map, and solves to
// the bits of a fresh solver; the two problems have different minima (so a stale map or the
// wrong loss would show).
TEST(GroupedTerms, ResetRebuildsTheScatterMapWhenOnlyTheGroupingChanges) {
  EpochChain plain(false), grp(true), grp_fresh(true), plain2(false), plain_fresh(false);
  SparseLmOptions o;
  o.function_tolerance = 1e-12;
  SparseLm lm(plain.problem, /*keep_for_reuse=*/true);
  ASSERT_TRUE(lm.Solve(o).usable);
  EXPECT_EQ(lm.scatter_builds(), 1);
  EXPECT_TRUE(lm.Reset(grp.problem));
  EXPECT_EQ(lm.symbolic_analyses(), 1);
  EXPECT_EQ(lm.scatter_builds(), 2);
  const SparseLmSummary a = lm.Solve(o), b = SparseLm(grp_fresh.problem).Solve(o);
  ASSERT_TRUE(a.usable && b.usable);
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.final_cost, b.final_cost);
  double max_gap = 0.0;
  for (int k = 0; k < EpochChain::kPoses; ++k) {
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(grp.pose[k][c], grp_fresh.pose[k][c]) << k << " " << c;
      max_gap = std::max(max_gap, std::abs(grp.pose[k][c] - plain.pose[k][c]));
    }
  }
  EXPECT_GT(max_gap, 1e-6);  // the loss per reading is another problem than one per epoch
  EXPECT_TRUE(lm.Reset(plain2.problem));
  EXPECT_EQ(lm.scatter_builds(), 3);
  const SparseLmSummary c = lm.Solve(o), d = SparseLm(plain_fresh.problem).Solve(o);
  EXPECT_EQ(c.final_cost, d.final_cost);
  for (int k = 0; k < EpochChain::kPoses; ++k) {
    for (int q = 0; q < 3; ++q) EXPECT_EQ(plain2.pose[k][q], plain_fresh.pose[k][q]) << k;
  }
}

}  // namespace
}  // namespace ofsfuse::solver
