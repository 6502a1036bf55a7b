// Marginalization of leaving states into a linear prior (DESIGN.md "Online smoother"; the
// scheme of VINS-Mono's MarginalizationInfo and OKVIS' MarginalizationError).
//
// Given factors f_j(x) touching the states m (to marginalize) and k (kept), linearised at x_bar:
//   r_j(x_bar [+] d) ~ r_j + J_j d,   H = sum J_j^T J_j,   g = sum J_j^T r_j
// the Schur complement onto k is
//   H* = H_kk - H_km H_mm^+ H_mk,    g* = g_k - H_km H_mm^+ g_m
// (H_mm^+ the eigen-thresholded pseudo-inverse). H* = U S U^T with eigenvalues below the
// threshold dropped gives the prior
//   r(x_k) = r0 + L (x_k [-] x_bar_k),   L = S^(1/2) U^T,   r0 = S^(-1/2) U^T g*
// whose cost 0.5 |r|^2 equals, up to a constant, the linearised cost minimised over m. L and x_bar
// stay fixed (first-estimate Jacobians): later solves move x_k, never the prior's linearisation.
//
// Blocks are [x, y, yaw] poses (the Se2Manifold chart: x [-] x_bar additive, yaw difference
// wrapped) or plain vectors (bias nodes). In both charts the plus-Jacobian is the identity, so
// a cost function's ambient Jacobian is its tangent Jacobian.
#pragma once

#include <memory>
#include <set>
#include <vector>

#include <ceres/cost_function.h>
#include <ceres/loss_function.h>
#include <Eigen/Core>

namespace ofsfuse::graph {

enum class BlockKind { kPose, kVector };

struct BlockInfo {
  double* data = nullptr;
  int size = 0;  // ambient = tangent size
  BlockKind kind = BlockKind::kVector;
};

// x [-] x_bar of one block (yaw wrapped for poses).
Eigen::VectorXd BlockMinus(BlockKind kind, const double* x, const Eigen::VectorXd& x_bar);

// The linear prior r0 + L (x [-] x_bar) on the kept blocks. An empty prior (no blocks) is valid
// and adds nothing.
struct LinearPrior {
  std::vector<BlockInfo> blocks;
  std::vector<Eigen::VectorXd> x_bar;  // linearisation point per block
  Eigen::VectorXd r0;                  // rank(H*) rows
  Eigen::MatrixXd L;                   // rank(H*) x sum(block sizes)
  int dropped_eigenvalues = 0;         // directions of H* below the threshold (no information)
  bool empty() const { return blocks.empty() || r0.size() == 0; }
};

// The prior as a Ceres cost function, parameter blocks in LinearPrior::blocks order.
class LinearPriorCostFunction final : public ceres::CostFunction {
 public:
  explicit LinearPriorCostFunction(LinearPrior prior);
  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override;
  const LinearPrior& prior() const { return prior_; }

 private:
  LinearPrior prior_;
};

// One factor to marginalize. cost is not owned; loss may be null. Its blocks must all appear in
// the block table passed to Marginalize.
struct FactorToMarginalize {
  const ceres::CostFunction* cost = nullptr;
  const ceres::LossFunction* loss = nullptr;
  std::vector<double*> blocks;
};

struct MarginalizationOptions {
  // Eigenvalues of H_mm and H* at or below eigen_threshold * max(1, largest eigenvalue) are
  // taken as zero (no information in that direction): the prior then has fewer rows than
  // states, and an unobservable direction (a stationary robot's scale bias, a sensor that never
  // reported) gets no false information. 1e-12 relative: far below any real information here
  // (a 1 m pose prior is 1, a count residual of 0.5 counts per 0.5 mm is ~1e7 per m^2).
  double eigen_threshold = 1e-12;
};

// Linearises every factor at the blocks' current values except those listed in x_bar_override
// (the FEJ points of blocks an earlier prior already fixed), applies the robust loss as the
// first-order corrector sqrt(rho'(|r|^2)) (r, J scaled), and returns the Schur prior on the
// blocks that are touched and not in `marginalized`. `blocks` lists every block any factor
// touches (with its kind); x_bar_override maps a block to its linearisation point.
LinearPrior Marginalize(const std::vector<FactorToMarginalize>& factors,
                        const std::vector<BlockInfo>& blocks,
                        const std::set<const double*>& marginalized,
                        const std::vector<std::pair<const double*, Eigen::VectorXd>>& x_bar_override,
                        const MarginalizationOptions& options = {});

}  // namespace ofsfuse::graph
