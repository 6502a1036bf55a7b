#include "graph/marginalization.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>

#include <Eigen/Eigenvalues>

#include "core/se2.h"

namespace ofsfuse::graph {

Eigen::VectorXd BlockMinus(BlockKind kind, const double* x, const Eigen::VectorXd& x_bar) {
  Eigen::VectorXd d = Eigen::Map<const Eigen::VectorXd>(x, x_bar.size()) - x_bar;
  if (kind == BlockKind::kPose) d(2) = WrapAngle(d(2));
  return d;
}

LinearPriorCostFunction::LinearPriorCostFunction(LinearPrior prior) : prior_(std::move(prior)) {
  set_num_residuals(static_cast<int>(prior_.r0.size()));
  for (const BlockInfo& b : prior_.blocks) mutable_parameter_block_sizes()->push_back(b.size);
}

bool LinearPriorCostFunction::Evaluate(double const* const* parameters, double* residuals,
                                       double** jacobians) const {
  const int m = static_cast<int>(prior_.r0.size());
  Eigen::Map<Eigen::VectorXd> r(residuals, m);
  r = prior_.r0;
  int col = 0;
  for (size_t b = 0; b < prior_.blocks.size(); ++b) {
    const int n = prior_.blocks[b].size;
    r += prior_.L.middleCols(col, n) *
         BlockMinus(prior_.blocks[b].kind, parameters[b], prior_.x_bar[b]);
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

// Symmetric eigen-thresholded pseudo-inverse and square-root factors of a PSD matrix.
struct EigenSplit {
  Eigen::MatrixXd U;  // kept eigenvectors (columns)
  Eigen::VectorXd s;  // kept eigenvalues
  int dropped = 0;
};

EigenSplit SplitPsd(const Eigen::MatrixXd& A, double rel_threshold) {
  EigenSplit out;
  if (A.rows() == 0) return out;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(0.5 * (A + A.transpose()));
  const Eigen::VectorXd& ev = es.eigenvalues();
  const double threshold = rel_threshold * std::max(1.0, ev.maxCoeff());
  std::vector<int> keep;
  for (int i = 0; i < ev.size(); ++i) {
    if (ev(i) > threshold) keep.push_back(i);
  }
  out.dropped = static_cast<int>(ev.size() - keep.size());
  out.U.resize(A.rows(), static_cast<int>(keep.size()));
  out.s.resize(static_cast<int>(keep.size()));
  for (size_t j = 0; j < keep.size(); ++j) {
    out.U.col(j) = es.eigenvectors().col(keep[j]);
    out.s(j) = ev(keep[j]);
  }
  return out;
}

}  // namespace

LinearPrior Marginalize(const std::vector<FactorToMarginalize>& factors,
                        const std::vector<BlockInfo>& blocks,
                        const std::set<const double*>& marginalized,
                        const std::vector<std::pair<const double*, Eigen::VectorXd>>& x_bar_override,
                        const MarginalizationOptions& options) {
  // Touched blocks only, marginalized first then kept, each group in the order of `blocks`.
  std::map<const double*, const BlockInfo*> info;
  for (const BlockInfo& b : blocks) info[b.data] = &b;
  std::set<const double*> touched;
  for (const FactorToMarginalize& f : factors) {
    for (double* p : f.blocks) {
      if (info.find(p) == info.end()) {
        throw std::invalid_argument("Marginalize: a factor touches a block not in the table");
      }
      touched.insert(p);
    }
  }
  std::vector<const BlockInfo*> order;
  for (int pass = 0; pass < 2; ++pass) {
    for (const BlockInfo& b : blocks) {
      if (touched.count(b.data) == 0) continue;
      if ((marginalized.count(b.data) > 0) == (pass == 0)) order.push_back(&b);
    }
  }
  std::map<const double*, int> offset;
  std::map<const double*, Eigen::VectorXd> x_bar;
  int dim = 0, dim_m = 0;
  for (const BlockInfo* b : order) {
    offset[b->data] = dim;
    dim += b->size;
    if (marginalized.count(b->data)) dim_m += b->size;
    x_bar[b->data] = Eigen::Map<const Eigen::VectorXd>(b->data, b->size);
  }
  for (const auto& [p, v] : x_bar_override) {
    auto it = x_bar.find(p);
    if (it != x_bar.end()) it->second = v;
  }

  // H and g of the linearised factors at x_bar.
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(dim, dim);
  Eigen::VectorXd g = Eigen::VectorXd::Zero(dim);
  for (const FactorToMarginalize& f : factors) {
    const int nr = f.cost->num_residuals();
    const auto& sizes = f.cost->parameter_block_sizes();
    std::vector<const double*> params;
    std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jac;
    std::vector<double*> jac_ptr;
    for (size_t b = 0; b < f.blocks.size(); ++b) {
      params.push_back(x_bar[f.blocks[b]].data());
      jac.emplace_back(nr, sizes[b]);
    }
    for (auto& j : jac) jac_ptr.push_back(j.data());
    Eigen::VectorXd r(nr);
    if (!f.cost->Evaluate(params.data(), r.data(), jac_ptr.data())) {
      throw std::runtime_error("Marginalize: a factor failed to evaluate");
    }
    if (f.loss != nullptr) {
      // First-order corrector: rho(|r|^2) ~ |sqrt(rho') r|^2 locally (the Ceres corrector
      // without its curvature term, as VINS does).
      double rho[3];
      f.loss->Evaluate(r.squaredNorm(), rho);
      const double w = std::sqrt(std::max(rho[1], 0.0));
      r *= w;
      for (auto& j : jac) j *= w;
    }
    for (size_t a = 0; a < f.blocks.size(); ++a) {
      const int oa = offset[f.blocks[a]];
      g.segment(oa, sizes[a]) += jac[a].transpose() * r;
      for (size_t b = 0; b < f.blocks.size(); ++b) {
        const int ob = offset[f.blocks[b]];
        H.block(oa, ob, sizes[a], sizes[b]) += jac[a].transpose() * jac[b];
      }
    }
  }

  // Schur complement onto the kept blocks.
  const int dim_k = dim - dim_m;
  const EigenSplit mm = SplitPsd(H.topLeftCorner(dim_m, dim_m), options.eigen_threshold);
  const Eigen::MatrixXd Hmm_pinv = mm.U * mm.s.cwiseInverse().asDiagonal() * mm.U.transpose();
  const Eigen::MatrixXd Hkm = H.bottomLeftCorner(dim_k, dim_m);
  const Eigen::MatrixXd H_star =
      H.bottomRightCorner(dim_k, dim_k) - Hkm * Hmm_pinv * Hkm.transpose();
  const Eigen::VectorXd g_star = g.tail(dim_k) - Hkm * (Hmm_pinv * g.head(dim_m));
  const EigenSplit kk = SplitPsd(H_star, options.eigen_threshold);

  LinearPrior prior;
  for (const BlockInfo* b : order) {
    if (marginalized.count(b->data)) continue;
    prior.blocks.push_back(*b);
    prior.x_bar.push_back(x_bar[b->data]);
  }
  prior.L = kk.s.cwiseSqrt().asDiagonal() * kk.U.transpose();
  prior.r0 = kk.s.cwiseSqrt().cwiseInverse().asDiagonal() * (kk.U.transpose() * g_star);
  prior.dropped_eigenvalues = kk.dropped;
  return prior;
}

}  // namespace ofsfuse::graph
