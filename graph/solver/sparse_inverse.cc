#include "graph/solver/sparse_inverse.h"

#include <algorithm>

#include "graph/solver/huge_pages.h"

namespace ofsfuse::solver {

bool SparseInverse::Compute(const SpMat& L, const Eigen::VectorXd& D) {
  ok_ = false;
  const int n = static_cast<int>(D.size());
  if (!(D.array() > 0.0).all()) return false;
  col_ptr_.assign(n + 1, 0);
  row_.clear();
  row_.reserve(L.nonZeros());
  AdviseHugePagesFor(row_.data(), row_.capacity());
  std::vector<double> l_val;
  l_val.reserve(L.nonZeros());
  AdviseHugePagesFor(l_val.data(), l_val.capacity());
  for (int i = 0; i < n; ++i) {
    for (SpMat::InnerIterator it(L, i); it; ++it) {
      if (it.row() > i) {
        row_.push_back(it.row());
        l_val.push_back(it.value());
      }
    }
    col_ptr_[i + 1] = static_cast<int>(row_.size());
  }
  if (val_.capacity() < row_.size()) {
    val_ = std::vector<double>();
    val_.reserve(row_.size());
    AdviseHugePagesFor(val_.data(), val_.capacity());
  }
  val_.assign(row_.size(), 0.0);
  diag_.assign(n, 0.0);
  ok_ = true;  // At() reads the entries computed so far
  for (int i = n - 1; i >= 0; --i) {
    const int p0 = col_ptr_[i], p1 = col_ptr_[i + 1];
    // Where each pair of column i's rows sits: pos_[k c + l] = the entry of Z(R_max, R_min)
    // for rows R = row_[p0..p1) (each R_k's column merged once with the rows after it; -1
    // outside the pattern, which the clique property rules out for a true factor). The same
    // values At() would find by a binary search per term, read in the same order.
    const int c = p1 - p0;
    pos_.resize(static_cast<size_t>(c) * c);
    for (int k = 0; k < c; ++k) {
      const int a = row_[p0 + k];
      int q = col_ptr_[a];
      const int q1 = col_ptr_[a + 1];
      for (int l = k + 1; l < c; ++l) {
        const int b = row_[p0 + l];
        while (q < q1 && row_[q] < b) ++q;
        const int at = q < q1 && row_[q] == b ? q : -1;
        pos_[static_cast<size_t>(k) * c + l] = at;
        pos_[static_cast<size_t>(l) * c + k] = at;
      }
    }
    for (int pj = p1 - 1; pj >= p0; --pj) {
      const int l = pj - p0;
      const int j = row_[pj];
      const int* pl = pos_.data() + static_cast<size_t>(l) * c;
      double s = 0.0;
      for (int k = 0; k < c; ++k) {
        const double z = k == l ? diag_[j] : (pl[k] >= 0 ? val_[pl[k]] : 0.0);
        s += l_val[p0 + k] * z;
      }
      val_[pj] = -s;
    }
    double s = 0.0;
    for (int pk = p0; pk < p1; ++pk) s += l_val[pk] * val_[pk];
    diag_[i] = 1.0 / D(i) - s;
  }
  return true;
}

double SparseInverse::At(int a, int b, bool* in_pattern) const {
  if (a == b) return diag_[a];
  if (a < b) std::swap(a, b);
  const auto first = row_.begin() + col_ptr_[b], last = row_.begin() + col_ptr_[b + 1];
  const auto it = std::lower_bound(first, last, a);
  if (it != last && *it == a) return val_[it - row_.begin()];
  if (in_pattern != nullptr) *in_pattern = false;
  return 0.0;
}

}  // namespace ofsfuse::solver
