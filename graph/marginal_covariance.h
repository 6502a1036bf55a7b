// Marginal covariances of selected parameter blocks of a solved ceres::Problem, from the sparse
// inverse subset of the Gauss-Newton Hessian (Takahashi et al. 1973; Erisman & Tinney 1975).
//
// Why not ceres::Covariance: its SPARSE_QR path back-substitutes one column of R per requested
// tangent dimension through the whole factor, O(n * nnz(R)) -- quadratic in the log length
// (hours for the 1-hour 100 Hz log). Here: H = J^T J (tangent space, robust loss applied as in
// the solve), H P = L D L^T with AMD ordering (Eigen SimplicialLDLT), then the entries of H^-1 on
// the pattern of L by the recurrence
//   Z_ji = -sum_{k in L(:,i)} L_ki Z_kj  (j in L(:,i), descending),
//   Z_ii = 1/D_i - sum_{k in L(:,i)} L_ki Z_ki,
// which needs only entries inside the pattern. Cost O(sum_i c_i^2 log c_i), c_i = nnz of column
// i of L: linear in the log for the smoother's banded chain (plus bias nodes). Memory: J, H, L.
#pragma once

#include <vector>

#include <Eigen/Core>

namespace ceres {
class Problem;
}

namespace ofsfuse::graph {

// blocks: every parameter block of the problem that is not constant, in any order (all must be
// listed: H is the full Hessian); sizes: their tangent sizes. Fills cov[b] with the tangent-space
// marginal covariance of blocks[b] (sizes[b] x sizes[b]). Returns false when H is singular.
bool MarginalCovariances(ceres::Problem& problem, const std::vector<double*>& blocks,
                         const std::vector<int>& sizes, int num_threads,
                         std::vector<Eigen::MatrixXd>* cov);

}  // namespace ofsfuse::graph
