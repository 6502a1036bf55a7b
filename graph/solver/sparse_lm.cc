#include "graph/solver/sparse_lm.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "core/stop.h"
#include "graph/solver/huge_pages.h"
#include "graph/solver/jtj_kernels.h"

namespace ofsfuse::solver {

namespace {

// v->reserve(n), the new storage advised for huge pages before anything touches it.
template <class T>
void ReserveHuge(std::vector<T>* v, size_t n) {
  if (v->capacity() >= n) return;
  v->reserve(n);
  AdviseHugePagesFor(v->data(), n);
}

// The units of term t: each group of a grouped term, or the whole term (rows 0..nr, every
// block). fn(first_row, rows, in) with in(i): whether the unit reads the term's i-th block.
template <class Fn>
void ForEachUnit(const Problem& p, int t, int nr, const Fn& fn) {
  const GroupedCostFunction* gc = p.grouped(t);
  if (gc == nullptr) {
    fn(0, nr, [](int) { return true; });
    return;
  }
  for (int u = 0; u < gc->num_groups(); ++u) {
    const GroupedCostFunction::Group grp = gc->group(u);
    fn(grp.first_row, grp.rows, [m = grp.block_mask](int i) { return ((m >> i) & 1u) != 0; });
  }
}

}  // namespace

SparseLm::SparseLm(const Problem& problem, bool keep_for_reuse) : keep_for_reuse_(keep_for_reuse) {
  Reset(problem);
}

void SparseLm::Factorize() {
  if (ldlt_.has_row_patterns()) {
    ldlt_.Factor(H_);
  } else {
    ldlt_.factorize(H_);
  }
}

bool SparseLm::Reset(const Problem& problem) {
  problem_ = &problem;
  solved_ = false;
  have_marginals_ = false;
  const int nb = problem.num_blocks();
  new_offset_.assign(nb + 1, 0);
  for (int b = 0; b < nb; ++b) new_offset_[b + 1] = new_offset_[b] + problem.block(b).size;
  max_rows_ = 0;
  max_cols_ = 0;
  for (int t = 0; t < problem.num_terms(); ++t) {
    const int m = problem.term_size(t);
    const int* tb = problem.term_blocks(t);
    size_t cols = 0;
    for (int i = 0; i < m; ++i) {
      if (tb[i] < 0 || tb[i] >= nb) throw std::logic_error("SparseLm: term block out of range");
      cols += problem.block(tb[i]).size;
    }
    max_cols_ = std::max(max_cols_, cols);
    max_rows_ = std::max(max_rows_, problem.cost(t)->num_residuals());
  }
  const bool same_sizes = analysed_ && new_offset_ == offset_;
  bool reused = false;
  if (same_sizes && SameTerms(problem)) {
    reused = true;  // the same terms on the same blocks: pattern and scatter map as they are
  } else {
    BlockPattern(problem, &new_nbr_ptr_, &new_nbr_);
    reused = same_sizes && new_nbr_ptr_ == nbr_ptr_ && new_nbr_ == nbr_;
    if (!reused) {
      offset_.swap(new_offset_);
      nbr_ptr_.swap(new_nbr_ptr_);
      nbr_.swap(new_nbr_);
      dim_ = offset_[nb];
      BuildLayout();
      analysed_ = true;
      ++symbolic_analyses_;
    }
    BuildScatter(/*pattern_kept=*/reused);
  }
  BuildUnits();
  jac_buf_.resize(static_cast<size_t>(max_rows_) * max_cols_);
  r_buf_.resize(max_rows_);
  g_.resize(dim_);
  if (!keep_for_reuse_) {
    // One-shot: the key and the scratch go (the next Reset() analyses anew).
    for (std::vector<int>* v : {&nbr_ptr_, &nbr_, &prefix_, &term_key_, &new_offset_, &new_nbr_ptr_,
                                &new_nbr_, &count_, &raw_}) {
      std::vector<int>().swap(*v);
    }
    std::vector<size_t>().swap(start_);
    std::vector<size_t>().swap(fill_);
    std::vector<int>().swap(old_key_);
    std::vector<int>().swap(old_scatter_ptr_);
    std::vector<int>().swap(old_scatter_);
    analysed_ = false;
  }
  return reused;
}

// Only for a solver kept for reuse (the window: ~5 linearisations per Reset()); a one-shot
// solver (the batch: 1 M units on the 1-hour log, ~10 MB) reads the groups as it goes.
void SparseLm::BuildUnits() {
  const Problem& p = *problem_;
  unit_ptr_.clear();
  units_.clear();
  if (!keep_for_reuse_) return;
  unit_ptr_.assign(p.num_terms() + 1, 0);
  for (int t = 0; t < p.num_terms(); ++t) {
    if (const GroupedCostFunction* gc = p.grouped(t)) {
      for (int u = 0; u < gc->num_groups(); ++u) {
        const GroupedCostFunction::Group grp = gc->group(u);
        if (grp.rows <= 0 || grp.rows > 0xffff || grp.first_row < 0 || grp.first_row > 0xffff) {
          throw std::logic_error("SparseLm: a group's rows out of range");
        }
        units_.push_back({static_cast<uint16_t>(grp.first_row), static_cast<uint16_t>(grp.rows),
                          grp.block_mask});
      }
    } else {
      units_.push_back({0, 0, 0u});  // rows 0: the whole term, every block
    }
    unit_ptr_[t + 1] = static_cast<int>(units_.size());
  }
}

// term_key_ per term: its size m, its m blocks, then its number of groups (-1: not grouped)
// and each group's block mask (the scatter map has one entry per unit's upper block pair).
bool SparseLm::SameTerms(const Problem& p) const {
  size_t k = 0;
  for (int t = 0; t < p.num_terms(); ++t) {
    const int m = p.term_size(t);
    if (k + 2 + m > term_key_.size() || term_key_[k] != m) return false;
    if (!std::equal(p.term_blocks(t), p.term_blocks(t) + m, term_key_.begin() + k + 1)) {
      return false;
    }
    k += 1 + m;
    const GroupedCostFunction* gc = p.grouped(t);
    const int ng = gc == nullptr ? -1 : gc->num_groups();
    if (term_key_[k++] != ng) return false;
    for (int u = 0; u < ng; ++u) {
      if (k >= term_key_.size() ||
          term_key_[k++] != static_cast<int>(gc->group(u).block_mask)) {
        return false;
      }
    }
  }
  return k == term_key_.size();
}

// Block pattern of the upper triangle, as CSR over block columns: for each block column b, the
// blocks a <= b some term couples to it (b itself included), sorted. Flat arrays: a vector per
// block would be a million allocations on the 1-hour log.
void SparseLm::BlockPattern(const Problem& p, std::vector<int>* nbr_ptr, std::vector<int>* nbr) {
  const int nb = p.num_blocks();
  // Pass 1: count the (duplicated) couplings per column; pass 2: fill; then sort and
  // deduplicate each column's short list in place and compact.
  count_.assign(nb, 1);  // b itself
  for (int t = 0; t < p.num_terms(); ++t) {
    const int m = p.term_size(t);
    const int* tb = p.term_blocks(t);
    ForEachUnit(p, t, p.cost(t)->num_residuals(), [&](int, int, const auto& in) {
      for (int i = 0; i < m; ++i) {
        if (!in(i)) continue;
        for (int j = 0; j < m; ++j) count_[tb[j]] += in(j) && tb[i] < tb[j];
      }
    });
  }
  start_.assign(nb + 1, 0);
  for (int b = 0; b < nb; ++b) start_[b + 1] = start_[b] + count_[b];
  ReserveHuge(&raw_, start_[nb]);
  raw_.resize(start_[nb]);
  fill_.assign(start_.begin(), start_.end() - 1);
  for (int b = 0; b < nb; ++b) raw_[fill_[b]++] = b;
  for (int t = 0; t < p.num_terms(); ++t) {
    const int m = p.term_size(t);
    const int* tb = p.term_blocks(t);
    ForEachUnit(p, t, p.cost(t)->num_residuals(), [&](int, int, const auto& in) {
      for (int i = 0; i < m; ++i) {
        if (!in(i)) continue;
        for (int j = 0; j < m; ++j) {
          if (in(j) && tb[i] < tb[j]) raw_[fill_[tb[j]]++] = tb[i];
        }
      }
    });
  }
  nbr_ptr->assign(nb + 1, 0);
  nbr->clear();
  ReserveHuge(nbr, raw_.size());
  for (int b = 0; b < nb; ++b) {
    int* first = raw_.data() + start_[b];
    int* last = raw_.data() + start_[b + 1];
    std::sort(first, last);
    last = std::unique(first, last);
    nbr->insert(nbr->end(), first, last);
    (*nbr_ptr)[b + 1] = static_cast<int>(nbr->size());
  }
}

// Scalar CSC of H's upper triangle from the block pattern: column (b, c) holds every neighbour
// block a < b whole, then rows 0..c of b; prefix_[k]: first row of neighbour k (in nbr_ order)
// within its column. Then the symbolic analysis in this order.
void SparseLm::BuildLayout() {
  const Problem& p = *problem_;
  const int nb = p.num_blocks();
  prefix_.resize(nbr_.size());
  std::vector<int> col_ptr(dim_ + 1, 0);
  for (int b = 0; b < nb; ++b) {
    int acc = 0;
    for (int k = nbr_ptr_[b]; k < nbr_ptr_[b + 1]; ++k) {
      prefix_[k] = acc;
      if (nbr_[k] != b) acc += p.block(nbr_[k]).size;
    }
    for (int c = 0; c < p.block(b).size; ++c) col_ptr[offset_[b] + c + 1] = acc + c + 1;
  }
  for (int j = 0; j < dim_; ++j) col_ptr[j + 1] += col_ptr[j];
  H_.resize(dim_, dim_);
  H_.resizeNonZeros(col_ptr[dim_]);
  AdviseHugePagesFor(H_.valuePtr(), H_.nonZeros());
  AdviseHugePagesFor(H_.innerIndexPtr(), H_.nonZeros());
  std::copy(col_ptr.begin(), col_ptr.end(), H_.outerIndexPtr());
  int* rows = H_.innerIndexPtr();
  for (int b = 0; b < nb; ++b) {
    for (int c = 0; c < p.block(b).size; ++c) {
      int q = col_ptr[offset_[b] + c];
      for (int k = nbr_ptr_[b]; k < nbr_ptr_[b + 1]; ++k) {
        const int a = nbr_[k];
        const int n = a == b ? c + 1 : p.block(a).size;
        for (int r = 0; r < n; ++r) rows[q++] = offset_[a] + r;
      }
    }
  }
  std::fill(H_.valuePtr(), H_.valuePtr() + H_.nonZeros(), 0.0);
  ldlt_.AnalyzeInOrder(H_);
  if (keep_for_reuse_) {
    ldlt_.RecordRowPatterns(H_);
  } else {
    ldlt_.ForgetRowPatterns();
  }
}

// Scatter map: for each of term t's block pairs (i, j) with block(i) <= block(j), in (i, j)
// order, where block i's rows start within each column of block j (the lower pairs are not
// stored: Linearize skips them by the same test). term_key_ records the terms it is for.
// pattern_kept: H's layout is the previous map's, whose entries are a function of a term's key
// (blocks, groups) only; a term whose key equals the previous map's term at the same index
// (the window slid by whole epochs: all but the terms where a reading was dropped, a fix
// entered or left) copies its entries instead of searching them.
void SparseLm::BuildScatter(bool pattern_kept) {
  const Problem& p = *problem_;
  ++scatter_builds_;
  old_key_.swap(term_key_);
  old_scatter_ptr_.swap(scatter_ptr_);
  old_scatter_.swap(scatter_);
  if (!pattern_kept) old_scatter_ptr_.clear();
  const int old_terms = old_scatter_ptr_.empty() ? 0 : static_cast<int>(old_scatter_ptr_.size()) - 1;
  term_key_.clear();
  scatter_ptr_.assign(p.num_terms() + 1, 0);
  copy_from_.assign(p.num_terms(), 0);
  size_t old_k = 0;  // term t's key in old_key_ (while t < old_terms)
  for (int t = 0; t < p.num_terms(); ++t) {
    const int m = p.term_size(t);
    const int* tb = p.term_blocks(t);
    const size_t k0 = term_key_.size();
    term_key_.push_back(m);
    term_key_.insert(term_key_.end(), tb, tb + m);
    const GroupedCostFunction* gc = p.grouped(t);
    term_key_.push_back(gc == nullptr ? -1 : gc->num_groups());
    for (int u = 0; gc != nullptr && u < gc->num_groups(); ++u) {
      term_key_.push_back(static_cast<int>(gc->group(u).block_mask));
    }
    if (t < old_terms) {
      const size_t len = term_key_.size() - k0;
      const int om = old_key_[old_k];
      const size_t old_len = 2 + om + std::max(0, old_key_[old_k + 1 + om]);
      copy_from_[t] = len == old_len && std::equal(term_key_.begin() + k0, term_key_.end(),
                                                   old_key_.begin() + old_k);
      old_k += old_len;
    }
    int upper = 0;
    if (copy_from_[t]) {
      upper = old_scatter_ptr_[t + 1] - old_scatter_ptr_[t];
    } else {
      ForEachUnit(p, t, p.cost(t)->num_residuals(), [&](int, int, const auto& in) {
        for (int i = 0; i < m; ++i) {
          for (int j = 0; j < m; ++j) upper += in(i) && in(j) && tb[i] <= tb[j];
        }
      });
    }
    scatter_ptr_[t + 1] = scatter_ptr_[t] + upper;
  }
  ReserveHuge(&scatter_, scatter_ptr_.back());
  scatter_.resize(scatter_ptr_.back());
  scatter_terms_searched_ = 0;
  for (int t = 0; t < p.num_terms(); ++t) {
    int* sc = scatter_.data() + scatter_ptr_[t];
    if (copy_from_[t]) {
      std::copy(old_scatter_.begin() + old_scatter_ptr_[t],
                old_scatter_.begin() + old_scatter_ptr_[t + 1], sc);
      continue;
    }
    ++scatter_terms_searched_;
    const int m = p.term_size(t);
    const int* tb = p.term_blocks(t);
    ForEachUnit(p, t, p.cost(t)->num_residuals(), [&](int, int, const auto& in) {
      for (int i = 0; i < m; ++i) {
        if (!in(i)) continue;
        for (int j = 0; j < m; ++j) {
          if (!in(j) || tb[i] > tb[j]) continue;
          const int* first = nbr_.data() + nbr_ptr_[tb[j]];
          const int* last = nbr_.data() + nbr_ptr_[tb[j] + 1];
          *sc++ = prefix_[std::lower_bound(first, last, tb[i]) - nbr_.data()];
        }
      }
    });
  }
  if (!keep_for_reuse_) {  // a one-shot solver: no previous map to copy from next time
    std::vector<int>().swap(old_scatter_);
    std::vector<unsigned char>().swap(copy_from_);
  }
}

SparseLmSummary SparseLm::Solve(const SparseLmOptions& o) {
  SparseLmSummary res;
  double cost = Linearize();
  res.initial_cost = res.final_cost = cost;
  if (!std::isfinite(cost)) {
    res.message = "the cost is not finite at the initial values";
    return res;
  }
  double radius = o.initial_radius, decrease = 2.0;
  std::vector<double>& x0 = x0_;
  Eigen::VectorXd& dx = dx_;
  Eigen::VectorXd& diag = diag_;
  x0.resize(dim_);
  dx.resize(dim_);
  diag.resize(dim_);
  const int* cp = H_.outerIndexPtr();
  double* hv = H_.valuePtr();
  res.message = "iteration cap reached";
  for (int it = 0; it < o.max_iterations; ++it) {
    if (StopRequested()) {  // SIGINT/SIGTERM (core/stop.h): the last accepted values stand
      res.message = "stopped by a signal";
      break;
    }
    ++res.iterations;
    // Damped system, in place (the diagonal is the last entry of each column; restored after
    // the factorisation, so H needs no copy).
    for (int j = 0; j < dim_; ++j) {
      double& h = hv[cp[j + 1] - 1];
      diag(j) = h;
      h += std::clamp(h, 1e-6, 1e32) / radius;
    }
    Factorize();
    for (int j = 0; j < dim_; ++j) hv[cp[j + 1] - 1] = diag(j);
    bool ok = ldlt_.info() == Eigen::Success;
    if (ok) {
      dx = ldlt_.solve(-g_);
      ok = dx.allFinite();
    }
    if (!ok) {
      radius /= decrease;
      decrease *= 2.0;
      if (radius < 1e-32) {
        res.message = "the damped system stays singular";
        break;
      }
      continue;
    }
    const double model_change = -(g_.dot(dx) + 0.5 * QuadForm(dx));
    Save(&x0);
    Plus(dx);
    // The trial point linearised at once: an accepted step (nearly every step of the smoothers'
    // solves) needs H and g there next, so its cost comes with them and no separate residual
    // pass is spent; a rejected one linearises the restored point again.
    const double new_cost = Linearize();
    const double rho = (cost - new_cost) / std::max(model_change, 1e-300);
    // Near the minimum the predicted decrease falls below the rounding of the cost and rho is
    // noise: such a step is taken when the cost did not grow beyond rounding (it is the
    // Gauss-Newton refinement a linear problem needs for its last digits), and ends the solve.
    const bool at_rounding = model_change > 0.0 && model_change <= 1e-13 * std::abs(cost) &&
                             new_cost <= cost + 1e-15 * std::abs(cost);
    const bool accepted =
        std::isfinite(new_cost) && model_change > 0.0 && (rho > 1e-3 || at_rounding);
    if (o.progress != nullptr) {
      (*o.progress) << o.progress_prefix << ": iter " << it + 1 << " cost "
                    << (accepted ? new_cost : cost) << " |step| " << dx.norm() << " "
                    << (accepted ? "ok" : "rejected") << "\n";
      o.progress->flush();
    }
    if (accepted) {
      const double change = cost - new_cost;
      radius = std::min(1e16, radius / std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3)));
      decrease = 2.0;
      const bool f_conv = change <= o.function_tolerance * cost || at_rounding;
      const bool x_conv = dx.norm() <= o.parameter_tolerance * (XNorm() + o.parameter_tolerance);
      cost = new_cost;
      if (f_conv || x_conv) {
        res.converged = true;
        res.message = f_conv ? "function tolerance reached" : "parameter tolerance reached";
        break;
      }
    } else {
      Restore(x0);
      cost = Linearize();
      radius /= decrease;
      decrease *= 2.0;
      if (model_change <= 0.0 && !(g_.cwiseAbs().maxCoeff() > 1e-10)) {
        res.converged = true;
        res.message = "stationary point (gradient below 1e-10)";
        break;
      }
    }
  }
  if (!keep_for_reuse_) {  // a one-shot solver frees its step buffers (the batch's peak RSS)
    std::vector<double>().swap(x0_);
    dx_ = Eigen::VectorXd();
    diag_ = Eigen::VectorXd();
  }
  res.final_cost = cost;
  res.usable = std::isfinite(cost);
  solved_ = res.usable;  // H is at the returned values (relinearised after each accepted step,
                         // the values restored after each rejected one)
  if (o.check_rank && res.usable && dim_ > 0) {
    res.rank_deficient_column = FirstSingularColumn(o.rank_tolerance);
    res.rank_deficient = res.rank_deficient_column >= 0;
    if (res.rank_deficient) {
      res.message += "; H is rank deficient at scalar column " +
                     std::to_string(res.rank_deficient_column) +
                     " (a direction without information)";
    }
  }
  return res;
}

int SparseLm::FirstSingularColumn(double tolerance) {
  Factorize();
  const Eigen::VectorXd D = ldlt_.vectorD();
  const int* cp = H_.outerIndexPtr();
  for (int j = 0; j < dim_; ++j) {
    const double h = H_.valuePtr()[cp[j + 1] - 1];
    if (!(D(j) > tolerance * std::max(h, 1e-300))) return j;
  }
  return -1;
}

double SparseLm::LastScalarVariance() {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  if (dim_ == 0 || (!solved_ && !std::isfinite(Linearize()))) return kNaN;
  Factorize();
  if (ldlt_.info() != Eigen::Success) return kNaN;
  const double d = ldlt_.vectorD()(dim_ - 1);
  return d > 0.0 ? 1.0 / d : kNaN;
}

bool SparseLm::Marginals(std::vector<Eigen::MatrixXd>* cov, bool relinearize) {
  have_marginals_ = false;
  if ((relinearize || !solved_) && !std::isfinite(Linearize())) return false;
  Factorize();
  if (ldlt_.info() != Eigen::Success) return false;
  if (!inverse_.Compute(ldlt_.matrixL().nestedExpression(), ldlt_.vectorD())) return false;
  have_marginals_ = true;
  cov->resize(problem_->num_blocks());
  for (int b = 0; b < problem_->num_blocks(); ++b) {
    const int m = problem_->block(b).size, o = offset_[b];
    Eigen::MatrixXd& C = (*cov)[b];
    C.resize(m, m);
    for (int r = 0; r < m; ++r) {
      for (int c = 0; c < m; ++c) C(r, c) = inverse_.At(o + r, o + c);
    }
  }
  return true;
}

Eigen::MatrixXd SparseLm::Joint(const std::vector<int>& ids) const {
  if (!have_marginals_ || !inverse_.ok()) return {};
  int n = 0;
  std::vector<int> start;
  for (int b : ids) {
    start.push_back(n);
    n += problem_->block(b).size;
  }
  Eigen::MatrixXd J(n, n);
  for (size_t a = 0; a < ids.size(); ++a) {
    for (size_t b = 0; b < ids.size(); ++b) {
      for (int r = 0; r < problem_->block(ids[a]).size; ++r) {
        for (int c = 0; c < problem_->block(ids[b]).size; ++c) {
          bool in = true;
          const double v = inverse_.At(offset_[ids[a]] + r, offset_[ids[b]] + c, &in);
          if (!in) return {};
          J(start[a] + r, start[b] + c) = v;
        }
      }
    }
  }
  J = 0.5 * (J + J.transpose());
  if (Eigen::LLT<Eigen::MatrixXd>(J).info() != Eigen::Success) return {};
  return J;
}

double SparseLm::Linearize() {
  std::fill(H_.valuePtr(), H_.valuePtr() + H_.nonZeros(), 0.0);
  g_.setZero();
  double cost = 0.0;
  const int* cp = H_.outerIndexPtr();
  double* hv = H_.valuePtr();
  std::vector<double*>& jac_ptr = jac_ptr_;
  std::vector<const double*>& params = params_;
  for (int t = 0; t < problem_->num_terms(); ++t) {
    const ceres::CostFunction* fn = problem_->cost(t);
    const int nr = fn->num_residuals();
    const int m = problem_->term_size(t);
    const int* tb = problem_->term_blocks(t);
    jac_ptr.resize(m);
    params.resize(m);
    size_t col = 0;
    for (int i = 0; i < m; ++i) {
      jac_ptr[i] = jac_buf_.data() + col * nr;
      col += problem_->block(tb[i]).size;
      params[i] = problem_->block(tb[i]).x;
    }
    double* rv = r_buf_.data();
    if (!fn->Evaluate(params.data(), rv, jac_ptr.data())) {
      return std::numeric_limits<double>::quiet_NaN();
    }
    const int* sc = scatter_.data() + scatter_ptr_[t];
    // Per unit (the term, or each group of a grouped term: its rows r0.., its blocks). The
    // kernels take the unit's row count (2 for a reading, 3 for poses: instantiated, unrolled).
    auto add_unit = [&](int r0, int nu, const auto& in) {
      const double* ru = rv + r0;
      double sq = 0.0;
      for (int k = 0; k < nu; ++k) sq += ru[k] * ru[k];
      double w = 1.0;
      cost += RobustCost(problem_->loss(t), sq, &w);
      // g += w^2 J^T r and H += w^2 J_i^T J_j in place (blocks are 2-3 columns).
      const double w2 = w * w;
      for (int i = 0; i < m; ++i) {
        if (!in(i)) continue;
        const int bi = tb[i], si = problem_->block(bi).size;
        const double* Ji = jac_ptr[i] + r0 * si;
        jtj::AddGradientSized(nu, si, Ji, ru, w2, g_.data() + offset_[bi]);
        for (int j = 0; j < m; ++j) {
          if (!in(j) || bi > tb[j]) continue;  // the lower pairs (not in the scatter map)
          const int base = *sc++;
          const int bj = tb[j], sj = problem_->block(bj).size;
          jtj::AddPairSized(nu, si, sj, bi == bj, Ji, jac_ptr[j] + r0 * sj, w2,
                            cp + offset_[bj], base, hv);
        }
      }
    };
    if (unit_ptr_.empty()) {
      ForEachUnit(*problem_, t, nr, add_unit);
      continue;
    }
    for (int u = unit_ptr_[t]; u < unit_ptr_[t + 1]; ++u) {
      const Unit unit = units_[u];
      if (unit.rows == 0) {
        add_unit(0, nr, [](int) { return true; });
      } else {
        add_unit(unit.first_row, unit.rows, [m = unit.mask](int i) { return ((m >> i) & 1u) != 0; });
      }
    }
  }
  return cost;
}

void SparseLm::Save(std::vector<double>* x) const {
  for (int b = 0; b < problem_->num_blocks(); ++b) {
    const Block& blk = problem_->block(b);
    std::copy(blk.x, blk.x + blk.size, x->data() + offset_[b]);
  }
}

void SparseLm::Restore(const std::vector<double>& x) {
  for (int b = 0; b < problem_->num_blocks(); ++b) {
    const Block& blk = problem_->block(b);
    std::copy(x.data() + offset_[b], x.data() + offset_[b] + blk.size, blk.x);
  }
}

void SparseLm::Plus(const Eigen::VectorXd& dx) {
  for (int b = 0; b < problem_->num_blocks(); ++b) {
    const Block& blk = problem_->block(b);
    BlockPlus(blk.chart, blk.size, dx.data() + offset_[b], blk.x);
  }
}

// dx^T H dx from the upper triangle.
double SparseLm::QuadForm(const Eigen::VectorXd& dx) const {
  const int* cp = H_.outerIndexPtr();
  const int* ri = H_.innerIndexPtr();
  const double* v = H_.valuePtr();
  double s = 0.0;
  for (int j = 0; j < dim_; ++j) {
    double off = 0.0;
    for (int p = cp[j]; p < cp[j + 1] - 1; ++p) off += v[p] * dx(ri[p]);
    s += dx(j) * (2.0 * off + v[cp[j + 1] - 1] * dx(j));
  }
  return s;
}

double SparseLm::XNorm() const {
  double s = 0.0;
  for (const Block& b : problem_->blocks()) {
    for (int k = 0; k < b.size; ++k) s += b.x[k] * b.x[k];
  }
  return std::sqrt(s);
}

}  // namespace ofsfuse::solver
