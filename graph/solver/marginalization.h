// Marginalization of leaving blocks into a linear prior (DESIGN.md "Online smoother"; the
// scheme of VINS-Mono's MarginalizationInfo and OKVIS' MarginalizationError).
//
// Given the terms f_j(x) touching the blocks m (to marginalize) and k (kept), linearised at
// x_bar with the robust weight of graph/solver/problem.h:
//   r_j(x_bar [+] d) ~ r_j + J_j d,   H = sum J_j^T J_j,   g = sum J_j^T r_j
// the Schur complement onto k is
//   H* = H_kk - H_km H_mm^+ H_mk,    g* = g_k - H_km H_mm^+ g_m
// and H* = U S U^T with the directions without information dropped gives the prior
//   r(x_k) = r0 + L (x_k [-] x_bar_k),   L = S^(1/2) U^T,   r0 = S^(-1/2) U^T g*
// whose cost 0.5 |r|^2 equals, up to a constant, the linearised cost minimised over m. L and
// x_bar stay fixed (first-estimate Jacobians).
//
// Unit independence: H mixes metres, radians, counts/s and scale, so a threshold relative to
// the largest eigenvalue of H would depend on the units. Both eigen-splits run on Jacobi-scaled
// matrices D^-1/2 A D^-1/2, D = diag(H_mm) for H_mm and D = diag(H_kk) for H* (the information
// the kept states had before the complement), which do not change with the units; a direction
// is dropped when its scaled eigenvalue is below eigen_threshold.
#pragma once

#include <ceres/cost_function.h>

#include <Eigen/Core>
#include <optional>
#include <vector>

#include "graph/solver/problem.h"

namespace ofsfuse::solver {

// The linear prior r0 + L (x [-] x_bar) on the kept blocks. An empty prior (no blocks or no
// rows) adds nothing.
struct LinearPrior {
  std::vector<int> blocks;             // indices into the problem given to Marginalize
  std::vector<Chart> charts;           // per block
  std::vector<Eigen::VectorXd> x_bar;  // linearisation point per block
  Eigen::VectorXd r0;                  // rank(H*) rows
  Eigen::MatrixXd L;                   // rank(H*) x sum(block sizes)
  int dropped_eigenvalues = 0;         // directions of H* without information
  bool empty() const { return blocks.empty() || r0.size() == 0; }
};

// The prior as a cost function, parameter blocks in LinearPrior::blocks order.
class LinearPriorCostFunction final : public ceres::CostFunction {
 public:
  explicit LinearPriorCostFunction(LinearPrior prior);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;
  const LinearPrior& prior() const { return prior_; }

 private:
  LinearPrior prior_;
};

struct MarginalizationOptions {
  // Scaled eigenvalues (see above) at or below this are taken as zero: the prior then has
  // fewer rows than states, and an unobservable direction (a stationary robot's scale bias, a
  // sensor that never reported) gets no false information. Default 1e-10: the scaled matrix
  // has unit diagonal, so this is a condition number of 1e10, far beyond any information the
  // smoothers' states carry and far above the rounding of a dense eigen-solve (~1e-15).
  double eigen_threshold = 1e-10;
};

// Linearises every term of `problem` at x_bar (the blocks' current values, or x_bar_override
// for blocks that have one: the FEJ points of blocks an earlier prior already fixed) and
// returns the Schur prior on the blocks not marked in `marginalize` (one flag per block of
// the problem). Every block of the problem must be touched by some term. Kept blocks appear
// in the prior in block order.
LinearPrior Marginalize(const Problem& problem, const std::vector<bool>& marginalize,
                        const std::vector<std::optional<Eigen::VectorXd>>& x_bar_override,
                        const MarginalizationOptions& options = {});

}  // namespace ofsfuse::solver
