#include "graph/solver/marginalization.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <memory>
#include <random>
#include <set>

#include "core/se2.h"
#include "graph/solver/sparse_lm.h"
#include "tests/graph/solver/linear_term.h"

namespace ofsfuse::solver {
namespace {

struct Chain {
  std::vector<std::array<double, 2>> x;
  std::vector<std::unique_ptr<LinearTerm>> terms;
  std::vector<std::vector<int>> term_blocks;
};

// Five 2-vector states: an absolute term on x0, relative terms x_i -> x_i+1, a term on (x0, x2)
// (fill-in across the marginalized set), an absolute term on x3. unit_scale: x2's unit (its
// columns in every A are divided by it, so x2 = unit_scale * the unscaled x2).
Chain MakeChain(std::uint32_t seed, double unit_scale = 1.0) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01;
  auto rnd = [&](int r, int c) {
    Eigen::MatrixXd m(r, c);
    for (int i = 0; i < r; ++i)
      for (int j = 0; j < c; ++j) m(i, j) = n01(rng);
    return m;
  };
  Chain c;
  c.x.assign(5, {0.0, 0.0});
  auto add = [&](std::vector<int> blocks) {
    std::vector<Eigen::MatrixXd> A;
    for (int b : blocks) {
      A.push_back(rnd(2, 2) + 2 * Eigen::MatrixXd::Identity(2, 2));
      if (b == 2) A.back() /= unit_scale;
    }
    c.terms.push_back(std::make_unique<LinearTerm>(A, rnd(2, 1)));
    c.term_blocks.push_back(blocks);
  };
  add({0});
  for (int i = 0; i + 1 < 5; ++i) add({i, i + 1});
  add({0, 2});
  add({3});
  return c;
}

// Solves the chain's terms not touching skip (plus `extra` on `extra_blocks`) exactly.
void SolveChain(Chain& c, const std::set<int>& skip, const ceres::CostFunction* extra,
                const std::vector<int>& extra_blocks) {
  Problem p;
  for (auto& x : c.x) p.AddBlock(x.data(), 2, Chart::kEuclidean);
  for (size_t t = 0; t < c.terms.size(); ++t) {
    bool s = false;
    for (int b : c.term_blocks[t]) s |= skip.count(b) > 0;
    if (!s) p.AddTerm(c.terms[t].get(), nullptr, c.term_blocks[t]);
  }
  if (extra != nullptr) p.AddTerm(extra, nullptr, extra_blocks);
  // Skipped blocks get an identity prior so H stays regular (they are not read back).
  LinearTerm pin({Eigen::MatrixXd::Identity(2, 2)}, Eigen::VectorXd::Zero(2));
  for (int b : skip) p.AddTerm(&pin, nullptr, {b});
  SparseLmOptions o;
  o.function_tolerance = o.parameter_tolerance = 1e-16;
  SparseLm(p).Solve(o);
}

// The problem of the terms touching x0 or x1, over the blocks they touch.
Problem Touching01(Chain& c, std::vector<int>* block_map) {
  Problem p;
  block_map->assign(5, -1);
  for (size_t t = 0; t < c.terms.size(); ++t) {
    bool touches = false;
    for (int b : c.term_blocks[t]) touches |= b <= 1;
    if (!touches) continue;
    std::vector<int> blocks;
    for (int b : c.term_blocks[t]) {
      if ((*block_map)[b] < 0) (*block_map)[b] = -2;  // mark
      blocks.push_back(b);
    }
  }
  for (int b = 0; b < 5; ++b) {
    if ((*block_map)[b] == -2) (*block_map)[b] = p.AddBlock(c.x[b].data(), 2, Chart::kEuclidean);
  }
  for (size_t t = 0; t < c.terms.size(); ++t) {
    bool touches = false;
    for (int b : c.term_blocks[t]) touches |= b <= 1;
    if (!touches) continue;
    std::vector<int> blocks;
    for (int b : c.term_blocks[t]) blocks.push_back((*block_map)[b]);
    p.AddTerm(c.terms[t].get(), nullptr, blocks);
  }
  return p;
}

TEST(Marginalization, SchurPriorReproducesTheFullSolutionOfALinearProblem) {
  for (std::uint32_t seed = 1; seed <= 5; ++seed) {
    Chain full = MakeChain(seed);
    SolveChain(full, {}, nullptr, {});

    // Marginalize x0 and x1 at an arbitrary linearisation point (linear: any point is exact).
    Chain c = MakeChain(seed);
    for (auto& x : c.x) x = {0.3, -0.7};
    std::vector<int> map;
    const Problem p = Touching01(c, &map);
    std::vector<bool> marg(p.num_blocks(), false);
    marg[map[0]] = marg[map[1]] = true;
    const LinearPrior prior = Marginalize(p, marg, {});
    ASSERT_EQ(prior.blocks.size(), 1u);  // only x2 is touched by the eliminated terms
    EXPECT_EQ(prior.blocks[0], map[2]);
    EXPECT_EQ(prior.dropped_eigenvalues, 0);
    const LinearPriorCostFunction prior_cost(prior);
    SolveChain(c, {0, 1}, &prior_cost, {2});
    for (int i = 2; i < 5; ++i) {
      EXPECT_NEAR(c.x[i][0], full.x[i][0], 1e-9) << "seed " << seed << " x" << i;
      EXPECT_NEAR(c.x[i][1], full.x[i][1], 1e-9) << "seed " << seed << " x" << i;
    }
  }
}

// The prior must not depend on the units of a state: x2 in units 1e-6 or 1e6 times smaller
// (a state in counts/s next to one in metres) gives the same solution, scaled, and the same rank.
TEST(Marginalization, PriorDoesNotDependOnTheUnitsOfAState) {
  for (double unit : {1e-6, 1.0, 1e6}) {
    Chain full = MakeChain(4, unit);
    SolveChain(full, {}, nullptr, {});
    Chain c = MakeChain(4, unit);
    std::vector<int> map;
    const Problem p = Touching01(c, &map);
    std::vector<bool> marg(p.num_blocks(), false);
    marg[map[0]] = marg[map[1]] = true;
    const LinearPrior prior = Marginalize(p, marg, {});
    EXPECT_EQ(prior.dropped_eigenvalues, 0) << "unit " << unit;
    ASSERT_EQ(prior.r0.size(), 2) << "unit " << unit;
    const LinearPriorCostFunction prior_cost(prior);
    SolveChain(c, {0, 1}, &prior_cost, {2});
    EXPECT_NEAR(c.x[2][0] / unit, full.x[2][0] / unit, 1e-8) << "unit " << unit;
    EXPECT_NEAR(c.x[3][1], full.x[3][1], 1e-8) << "unit " << unit;
  }
}

TEST(Marginalization, UnobservableDirectionIsDroppedNotInvented) {
  // x0 is tied to x1 by a relative term only and nothing else knows x1: marginalizing x0
  // leaves no information on x1 (H* = 0), so the prior must have no rows -- also when x1's
  // units make its entries tiny or huge.
  for (double unit : {1e-6, 1.0, 1e6}) {
    std::array<double, 2> x0{0.0, 0.0}, x1{1.0, 2.0};
    LinearTerm rel({Eigen::MatrixXd::Identity(2, 2), -Eigen::MatrixXd::Identity(2, 2) * unit},
                   Eigen::Vector2d(0.5, -0.5));
    Problem p;
    p.AddBlock(x0.data(), 2, Chart::kEuclidean);
    p.AddBlock(x1.data(), 2, Chart::kEuclidean);
    p.AddTerm(&rel, nullptr, {0, 1});
    const LinearPrior prior = Marginalize(p, {true, false}, {});
    EXPECT_EQ(prior.r0.size(), 0) << "unit " << unit;
    EXPECT_EQ(prior.dropped_eigenvalues, 2) << "unit " << unit;
    EXPECT_TRUE(prior.empty());
  }
}

TEST(Marginalization, LinearisesAtTheOverridePoint) {
  // A nonlinear-looking check on a linear term: with x_bar overridden the prior's r0 is the
  // residual there, not at the current values.
  std::array<double, 2> x0{5.0, 5.0}, x1{0.0, 0.0};
  LinearTerm abs0({Eigen::MatrixXd::Identity(2, 2)}, Eigen::Vector2d(1.0, 2.0));
  LinearTerm rel({-Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Identity(2, 2)},
                 Eigen::Vector2d::Zero());
  Problem p;
  p.AddBlock(x0.data(), 2, Chart::kEuclidean);
  p.AddBlock(x1.data(), 2, Chart::kEuclidean);
  p.AddTerm(&abs0, nullptr, {0});
  p.AddTerm(&rel, nullptr, {0, 1});
  std::vector<std::optional<Eigen::VectorXd>> over(2);
  over[1] = Eigen::Vector2d(3.0, 4.0);
  const LinearPrior prior = Marginalize(p, {true, false}, over);
  ASSERT_EQ(prior.x_bar.size(), 1u);
  EXPECT_NEAR((prior.x_bar[0] - Eigen::Vector2d(3.0, 4.0)).norm(), 0.0, 0.0);
  // Marginal of x1: x1 ~ N((1, 2), 2 I): the prior's minimum is there whatever x_bar.
  const LinearPriorCostFunction cost(prior);
  Eigen::Vector2d x(1.0, 2.0);
  const double* params[] = {x.data()};
  Eigen::VectorXd r(prior.r0.size());
  ASSERT_TRUE(cost.Evaluate(params, r.data(), nullptr));
  EXPECT_NEAR(r.norm(), 0.0, 1e-12);
  EXPECT_NEAR((prior.L.transpose() * prior.L - 0.5 * Eigen::Matrix2d::Identity()).norm(), 0.0,
              1e-12);
}

TEST(Marginalization, PoseBlocksUseTheWrappedChartAndFixedJacobian) {
  // The prior residual is r0 + L (x [-] x_bar) with the yaw difference wrapped, and L fixed.
  LinearPrior prior;
  prior.blocks = {0};
  prior.charts = {Chart::kSe2};
  prior.x_bar = {Eigen::Vector3d(0.0, 0.0, 3.1)};
  prior.r0 = Eigen::Vector3d(0.1, 0.2, 0.3);
  prior.L = 2.0 * Eigen::Matrix3d::Identity();
  const LinearPriorCostFunction cost(prior);
  std::array<double, 3> x{0.5, 0.0, -3.1};  // yaw 0.0832 rad past +pi, not -6.2
  const double* params[] = {x.data()};
  Eigen::Vector3d r;
  Eigen::Matrix<double, 3, 3, Eigen::RowMajor> J;
  double* jac[] = {J.data()};
  ASSERT_TRUE(cost.Evaluate(params, r.data(), jac));
  EXPECT_NEAR(r(0), 0.1 + 2 * 0.5, 1e-12);
  EXPECT_NEAR(r(2), 0.3 + 2 * (2 * kPi - 6.2), 1e-12);
  EXPECT_NEAR((J - 2.0 * Eigen::Matrix3d::Identity()).norm(), 0.0, 0.0);
}

}  // namespace
}  // namespace ofsfuse::solver
