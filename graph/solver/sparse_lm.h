// Levenberg-Marquardt for the smoothers' sparse problems (the default solver of the batch
// smoother and of the window; graph/solver/ceres_adapter.h is the cross-check).
//
// Per construction: the block pattern of H = J^T J (upper triangle, CSC) and a scatter map from
// every term's block pairs into it, and one symbolic analysis of H in the block order given
// (natural order: the callers order states by time, each bias node after the last pose that
// reads it, so the factor is banded and no fill-reducing ordering is computed). Per iteration:
// every cost function is evaluated with its analytic Jacobians, w^2 J_a^T J_b is added in
// place (w the robust weight of graph/solver/problem.h), and (H + diag(H) / radius) dx = -g is
// solved by a numeric LDL^T on that symbolic analysis. Step rules are Ceres' LM (step quality 1e-3,
// radius update max(1/3, 1 - (2 rho - 1)^3), function and parameter tolerances).
//
// Why not Ceres for every solve: a Ceres Solve() redoes program, Jacobian layout, J^T J pattern,
// AMD and CHOLMOD analysis each call, about 40 % of a window solve (perf), and its general
// block-sparse Jacobian costs the 1-hour batch 2x a plain chain (bench/README.md).
#pragma once

#include <Eigen/Core>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <cstdint>
#include <ostream>
#include <string>
#include <vector>

#include "graph/solver/problem.h"
#include "graph/solver/sparse_inverse.h"

namespace ofsfuse::solver {

struct SparseLmOptions {
  // Iteration cap; each is one linearisation and one numeric LDL^T. 0 evaluates only.
  int max_iterations = 50;
  // Stop when an accepted step lowers the cost by less than this fraction of it (Ceres'
  // function_tolerance). Default 1e-6.
  double function_tolerance = 1e-6;
  // Stop when |dx| <= parameter_tolerance (|x| + parameter_tolerance). Default 1e-8.
  double parameter_tolerance = 1e-8;
  // Initial trust region radius: the damping is diag(H) / radius. 1e10 starts as Gauss-Newton
  // (the smoothers start near the minimum; Ceres' 1e4 made the first steps gradient-like along
  // the slow drift modes of a 1000-pose chain, whose eigenvalues are ~1e-6 of the diagonal).
  double initial_radius = 1e10;
  // After the solve, factor the undamped H once more and report a rank-deficient problem
  // (SparseLmSummary::rank_deficient): a pivot D_i <= rank_tolerance * H_ii. Costs one
  // numeric factorisation. Default on; the window turns it off (its covariance step detects
  // the same).
  bool check_rank = true;
  double rank_tolerance = 1e-10;
  // One line per iteration ("PREFIX: iter N cost C |step| S ok|rejected") when non-null.
  std::ostream* progress = nullptr;
  std::string progress_prefix = "lm";
};

struct SparseLmSummary {
  int iterations = 0;                           // linear solves (accepted and rejected steps)
  double initial_cost = 0.0, final_cost = 0.0;  // 0.5 sum rho(|r|^2)
  bool usable = false;                          // finite cost at the returned values
  bool converged = false;                       // a tolerance was met (not the iteration cap)
  bool rank_deficient = false;     // H singular at the solution (check_rank): some direction
                                   // has no information; the values there are arbitrary
  int rank_deficient_column = -1;  // first such scalar column (block order)
  std::string message;
};

class SparseLm {
 public:
  // The problem's blocks in elimination order. The problem and the values it points to must
  // outlive the solver (or the next Reset()).
  // keep_for_reuse: a solver that will be Reset() onto problems of one structure many times
  // (the window). It keeps the structure key and Reset()'s scratch buffers, and with the
  // symbolic analysis each row's pattern of L in the order the numeric LDL^T visits it (one int
  // per entry of L), so every factorisation skips the elimination-tree walks (the same
  // operations in Eigen's order: the same bits). Off by default: a one-shot solver (the batch)
  // frees all that after construction (on the 1-hour log it would be ~30 % more than L), and a
  // Reset() of it analyses anew.
  explicit SparseLm(const Problem& problem, bool keep_for_reuse = false);

  // Re-targets the solver to another problem (the window after it slid), keeping what does not
  // change: every buffer keeps its storage (no allocation once the sizes have been seen), and
  // when the new problem has the same block sizes and the same block pattern of H as the one
  // analysed last, H's layout and the symbolic analysis of its LDL^T (elimination tree, column
  // counts, L's row storage) are kept, and with the same term list also the scatter map.
  // Everything kept is a function of the structure only, so a solve after Reset() gives the
  // bits a freshly constructed SparseLm gives. Returns true when the symbolic analysis was
  // reused. Invalidates Marginals()/Joint() of the previous problem.
  bool Reset(const Problem& problem);
  // Symbolic analyses done since construction (1 after the constructor; +1 per Reset() whose
  // structure differed from the last one analysed), and scatter maps built.
  int symbolic_analyses() const { return symbolic_analyses_; }
  int scatter_builds() const { return scatter_builds_; }
  // Of the last scatter map built, the terms whose entries were searched (the others were
  // copied from the previous map: same key at the same index, the pattern kept).
  int scatter_terms_searched() const { return scatter_terms_searched_; }

  // Minimises from the blocks' current values; leaves the solution in them.
  SparseLmSummary Solve(const SparseLmOptions& options);

  // Marginal covariance of every block at the current values (tangent space), from H by the
  // sparse inverse. false when H is not positive definite. relinearize = false reuses H of the
  // last Solve(), which is always at the values it returns: only when nothing changed them
  // since (the window's covariance right after its solve; saves one linearisation).
  bool Marginals(std::vector<Eigen::MatrixXd>* cov, bool relinearize = true);
  // After Marginals(): the joint covariance of the given blocks (stacked in that order); empty
  // when a pair lies outside the pattern of L or the result is not positive definite.
  Eigen::MatrixXd Joint(const std::vector<int>& blocks) const;

  // Marginal variance of the last scalar of the order (the last block, when of size 1): 1 / D
  // of the last pivot of H = L D L^T, the Schur complement of everything before it. One
  // numeric factorisation (and a linearisation when nothing was solved); NaN when H is not
  // positive definite there. The batch's camera time offset, without the full covariance.
  double LastScalarVariance();

  int dim() const { return dim_; }

 private:
  using SpMat = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
  // Eigen's SimplicialLDLT in the given order. Its analyzePattern() with NaturalOrdering<int>
  // still builds the full symmetric matrix and a permuted copy (it tests for
  // NaturalOrdering<Index>, a different type): a tenth of a batch solve. This analyses the
  // upper triangle as it is.
  class InOrderLdlt
      : public Eigen::SimplicialLDLT<SpMat, Eigen::Upper, Eigen::NaturalOrdering<int>> {
   public:
    void AnalyzeInOrder(const SpMat& upper) {
      m_Pinv.resize(0);
      m_P.resize(0);
      analyzePattern_preordered(upper, true);
      AdviseL();  // L's storage is allocated, not yet written (factorize fills it)
    }
    void AdviseL();  // graph/solver/huge_pages.h for L's values and row indices
    // The rows' patterns of L from the analysis (Eigen's factorize_preordered's walks, once),
    // and L's row indices written; then Factor() is factorize() without the walks.
    void RecordRowPatterns(const SpMat& upper);
    void Factor(const SpMat& upper);
    bool has_row_patterns() const { return !row_ptr_.empty(); }
    void ForgetRowPatterns() { row_ptr_.clear(); }

   private:
    std::vector<int> row_ptr_, row_cols_;  // per row k: the columns i of L(k, i), in order
    std::vector<int> count_;               // Factor(): entries of each column filled so far
    std::vector<double> y_;                // Factor(): the dense row being solved
  };
  void Factorize();    // H_ into ldlt_ (by the recorded row patterns when kept)
  double Linearize();  // H, g at the current values; returns the cost
  void Save(std::vector<double>* x) const;
  void Restore(const std::vector<double>& x);
  void Plus(const Eigen::VectorXd& dx);
  double QuadForm(const Eigen::VectorXd& dx) const;
  double XNorm() const;
  int FirstSingularColumn(double tolerance);  // factors the undamped H; -1 when regular

  // Reset() steps: the block pattern of a problem into nbr_ptr/nbr (buffers reused); H's
  // scalar layout and the symbolic analysis from offset_/nbr_ptr_/nbr_; the scatter map.
  void BlockPattern(const Problem& p, std::vector<int>* nbr_ptr, std::vector<int>* nbr);
  void BuildLayout();
  void BuildScatter(bool pattern_kept);
  bool SameTerms(const Problem& p) const;  // the terms' block lists equal term_key_'s

  const Problem* problem_ = nullptr;
  std::vector<int> offset_;
  int dim_ = 0;
  int max_rows_ = 0;
  size_t max_cols_ = 0;
  // The structure analysed last (the cache key): block offsets, the upper block pattern as CSR
  // over block columns (nbr_ptr_, nbr_), per neighbour its first row within the column
  // (prefix_), and the terms' block lists the scatter map was built for (per term its size,
  // then its blocks).
  std::vector<int> nbr_ptr_, nbr_, prefix_, term_key_;
  // Scratch of Reset() (kept for their storage).
  std::vector<int> new_offset_, new_nbr_ptr_, new_nbr_, count_, raw_;
  std::vector<size_t> start_, fill_;
  bool analysed_ = false;
  bool keep_for_reuse_ = false;
  int symbolic_analyses_ = 0, scatter_builds_ = 0, scatter_terms_searched_ = 0;
  std::vector<int> scatter_ptr_, scatter_;  // per term, the offsets of its upper block pairs
  // BuildScatter(): the previous key and map (terms unchanged at their index copy their
  // entries) and per term whether it did.
  std::vector<int> old_key_, old_scatter_ptr_, old_scatter_;
  std::vector<unsigned char> copy_from_;
  // Per term its units (Linearize's loop: the term, or each group of a grouped term), read once
  // per Reset() instead of through GroupedCostFunction::group() per linearisation; only with
  // keep_for_reuse (empty: Linearize asks the groups).
  struct Unit {
    uint16_t first_row = 0, rows = 0;  // rows 0: not grouped, the whole term and every block
    unsigned mask = 0;                 // the blocks the group reads (bit i: the term's block i)
  };
  std::vector<int> unit_ptr_;
  std::vector<Unit> units_;
  void BuildUnits();
  SpMat H_;                                 // upper triangle
  Eigen::VectorXd g_;
  InOrderLdlt ldlt_;
  std::vector<double> r_buf_, jac_buf_;
  std::vector<double*> jac_ptr_;
  std::vector<const double*> params_;
  std::vector<double> x0_;     // Solve(): the values before a trial step
  Eigen::VectorXd dx_, diag_;  // Solve(): the step, H's diagonal while damped
  SparseInverse inverse_;
  bool have_marginals_ = false;  // inverse_ is of the current problem
  bool solved_ = false;          // H is at the values the last Solve() returned
};

}  // namespace ofsfuse::solver
