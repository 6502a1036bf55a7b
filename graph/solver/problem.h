// A least-squares problem as the solvers see it: parameter blocks by index, terms (a cost
// function, an optional robust loss, the indices of the blocks it reads). No pointers identify
// anything: the block order is the elimination order, and every loop and every sum runs over
// blocks and terms by index, so a solve repeats bit for bit on any allocator and any build.
// graph::FactorGraph (the store) produces one of these for each solve.
#pragma once

#include <ceres/cost_function.h>
#include <ceres/loss_function.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <vector>

#include "factors/grouped_cost_function.h"

namespace ofsfuse::solver {

// The chart of a block: how a tangent step is applied and how two values differ.
//   kEuclidean: x + d;  kSe2: [x, y, yaw] with (x + dx, y + dy, WrapAngle(yaw + dyaw))
//   (factors/se2_manifold.h). In both the plus-Jacobian is the identity, so a cost function's
// ambient Jacobian is its tangent Jacobian.
enum class Chart { kEuclidean, kSe2 };

// Grouped terms (one robust-loss unit per group): factors/grouped_cost_function.h.
using factors::GroupedCostFunction;

struct Block {
  double* x = nullptr;  // values, owned by the caller (the store)
  int size = 0;         // ambient = tangent size
  Chart chart = Chart::kEuclidean;
};

class Problem {
 public:
  int AddBlock(double* x, int size, Chart chart) {
    blocks_.push_back({x, size, chart});
    return static_cast<int>(blocks_.size()) - 1;
  }
  // cost and loss are not owned (loss may be null); block indices in the cost function's
  // parameter order.
  int AddTerm(const ceres::CostFunction* cost, const ceres::LossFunction* loss, const int* blocks,
              int n_blocks) {
    grouped_.push_back(0);
    cost_.push_back(cost);
    loss_.push_back(loss);
    term_blocks_.insert(term_blocks_.end(), blocks, blocks + n_blocks);
    term_ptr_.push_back(static_cast<int>(term_blocks_.size()));
    return static_cast<int>(cost_.size()) - 1;
  }
  int AddTerm(const ceres::CostFunction* cost, const ceres::LossFunction* loss,
              const std::vector<int>& blocks) {
    return AddTerm(cost, loss, blocks.data(), static_cast<int>(blocks.size()));
  }
  // A grouped term (the loss applies per group; GroupedCostFunction).
  int AddGroupedTerm(const GroupedCostFunction* cost, const ceres::LossFunction* loss,
                     const int* blocks, int n_blocks) {
    const int t = AddTerm(cost, loss, blocks, n_blocks);
    grouped_.back() = 1;
    return t;
  }
  void Reserve(size_t blocks, size_t terms) {
    blocks_.reserve(blocks);
    cost_.reserve(terms);
    grouped_.reserve(terms);
    loss_.reserve(terms);
    term_ptr_.reserve(terms + 1);
    term_blocks_.reserve(3 * terms);
  }

  int num_blocks() const { return static_cast<int>(blocks_.size()); }
  int num_terms() const { return static_cast<int>(cost_.size()); }
  const Block& block(int b) const { return blocks_[b]; }
  const std::vector<Block>& blocks() const { return blocks_; }
  const ceres::CostFunction* cost(int t) const { return cost_[t]; }
  const ceres::LossFunction* loss(int t) const { return loss_[t]; }
  // Term t's groups; null for an ordinary term (one group: every row, every block).
  const GroupedCostFunction* grouped(int t) const {
    return grouped_[t] ? static_cast<const GroupedCostFunction*>(cost_[t]) : nullptr;
  }
  int term_size(int t) const { return term_ptr_[t + 1] - term_ptr_[t]; }
  const int* term_blocks(int t) const { return term_blocks_.data() + term_ptr_[t]; }

 private:
  std::vector<Block> blocks_;
  std::vector<const ceres::CostFunction*> cost_;
  std::vector<const ceres::LossFunction*> loss_;
  std::vector<unsigned char> grouped_;  // per term: 1 for a GroupedCostFunction
  std::vector<int> term_ptr_{0};
  std::vector<int> term_blocks_;
};

// The robust-loss correction every solver, the marginalization and the covariance use (one
// rule everywhere): a term's cost is 0.5 rho(|r|^2) and its residual and Jacobian are scaled
// by w = sqrt(rho'(|r|^2)) (the first-order corrector; Ceres' corrector without its curvature
// term, as VINS and Basalt do). Same stationary points as the full corrector; the Hessian
// omits the rho'' term, which only matters past the loss' knee. Returns the cost; *w the
// weight (1 without a loss).
inline double RobustCost(const ceres::LossFunction* loss, double squared_norm, double* w) {
  if (loss == nullptr) {
    *w = 1.0;
    return 0.5 * squared_norm;
  }
  double rho[3];
  loss->Evaluate(squared_norm, rho);
  *w = std::sqrt(std::max(rho[1], 0.0));
  return 0.5 * rho[0];
}

// x [-] x_bar of one block (yaw wrapped for kSe2).
Eigen::VectorXd BlockMinus(Chart chart, const double* x, const Eigen::VectorXd& x_bar);
// x <- x [+] d.
void BlockPlus(Chart chart, int size, const double* d, double* x);

}  // namespace ofsfuse::solver
