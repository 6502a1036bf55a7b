#include "graph/solver/marginalization.h"

#include <gtest/gtest.h>

#include <ceres/autodiff_cost_function.h>

#include <Eigen/Dense>
#include <array>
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

// A nonlinear SE(2) term: r = W (Log(T_a^-1 T_b) - z), the shape of an odometry factor, so its
// Jacobian depends on the linearisation point (unlike LinearTerm's).
struct RelativePoseFunctor {
  Eigen::Vector3d z;
  double w;
  template <typename T>
  bool operator()(const T* a, const T* b, T* r) const {
    const Vec3<T> xi = SE2<T>::FromArray(a).Inverse().operator*(SE2<T>::FromArray(b)).Log();
    for (int i = 0; i < 3; ++i) r[i] = T(w) * (xi(i) - T(z(i)));
    return true;
  }
};

// Marginalize on pose blocks: x0 (absolute term) -> x1 (nonlinear relative term) -> x2, x1
// marginalized, x2 kept with its yaw near +pi. The prior is linearised once, at x_bar, and then
// r(x) = r0 + L (x [-] x_bar) with the yaw difference wrapped and L fixed (first-estimate
// Jacobian): evaluated at x_bar, at a point past +pi (yaw -3.1 is 0.083 rad from 3.1, not 6.2)
// and at a point far from x_bar, the residual follows that formula and the Jacobian is L
// everywhere. L^T L is the Schur complement of H, computed here from the terms' Jacobians.
TEST(Marginalization, PoseBlocksUseTheWrappedChartAndFixedJacobian) {
  std::array<double, 3> x0{0.1, -0.2, 3.0}, x1{0.4, -0.1, 3.05}, x2{0.6, 0.1, 3.1};
  LinearTerm abs0({Eigen::MatrixXd::Identity(3, 3) * 10.0}, Eigen::Vector3d(1.0, -2.0, 30.0));
  auto* rel01 = new ceres::AutoDiffCostFunction<RelativePoseFunctor, 3, 3, 3>(
      new RelativePoseFunctor{Eigen::Vector3d(0.3, 0.05, 0.05), 20.0});
  auto* rel12 = new ceres::AutoDiffCostFunction<RelativePoseFunctor, 3, 3, 3>(
      new RelativePoseFunctor{Eigen::Vector3d(0.2, 0.2, 0.05), 20.0});
  std::unique_ptr<ceres::CostFunction> own01(rel01), own12(rel12);
  Problem p;
  p.AddBlock(x0.data(), 3, Chart::kSe2);
  p.AddBlock(x1.data(), 3, Chart::kSe2);
  p.AddBlock(x2.data(), 3, Chart::kSe2);
  p.AddTerm(&abs0, nullptr, {0});
  p.AddTerm(rel01, nullptr, {0, 1});
  p.AddTerm(rel12, nullptr, {1, 2});
  const LinearPrior prior = Marginalize(p, {true, true, false}, {});
  ASSERT_EQ(prior.blocks, std::vector<int>{2});
  ASSERT_EQ(prior.charts, std::vector<Chart>{Chart::kSe2});
  ASSERT_EQ(prior.r0.size(), 3);
  EXPECT_EQ(prior.dropped_eigenvalues, 0);
  EXPECT_NEAR((prior.x_bar[0] - Eigen::Map<const Eigen::Vector3d>(x2.data())).norm(), 0.0, 0.0);

  // H and g at x_bar from the terms' own Jacobians (tangent = ambient for both charts).
  Eigen::Matrix<double, 9, 9> H = Eigen::Matrix<double, 9, 9>::Zero();
  Eigen::Matrix<double, 9, 1> g = Eigen::Matrix<double, 9, 1>::Zero();
  auto accumulate = [&](const ceres::CostFunction* f, std::vector<int> blocks) {
    std::vector<const double*> params;
    for (int b : blocks) params.push_back(b == 0 ? x0.data() : b == 1 ? x1.data() : x2.data());
    Eigen::Vector3d r;
    std::vector<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J(blocks.size());
    std::vector<double*> jp;
    for (auto& j : J) jp.push_back(j.data());
    ASSERT_TRUE(f->Evaluate(params.data(), r.data(), jp.data()));
    for (size_t i = 0; i < blocks.size(); ++i) {
      g.segment<3>(3 * blocks[i]) += J[i].transpose() * r;
      for (size_t k = 0; k < blocks.size(); ++k)
        H.block<3, 3>(3 * blocks[i], 3 * blocks[k]) += J[i].transpose() * J[k];
    }
  };
  accumulate(&abs0, {0});
  accumulate(rel01, {0, 1});
  accumulate(rel12, {1, 2});
  const Eigen::Matrix<double, 6, 6> Hmm = H.topLeftCorner<6, 6>();
  const Eigen::Matrix<double, 3, 6> Hkm = H.bottomLeftCorner<3, 6>();
  const Eigen::Matrix3d Hs = H.bottomRightCorner<3, 3>() - Hkm * Hmm.ldlt().solve(Hkm.transpose());
  const Eigen::Vector3d gs = g.tail<3>() - Hkm * Hmm.ldlt().solve(g.head<6>());
  EXPECT_LT((prior.L.transpose() * prior.L - Hs).norm(), 1e-9 * Hs.norm());
  EXPECT_LT((prior.L.transpose() * prior.r0 - gs).norm(), 1e-9 * (gs.norm() + 1.0));

  const LinearPriorCostFunction cost(prior);
  const Eigen::Vector3d xb = prior.x_bar[0];
  for (const Eigen::Vector3d& x : {xb, Eigen::Vector3d(0.5, 0.0, -3.1),
                                   Eigen::Vector3d(-1.0, 2.0, 0.5)}) {
    Eigen::Vector3d d = x - xb;
    d(2) = WrapAngle(d(2));
    const double* params[] = {x.data()};
    Eigen::Vector3d r;
    Eigen::Matrix<double, 3, 3, Eigen::RowMajor> J;
    double* jac[] = {J.data()};
    ASSERT_TRUE(cost.Evaluate(params, r.data(), jac));
    EXPECT_LT((r - (prior.r0 + prior.L * d)).norm(), 1e-12) << x.transpose();
    EXPECT_NEAR((J - prior.L).norm(), 0.0, 0.0) << x.transpose();  // fixed, not relinearised
  }
  // Past +pi: the wrapped difference (0.083 rad), not the raw one (-6.2 rad).
  const Eigen::Vector3d past(xb(0), xb(1), -3.1);
  const double* pp[] = {past.data()};
  Eigen::Vector3d r_past;
  ASSERT_TRUE(cost.Evaluate(pp, r_past.data(), nullptr));
  EXPECT_LT((r_past - prior.r0).norm(), 0.1 * prior.L.norm());
}

}  // namespace
}  // namespace ofsfuse::solver
