// Entries of H^-1 on the pattern of its sparse LDL^T factor (Takahashi et al. 1973; Erisman &
// Tinney 1975): the marginal covariances of a Gauss-Newton Hessian without forming H^-1.
//   Z_ji = -sum_{k in L(:,i)} L_ki Z_kj  (j in L(:,i), descending),
//   Z_ii = 1/D_i - sum_{k in L(:,i)} L_ki Z_ki,
// which needs only entries inside the pattern (its clique property). Cost O(sum_i c_i^2 log c_i),
// c_i = nnz of column i of L: linear in the log for the smoothers' banded chains. The one
// implementation of the recursion: the batch smoother, the window and the Ceres cross-check
// all take their covariances from here.
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <vector>

namespace ofsfuse::solver {

class SparseInverse {
 public:
  using SpMat = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
  // L: the unit lower factor, column major with sorted row indices (its diagonal, stored or
  // not, is ignored); D: the diagonal. Returns false (and holds nothing) when some D_i <= 0
  // (H not positive definite).
  bool Compute(const SpMat& L, const Eigen::VectorXd& D);
  // Z(a, b) in the factor's (permuted) numbering. Outside the pattern of L the value is not
  // known: 0 is returned and *in_pattern (when given) set to false.
  double At(int a, int b, bool* in_pattern = nullptr) const;
  bool ok() const { return ok_; }

 private:
  bool ok_ = false;
  std::vector<int> col_ptr_, row_;
  std::vector<double> val_, diag_;
  std::vector<int> pos_;  // Compute(): per column, where its row pairs' entries are
};

}  // namespace ofsfuse::solver
