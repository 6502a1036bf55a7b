#include "graph/solver/sparse_lm.h"

#include <ceres/ceres.h>
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <memory>
#include <random>

#include "core/se2.h"
#include "graph/solver/ceres_adapter.h"
#include "tests/graph/solver/linear_term.h"

namespace ofsfuse::solver {
namespace {

Eigen::MatrixXd Random(std::mt19937* rng, int r, int c) {
  std::normal_distribution<double> n01;
  Eigen::MatrixXd m(r, c);
  for (int i = 0; i < r; ++i)
    for (int j = 0; j < c; ++j) m(i, j) = n01(*rng);
  return m;
}

// A random sparse linear least-squares problem on a chain of blocks of sizes 1-3 (absolute terms
// on some, relative terms between neighbours and one long-range term), with its dense normal
// equations for reference.
struct LinearProblem {
  std::vector<std::vector<double>> x;
  std::vector<std::unique_ptr<LinearTerm>> terms;
  std::vector<std::vector<int>> term_blocks;
  Problem problem;
  Eigen::MatrixXd H;
  Eigen::VectorXd rhs;  // H x* = rhs
  std::vector<int> offset;
};

void MakeLinear(std::uint32_t seed, int n_blocks, LinearProblem* lp,
                const std::vector<std::vector<int>>& extra_terms = {}) {
  std::mt19937 rng(seed);
  lp->x.clear();
  int dim = 0;
  for (int b = 0; b < n_blocks; ++b) {
    lp->x.emplace_back(1 + b % 3, 0.3);
    lp->offset.push_back(dim);
    dim += 1 + b % 3;
  }
  auto add = [&](std::vector<int> blocks) {
    std::vector<Eigen::MatrixXd> A;
    int rows = 3;
    for (int b : blocks) A.push_back(Random(&rng, rows, static_cast<int>(lp->x[b].size())));
    lp->terms.push_back(std::make_unique<LinearTerm>(A, Random(&rng, rows, 1)));
    lp->term_blocks.push_back(blocks);
  };
  for (int b = 0; b < n_blocks; ++b) add({b});
  for (int b = 0; b + 1 < n_blocks; ++b) add({b, b + 1});
  add({0, n_blocks - 1});
  for (const std::vector<int>& t : extra_terms) add(t);
  for (auto& v : lp->x)
    lp->problem.AddBlock(v.data(), static_cast<int>(v.size()), Chart::kEuclidean);
  lp->H = Eigen::MatrixXd::Zero(dim, dim);
  lp->rhs = Eigen::VectorXd::Zero(dim);
  for (size_t t = 0; t < lp->terms.size(); ++t) {
    lp->problem.AddTerm(lp->terms[t].get(), nullptr, lp->term_blocks[t]);
    const auto& A = lp->terms[t]->A();
    const auto& bl = lp->term_blocks[t];
    for (size_t i = 0; i < bl.size(); ++i) {
      lp->rhs.segment(lp->offset[bl[i]], A[i].cols()) += A[i].transpose() * lp->terms[t]->z();
      for (size_t j = 0; j < bl.size(); ++j) {
        lp->H.block(lp->offset[bl[i]], lp->offset[bl[j]], A[i].cols(), A[j].cols()) +=
            A[i].transpose() * A[j];
      }
    }
  }
}

TEST(SparseLm, SolvesLinearLeastSquaresToMachinePrecision) {
  for (std::uint32_t seed = 1; seed <= 5; ++seed) {
    LinearProblem lp;
    MakeLinear(seed, 12, &lp);
    const Eigen::VectorXd x_ref = lp.H.ldlt().solve(lp.rhs);
    SparseLmOptions o;
    o.function_tolerance = 1e-16;
    o.parameter_tolerance = 1e-16;
    const SparseLmSummary s = SparseLm(lp.problem).Solve(o);
    ASSERT_TRUE(s.usable) << s.message;
    EXPECT_FALSE(s.rank_deficient);
    for (size_t b = 0; b < lp.x.size(); ++b) {
      for (size_t k = 0; k < lp.x[b].size(); ++k) {
        EXPECT_NEAR(lp.x[b][k], x_ref(lp.offset[b] + k), 1e-12) << "seed " << seed;
      }
    }
  }
}

// Terms may name their blocks in any order (the scatter map keeps only the pairs of the upper
// triangle, by block index, whatever the term's parameter order): a chain whose relative terms
// read (b + 1, b) and a three-block term read backwards reaches the dense normal equations'
// solution as the forward-ordered problem does.
TEST(SparseLm, TermsReadingBlocksInAnyOrderSolveToMachinePrecision) {
  for (std::uint32_t seed = 11; seed <= 13; ++seed) {
    std::mt19937 rng(seed);
    const int n = 9;
    std::vector<std::vector<double>> x;
    std::vector<int> offset;
    int dim = 0;
    for (int b = 0; b < n; ++b) {
      x.emplace_back(1 + b % 3, -0.2);
      offset.push_back(dim);
      dim += 1 + b % 3;
    }
    std::vector<std::unique_ptr<LinearTerm>> terms;
    std::vector<std::vector<int>> blocks;
    auto add = [&](std::vector<int> bl) {
      std::vector<Eigen::MatrixXd> A;
      for (int b : bl) A.push_back(Random(&rng, 4, static_cast<int>(x[b].size())));
      terms.push_back(std::make_unique<LinearTerm>(A, Random(&rng, 4, 1)));
      blocks.push_back(bl);
    };
    for (int b = 0; b < n; ++b) add({b});
    for (int b = 0; b + 1 < n; ++b) add({b + 1, b});
    add({n - 1, 4, 0});
    add({2, 7, 5});
    Problem problem;
    for (auto& v : x) problem.AddBlock(v.data(), static_cast<int>(v.size()), Chart::kEuclidean);
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(dim, dim);
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(dim);
    for (size_t t = 0; t < terms.size(); ++t) {
      problem.AddTerm(terms[t].get(), nullptr, blocks[t]);
      const auto& A = terms[t]->A();
      for (size_t i = 0; i < blocks[t].size(); ++i) {
        rhs.segment(offset[blocks[t][i]], A[i].cols()) += A[i].transpose() * terms[t]->z();
        for (size_t j = 0; j < blocks[t].size(); ++j) {
          H.block(offset[blocks[t][i]], offset[blocks[t][j]], A[i].cols(), A[j].cols()) +=
              A[i].transpose() * A[j];
        }
      }
    }
    const Eigen::VectorXd x_ref = H.ldlt().solve(rhs);
    SparseLmOptions o;
    o.function_tolerance = 1e-16;
    o.parameter_tolerance = 1e-16;
    const SparseLmSummary s = SparseLm(problem).Solve(o);
    ASSERT_TRUE(s.usable) << s.message;
    EXPECT_FALSE(s.rank_deficient);
    for (int b = 0; b < n; ++b) {
      for (size_t k = 0; k < x[b].size(); ++k) {
        EXPECT_NEAR(x[b][k], x_ref(offset[b] + static_cast<int>(k)), 1e-12) << "seed " << seed;
      }
    }
  }
}

TEST(SparseLm, MarginalsAreTheInverseHessianBlocks) {
  LinearProblem lp;
  MakeLinear(7, 15, &lp);
  SparseLm lm(lp.problem);
  lm.Solve(SparseLmOptions());
  std::vector<Eigen::MatrixXd> cov;
  ASSERT_TRUE(lm.Marginals(&cov));
  const Eigen::MatrixXd Hinv = lp.H.inverse();
  for (size_t b = 0; b < lp.x.size(); ++b) {
    const int n = static_cast<int>(lp.x[b].size());
    const Eigen::MatrixXd ref = Hinv.block(lp.offset[b], lp.offset[b], n, n);
    EXPECT_LT((cov[b] - ref).norm(), 1e-10 * ref.norm()) << "block " << b;
  }
  // Neighbouring blocks lie inside the pattern of L: their joint covariance is known.
  const Eigen::MatrixXd J = lm.Joint({3, 4});
  ASSERT_EQ(J.rows(), static_cast<int>(lp.x[3].size() + lp.x[4].size()));
  const Eigen::MatrixXd ref34 =
      Hinv.block(lp.offset[3], lp.offset[4], lp.x[3].size(), lp.x[4].size());
  EXPECT_LT((J.topRightCorner(lp.x[3].size(), lp.x[4].size()) - ref34).norm(),
            1e-10 * ref34.norm());
}

// The scalar values of every block, in order.
std::vector<double> Values(const LinearProblem& lp) {
  std::vector<double> v;
  for (const auto& x : lp.x) v.insert(v.end(), x.begin(), x.end());
  return v;
}

void ExpectSolvesTheNormalEquations(const LinearProblem& lp, const char* what) {
  const Eigen::VectorXd x_ref = lp.H.ldlt().solve(lp.rhs);
  for (size_t b = 0; b < lp.x.size(); ++b) {
    for (size_t k = 0; k < lp.x[b].size(); ++k) {
      EXPECT_NEAR(lp.x[b][k], x_ref(lp.offset[b] + static_cast<int>(k)), 1e-12) << what;
    }
  }
}

SparseLmOptions Exact() {
  SparseLmOptions o;
  o.function_tolerance = 1e-16;
  o.parameter_tolerance = 1e-16;
  return o;
}

// Reset() onto a problem with the same structure (same blocks, same terms on them) but other
// values keeps the symbolic analysis and the scatter map, and the solve is the one a freshly
// constructed solver does: the same bits (everything kept depends on the structure only; the
// reused solver also factors by its recorded row patterns, the fresh one by Eigen's walks), and
// the dense normal equations' solution to 1e-12. So are the marginals.
TEST(SparseLm, ResetOnTheSameStructureReusesTheAnalysisAndSolvesAsAFreshSolver) {
  LinearProblem first, second, reference;
  MakeLinear(21, 14, &first);
  MakeLinear(22, 14, &second);  // other matrices and right-hand sides, the same structure
  MakeLinear(22, 14, &reference);
  SparseLm lm(first.problem, /*keep_for_reuse=*/true);  // as the window keeps it
  ASSERT_TRUE(lm.Solve(Exact()).usable);
  ExpectSolvesTheNormalEquations(first, "first problem");
  std::vector<Eigen::MatrixXd> cov_first;
  ASSERT_TRUE(lm.Marginals(&cov_first));

  EXPECT_TRUE(lm.Reset(second.problem));
  EXPECT_EQ(lm.symbolic_analyses(), 1);
  EXPECT_EQ(lm.scatter_builds(), 1);
  EXPECT_TRUE(lm.Joint({3, 4}).size() == 0);  // the first problem's marginals are gone
  const SparseLmSummary s = lm.Solve(Exact());
  ASSERT_TRUE(s.usable) << s.message;
  SparseLm fresh(reference.problem);
  const SparseLmSummary f = fresh.Solve(Exact());
  EXPECT_EQ(s.iterations, f.iterations);
  EXPECT_EQ(s.final_cost, f.final_cost);
  EXPECT_EQ(Values(second), Values(reference));  // bit for bit
  ExpectSolvesTheNormalEquations(second, "after Reset");
  std::vector<Eigen::MatrixXd> cov, cov_fresh;
  ASSERT_TRUE(lm.Marginals(&cov));
  ASSERT_TRUE(fresh.Marginals(&cov_fresh));
  const Eigen::MatrixXd Hinv = second.H.inverse();
  for (size_t b = 0; b < cov.size(); ++b) {
    EXPECT_EQ(cov[b], cov_fresh[b]) << "block " << b;
    const int n = static_cast<int>(second.x[b].size());
    const Eigen::MatrixXd ref = Hinv.block(second.offset[b], second.offset[b], n, n);
    EXPECT_LT((cov[b] - ref).norm(), 1e-10 * ref.norm()) << "block " << b;
  }
}

// A changed structure is analysed again: more blocks; the same blocks with a term coupling a
// new pair; and the same block pattern reached by another term list (an extra term on a pair
// already coupled) keeps the analysis but builds a new scatter map. Each solve reaches its own
// normal equations' solution.
TEST(SparseLm, ResetOnAChangedStructureAnalysesAgain) {
  LinearProblem base, longer, coupled, same_pattern;
  MakeLinear(31, 10, &base);
  MakeLinear(32, 11, &longer);
  MakeLinear(33, 10, &coupled, {{2, 6}});
  MakeLinear(34, 10, &same_pattern, {{4, 5}, {7}});
  SparseLm lm(base.problem, /*keep_for_reuse=*/true);
  ASSERT_TRUE(lm.Solve(Exact()).usable);
  ExpectSolvesTheNormalEquations(base, "base");

  EXPECT_FALSE(lm.Reset(longer.problem));
  EXPECT_EQ(lm.symbolic_analyses(), 2);
  ASSERT_TRUE(lm.Solve(Exact()).usable);
  ExpectSolvesTheNormalEquations(longer, "one block more");

  EXPECT_FALSE(lm.Reset(coupled.problem));
  EXPECT_EQ(lm.symbolic_analyses(), 3);
  ASSERT_TRUE(lm.Solve(Exact()).usable);
  ExpectSolvesTheNormalEquations(coupled, "a new pair coupled");

  EXPECT_TRUE(lm.Reset(same_pattern.problem) == false);  // the pattern of `coupled` differs
  EXPECT_EQ(lm.symbolic_analyses(), 4);
  LinearProblem same_pattern_values;
  MakeLinear(35, 10, &same_pattern_values, {{5, 4}, {7}});  // another term list, same pattern
  EXPECT_TRUE(lm.Reset(same_pattern_values.problem));
  EXPECT_EQ(lm.symbolic_analyses(), 4);
  EXPECT_EQ(lm.scatter_builds(), 5);
  ASSERT_TRUE(lm.Solve(Exact()).usable);
  ExpectSolvesTheNormalEquations(same_pattern_values, "same pattern, other terms");
  EXPECT_TRUE(lm.Reset(base.problem));  // base has that pattern too ({4,5} and {7} add no pair)
  EXPECT_EQ(lm.symbolic_analyses(), 4);

  // A one-shot solver (the default) keeps no key: its Reset() analyses anew, even onto the
  // same structure, and still solves.
  LinearProblem again;
  MakeLinear(36, 10, &again);
  SparseLm once(base.problem);
  EXPECT_FALSE(once.Reset(again.problem));
  EXPECT_EQ(once.symbolic_analyses(), 2);
  ASSERT_TRUE(once.Solve(Exact()).usable);
  ExpectSolvesTheNormalEquations(again, "one-shot solver after Reset");
}

// The window's case: Reset() onto a problem with the same block pattern whose term list differs
// from the last one only at some indices (a reading dropped: a term on fewer blocks; another
// term on a pair already coupled). The terms whose key is unchanged at their index copy their
// scatter entries, the others search theirs, and the solve is a fresh solver's bit for bit.
// Random structures: 8 seeds, each a chain with 1-3 extra terms on coupled pairs, Reset onto
// a variant with some of them moved, removed or split.
TEST(SparseLm, ResetWithAFewTermsChangedCopiesTheRestOfTheScatterMap) {
  for (std::uint32_t seed = 1; seed <= 8; ++seed) {
    std::mt19937 rng(100 + seed);
    const int n = 12 + static_cast<int>(rng() % 8);
    auto pair_term = [&] {
      const int b = static_cast<int>(rng() % (n - 1));
      return rng() % 2 ? std::vector<int>{b, b + 1} : std::vector<int>{b + 1, b};
    };
    std::vector<std::vector<int>> extra_a, extra_b;
    for (int k = 0; k < 3; ++k) extra_a.push_back(pair_term());
    extra_b = extra_a;
    extra_b[rng() % 3] = pair_term();                              // another pair (coupled)
    extra_b[rng() % 3] = {static_cast<int>(rng() % n)};            // a term on one block only
    LinearProblem a, b, reference;
    MakeLinear(seed, n, &a, extra_a);
    MakeLinear(seed + 50, n, &b, extra_b);
    MakeLinear(seed + 50, n, &reference, extra_b);
    SparseLm lm(a.problem, /*keep_for_reuse=*/true);
    ASSERT_TRUE(lm.Solve(Exact()).usable);
    const bool same_terms = extra_a == extra_b;
    EXPECT_TRUE(lm.Reset(b.problem)) << seed;  // the chain's pairs cover every extra term
    EXPECT_EQ(lm.symbolic_analyses(), 1) << seed;
    EXPECT_EQ(lm.scatter_builds(), same_terms ? 1 : 2) << seed;
    int changed = 0;
    for (int k = 0; k < 3; ++k) changed += extra_a[k] != extra_b[k];
    if (!same_terms) EXPECT_EQ(lm.scatter_terms_searched(), changed) << seed;
    const SparseLmSummary s = lm.Solve(Exact());
    ASSERT_TRUE(s.usable) << s.message;
    SparseLm fresh(reference.problem);
    const SparseLmSummary f = fresh.Solve(Exact());
    EXPECT_EQ(s.iterations, f.iterations) << seed;
    EXPECT_EQ(s.final_cost, f.final_cost) << seed;
    EXPECT_EQ(Values(b), Values(reference)) << seed;  // bit for bit
    ExpectSolvesTheNormalEquations(b, "a few terms changed");
    std::vector<Eigen::MatrixXd> cov, cov_fresh;
    ASSERT_TRUE(lm.Marginals(&cov));
    ASSERT_TRUE(fresh.Marginals(&cov_fresh));
    for (size_t k = 0; k < cov.size(); ++k) EXPECT_EQ(cov[k], cov_fresh[k]) << seed << " " << k;
    // And back onto a's structure: the changed terms search again, the solve is a's.
    LinearProblem a2, a_ref;
    MakeLinear(seed + 90, n, &a2, extra_a);
    MakeLinear(seed + 90, n, &a_ref, extra_a);
    EXPECT_TRUE(lm.Reset(a2.problem));
    ASSERT_TRUE(lm.Solve(Exact()).usable);
    SparseLm fresh_a(a_ref.problem);
    ASSERT_TRUE(fresh_a.Solve(Exact()).usable);
    EXPECT_EQ(Values(a2), Values(a_ref)) << seed;
  }
}

// r1 = 10 (y - x^2), r2 = 1 - x: Rosenbrock's function, minimum 0 at (1, 1), from (-1.2, 1).
class RosenbrockTerm final : public ceres::SizedCostFunction<2, 1, 1> {
 public:
  bool Evaluate(double const* const* p, double* r, double** J) const override {
    const double x = p[0][0], y = p[1][0];
    r[0] = 10.0 * (y - x * x);
    r[1] = 1.0 - x;
    if (J != nullptr) {
      if (J[0] != nullptr) {
        J[0][0] = -20.0 * x;
        J[0][1] = -1.0;
      }
      if (J[1] != nullptr) {
        J[1][0] = 10.0;
        J[1][1] = 0.0;
      }
    }
    return true;
  }
};

TEST(SparseLm, FindsTheRosenbrockMinimum) {
  double x = -1.2, y = 1.0;
  RosenbrockTerm term;
  Problem p;
  p.AddBlock(&x, 1, Chart::kEuclidean);
  p.AddBlock(&y, 1, Chart::kEuclidean);
  p.AddTerm(&term, nullptr, {0, 1});
  SparseLmOptions o;
  o.max_iterations = 200;
  o.function_tolerance = 1e-20;
  o.parameter_tolerance = 1e-14;
  o.initial_radius = 1e4;  // far from the minimum: start as Ceres does
  const SparseLmSummary s = SparseLm(p).Solve(o);
  ASSERT_TRUE(s.usable);
  EXPECT_TRUE(s.converged) << s.message;
  EXPECT_NEAR(x, 1.0, 1e-8);
  EXPECT_NEAR(y, 1.0, 1e-8);
  EXPECT_LT(s.final_cost, 1e-16);
  EXPECT_FALSE(s.rank_deficient);
}

TEST(SparseLm, ReportsARankDeficientProblem) {
  // r = x + y - 1 alone: the line x + y = 1 is a valley of minima, H = [1 1; 1 1] singular.
  double x = 0.3, y = -0.2;
  LinearTerm term({Eigen::MatrixXd::Ones(1, 1), Eigen::MatrixXd::Ones(1, 1)},
                  Eigen::VectorXd::Ones(1));
  Problem p;
  p.AddBlock(&x, 1, Chart::kEuclidean);
  p.AddBlock(&y, 1, Chart::kEuclidean);
  p.AddTerm(&term, nullptr, {0, 1});
  SparseLm lm(p);
  const SparseLmSummary s = lm.Solve(SparseLmOptions());
  ASSERT_TRUE(s.usable);
  EXPECT_TRUE(s.rank_deficient);
  EXPECT_EQ(s.rank_deficient_column, 1);
  EXPECT_NE(s.message.find("rank deficient"), std::string::npos) << s.message;
  std::vector<Eigen::MatrixXd> cov;
  EXPECT_FALSE(lm.Marginals(&cov));
  // The same problem with a prior on x is regular.
  LinearTerm prior({Eigen::MatrixXd::Ones(1, 1)}, Eigen::VectorXd::Zero(1));
  p.AddTerm(&prior, nullptr, {0});
  const SparseLmSummary s2 = SparseLm(p).Solve(SparseLmOptions());
  EXPECT_FALSE(s2.rank_deficient) << s2.message;
  EXPECT_NEAR(x, 0.0, 1e-9);
  EXPECT_NEAR(y, 1.0, 1e-9);
}

// r = (pose_b [-] (pose_a (+) z)) whitened: a nonlinear SE(2) odometry term.
class Se2BetweenTerm final : public ceres::SizedCostFunction<3, 3, 3> {
 public:
  explicit Se2BetweenTerm(const SE2d& z) : z_(z) {}
  bool Evaluate(double const* const* p, double* r, double** J) const override {
    auto residual = [&](const double* a, const double* b, double* out) {
      const SE2d e = z_.Inverse() * SE2d::FromArray(a).Between(SE2d::FromArray(b));
      const Eigen::Vector3d l = e.Log();
      for (int i = 0; i < 3; ++i) out[i] = 10.0 * l(i);
    };
    residual(p[0], p[1], r);
    if (J == nullptr) return true;
    for (int blk = 0; blk < 2; ++blk) {
      if (J[blk] == nullptr) continue;
      for (int c = 0; c < 3; ++c) {  // central differences in the chart
        double a[3], b[3];
        std::copy(p[0], p[0] + 3, a);
        std::copy(p[1], p[1] + 3, b);
        double* v = blk == 0 ? a : b;
        const double h = 1e-6;
        double rp[3], rm[3];
        v[c] += h;
        residual(a, b, rp);
        v[c] -= 2 * h;
        residual(a, b, rm);
        for (int i = 0; i < 3; ++i) J[blk][i * 3 + c] = (rp[i] - rm[i]) / (2 * h);
      }
    }
    return true;
  }

 private:
  SE2d z_;
};

TEST(SparseLm, AgreesWithCeresOnANonlinearPoseChain) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n01;
  const int n = 30;
  std::vector<std::unique_ptr<Se2BetweenTerm>> terms;
  LinearTerm anchor({Eigen::MatrixXd::Identity(3, 3) * 100.0}, Eigen::VectorXd::Zero(3));
  std::vector<std::array<double, 3>> a(n), b(n);
  for (int k = 0; k < n; ++k) a[k] = {0.1 * k + 0.05 * n01(rng), 0.05 * n01(rng), 0.5 * n01(rng)};
  b = a;
  for (int k = 0; k + 1 < n; ++k)
    terms.push_back(std::make_unique<Se2BetweenTerm>(SE2d::Exp(Eigen::Vector3d(0.1, 0.02, 0.3))));
  // A loop closure: the first and last poses related too.
  terms.push_back(std::make_unique<Se2BetweenTerm>(SE2d(0.5, -0.2, 0.1)));
  auto build = [&](std::vector<std::array<double, 3>>& x, Problem* p) {
    for (auto& v : x) p->AddBlock(v.data(), 3, Chart::kSe2);
    p->AddTerm(&anchor, nullptr, {0});
    for (int k = 0; k + 1 < n; ++k) p->AddTerm(terms[k].get(), nullptr, {k, k + 1});
    p->AddTerm(terms.back().get(), nullptr, {0, n - 1});
  };
  Problem pa, pb;
  build(a, &pa);
  build(b, &pb);
  SparseLmOptions lo;
  lo.function_tolerance = 1e-14;
  lo.max_iterations = 100;
  const SparseLmSummary sa = SparseLm(pa).Solve(lo);
  CeresOptions co;
  co.function_tolerance = 1e-14;
  co.max_iterations = 100;
  const SparseLmSummary sb = SolveWithCeres(pb, co);
  ASSERT_TRUE(sa.usable && sb.usable);
  EXPECT_GT(sa.initial_cost, 10.0 * sa.final_cost);  // the loop closure makes it a real solve
  EXPECT_NEAR(sa.final_cost, sb.final_cost, 1e-9 * sb.final_cost);
  for (int k = 0; k < n; ++k) {
    EXPECT_NEAR(a[k][0], b[k][0], 1e-6);
    EXPECT_NEAR(a[k][1], b[k][1], 1e-6);
    EXPECT_NEAR(WrapAngle(a[k][2] - b[k][2]), 0.0, 1e-6);
  }
}

}  // namespace
}  // namespace ofsfuse::solver
