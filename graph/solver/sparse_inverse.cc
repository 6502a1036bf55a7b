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
    for (int pj = p1 - 1; pj >= p0; --pj) {
      const int j = row_[pj];
      double s = 0.0;
      for (int pk = p0; pk < p1; ++pk) s += l_val[pk] * At(row_[pk], j);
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
