#include "graph/sliding_window_smoother.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <stdexcept>

#include <limits>
#include <unordered_map>

#include <ceres/ceres.h>
#include <Eigen/Dense>
#include <Eigen/Sparse>
#include <Eigen/SparseCholesky>

#include "core/error.h"
#include "factors/bias_prior_factor.h"
#include "factors/bias_random_walk_factor.h"
#include "factors/camera_pose_factor.h"
#include "factors/interpolated_camera_pose_factor.h"
#include "factors/motion_smoothness_factor.h"
#include "factors/ofs_count_factor.h"
#include "factors/pose_prior_factor.h"
#include "factors/se2_manifold.h"
#include "factors/sqrt_information.h"
#include "graph/marginal_covariance.h"

namespace ofsfuse::graph {

namespace {

enum FactorType { kOfs, kCamera, kMotion, kPosePrior, kBiasPrior, kBiasRw, kMargPrior };

// A fix this close to an epoch is on it (the batch smoother's snap tolerance).
constexpr double kSnapTolS = 1e-9;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// Levenberg-Marquardt over the window's factors with a fixed sparsity pattern, the window
// solver (SlidingWindowSolver::kSparseLm). Why not Ceres: a Ceres Solve() re-derives everything
// from scratch on each call (program, Jacobian layout, J^T J pattern, ordering, symbolic
// factorisation), which for a 1000-pose window costs as much as the iterations themselves,
// and its thread pool stalls on a busy 2-core machine. Here, per solve: the block pattern of
// H = J^T J (lower triangle, CSC) and a scatter map from every factor's block pairs into it are
// built once, with one symbolic analysis (natural order: the blocks come banded); per iteration: each cost function is evaluated
// with Jacobians (the analytic ones of factors/), J_a^T J_b is added in place, and
// (H + diag(H) / radius) dx = -g is solved by a numeric LDL^T. The step rules are Ceres' LM
// (step quality 1e-3, radius update max(1/3, 1 - (2 rho - 1)^3), function
// tolerance). Robust losses use the first-order corrector sqrt(rho') on r and J (the same
// stationary points as Ceres' corrector). The Se2Manifold chart is additive with the yaw
// wrapped, so the tangent step is applied block by block.
class SparseLm {
 public:
  using SpMat = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
  // Initial trust region radius: the damping is diag(H) / radius. Ceres' default 1e4 makes the
  // first steps nearly gradient steps along the window's weak directions (the slow drift modes
  // of a 1000-pose chain have eigenvalues ~1e-6 of the diagonal): it needed the full 5
  // iterations per solve, with the cost falling linearly. 1e10 is Gauss-Newton unless a step
  // fails, and a failed step shrinks the radius as usual.
  static constexpr double kInitialRadius = 1e10;

  // blocks: in elimination order (the caller interleaves poses and bias nodes by time, so the
  // factor of H is banded and no ordering needs computing).
  SparseLm(const std::vector<BlockInfo>& blocks, std::vector<FactorToMarginalize> factors)
      : blocks_(blocks), factors_(std::move(factors)) {
    const int nb = static_cast<int>(blocks_.size());
    index_.reserve(2 * blocks_.size());
    offset_.resize(nb + 1, 0);
    for (int b = 0; b < nb; ++b) {
      index_[blocks_[b].data] = b;
      offset_[b + 1] = offset_[b] + blocks_[b].size;
    }
    dim_ = offset_[nb];
    // Block pattern of the upper triangle: for each block column b, the blocks a <= b some
    // factor couples to it (b itself last).
    std::vector<std::vector<int>> nbr(nb);
    for (int b = 0; b < nb; ++b) nbr[b].push_back(b);
    fb_.resize(factors_.size());
    size_t max_cols = 0;
    for (size_t f = 0; f < factors_.size(); ++f) {
      size_t cols = 0;
      for (double* p : factors_[f].blocks) {
        const auto it = index_.find(p);
        if (it == index_.end()) throw std::logic_error("SparseLm: factor block not in the table");
        fb_[f].push_back(it->second);
        cols += blocks_[it->second].size;
      }
      max_cols = std::max(max_cols, cols);
      max_rows_ = std::max(max_rows_, factors_[f].cost->num_residuals());
      for (int a : fb_[f]) {
        for (int b : fb_[f]) {
          if (a < b) nbr[b].push_back(a);
        }
      }
    }
    // Scalar CSC: column (b, c) holds every neighbour block a < b whole, then rows 0..c of b.
    std::vector<std::vector<int>> prefix(nb);  // first row of neighbour k within the column
    std::vector<int> col_ptr(dim_ + 1, 0);
    for (int b = 0; b < nb; ++b) {
      auto& v = nbr[b];
      std::sort(v.begin(), v.end());
      v.erase(std::unique(v.begin(), v.end()), v.end());
      int acc = 0;
      for (int a : v) {
        prefix[b].push_back(acc);
        if (a != b) acc += blocks_[a].size;
      }
      for (int c = 0; c < blocks_[b].size; ++c) col_ptr[offset_[b] + c + 1] = acc + c + 1;
    }
    for (int j = 0; j < dim_; ++j) col_ptr[j + 1] += col_ptr[j];
    std::vector<int> rows(col_ptr[dim_]);
    for (int b = 0; b < nb; ++b) {
      for (int c = 0; c < blocks_[b].size; ++c) {
        int p = col_ptr[offset_[b] + c];
        for (int a : nbr[b]) {
          const int n = a == b ? c + 1 : blocks_[a].size;
          for (int r = 0; r < n; ++r) rows[p++] = offset_[a] + r;
        }
      }
    }
    H_.resize(dim_, dim_);
    H_.resizeNonZeros(static_cast<int>(rows.size()));
    std::copy(col_ptr.begin(), col_ptr.end(), H_.outerIndexPtr());
    std::copy(rows.begin(), rows.end(), H_.innerIndexPtr());
    std::fill(H_.valuePtr(), H_.valuePtr() + rows.size(), 0.0);
    // Scatter map: for factor f's block pair (i, j) with block(i) <= block(j), where block
    // i's rows start within each column of block j; -1 for the lower pairs.
    scatter_.resize(factors_.size());
    for (size_t f = 0; f < factors_.size(); ++f) {
      const auto& fb = fb_[f];
      for (size_t i = 0; i < fb.size(); ++i) {
        for (size_t j = 0; j < fb.size(); ++j) {
          if (fb[i] > fb[j]) {
            scatter_[f].push_back(-1);
            continue;
          }
          const auto& v = nbr[fb[j]];
          const auto k = std::lower_bound(v.begin(), v.end(), fb[i]) - v.begin();
          scatter_[f].push_back(prefix[fb[j]][k]);
        }
      }
    }
    g_.resize(dim_);
    r_buf_.resize(max_rows_);
    jac_buf_.resize(static_cast<size_t>(max_rows_) * max_cols);
    ldlt_.analyzePattern(H_);
  }

  struct Result {
    int iterations = 0;
    bool usable = true;
  };

  Result Solve(int max_iterations, double function_tolerance) {
    Result res;
    double cost = Linearize();
    if (!std::isfinite(cost)) {
      res.usable = false;
      return res;
    }
    double radius = kInitialRadius, decrease = 2.0;
    std::vector<double> x0(dim_);
    Eigen::VectorXd dx(dim_);
    SpMat A = H_;
    const int* cp = H_.outerIndexPtr();
    for (int it = 0; it < max_iterations; ++it) {
      ++res.iterations;
      // Damped system (the diagonal is the last entry of each column).
      std::copy(H_.valuePtr(), H_.valuePtr() + H_.nonZeros(), A.valuePtr());
      for (int j = 0; j < dim_; ++j) {
        A.valuePtr()[cp[j + 1] - 1] += std::clamp(H_.valuePtr()[cp[j + 1] - 1], 1e-6, 1e32) / radius;
      }
      ldlt_.factorize(A);
      bool ok = ldlt_.info() == Eigen::Success;
      if (ok) {
        dx = ldlt_.solve(-g_);
        ok = dx.allFinite();
      }
      if (!ok) {
        radius /= decrease;
        decrease *= 2.0;
        if (radius < 1e-32) break;
        continue;
      }
      const double model_change = -(g_.dot(dx) + 0.5 * QuadForm(dx));
      Save(&x0);
      Plus(dx);
      const double new_cost = Cost();
      const double rho = (cost - new_cost) / std::max(model_change, 1e-300);
      if (std::isfinite(new_cost) && model_change > 0.0 && rho > 1e-3) {
        const double change = cost - new_cost;
        radius = std::min(1e16, radius / std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3)));
        decrease = 2.0;
        const bool converged = change <= function_tolerance * cost ||
                               dx.norm() <= 1e-8 * (XNorm() + 1e-8);
        cost = Linearize();
        if (converged) break;
      } else {
        Restore(x0);
        radius /= decrease;
        decrease *= 2.0;
        if (model_change <= 0.0 && !(g_.cwiseAbs().maxCoeff() > 1e-10)) break;  // stationary
      }
    }
    res.usable = std::isfinite(cost);
    return res;
  }

  // Marginal covariance of every block (in the constructor's order) at the current values (H
  // of the last linearisation, which Solve() leaves at the current values): H^-1 on the
  // pattern of L by the Takahashi recursion, as graph/marginal_covariance.cc does.
  bool Marginals(std::vector<Eigen::MatrixXd>* cov) {
    ldlt_.factorize(H_);
    if (ldlt_.info() != Eigen::Success) return false;
    const Eigen::VectorXd D = ldlt_.vectorD();
    if (!(D.array() > 0.0).all()) return false;
    const SpMat& L = ldlt_.matrixL().nestedExpression();
    const int n = dim_;
    z_col_ptr_.assign(n + 1, 0);
    z_row_.clear();
    std::vector<double> l_val;
    z_row_.reserve(L.nonZeros());
    l_val.reserve(L.nonZeros());
    for (int i = 0; i < n; ++i) {
      for (SpMat::InnerIterator it(L, i); it; ++it) {
        if (it.row() > i) {
          z_row_.push_back(it.row());
          l_val.push_back(it.value());
        }
      }
      z_col_ptr_[i + 1] = static_cast<int>(z_row_.size());
    }
    z_val_.assign(z_row_.size(), 0.0);
    z_diag_.assign(n, 0.0);
    const std::vector<int>& row = z_row_;
    const std::vector<int>& col_ptr = z_col_ptr_;
    for (int i = n - 1; i >= 0; --i) {
      const int p0 = col_ptr[i], p1 = col_ptr[i + 1];
      for (int pj = p1 - 1; pj >= p0; --pj) {
        const int j = row[pj];
        double s = 0.0;
        for (int pk = p0; pk < p1; ++pk) s += l_val[pk] * ZAt(row[pk], j);
        z_val_[pj] = -s;
      }
      double s = 0.0;
      for (int pk = p0; pk < p1; ++pk) s += l_val[pk] * z_val_[pk];
      z_diag_[i] = 1.0 / D(i) - s;
    }
    have_z_ = true;
    cov->resize(blocks_.size());
    for (size_t b = 0; b < blocks_.size(); ++b) {
      const int m = blocks_[b].size, o = offset_[b];
      Eigen::MatrixXd& C = (*cov)[b];
      C.resize(m, m);
      for (int r = 0; r < m; ++r) {
        for (int c = 0; c < m; ++c) C(r, c) = ZAt(o + r, o + c);
      }
    }
    return true;
  }

  // After Marginals(): the joint covariance of the given blocks (stacked in that order), or an
  // empty matrix when a pair lies outside the pattern of L (Takahashi has no value there) or
  // the result is not positive definite.
  Eigen::MatrixXd Joint(const std::vector<int>& ids) const {
    if (!have_z_) return {};
    int n = 0;
    std::vector<int> start;
    for (int b : ids) {
      start.push_back(n);
      n += blocks_[b].size;
    }
    Eigen::MatrixXd J(n, n);
    for (size_t a = 0; a < ids.size(); ++a) {
      for (size_t b = 0; b < ids.size(); ++b) {
        for (int r = 0; r < blocks_[ids[a]].size; ++r) {
          for (int c = 0; c < blocks_[ids[b]].size; ++c) {
            const int i = offset_[ids[a]] + r, j = offset_[ids[b]] + c;
            bool in = true;
            const double v = ZAt(i, j, &in);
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

 private:
  // H, g at the current values; returns the cost 0.5 sum rho(|r|^2).
  double Linearize() {
    std::fill(H_.valuePtr(), H_.valuePtr() + H_.nonZeros(), 0.0);
    g_.setZero();
    double cost = 0.0;
    const int* cp = H_.outerIndexPtr();
    double* hv = H_.valuePtr();
    double* jac_ptr[16];
    const double* params[16];
    for (size_t f = 0; f < factors_.size(); ++f) {
      const FactorToMarginalize& fac = factors_[f];
      const int nr = fac.cost->num_residuals();
      const auto& fb = fb_[f];
      const size_t m = fb.size();
      if (m > 16) throw std::logic_error("SparseLm: more than 16 blocks in a factor");
      size_t col = 0;
      for (size_t i = 0; i < m; ++i) {
        jac_ptr[i] = jac_buf_.data() + col * nr;
        col += blocks_[fb[i]].size;
        params[i] = fac.blocks[i];
      }
      Eigen::Map<Eigen::VectorXd> r(r_buf_.data(), nr);
      if (!fac.cost->Evaluate(params, r.data(), jac_ptr)) {
        return std::numeric_limits<double>::quiet_NaN();
      }
      const double sq = r.squaredNorm();
      double w = 1.0;
      if (fac.loss != nullptr) {
        double rho[3];
        fac.loss->Evaluate(sq, rho);
        cost += 0.5 * rho[0];
        w = std::sqrt(std::max(rho[1], 0.0));
      } else {
        cost += 0.5 * sq;
      }
      // g += w^2 J^T r and H += w^2 J_i^T J_j in place (plain loops: blocks are 2-3 columns).
      const double w2 = w * w;
      const double* rv = r.data();
      for (size_t i = 0; i < m; ++i) {
        const int bi = fb[i], si = blocks_[bi].size;
        const double* Ji = jac_ptr[i];
        double* gi = g_.data() + offset_[bi];
        for (int q = 0; q < si; ++q) {
          double acc = 0.0;
          for (int k = 0; k < nr; ++k) acc += Ji[k * si + q] * rv[k];
          gi[q] += w2 * acc;
        }
        for (size_t j = 0; j < m; ++j) {
          const int base = scatter_[f][i * m + j];
          if (base < 0) continue;
          const int bj = fb[j], sj = blocks_[bj].size;
          const double* Jj = jac_ptr[j];
          for (int c = 0; c < sj; ++c) {
            double* dst = hv + cp[offset_[bj] + c] + base;
            const int n = bi == bj ? c + 1 : si;
            for (int q = 0; q < n; ++q) {
              double acc = 0.0;
              for (int k = 0; k < nr; ++k) acc += Ji[k * si + q] * Jj[k * sj + c];
              dst[q] += w2 * acc;
            }
          }
        }
      }
    }
    return cost;
  }

  double Cost() {
    double cost = 0.0;
    const double* params[16];
    for (const FactorToMarginalize& fac : factors_) {
      Eigen::Map<Eigen::VectorXd> r(r_buf_.data(), fac.cost->num_residuals());
      for (size_t i = 0; i < fac.blocks.size(); ++i) params[i] = fac.blocks[i];
      if (!fac.cost->Evaluate(params, r.data(), nullptr)) {
        return std::numeric_limits<double>::quiet_NaN();
      }
      const double sq = r.squaredNorm();
      if (fac.loss != nullptr) {
        double rho[3];
        fac.loss->Evaluate(sq, rho);
        cost += 0.5 * rho[0];
      } else {
        cost += 0.5 * sq;
      }
    }
    return cost;
  }

  void Save(std::vector<double>* x) const {
    for (size_t b = 0; b < blocks_.size(); ++b) {
      std::copy(blocks_[b].data, blocks_[b].data + blocks_[b].size, x->data() + offset_[b]);
    }
  }
  void Restore(const std::vector<double>& x) {
    for (size_t b = 0; b < blocks_.size(); ++b) {
      std::copy(x.data() + offset_[b], x.data() + offset_[b] + blocks_[b].size, blocks_[b].data);
    }
  }
  void Plus(const Eigen::VectorXd& dx) {
    for (size_t b = 0; b < blocks_.size(); ++b) {
      double* x = blocks_[b].data;
      for (int k = 0; k < blocks_[b].size; ++k) x[k] += dx(offset_[b] + k);
      if (blocks_[b].kind == BlockKind::kPose) x[2] = WrapAngle(x[2]);
    }
  }
  // dx^T H dx from the upper triangle.
  double QuadForm(const Eigen::VectorXd& dx) const {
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
  double XNorm() const {
    double s = 0.0;
    for (const BlockInfo& b : blocks_) {
      for (int k = 0; k < b.size; ++k) s += b.data[k] * b.data[k];
    }
    return std::sqrt(s);
  }

  std::vector<BlockInfo> blocks_;
  std::vector<FactorToMarginalize> factors_;
  std::unordered_map<const double*, int> index_;
  std::vector<int> offset_;
  int dim_ = 0;
  int max_rows_ = 0;
  std::vector<std::vector<int>> fb_;       // block indices per factor
  std::vector<std::vector<int>> scatter_;  // per factor, m x m, -1 below the diagonal
  SpMat H_;                                // upper triangle
  Eigen::VectorXd g_;
  Eigen::SimplicialLDLT<SpMat, Eigen::Upper, Eigen::NaturalOrdering<int>> ldlt_;
  std::vector<double> r_buf_, jac_buf_;
  // H^-1 on the pattern of L (Marginals()).
  bool have_z_ = false;
  std::vector<int> z_col_ptr_, z_row_;
  std::vector<double> z_val_, z_diag_;

  double ZAt(int a, int b, bool* in_pattern = nullptr) const {
    if (a == b) return z_diag_[a];
    if (a < b) std::swap(a, b);
    const auto first = z_row_.begin() + z_col_ptr_[b], last = z_row_.begin() + z_col_ptr_[b + 1];
    const auto it = std::lower_bound(first, last, a);
    if (it != last && *it == a) return z_val_[it - z_row_.begin()];
    if (in_pattern != nullptr) *in_pattern = false;
    return 0.0;
  }
};

}  // namespace

struct SlidingWindowSmoother::Epoch {
  double t = 0.0;
  std::array<double, 3> pose{};
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  bool has_cov = false;
  Eigen::Vector3d vel_B = Eigen::Vector3d::Zero();  // published: the interval ending here
  SE2d T() const { return SE2d::FromArray(pose.data()); }
};

struct SlidingWindowSmoother::BiasNode {
  // Per sensor; sized once, so the parameter-block pointers stay valid.
  std::vector<std::array<double, 2>> b, s;
};

struct SlidingWindowSmoother::Factor {
  std::unique_ptr<ceres::CostFunction> cost;
  const ceres::LossFunction* loss = nullptr;
  std::vector<double*> blocks;
  int type = kOfs;
  bool alive = true;
};

SlidingWindowSmoother::SlidingWindowSmoother(const Rig& rig, SlidingWindowOptions options)
    : rig_(rig), options_(std::move(options)), propagator_(rig_, options_.batch) {
  const BatchSmootherOptions& o = options_.batch;
  if (rig_.sensors.empty()) throw InputError("rig has no sensors");
  ValidateOptions(o, "online smoother");
  if (!(options_.window_s > 0.0) || !std::isfinite(options_.window_s)) {
    throw InputError("online smoother option window_s must be positive, got " +
                     std::to_string(options_.window_s));
  }
  if (options_.max_iterations_per_solve < 0) {
    throw InputError("online smoother option max_iterations_per_solve must be >= 0");
  }
  count_sigma_ = o.count_sigma > 0.0 ? o.count_sigma : rig_.count_sigma;
  if (!(count_sigma_ > 0.0)) {
    throw InputError("online smoother: count_sigma (rig noise.count_sigma) must be positive");
  }
  ofs_loss_ = MakeLoss(o.ofs_loss, o.ofs_loss_scale);
  camera_loss_ = MakeLoss(o.camera_loss, o.camera_loss_scale);
  aligned_ = o.initial_pose_GB.has_value();
}

SlidingWindowSmoother::~SlidingWindowSmoother() = default;

int SlidingWindowSmoother::NodeIndex(double t) const {
  const double dt = options_.batch.bias_dt_s;
  if (dt <= 0.0) return 0;
  // Zero-order hold, as the batch smoother: the node at or before t.
  return std::max(0, static_cast<int>(std::floor((t - t_first_) / dt + 1e-9)));
}

void SlidingWindowSmoother::AddFactor(std::unique_ptr<ceres::CostFunction> cost,
                                      const ceres::LossFunction* loss,
                                      std::vector<double*> blocks, int type) {
  auto f = std::make_unique<Factor>();
  f->cost = std::move(cost);
  f->loss = loss;
  f->blocks = std::move(blocks);
  f->type = type;
  for (double* b : f->blocks) adjacency_[b].push_back(f.get());
  if (type == kMargPrior) prior_factor_ = f.get();
  if (type == kPosePrior) pose_prior_factor_ = f.get();
  factors_.push_back(std::move(f));
}

void SlidingWindowSmoother::KillFactor(Factor* f) {
  if (!f->alive) return;
  f->alive = false;
  for (double* b : f->blocks) {
    auto it = adjacency_.find(b);
    if (it == adjacency_.end()) continue;
    auto& v = it->second;
    v.erase(std::remove(v.begin(), v.end(), f), v.end());
  }
  if (f == prior_factor_) prior_factor_ = nullptr;
  if (f == pose_prior_factor_) pose_prior_factor_ = nullptr;
}

SlidingWindowSmoother::BiasNode& SlidingWindowSmoother::NodeFor(double t) {
  const BatchSmootherOptions& o = options_.batch;
  const bool use_b = HasAdditive(o.bias_model), use_s = HasScale(o.bias_model);
  const int n = static_cast<int>(rig_.sensors.size());
  const int j = NodeIndex(t);
  auto make = [&](const BiasNode* from) {
    BiasNode node;
    node.b.assign(use_b ? n : 0, {0.0, 0.0});
    node.s.assign(use_s ? n : 0, {0.0, 0.0});
    if (from != nullptr) {
      node.b = from->b;
      node.s = from->s;
    }
    return node;
  };
  if (nodes_.empty()) {
    // Only for the first epoch: node 0 with the zero-mean priors of the batch smoother.
    BiasNode& node = nodes_[j] = make(nullptr);
    for (int i = 0; i < n; ++i) {
      if (use_b) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasPriorFactor::Create(o.bias_prior_sigma_additive)),
                  nullptr, {node.b[i].data()}, kBiasPrior);
      }
      if (use_s) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasPriorFactor::Create(o.bias_prior_sigma_scale)),
                  nullptr, {node.s[i].data()}, kBiasPrior);
      }
    }
    return node;
  }
  const double rw_dt = o.bias_dt_s > 0.0 ? o.bias_dt_s : 1.0;
  while (nodes_.rbegin()->first < j) {
    const int last = nodes_.rbegin()->first;
    BiasNode& prev = nodes_.rbegin()->second;
    BiasNode& next = nodes_[last + 1] = make(&prev);  // the random walk's mean: carry forward
    for (int i = 0; i < n; ++i) {
      if (use_b) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasRandomWalkFactor::Create(o.bias_rw_sigma_additive, rw_dt)),
                  nullptr, {prev.b[i].data(), next.b[i].data()}, kBiasRw);
      }
      if (use_s) {
        AddFactor(std::unique_ptr<ceres::CostFunction>(
                      factors::BiasRandomWalkFactor::Create(o.bias_rw_sigma_scale, rw_dt)),
                  nullptr, {prev.s[i].data(), next.s[i].data()}, kBiasRw);
      }
    }
  }
  return nodes_.rbegin()->second;
}

EpochPropagator::EpochPropagator(const Rig& rig, const BatchSmootherOptions& options)
    : o_(options),
      count_sigma_(options.count_sigma > 0.0 ? options.count_sigma : rig.count_sigma),
      n_sensors_(static_cast<int>(rig.sensors.size())),
      use_b_(HasAdditive(options.bias_model)),
      use_s_(HasScale(options.bias_model)) {
  per_sensor_ = 2 * (use_b_ ? 1 : 0) + 2 * (use_s_ ? 1 : 0);
  for (const OfsSensor& s : rig.sensors) {
    Eigen::Matrix<double, 2, 3> C;
    for (int j = 0; j < 3; ++j) C.col(j) = PredictCounts<double>(s, Eigen::Vector3d::Unit(j));
    C_.push_back(C);
  }
}

PropagationState EpochPropagator::Initial(double t, const Eigen::Vector3d& mean,
                                          const Eigen::Vector3d& sigma) const {
  PropagationState st;
  st.t = t;
  st.T_GB = SE2d(mean(0), mean(1), mean(2));
  st.cov = sigma.cwiseAbs2().asDiagonal();
  const int nb = bias_size();
  st.bias = Eigen::VectorXd::Zero(nb);
  st.cov_bias = Eigen::MatrixXd::Zero(nb, nb);
  for (int i = 0; i < n_sensors_; ++i) {
    int k = i * per_sensor_;
    if (use_b_) {
      st.cov_bias.diagonal().segment(k, 2).setConstant(o_.bias_prior_sigma_additive *
                                                       o_.bias_prior_sigma_additive);
      k += 2;
    }
    if (use_s_) {
      st.cov_bias.diagonal().segment(k, 2).setConstant(o_.bias_prior_sigma_scale *
                                                       o_.bias_prior_sigma_scale);
    }
  }
  st.cov_pose_bias = Eigen::MatrixXd::Zero(3, nb);
  return st;
}

TrajectoryPoint EpochPropagator::Propagate(const OfsEpoch& e, PropagationState* st) const {
  const double dt = e.t - st->t;
  const int nb = bias_size();
  const bool track_bias = nb > 0 && st->cov_bias.rows() == nb && st->cov_pose_bias.cols() == nb;
  Eigen::Matrix3d N = Eigen::Matrix3d::Zero();
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  struct Used {
    int i;
    double w;
    Eigen::Matrix<double, 2, 3> A;
  };
  std::array<Used, 16> used_buf;
  std::vector<Used> used_heap;
  int used = 0;
  auto push = [&](const Used& u) {
    if (used < 16) {
      used_buf[used] = u;
    } else {
      used_heap.push_back(u);
    }
    ++used;
  };
  for (int i = 0; i < static_cast<int>(e.readings.size()) && i < n_sensors_; ++i) {
    const OfsReading& r = e.readings[i];
    if (!r.valid) continue;
    if (o_.drop_saturated && IsSaturated(r)) {
      continue;
    }
    double w = 1.0 / (count_sigma_ * count_sigma_);
    if (o_.squal_min > 0 && r.squal >= 0 && r.squal < o_.squal_min) {
      if (o_.squal_action == SqualAction::kDrop) continue;
      w /= o_.squal_sigma_factor * o_.squal_sigma_factor;
    }
    Eigen::Matrix<double, 2, 3> A = C_[i];
    Eigen::Vector2d z(r.dx, r.dy);
    const int k = i * per_sensor_;
    if (use_b_) z -= st->bias.segment<2>(k) * dt;
    if (use_s_) {
      const int ks = k + (use_b_ ? 2 : 0);
      A.row(0) *= 1.0 + st->bias(ks);
      A.row(1) *= 1.0 + st->bias(ks + 1);
    }
    N += w * A.transpose() * A;
    v += w * A.transpose() * z;
    push({i, w, A});
  }
  auto used_at = [&](int j) -> const Used& { return j < 16 ? used_buf[j] : used_heap[j - 16]; };
  Eigen::Matrix3d Q;
  Eigen::Vector3d xi;
  Eigen::MatrixXd B;  // d xi / d bias, 3 x nb
  bool ls = false;
  if (used >= 2) {
    const Eigen::LDLT<Eigen::Matrix3d> ldlt(N);
    if (ldlt.info() == Eigen::Success && ldlt.isPositive() && ldlt.vectorD().minCoeff() > 1e-12) {
      Q = ldlt.solve(Eigen::Matrix3d::Identity());
      xi = ldlt.solve(v);
      ls = true;
      if (track_bias) {
        B = Eigen::MatrixXd::Zero(3, nb);
        for (int j = 0; j < used; ++j) {
          const Used& u = used_at(j);
          const Eigen::Matrix<double, 3, 2> K = Q * u.A.transpose() * u.w;
          int k = u.i * per_sensor_;
          if (use_b_) {
            B.middleCols<2>(k) = -dt * K;
            k += 2;
          }
          if (use_s_) B.middleCols<2>(k) = -K * (C_[u.i] * xi).asDiagonal();
        }
      }
    }
  }
  if (!ls) {
    const double q_xy = o_.motion_sigma_xy > 0.0 ? o_.motion_sigma_xy : 1.0;
    const double q_yaw = o_.motion_sigma_yaw > 0.0 ? o_.motion_sigma_yaw : 2.0;
    // Velocity random walk over dt: displacement variance q^2 dt^3 / 3.
    Q = Eigen::Vector3d(q_xy * q_xy, q_xy * q_xy, q_yaw * q_yaw).asDiagonal() * (dt * dt * dt / 3);
    xi = st->vel_B * dt;
  }
  const SE2d T_prev = st->T_GB;
  const SE2d step = SE2d::Exp(xi);
  // Covariance of additive (x, y, yaw) errors in G through T_k = T_k-1 Exp(xi):
  //   F = d x_k / d x_k-1 = [I  J R t_rel; 0 1],  G = d x_k / d xi ~ blockdiag(R V(theta), 1)
  const Eigen::Vector2d t_rel_G = T_prev.rotation() * step.translation();
  Eigen::Matrix3d F = Eigen::Matrix3d::Identity();
  F(0, 2) = -t_rel_G.y();
  F(1, 2) = t_rel_G.x();
  Eigen::Matrix3d G = Eigen::Matrix3d::Identity();
  G.topLeftCorner<2, 2>() = T_prev.rotation() * LeftJacobianSE2(xi(2));
  Eigen::Matrix3d P = F * st->cov * F.transpose() + G * Q * G.transpose();
  if (track_bias) {
    if (B.size() > 0) {
      const Eigen::MatrixXd GB = G * B;
      const Eigen::MatrixXd FPpb = F * st->cov_pose_bias;
      const Eigen::MatrixXd GBPbb = GB * st->cov_bias;
      const Eigen::Matrix3d cross = FPpb * GB.transpose();
      P += cross + cross.transpose() + GBPbb * GB.transpose();
      st->cov_pose_bias = FPpb + GBPbb;
    } else {
      st->cov_pose_bias = F * st->cov_pose_bias;
    }
    for (int i = 0; i < n_sensors_; ++i) {
      int k = i * per_sensor_;
      if (use_b_) {
        st->cov_bias.diagonal().segment(k, 2).array() +=
            o_.bias_rw_sigma_additive * o_.bias_rw_sigma_additive * dt;
        k += 2;
      }
      if (use_s_) {
        st->cov_bias.diagonal().segment(k, 2).array() +=
            o_.bias_rw_sigma_scale * o_.bias_rw_sigma_scale * dt;
      }
    }
  }
  st->t = e.t;
  st->T_GB = T_prev * step;
  st->cov = 0.5 * (P + P.transpose());
  st->vel_B = xi / dt;
  TrajectoryPoint p;
  p.t = e.t;
  p.T_GB = st->T_GB;
  p.cov = st->cov;
  p.vel_B = st->vel_B;
  return p;
}

TrajectoryPoint SlidingWindowSmoother::AddEpoch(const OfsEpoch& e) {
  const BatchSmootherOptions& o = options_.batch;
  const int n_sensors = static_cast<int>(rig_.sensors.size());
  if (finished_) throw std::logic_error("SlidingWindowSmoother::AddEpoch after Finish");
  if (static_cast<int>(e.readings.size()) != n_sensors) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) + " has " +
                     std::to_string(e.readings.size()) + " sensors, the rig " +
                     std::to_string(n_sensors));
  }
  if (!std::isfinite(e.t) || (!epochs_.empty() && !(e.t > epochs_.back().t))) {
    throw InputError("OFS epoch at t=" + std::to_string(e.t) +
                     " is not after the previous epoch (time jump backwards)");
  }
  ++stats_.epochs;
  if (epochs_.empty()) {
    t_first_ = last_solve_t_ = e.t;
    Epoch& first = epochs_.emplace_back();
    first.t = e.t;
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    Eigen::Vector3d sigma(o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw);
    if (o.initial_pose_GB) {
      mean = *o.initial_pose_GB;
      sigma << o.initial_pose_sigma_xy, o.initial_pose_sigma_xy, o.initial_pose_sigma_yaw;
    }
    SE2d(mean(0), mean(1), mean(2)).ToArray(first.pose.data());
    first.cov = sigma.cwiseAbs2().asDiagonal();
    first.has_cov = true;
    prop_ = propagator_.Initial(e.t, mean, sigma);
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::PosePriorFactor::Create(
                  mean, factors::SqrtInformationFromSigmas<3>(sigma))),
              nullptr, {first.pose.data()}, kPosePrior);
    if (o.bias_model != BiasModel::kNone) NodeFor(e.t);
    // The first row's counts cover an unknown interval: ignored, as in the batch smoother.
  } else {
    const double dt = e.t - epochs_.back().t;
    BiasNode* node = o.bias_model != BiasModel::kNone ? &NodeFor(e.t) : nullptr;
    const TrajectoryPoint published = propagator_.Propagate(e, &prop_);
    Epoch& cur = epochs_.emplace_back();
    cur.t = e.t;
    published.T_GB.ToArray(cur.pose.data());
    cur.cov = published.cov;
    cur.has_cov = true;
    cur.vel_B = published.vel_B;
    last_vel_ = cur.vel_B;
    const Epoch& p = epochs_[epochs_.size() - 2];

    const Eigen::Matrix2d sqrt_info_nominal = Eigen::Matrix2d::Identity() / count_sigma_;
    for (int i = 0; i < n_sensors; ++i) {
      const OfsReading& r = e.readings[i];
      if (!r.valid) {
        ++stats_.readings_empty;
        continue;
      }
      if (o.drop_saturated && IsSaturated(r)) {
        ++stats_.readings_saturated;
        continue;
      }
      Eigen::Matrix2d sqrt_info = sqrt_info_nominal;
      if (o.squal_min > 0 && r.squal >= 0 && r.squal < o.squal_min) {
        ++stats_.readings_squal;
        if (o.squal_action == SqualAction::kDrop) continue;
        sqrt_info /= o.squal_sigma_factor;
      }
      ++stats_.readings_used;
      std::vector<double*> blocks{const_cast<double*>(p.pose.data()), cur.pose.data()};
      if (node != nullptr && !node->b.empty()) blocks.push_back(node->b[i].data());
      if (node != nullptr && !node->s.empty()) blocks.push_back(node->s[i].data());
      AddFactor(std::unique_ptr<ceres::CostFunction>(factors::OfsCountFactor::Create(
                    o.bias_model, rig_.sensors[i], Eigen::Vector2d(r.dx, r.dy), dt, sqrt_info)),
                ofs_loss_.get(), std::move(blocks), kOfs);
    }
    if (o.motion_sigma_xy > 0.0 && epochs_.size() >= 3) {
      Epoch& a = epochs_[epochs_.size() - 3];
      Epoch& b = epochs_[epochs_.size() - 2];
      AddFactor(std::unique_ptr<ceres::CostFunction>(factors::MotionSmoothnessFactor::Create(
                    b.t - a.t, cur.t - b.t, o.motion_sigma_xy, o.motion_sigma_yaw)),
                nullptr, {a.pose.data(), b.pose.data(), cur.pose.data()}, kMotion);
    }
  }
  // Fixes that were waiting for the OFS stream to reach them.
  if (!pending_fixes_.empty()) {
    std::vector<CameraFix> waiting;
    waiting.swap(pending_fixes_);
    stats_.fixes_pending = 0;
    for (const CameraFix& f : waiting) AddFix(f);
  }
  return Newest();
}

bool SlidingWindowSmoother::InsertFix(const CameraFix& fix) {
  const int n = static_cast<int>(epochs_.size());
  if (fix.t < epochs_.front().t - kSnapTolS) return false;
  Eigen::Matrix3d sqrt_info;
  try {
    sqrt_info = factors::SqrtInformation<3>(CameraFixCovariance(rig_, fix));
  } catch (const std::invalid_argument&) {
    throw InputError("camera fix at t=" + std::to_string(fix.t) +
                     ": covariance not positive definite");
  }
  const Eigen::Vector3d z(fix.T_GB.x(), fix.T_GB.y(), fix.T_GB.yaw());
  // Interval [t_k, t_k+1] containing fix.t.
  int k = 0;
  {
    int lo = 0, hi = n;  // first epoch with t > fix.t
    while (lo < hi) {
      const int mid = (lo + hi) / 2;
      if (epochs_[mid].t > fix.t) {
        hi = mid;
      } else {
        lo = mid + 1;
      }
    }
    k = std::clamp(lo - 1, 0, std::max(0, n - 2));
  }
  if (n == 1 || std::abs(fix.t - epochs_[k].t) <= kSnapTolS) {
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::CameraPoseFactor::Create(z, sqrt_info)),
              camera_loss_.get(), {epochs_[k].pose.data()}, kCamera);
  } else if (std::abs(fix.t - epochs_[k + 1].t) <= kSnapTolS) {
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::CameraPoseFactor::Create(z, sqrt_info)),
              camera_loss_.get(), {epochs_[k + 1].pose.data()}, kCamera);
  } else {
    const double s = (fix.t - epochs_[k].t) / (epochs_[k + 1].t - epochs_[k].t);
    AddFactor(std::unique_ptr<ceres::CostFunction>(
                  factors::InterpolatedCameraPoseFactor::Create(z, s, sqrt_info)),
              camera_loss_.get(), {epochs_[k].pose.data(), epochs_[k + 1].pose.data()}, kCamera);
  }
  return true;
}

// Before the first fix the poses are dead reckoning from the first-pose prior's mean; the first
// fix moves the whole window rigidly onto it (C T_est(t_fix) = T_fix) and re-centres the weak
// first-pose prior on the moved first pose, as the batch smoother's initial guess does.
void SlidingWindowSmoother::AlignToFirstFix(const CameraFix& fix) {
  aligned_ = true;
  if (prior_factor_ != nullptr) return;  // the window already left the start: solves decide
  const int n = static_cast<int>(epochs_.size());
  SE2d T_est = epochs_.front().T();
  if (n > 1) {
    int k = 0;
    while (k + 2 < n && epochs_[k + 1].t <= fix.t) ++k;
    const double s = std::clamp((fix.t - epochs_[k].t) / (epochs_[k + 1].t - epochs_[k].t), 0.0,
                                1.0);
    T_est = Interpolate(epochs_[k].T(), epochs_[k + 1].T(), s);
  }
  const SE2d C = fix.T_GB * T_est.Inverse();
  for (Epoch& e : epochs_) (C * e.T()).ToArray(e.pose.data());
  prop_.T_GB = epochs_.back().T();
  if (pose_prior_factor_ != nullptr) {
    Factor* old = pose_prior_factor_;
    double* block = old->blocks[0];
    KillFactor(old);
    const BatchSmootherOptions& o = options_.batch;
    const Eigen::Vector3d sigma(o.prior_sigma_xy, o.prior_sigma_xy, o.prior_sigma_yaw);
    AddFactor(std::unique_ptr<ceres::CostFunction>(factors::PosePriorFactor::Create(
                  Eigen::Vector3d(block[0], block[1], block[2]),
                  factors::SqrtInformationFromSigmas<3>(sigma))),
              nullptr, {block}, kPosePrior);
  }
}

FixStatus SlidingWindowSmoother::AddFix(const CameraFix& fix) {
  if (finished_ || !std::isfinite(fix.t)) {
    ++stats_.fixes_rejected_outside;
    return FixStatus::kRejectedOld;
  }
  if (epochs_.empty() || fix.t > epochs_.back().t + kSnapTolS) {
    pending_fixes_.push_back(fix);
    stats_.fixes_pending = static_cast<int>(pending_fixes_.size());
    return FixStatus::kPending;
  }
  if (!InsertFix(fix)) {
    if (fix.t < t_first_ - kSnapTolS) {
      ++stats_.fixes_rejected_outside;
    } else {
      ++stats_.fixes_rejected_old;
    }
    return FixStatus::kRejectedOld;
  }
  ++stats_.fixes_used;
  if (!aligned_) AlignToFirstFix(fix);
  fix_since_solve_ = true;
  return FixStatus::kAccepted;
}

bool SlidingWindowSmoother::SolveDue() const {
  if (finished_ || epochs_.size() < 2) return false;
  if (options_.solve_on_fix && fix_since_solve_) return true;
  return options_.solve_rate_hz > 0.0 &&
         epochs_.back().t - last_solve_t_ >= 1.0 / options_.solve_rate_hz - 1e-9;
}

void SlidingWindowSmoother::EmitFinal(const Epoch& e, const Epoch* next) {
  TrajectoryPoint p;
  p.t = e.t;
  p.T_GB = e.T();
  if (e.has_cov && options_.covariance) p.cov = e.cov;
  // Velocity as the batch smoother defines it: the mean of the two intervals an epoch joins.
  if (next != nullptr) {
    const Eigen::Vector3d cur = e.T().Between(next->T()).Log() / (next->t - e.t);
    p.vel_B = have_final_vel_ ? Eigen::Vector3d(0.5 * (last_final_interval_vel_ + cur)) : cur;
    last_final_interval_vel_ = cur;
    have_final_vel_ = true;
  } else {
    p.vel_B = last_final_interval_vel_;
  }
  final_.push_back(p);
}

std::vector<BlockInfo> SlidingWindowSmoother::AllBlocks() const {
  std::vector<BlockInfo> blocks;
  for (const Epoch& e : epochs_) {
    blocks.push_back({const_cast<double*>(e.pose.data()), 3, BlockKind::kPose});
  }
  for (const auto& [j, node] : nodes_) {
    for (const auto* v : {&node.b, &node.s}) {
      for (const auto& u : *v) blocks.push_back({const_cast<double*>(u.data()), 2, BlockKind::kVector});
    }
  }
  return blocks;
}

// One epoch at a time (sequential elimination keeps each Schur complement ~20 states): the
// oldest pose, and every bias node older than the node of the new oldest epoch's reading.
void SlidingWindowSmoother::MarginalizeFront() {
  bool any = false;
  while (epochs_.size() > 3 && epochs_.front().t < epochs_.back().t - options_.window_s) {
    any = true;
    Epoch& e0 = epochs_[0];
    const int keep_node = NodeIndex(epochs_[1].t);
    std::set<const double*> marg{e0.pose.data()};
    std::vector<int> marg_nodes;
    for (auto& [j, node] : nodes_) {
      if (j >= keep_node) break;
      marg_nodes.push_back(j);
      for (auto* v : {&node.b, &node.s}) {
        for (auto& u : *v) marg.insert(u.data());
      }
    }
    std::vector<Factor*> involved;
    std::set<Factor*> seen;
    for (const double* b : marg) {
      auto it = adjacency_.find(b);
      if (it == adjacency_.end()) continue;
      for (Factor* f : it->second) {
        if (f->alive && seen.insert(f).second) involved.push_back(f);
      }
    }
    std::vector<FactorToMarginalize> to_marg;
    std::vector<BlockInfo> table;
    std::set<const double*> in_table;
    for (Factor* f : involved) {
      to_marg.push_back({f->cost.get(), f->loss, f->blocks});
      const auto& sizes = f->cost->parameter_block_sizes();
      for (size_t b = 0; b < f->blocks.size(); ++b) {
        if (in_table.insert(f->blocks[b]).second) {
          // Poses are the only 3-blocks, bias nodes the only 2-blocks.
          table.push_back({f->blocks[b], sizes[b], sizes[b] == 3 ? BlockKind::kPose
                                                                 : BlockKind::kVector});
        }
      }
    }
    std::vector<std::pair<const double*, Eigen::VectorXd>> x_bar_override;
    if (prior_factor_ != nullptr && seen.count(prior_factor_)) {
      const LinearPrior& old =
          static_cast<const LinearPriorCostFunction*>(prior_factor_->cost.get())->prior();
      for (size_t b = 0; b < old.blocks.size(); ++b) {
        x_bar_override.emplace_back(old.blocks[b].data, old.x_bar[b]);
      }
    }
    EmitFinal(e0, &epochs_[1]);
    LinearPrior prior =
        Marginalize(to_marg, table, marg, x_bar_override, options_.marginalization);
    for (Factor* f : involved) KillFactor(f);
    stats_.prior_rows = static_cast<int>(prior.r0.size());
    stats_.prior_dropped_eigenvalues = prior.dropped_eigenvalues;
    if (!prior.empty()) {
      std::vector<double*> blocks;
      for (const BlockInfo& b : prior.blocks) blocks.push_back(b.data);
      AddFactor(std::make_unique<LinearPriorCostFunction>(std::move(prior)), nullptr,
                std::move(blocks), kMargPrior);
    }
    for (const double* b : marg) adjacency_.erase(b);
    for (int j : marg_nodes) nodes_.erase(j);
    epochs_.pop_front();
    ++stats_.marginalized_epochs;
  }
  if (any) {
    factors_.erase(std::remove_if(factors_.begin(), factors_.end(),
                                  [](const std::unique_ptr<Factor>& f) { return !f->alive; }),
                   factors_.end());
  }
}

SolveReport SlidingWindowSmoother::SolveWindow(int max_iterations, bool covariance) {
  const BatchSmootherOptions& o = options_.batch;
  SolveReport report;
  const auto t_start = std::chrono::steady_clock::now();
  if (options_.solver == WindowSolver::kSparseLm) {
    // Elimination order: poses in time, each bias node right after the last pose it covers.
    std::vector<BlockInfo> blocks;
    std::vector<int> pose_at;  // epoch -> index in blocks
    auto node_it = nodes_.begin();
    std::vector<int> newest_bias;  // block ids of the newest node, per sensor b_i then s_i
    auto push_node = [&](const BiasNode& node) {
      if (&node == &nodes_.rbegin()->second) {
        const int first = static_cast<int>(blocks.size());
        const int nb = static_cast<int>(node.b.size()), ns = static_cast<int>(node.s.size());
        newest_bias.clear();
        for (size_t i = 0; i < rig_.sensors.size(); ++i) {
          if (nb > 0) newest_bias.push_back(first + static_cast<int>(i));
          if (ns > 0) newest_bias.push_back(first + nb + static_cast<int>(i));
        }
      }
      for (const auto* v : {&node.b, &node.s}) {
        for (const auto& u : *v) {
          blocks.push_back({const_cast<double*>(u.data()), 2, BlockKind::kVector});
        }
      }
    };
    for (size_t k = 0; k < epochs_.size(); ++k) {
      pose_at.push_back(static_cast<int>(blocks.size()));
      blocks.push_back({epochs_[k].pose.data(), 3, BlockKind::kPose});
      const int next = k + 1 < epochs_.size() ? NodeIndex(epochs_[k + 1].t)
                                               : std::numeric_limits<int>::max();
      while (node_it != nodes_.end() && node_it->first < next) push_node((node_it++)->second);
    }
    while (node_it != nodes_.end()) push_node((node_it++)->second);
    std::vector<FactorToMarginalize> list;
    list.reserve(factors_.size());
    for (const auto& f : factors_) {
      if (f->alive) list.push_back({f->cost.get(), f->loss, f->blocks});
    }
    SparseLm lm(blocks, std::move(list));
    SparseLm::Result r;
    if (max_iterations > 0) r = lm.Solve(max_iterations, o.function_tolerance);
    report.iterations = r.iterations;
    report.usable = r.usable;
    report.window_epochs = static_cast<int>(epochs_.size());
    report.solve_time_s = Seconds(t_start);
    if (covariance) {
      const auto t_cov = std::chrono::steady_clock::now();
      std::vector<Eigen::MatrixXd> cov;
      Eigen::MatrixXd joint;
      if (lm.Marginals(&cov)) {
        std::vector<Eigen::MatrixXd> pose_cov;
        for (int i : pose_at) pose_cov.push_back(cov[i]);
        StoreCovariances(pose_cov);
        if (!newest_bias.empty()) {
          std::vector<int> ids{pose_at.back()};
          ids.insert(ids.end(), newest_bias.begin(), newest_bias.end());
          joint = lm.Joint(ids);
        }
      }
      report.covariance_time_s = Seconds(t_cov);
      FinishSolve(joint.size() > 0 ? &joint : nullptr);
      return report;
    }
    FinishSolve(nullptr);
    return report;
  }
  ceres::Problem::Options problem_options;
  problem_options.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  problem_options.enable_fast_removal = false;
  ceres::Problem problem(problem_options);
  factors::Se2Manifold se2_manifold;
  const std::vector<BlockInfo> blocks = AllBlocks();
  for (const BlockInfo& b : blocks) {
    problem.AddParameterBlock(b.data, b.size,
                              b.kind == BlockKind::kPose ? &se2_manifold : nullptr);
  }
  for (const auto& f : factors_) {
    if (!f->alive) continue;
    problem.AddResidualBlock(f->cost.get(), const_cast<ceres::LossFunction*>(f->loss),
                             f->blocks);
  }
  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  solver_options.sparse_linear_algebra_library_type =
      ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE) ? ceres::SUITE_SPARSE
                                                                            : ceres::EIGEN_SPARSE;
  solver_options.max_num_iterations = max_iterations;
  solver_options.function_tolerance = o.function_tolerance;
  solver_options.num_threads = o.num_threads;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  ceres::Solver::Summary summary;
  if (max_iterations > 0) ceres::Solve(solver_options, &problem, &summary);
  report.iterations = std::max(0, static_cast<int>(summary.iterations.size()) - 1);
  report.usable = max_iterations == 0 || summary.IsSolutionUsable();
  report.window_epochs = static_cast<int>(epochs_.size());
  report.solve_time_s = Seconds(t_start);

  if (covariance) {
    const auto t_cov = std::chrono::steady_clock::now();
    std::vector<double*> ptrs;
    std::vector<int> sizes;
    for (const BlockInfo& b : blocks) {
      ptrs.push_back(b.data);
      sizes.push_back(b.size);
    }
    std::vector<Eigen::MatrixXd> cov;
    if (MarginalCovariances(problem, ptrs, sizes, o.num_threads, &cov)) StoreCovariances(cov);
    report.covariance_time_s = Seconds(t_cov);
  }
  FinishSolve(nullptr);
  return report;
}

// cov: per epoch (its first epochs_.size() entries).
void SlidingWindowSmoother::StoreCovariances(const std::vector<Eigen::MatrixXd>& cov) {
  for (size_t i = 0; i < epochs_.size(); ++i) {
    epochs_[i].cov = 0.5 * (cov[i] + cov[i].transpose());
    epochs_[i].has_cov = true;
  }
}

Eigen::VectorXd SlidingWindowSmoother::NewestBias() const {
  Eigen::VectorXd v = Eigen::VectorXd::Zero(propagator_.bias_size());
  if (nodes_.empty() || v.size() == 0) return v;
  const BiasNode& node = nodes_.rbegin()->second;
  int k = 0;
  for (size_t i = 0; i < rig_.sensors.size(); ++i) {
    if (!node.b.empty()) {
      v.segment<2>(k) << node.b[i][0], node.b[i][1];
      k += 2;
    }
    if (!node.s.empty()) {
      v.segment<2>(k) << node.s[i][0], node.s[i][1];
      k += 2;
    }
  }
  return v;
}

// After a solve: velocity of the newest interval, and the propagation restarts from the solved
// newest pose and bias; joint = covariance of (newest pose, newest bias node) when this solve
// computed one (else the propagated covariances go on).
void SlidingWindowSmoother::FinishSolve(const Eigen::MatrixXd* joint) {
  if (epochs_.size() >= 2) {
    Epoch& a = epochs_[epochs_.size() - 2];
    Epoch& b = epochs_.back();
    b.vel_B = a.T().Between(b.T()).Log() / (b.t - a.t);
    last_vel_ = b.vel_B;
  }
  if (!epochs_.empty()) {
    const Epoch& e = epochs_.back();
    prop_.t = e.t;
    prop_.T_GB = e.T();
    prop_.vel_B = e.vel_B;
    prop_.cov = e.cov;
    prop_.bias = NewestBias();
    const int nb = propagator_.bias_size();
    if (joint != nullptr && joint->rows() == 3 + nb) {
      prop_.cov = joint->topLeftCorner<3, 3>();
      prop_.cov_pose_bias = joint->topRightCorner(3, nb);
      prop_.cov_bias = joint->bottomRightCorner(nb, nb);
    }
  }
  ++stats_.solves;
}

SolveReport SlidingWindowSmoother::Solve() {
  const auto t_start = std::chrono::steady_clock::now();
  const int before = stats_.marginalized_epochs;
  MarginalizeFront();
  const double t_marg = Seconds(t_start);
  SolveReport r = SolveWindow(options_.max_iterations_per_solve,
                              options_.covariance &&
                                  (fix_since_solve_ || !options_.covariance_on_fixes_only));
  r.marginalize_time_s = t_marg;
  r.marginalized_epochs = stats_.marginalized_epochs - before;
  fix_since_solve_ = false;
  if (!epochs_.empty()) last_solve_t_ = epochs_.back().t;
  return r;
}

SolveReport SlidingWindowSmoother::Finish() {
  SolveReport r;
  if (finished_) return r;
  stats_.fixes_rejected_outside += static_cast<int>(pending_fixes_.size());
  pending_fixes_.clear();
  stats_.fixes_pending = 0;
  finished_ = true;
  if (epochs_.empty()) return r;
  r = SolveWindow(options_.batch.max_iterations, options_.covariance);
  for (size_t i = 0; i < epochs_.size(); ++i) {
    EmitFinal(epochs_[i], i + 1 < epochs_.size() ? &epochs_[i + 1] : nullptr);
  }
  return r;
}

std::vector<TrajectoryPoint> SlidingWindowSmoother::TakeFinal() {
  std::vector<TrajectoryPoint> out;
  out.swap(final_);
  return out;
}

TrajectoryPoint SlidingWindowSmoother::Newest() const {
  TrajectoryPoint p;
  if (epochs_.empty()) return p;
  const Epoch& e = epochs_.back();
  p.t = e.t;
  p.T_GB = e.T();
  p.cov = e.cov;
  p.vel_B = e.vel_B;
  return p;
}

Trajectory SlidingWindowSmoother::Window() const {
  Trajectory traj;
  traj.has_cov = true;
  traj.has_vel = true;
  for (const Epoch& e : epochs_) {
    TrajectoryPoint p;
    p.t = e.t;
    p.T_GB = e.T();
    p.cov = e.cov;
    p.vel_B = e.vel_B;
    traj.points.push_back(p);
  }
  return traj;
}

std::vector<BiasSample> SlidingWindowSmoother::WindowBias() const {
  std::vector<BiasSample> out;
  const double dt = options_.batch.bias_dt_s;
  for (const auto& [j, node] : nodes_) {
    for (size_t i = 0; i < rig_.sensors.size(); ++i) {
      BiasSample s;
      s.t = t_first_ + (dt > 0.0 ? j * dt : 0.0);
      s.sensor = static_cast<int>(i);
      if (!node.b.empty()) {
        s.has_additive = true;
        s.b << node.b[i][0], node.b[i][1];
      }
      if (!node.s.empty()) {
        s.has_scale = true;
        s.s << node.s[i][0], node.s[i][1];
      }
      out.push_back(s);
    }
  }
  return out;
}

}  // namespace ofsfuse::graph
