// The same solver::Problem solved by Ceres (SPARSE_NORMAL_CHOLESKY, SuiteSparse when built
// with it): the cross-check of SparseLm and the `--solver ceres` option. Blocks are added in
// problem order, terms in problem order; kSe2 blocks get factors/se2_manifold.h. Costs and
// losses are borrowed, never owned.
#pragma once

#include <Eigen/Core>
#include <ostream>
#include <string>
#include <vector>

#include "graph/solver/problem.h"
#include "graph/solver/sparse_lm.h"

namespace ofsfuse::solver {

struct CeresOptions {
  int max_iterations = 50;
  double function_tolerance = 1e-6;
  // true: eliminate in problem order (the banded time order); false: Ceres' AMD.
  bool problem_order = false;
  int num_threads = 2;
  std::ostream* progress = nullptr;  // one line per iteration, as SparseLm's
  std::string progress_prefix = "ceres";
};

// Solves in place; the summary in SparseLm's terms (rank_deficient is not checked).
SparseLmSummary SolveWithCeres(const Problem& problem, const CeresOptions& options);

// ceres::Covariance (SPARSE_QR) of every block, tangent space, robust loss applied with Ceres'
// corrector: the independent reference for graph/solver/sparse_inverse.h on short problems
// (quadratic in their length). false when Ceres reports the Jacobian rank deficient.
bool CeresCovariance(const Problem& problem, int num_threads, std::vector<Eigen::MatrixXd>* cov);

}  // namespace ofsfuse::solver
