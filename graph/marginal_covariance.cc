#include "graph/marginal_covariance.h"

#include <algorithm>

#include <ceres/ceres.h>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

namespace ofsfuse::graph {

bool MarginalCovariances(ceres::Problem& problem, const std::vector<double*>& blocks,
                         const std::vector<int>& sizes, int num_threads,
                         std::vector<Eigen::MatrixXd>* cov) {
  ceres::Problem::EvaluateOptions eval;
  eval.parameter_blocks = blocks;
  eval.apply_loss_function = true;
  eval.num_threads = num_threads;
  ceres::CRSMatrix crs;
  if (!problem.Evaluate(eval, nullptr, nullptr, nullptr, &crs)) return false;

  using SpMat = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
  const Eigen::Map<const Eigen::SparseMatrix<double, Eigen::RowMajor, int>> J(
      crs.num_rows, crs.num_cols, static_cast<int>(crs.values.size()), crs.rows.data(),
      crs.cols.data(), crs.values.data());
  const SpMat Jc = J;
  const SpMat H = (Jc.transpose() * Jc).pruned();
  Eigen::SimplicialLDLT<SpMat, Eigen::Lower, Eigen::AMDOrdering<int>> ldlt(H);
  if (ldlt.info() != Eigen::Success) return false;
  const Eigen::VectorXd D = ldlt.vectorD();
  const int n = static_cast<int>(H.rows());
  if (!(D.array() > 0.0).all()) return false;

  // Strictly lower L in CSC with sorted rows (the up-looking factorisation appends rows in
  // increasing order).
  const SpMat& L = ldlt.matrixL().nestedExpression();
  std::vector<int> col_ptr(n + 1, 0), row;
  std::vector<double> l_val;
  for (int i = 0; i < n; ++i) {
    for (SpMat::InnerIterator it(L, i); it; ++it) {
      if (it.row() > i) {
        row.push_back(it.row());
        l_val.push_back(it.value());
      }
    }
    col_ptr[i + 1] = static_cast<int>(row.size());
  }
  std::vector<double> z_val(row.size(), 0.0), z_diag(n, 0.0);
  // Z_ab with a > b: entry a of column b (inside the pattern by the clique property).
  auto z_at = [&](int a, int b) -> double {
    if (a == b) return z_diag[a];
    if (a < b) std::swap(a, b);
    const auto first = row.begin() + col_ptr[b], last = row.begin() + col_ptr[b + 1];
    const auto it = std::lower_bound(first, last, a);
    return (it != last && *it == a) ? z_val[it - row.begin()] : 0.0;
  };
  for (int i = n - 1; i >= 0; --i) {
    const int p0 = col_ptr[i], p1 = col_ptr[i + 1];
    for (int pj = p1 - 1; pj >= p0; --pj) {
      const int j = row[pj];
      double s = 0.0;
      for (int pk = p0; pk < p1; ++pk) s += l_val[pk] * z_at(row[pk], j);
      z_val[pj] = -s;
    }
    double s = 0.0;
    for (int pk = p0; pk < p1; ++pk) s += l_val[pk] * z_val[pk];
    z_diag[i] = 1.0 / D(i) - s;
  }

  // H^-1(a, b) = Z(perm(a), perm(b)) with P H P^T = L D L^T.
  const Eigen::VectorXi& perm = ldlt.permutationP().indices();
  cov->resize(blocks.size());
  int offset = 0;
  for (size_t b = 0; b < blocks.size(); ++b) {
    const int m = sizes[b];
    Eigen::MatrixXd& C = (*cov)[b];
    C.resize(m, m);
    for (int r = 0; r < m; ++r) {
      for (int c = 0; c < m; ++c) C(r, c) = z_at(perm(offset + r), perm(offset + c));
    }
    offset += m;
  }
  return true;
}

}  // namespace ofsfuse::graph
