#include "graph/marginalization.h"

#include <random>
#include <set>

#include <ceres/ceres.h>
#include <Eigen/Dense>
#include <gtest/gtest.h>

#include "core/se2.h"

namespace ofsfuse::graph {
namespace {

// r = sum_b A_b x_b - z (already whitened): a linear-Gaussian factor on 2-vector blocks.
class LinearFactor final : public ceres::CostFunction {
 public:
  LinearFactor(std::vector<Eigen::MatrixXd> A, Eigen::VectorXd z) : A_(std::move(A)), z_(z) {
    set_num_residuals(static_cast<int>(z_.size()));
    for (const auto& a : A_) mutable_parameter_block_sizes()->push_back(static_cast<int>(a.cols()));
  }
  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override {
    Eigen::Map<Eigen::VectorXd> r(residuals, z_.size());
    r = -z_;
    for (size_t b = 0; b < A_.size(); ++b) {
      r += A_[b] * Eigen::Map<const Eigen::VectorXd>(x[b], A_[b].cols());
      if (jacobians && jacobians[b]) {
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            jacobians[b], A_[b].rows(), A_[b].cols()) = A_[b];
      }
    }
    return true;
  }

 private:
  std::vector<Eigen::MatrixXd> A_;
  Eigen::VectorXd z_;
};

struct Chain {
  std::vector<std::array<double, 2>> x;
  std::vector<std::unique_ptr<LinearFactor>> factors;
  std::vector<std::vector<int>> factor_blocks;
};

// Five 2-vector states: an absolute factor on x0, relative factors x_i -> x_i+1, a factor on
// (x0, x2) (fill-in across the marginalized set), absolute factors on x3.
Chain MakeChain(std::uint32_t seed) {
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
    for (size_t b = 0; b < blocks.size(); ++b) A.push_back(rnd(2, 2) + 2 * Eigen::MatrixXd::Identity(2, 2));
    c.factors.push_back(std::make_unique<LinearFactor>(A, rnd(2, 1)));
    c.factor_blocks.push_back(blocks);
  };
  add({0});
  for (int i = 0; i + 1 < 5; ++i) add({i, i + 1});
  add({0, 2});
  add({3});
  return c;
}

std::vector<Eigen::Vector2d> SolveLinear(Chain& c, const LinearPriorCostFunction* prior,
                                         const std::set<int>& skip_blocks) {
  ceres::Problem::Options po;
  po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  for (size_t f = 0; f < c.factors.size(); ++f) {
    bool skip = false;
    std::vector<double*> blocks;
    for (int b : c.factor_blocks[f]) {
      skip |= skip_blocks.count(b) > 0;
      blocks.push_back(c.x[b].data());
    }
    if (!skip) problem.AddResidualBlock(c.factors[f].get(), nullptr, blocks);
  }
  if (prior != nullptr) {
    std::vector<double*> blocks;
    for (const BlockInfo& b : prior->prior().blocks) blocks.push_back(b.data);
    problem.AddResidualBlock(const_cast<LinearPriorCostFunction*>(prior), nullptr, blocks);
  }
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::DENSE_QR;
  so.function_tolerance = so.gradient_tolerance = so.parameter_tolerance = 1e-16;
  so.max_num_iterations = 20;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  std::vector<Eigen::Vector2d> out;
  for (const auto& x : c.x) out.emplace_back(x[0], x[1]);
  return out;
}

TEST(Marginalization, SchurPriorReproducesTheFullSolutionOfALinearProblem) {
  for (std::uint32_t seed = 1; seed <= 5; ++seed) {
    Chain full = MakeChain(seed);
    const std::vector<Eigen::Vector2d> x_full = SolveLinear(full, nullptr, {});

    // Marginalize x0 and x1 at an arbitrary linearisation point (linear: any point is exact).
    Chain c = MakeChain(seed);
    for (auto& x : c.x) x = {0.3, -0.7};
    std::vector<BlockInfo> table;
    for (auto& x : c.x) table.push_back({x.data(), 2, BlockKind::kVector});
    std::set<const double*> marg{c.x[0].data(), c.x[1].data()};
    std::vector<FactorToMarginalize> to_marg;
    for (size_t f = 0; f < c.factors.size(); ++f) {
      bool touches = false;
      std::vector<double*> blocks;
      for (int b : c.factor_blocks[f]) {
        touches |= b <= 1;
        blocks.push_back(c.x[b].data());
      }
      if (touches) to_marg.push_back({c.factors[f].get(), nullptr, blocks});
    }
    const LinearPrior prior = Marginalize(to_marg, table, marg, {});
    ASSERT_EQ(prior.blocks.size(), 1u);  // only x2 is touched by the eliminated factors
    EXPECT_EQ(prior.dropped_eigenvalues, 0);
    const LinearPriorCostFunction prior_cost(prior);
    const std::vector<Eigen::Vector2d> x_red = SolveLinear(c, &prior_cost, {0, 1});
    for (int i = 2; i < 5; ++i) {
      EXPECT_NEAR((x_red[i] - x_full[i]).norm(), 0.0, 1e-9) << "seed " << seed << " x" << i;
    }
  }
}

TEST(Marginalization, UnobservableDirectionIsDroppedNotInvented) {
  // x0 is tied to x1 by a relative factor only and nothing else knows x1: marginalizing x0
  // leaves no information on x1 (H* = 0), so the prior must have no rows.
  std::array<double, 2> x0{0.0, 0.0}, x1{1.0, 2.0};
  LinearFactor rel({Eigen::MatrixXd::Identity(2, 2), -Eigen::MatrixXd::Identity(2, 2)},
                   Eigen::Vector2d(0.5, -0.5));
  const LinearPrior prior =
      Marginalize({{&rel, nullptr, {x0.data(), x1.data()}}},
                  {{x0.data(), 2, BlockKind::kVector}, {x1.data(), 2, BlockKind::kVector}},
                  {x0.data()}, {});
  EXPECT_EQ(prior.r0.size(), 0);
  EXPECT_EQ(prior.dropped_eigenvalues, 2);
  EXPECT_TRUE(prior.empty());
}

TEST(Marginalization, PoseBlocksUseTheWrappedChartAndFixedJacobian) {
  // A pose prior on a pose block marginalized through a relative factor: the prior residual
  // must be r0 + L (x [-] x_bar) with the yaw difference wrapped, and L fixed.
  std::array<double, 3> p{0.0, 0.0, 3.1};
  LinearPrior prior;
  prior.blocks = {{p.data(), 3, BlockKind::kPose}};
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
}  // namespace ofsfuse::graph
