#include "graph/solver/ceres_adapter.h"

#include <ceres/ceres.h>

#include <array>
#include <memory>
#include <stdexcept>
#include <vector>

#include "factors/se2_manifold.h"

namespace ofsfuse::solver {

namespace {

class ProgressCallback final : public ceres::IterationCallback {
 public:
  ProgressCallback(std::ostream* os, std::string prefix) : os_(os), prefix_(std::move(prefix)) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    (*os_) << prefix_ << ": iter " << s.iteration << " cost " << s.cost << " |step| " << s.step_norm
           << " " << (s.step_is_successful ? "ok" : "rejected") << "\n";
    os_->flush();
    return ceres::SOLVER_CONTINUE;
  }

 private:
  std::ostream* os_;
  std::string prefix_;
};

// One group of a grouped term as a Ceres cost function of the group's blocks (Ceres applies a
// loss per residual block; a grouped term's loss is per group), evaluated alone
// (GroupedCostFunction::EvaluateGroup; the term's other blocks, not read, point to the store).
class GroupView final : public ceres::CostFunction {
 public:
  static constexpr int kMaxBlocks = 16;
  GroupView(const GroupedCostFunction* f, int g, const Problem& p, const int* blocks, int m)
      : f_(f), g_(g), grp_(f->group(g)), m_(m) {
    if (m > kMaxBlocks) {
      throw std::logic_error("GroupView: term too large");
    }
    set_num_residuals(grp_.rows);
    for (int i = 0; i < m; ++i) {
      store_[i] = p.block(blocks[i]).x;
      if ((grp_.block_mask >> i) & 1u) {
        mutable_parameter_block_sizes()->push_back(p.block(blocks[i]).size);
        store_x_.push_back(store_[i]);
      }
    }
  }
  // The store's values of the group's blocks (what the residual block is added with).
  const std::vector<double*>& parameters() const { return store_x_; }

  bool Evaluate(double const* const* parameters, double* residuals,
                double** jacobians) const override {
    std::array<const double*, kMaxBlocks> x{};
    std::array<double*, kMaxBlocks> jp{};
    int k = 0;
    for (int i = 0; i < m_; ++i) {
      const bool in = (grp_.block_mask >> i) & 1u;
      x[i] = in ? parameters[k] : store_[i];
      jp[i] = jacobians != nullptr && in ? jacobians[k] : nullptr;
      k += in;
    }
    return f_->EvaluateGroup(g_, x.data(), residuals, jacobians != nullptr ? jp.data() : nullptr);
  }

 private:
  const GroupedCostFunction* f_;
  int g_;
  GroupedCostFunction::Group grp_;
  int m_;
  std::array<double*, kMaxBlocks> store_{};
  std::vector<double*> store_x_;
};

// A ceres::Problem over the blocks and terms of `problem`, owning nothing but the group views.
struct CeresView {
  factors::Se2Manifold se2;
  std::unique_ptr<ceres::Problem> problem;
  std::vector<std::unique_ptr<GroupView>> groups;

  explicit CeresView(const Problem& p) {
    ceres::Problem::Options po;
    po.cost_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    po.enable_fast_removal = false;
    problem = std::make_unique<ceres::Problem>(po);
    for (const Block& b : p.blocks()) {
      problem->AddParameterBlock(b.x, b.size, b.chart == Chart::kSe2 ? &se2 : nullptr);
    }
    std::vector<double*> params;
    for (int t = 0; t < p.num_terms(); ++t) {
      if (const GroupedCostFunction* gc = p.grouped(t)) {  // one residual block per group
        for (int g = 0; g < gc->num_groups(); ++g) {
          groups.push_back(
              std::make_unique<GroupView>(gc, g, p, p.term_blocks(t), p.term_size(t)));
          problem->AddResidualBlock(groups.back().get(),
                                    const_cast<ceres::LossFunction*>(p.loss(t)),
                                    groups.back()->parameters());
        }
        continue;
      }
      params.clear();
      for (int i = 0; i < p.term_size(t); ++i) params.push_back(p.block(p.term_blocks(t)[i]).x);
      problem->AddResidualBlock(const_cast<ceres::CostFunction*>(p.cost(t)),
                                const_cast<ceres::LossFunction*>(p.loss(t)), params);
    }
  }
};

ceres::SparseLinearAlgebraLibraryType SparseLibrary() {
  return ceres::IsSparseLinearAlgebraLibraryTypeAvailable(ceres::SUITE_SPARSE)
             ? ceres::SUITE_SPARSE
             : ceres::EIGEN_SPARSE;
}

}  // namespace

SparseLmSummary SolveWithCeres(const Problem& problem, const CeresOptions& o) {
  CeresView view(problem);
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.sparse_linear_algebra_library_type = SparseLibrary();
  so.max_num_iterations = o.max_iterations;
  so.function_tolerance = o.function_tolerance;
  so.num_threads = o.num_threads;
  so.use_inner_iterations = false;
  so.logging_type = ceres::SILENT;
  so.minimizer_progress_to_stdout = false;
  if (o.problem_order) {
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (int b = 0; b < problem.num_blocks(); ++b) {
      ordering->AddElementToGroup(problem.block(b).x, b);
    }
    so.linear_solver_ordering = ordering;
  }
  std::unique_ptr<ProgressCallback> progress;
  if (o.progress != nullptr) {
    progress = std::make_unique<ProgressCallback>(o.progress, o.progress_prefix);
    so.callbacks.push_back(progress.get());
  }
  SparseLmSummary out;
  ceres::Solver::Summary summary;
  if (o.max_iterations > 0) {
    ceres::Solve(so, view.problem.get(), &summary);
    out.iterations = std::max(0, static_cast<int>(summary.iterations.size()) - 1);
    out.initial_cost = summary.initial_cost;
    out.final_cost = summary.final_cost;
    out.usable = summary.IsSolutionUsable();
    out.converged = summary.termination_type == ceres::CONVERGENCE;
    out.message = summary.message;
  } else {
    double cost = 0.0;
    out.usable =
        view.problem->Evaluate(ceres::Problem::EvaluateOptions(), &cost, nullptr, nullptr, nullptr);
    out.initial_cost = out.final_cost = cost;
    out.message = "no iterations";
  }
  return out;
}

bool CeresCovariance(const Problem& problem, int num_threads, std::vector<Eigen::MatrixXd>* cov) {
  CeresView view(problem);
  ceres::Covariance::Options co;
  co.algorithm_type = ceres::SPARSE_QR;
  co.sparse_linear_algebra_library_type = SparseLibrary();
  co.num_threads = num_threads;
  co.apply_loss_function = true;
  ceres::Covariance covariance(co);
  std::vector<std::pair<const double*, const double*>> pairs;
  for (const Block& b : problem.blocks()) pairs.emplace_back(b.x, b.x);
  if (!covariance.Compute(pairs, view.problem.get())) return false;
  cov->resize(problem.num_blocks());
  for (int b = 0; b < problem.num_blocks(); ++b) {
    const Block& blk = problem.block(b);
    Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> c(blk.size, blk.size);
    covariance.GetCovarianceBlockInTangentSpace(blk.x, blk.x, c.data());
    (*cov)[b] = c;
  }
  return true;
}

}  // namespace ofsfuse::solver
