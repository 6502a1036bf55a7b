// SparseLm's in-order LDL^T (graph/solver/sparse_lm.h, InOrderLdlt): Eigen's simplicial LDL^T
// with the pattern of each row of L recorded once, so a refactorization with the same structure
// skips the elimination-tree walks.
#include <algorithm>
#include <vector>

#include "graph/solver/huge_pages.h"
#include "graph/solver/sparse_lm.h"

namespace ofsfuse::solver {

void SparseLm::InOrderLdlt::AdviseL() {
  AdviseHugePagesFor(m_matrix.valuePtr(), static_cast<size_t>(m_matrix.nonZeros()));
  AdviseHugePagesFor(m_matrix.innerIndexPtr(), static_cast<size_t>(m_matrix.nonZeros()));
}

void SparseLm::InOrderLdlt::RecordRowPatterns(const SpMat& ap) {
  const int n = static_cast<int>(ap.cols());
  const int* Lp = m_matrix.outerIndexPtr();
  int* Li = m_matrix.innerIndexPtr();
  std::vector<int> tags(n), pattern(n), cnt(n, 0);
  row_ptr_.assign(n + 1, 0);
  row_cols_.clear();
  row_cols_.reserve(static_cast<size_t>(m_matrix.nonZeros()));
  for (int k = 0; k < n; ++k) {
    int top = n;
    tags[k] = k;
    for (SpMat::InnerIterator it(ap, k); it; ++it) {
      int i = static_cast<int>(it.index());
      if (i > k) continue;
      int len = 0;
      for (; tags[i] != k; i = m_parent[i]) {
        pattern[len++] = i;
        tags[i] = k;
      }
      while (len > 0) pattern[--top] = pattern[--len];
    }
    for (; top < n; ++top) {
      const int i = pattern[top];
      Li[Lp[i] + cnt[i]++] = k;
      row_cols_.push_back(i);
    }
    row_ptr_[k + 1] = static_cast<int>(row_cols_.size());
  }
  count_.resize(n);
  y_.assign(n, 0.0);
}

// Eigen's SimplicialCholeskyBase::factorize_preordered<true> (Eigen 3.4) with the pattern of
// each row read from RecordRowPatterns instead of walked: the same scatter, the same updates in
// the same order, so L and D are bit for bit those of factorize().
void SparseLm::InOrderLdlt::Factor(const SpMat& ap) {
  const int n = static_cast<int>(ap.cols());
  const int* Lp = m_matrix.outerIndexPtr();
  const int* Li = m_matrix.innerIndexPtr();
  double* Lx = m_matrix.valuePtr();
  double* y = y_.data();  // zero between rows: each entry is cleared when it is used
  std::fill(count_.begin(), count_.end(), 0);
  m_diag.resize(n);
  bool ok = true;
  for (int k = 0; k < n; ++k) {
    y[k] = 0.0;
    for (SpMat::InnerIterator it(ap, k); it; ++it) {
      if (it.index() <= k) y[it.index()] += it.value();
    }
    double d = y[k] * m_shiftScale + m_shiftOffset;
    y[k] = 0.0;
    for (int e = row_ptr_[k]; e < row_ptr_[k + 1]; ++e) {
      const int i = row_cols_[e];
      const double yi = y[i];
      y[i] = 0.0;
      const double l_ki = yi / m_diag[i];
      const int p2 = Lp[i] + count_[i]++;
      for (int p = Lp[i]; p < p2; ++p) y[Li[p]] -= Lx[p] * yi;
      d -= l_ki * yi;
      Lx[p2] = l_ki;
    }
    m_diag[k] = d;
    if (d == 0.0) {
      ok = false;
      // Eigen stops here too; the rows after k keep stale values, and y must be zero again
      std::fill(y_.begin(), y_.end(), 0.0);
      break;
    }
  }
  m_info = ok ? Eigen::Success : Eigen::NumericalIssue;
  m_factorizationIsOk = true;
}

}  // namespace ofsfuse::solver
