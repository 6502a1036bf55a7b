#include "graph/solver/marginalization.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace ofsfuse::solver {

LinearPriorCostFunction::LinearPriorCostFunction(LinearPrior prior) : prior_(std::move(prior)) {
  set_num_residuals(static_cast<int>(prior_.r0.size()));
  for (const Eigen::VectorXd& x : prior_.x_bar) {
    mutable_parameter_block_sizes()->push_back(static_cast<int>(x.size()));
  }
}

bool LinearPriorCostFunction::Evaluate(double const* const* parameters, double* residuals,
                                       double** jacobians) const {
  const int m = static_cast<int>(prior_.r0.size());
  Eigen::Map<Eigen::VectorXd> r(residuals, m);
  r = prior_.r0;
  int col = 0;
  for (size_t b = 0; b < prior_.blocks.size(); ++b) {
    const int n = static_cast<int>(prior_.x_bar[b].size());
    r += prior_.L.middleCols(col, n) * BlockMinus(prior_.charts[b], parameters[b], prior_.x_bar[b]);
    if (jacobians != nullptr && jacobians[b] != nullptr) {
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> J(
          jacobians[b], m, n);
      J = prior_.L.middleCols(col, n);
    }
    col += n;
  }
  return true;
}

namespace {

// A = S^-1 U diag(s) U^T S^-1 with S = diag(A)^-1/2 scaling and the scaled eigenvalues below
// the threshold dropped: Apinv = S U diag(1/s) U^T S and the square root R = diag(s)^1/2 U^T S^-1
// (A ~ R^T R).
struct ScaledSplit {
  Eigen::MatrixXd U;      // kept eigenvectors of the scaled matrix (columns)
  Eigen::VectorXd s;      // their eigenvalues
  Eigen::VectorXd scale;  // S (diagonal)
  int dropped = 0;
};

// diag_ref: the diagonal the scale is taken from. For H* it is diag(H_kk), the information the
// kept states had before the Schur complement: a direction the complement emptied then has a
// scaled eigenvalue at rounding level, whatever the units (scaling H* by its own, nearly zero,
// diagonal would blow the rounding up to 1).
ScaledSplit SplitPsd(const Eigen::MatrixXd& A, const Eigen::VectorXd& diag_ref, double threshold) {
  ScaledSplit out;
  const int n = static_cast<int>(A.rows());
  out.scale = Eigen::VectorXd::Ones(n);
  if (n == 0) return out;
  for (int i = 0; i < n; ++i) {
    const double d = diag_ref(i);
    out.scale(i) = d > 0.0 && std::isfinite(d) ? 1.0 / std::sqrt(d) : 1.0;
  }
  const Eigen::MatrixXd As =
      out.scale.asDiagonal() * (0.5 * (A + A.transpose())) * out.scale.asDiagonal();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(As);
  const Eigen::VectorXd& ev = es.eigenvalues();
  std::vector<int> keep;
  for (int i = 0; i < n; ++i) {
    if (ev(i) > threshold) keep.push_back(i);
  }
  out.dropped = n - static_cast<int>(keep.size());
  out.U.resize(n, static_cast<int>(keep.size()));
  out.s.resize(static_cast<int>(keep.size()));
  for (size_t j = 0; j < keep.size(); ++j) {
    out.U.col(j) = es.eigenvectors().col(keep[j]);
    out.s(j) = ev(keep[j]);
  }
  return out;
}

}  // namespace

LinearPrior Marginalize(const Problem& problem, const std::vector<bool>& marginalize,
                        const std::vector<std::optional<Eigen::VectorXd>>& x_bar_override,
                        const MarginalizationOptions& options) {
  const int nb = problem.num_blocks();
  if (static_cast<int>(marginalize.size()) != nb ||
      (!x_bar_override.empty() && static_cast<int>(x_bar_override.size()) != nb)) {
    throw std::invalid_argument("Marginalize: one flag and one override slot per block");
  }
  // Marginalized blocks first, then kept, each group in block order.
  std::vector<int> offset(nb, 0);
  std::vector<Eigen::VectorXd> x_bar(nb);
  int dim = 0, dim_m = 0;
  for (int pass = 0; pass < 2; ++pass) {
    for (int b = 0; b < nb; ++b) {
      if (marginalize[b] != (pass == 0)) continue;
      offset[b] = dim;
      dim += problem.block(b).size;
      if (pass == 0) dim_m += problem.block(b).size;
    }
  }
  for (int b = 0; b < nb; ++b) {
    const Block& blk = problem.block(b);
    x_bar[b] = !x_bar_override.empty() && x_bar_override[b]
                   ? *x_bar_override[b]
                   : Eigen::VectorXd(Eigen::Map<const Eigen::VectorXd>(blk.x, blk.size));
  }

  // H and g of the linearised terms at x_bar.
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(dim, dim);
  Eigen::VectorXd g = Eigen::VectorXd::Zero(dim);
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  // Per-term buffers kept across the terms (their storage reused when the sizes repeat).
  std::vector<const double*> params;
  std::vector<RowMajor> jac, unit_jac;
  std::vector<double*> jac_ptr;
  std::vector<int> unit_blocks;
  Eigen::VectorXd r, unit_r;
  // One unit (a term, or one group of a grouped term as if it were a term of its own: its rows,
  // its blocks in the term's order): the loss, then g += J^T r and H += J_a^T J_b. A group is
  // copied into unit_jac / unit_r of exactly a separate term's shapes, so a grouped term adds
  // the same bits in the same order as one term per group (as the sparse LM does).
  auto add_unit = [&](const ceres::LossFunction* loss, const std::vector<int>& blocks,
                      std::vector<RowMajor>& J, Eigen::VectorXd& res) {
    const int m = static_cast<int>(blocks.size());
    double w = 1.0;
    RobustCost(loss, res.squaredNorm(), &w);
    res *= w;
    for (int i = 0; i < m; ++i) J[i] *= w;
    for (int a = 0; a < m; ++a) {
      const int oa = offset[blocks[a]], sa = problem.block(blocks[a]).size;
      g.segment(oa, sa) += J[a].transpose() * res;
      for (int b = 0; b < m; ++b) {
        const int ob = offset[blocks[b]], sb = problem.block(blocks[b]).size;
        H.block(oa, ob, sa, sb) += J[a].transpose() * J[b];
      }
    }
  };
  for (int t = 0; t < problem.num_terms(); ++t) {
    const ceres::CostFunction* fn = problem.cost(t);
    const int nr = fn->num_residuals();
    const int m = problem.term_size(t);
    const int* tb = problem.term_blocks(t);
    params.resize(m);
    if (static_cast<int>(jac.size()) < m) jac.resize(m);
    jac_ptr.resize(m);
    for (int i = 0; i < m; ++i) {
      params[i] = x_bar[tb[i]].data();
      jac[i].resize(nr, problem.block(tb[i]).size);
      jac_ptr[i] = jac[i].data();
    }
    r.resize(nr);
    if (!fn->Evaluate(params.data(), r.data(), jac_ptr.data())) {
      throw std::runtime_error("Marginalize: a term failed to evaluate");
    }
    if (const GroupedCostFunction* gc = problem.grouped(t)) {
      for (int u = 0; u < gc->num_groups(); ++u) {
        const GroupedCostFunction::Group grp = gc->group(u);
        unit_blocks.clear();
        for (int i = 0; i < m; ++i) {
          if (((grp.block_mask >> i) & 1u) == 0) continue;
          const size_t k = unit_blocks.size();
          if (unit_jac.size() <= k) unit_jac.resize(k + 1);
          unit_jac[k] = jac[i].middleRows(grp.first_row, grp.rows);
          unit_blocks.push_back(tb[i]);
        }
        unit_r = r.segment(grp.first_row, grp.rows);
        add_unit(problem.loss(t), unit_blocks, unit_jac, unit_r);
      }
    } else {
      unit_blocks.assign(tb, tb + m);
      add_unit(problem.loss(t), unit_blocks, jac, r);
    }
  }

  // Schur complement onto the kept blocks.
  const int dim_k = dim - dim_m;
  const ScaledSplit mm =
      SplitPsd(H.topLeftCorner(dim_m, dim_m), H.diagonal().head(dim_m), options.eigen_threshold);
  const Eigen::MatrixXd SU = mm.scale.asDiagonal() * mm.U;
  const Eigen::MatrixXd Hmm_pinv = SU * mm.s.cwiseInverse().asDiagonal() * SU.transpose();
  const Eigen::MatrixXd Hkm = H.bottomLeftCorner(dim_k, dim_m);
  const Eigen::MatrixXd H_star =
      H.bottomRightCorner(dim_k, dim_k) - Hkm * Hmm_pinv * Hkm.transpose();
  const Eigen::VectorXd g_star = g.tail(dim_k) - Hkm * (Hmm_pinv * g.head(dim_m));
  const ScaledSplit kk = SplitPsd(H_star, H.diagonal().tail(dim_k), options.eigen_threshold);

  LinearPrior prior;
  for (int b = 0; b < nb; ++b) {
    if (marginalize[b]) continue;
    prior.blocks.push_back(b);
    prior.charts.push_back(problem.block(b).chart);
    prior.x_bar.push_back(x_bar[b]);
  }
  // H* ~ R^T R, R = diag(s)^1/2 U^T S^-1; r0 = R^-T g* restricted to the kept directions,
  // = diag(s)^-1/2 U^T S g*.
  prior.L = kk.s.cwiseSqrt().asDiagonal() * kk.U.transpose() * kk.scale.cwiseInverse().asDiagonal();
  prior.r0 = kk.s.cwiseSqrt().cwiseInverse().asDiagonal() *
             (kk.U.transpose() * (kk.scale.asDiagonal() * g_star));
  prior.dropped_eigenvalues = kk.dropped;
  return prior;
}

}  // namespace ofsfuse::solver
