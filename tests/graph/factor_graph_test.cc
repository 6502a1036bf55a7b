#include "graph/factor_graph.h"

#include <gtest/gtest.h>

#include <memory>
#include <stdexcept>
#include <utility>
#include <vector>

namespace ofsfuse::graph {
namespace {

std::vector<StateId> Ids(const StateList& l) { return {l.begin(), l.end()}; }

// r = sum of the first coordinates of n pose blocks (only its block sizes matter here).
class SumOfX final : public ceres::CostFunction {
 public:
  explicit SumOfX(int n) {
    set_num_residuals(1);
    for (int i = 0; i < n; ++i) mutable_parameter_block_sizes()->push_back(3);
  }
  bool Evaluate(double const* const* p, double* r, double** jac) const override {
    r[0] = 0.0;
    for (size_t i = 0; i < parameter_block_sizes().size(); ++i) {
      r[0] += p[i][0];
      if (jac != nullptr && jac[i] != nullptr) {
        jac[i][0] = 1.0;
        jac[i][1] = jac[i][2] = 0.0;
      }
    }
    return true;
  }
};

// A factor's states: up to four inline, more behind one pointer (the window's marginalization
// prior); copies are deep and a moved-from list is not read again.
TEST(StateList, HoldsInlineAndOverflowListsAndCopiesThemDeeply) {
  const StateId four[4] = {7, 3, 9, 1};
  const StateId many[7] = {11, 12, 13, 14, 15, 16, 17};
  StateList a(four, 4), b(many, 7);
  EXPECT_EQ(Ids(a), std::vector<StateId>({7, 3, 9, 1}));
  EXPECT_EQ(Ids(b), std::vector<StateId>({11, 12, 13, 14, 15, 16, 17}));
  EXPECT_EQ(b.size(), 7u);
  EXPECT_EQ(b[6], 17);
  StateList c(b);
  EXPECT_NE(c.begin(), b.begin());  // its own storage
  EXPECT_EQ(Ids(c), Ids(b));
  c = a;
  EXPECT_EQ(Ids(c), Ids(a));
  a = b;
  EXPECT_EQ(Ids(a), Ids(b));
  StateList d(std::move(b));
  EXPECT_EQ(Ids(d), std::vector<StateId>({11, 12, 13, 14, 15, 16, 17}));
  EXPECT_EQ(StateList().size(), 0u);
}

// The store keeps each factor's states in the cost function's parameter order, inline or not.
TEST(FactorGraph, FactorsKeepTheirStatesInOrder) {
  FactorGraph g(true);
  const double x[3] = {0.0, 0.0, 0.0};
  std::vector<StateId> ids;
  for (int i = 0; i < 6; ++i) ids.push_back(g.AddState(StateKind::kPose, x, 0.01 * i));
  const FactorId f4 = g.AddFactor(FactorKind::kMotion, std::make_unique<SumOfX>(3), nullptr,
                                  {ids[2], ids[0], ids[1]});
  const FactorId f6 =
      g.AddFactor(FactorKind::kMarginalPrior, std::make_unique<SumOfX>(6), nullptr, ids);
  EXPECT_EQ(Ids(g.factor(f4).states), std::vector<StateId>({ids[2], ids[0], ids[1]}));
  EXPECT_EQ(Ids(g.factor(f6).states), ids);
  EXPECT_EQ(g.state(ids[5]).factors, std::vector<FactorId>({f6}));
  EXPECT_EQ(g.state(ids[0]).factors, std::vector<FactorId>({f4, f6}));
}


// A rig state (self-calibration) is 4 wide: the store keeps all four values, knows its width by
// its kind, hands the solver a 4-wide Euclidean block and refuses a factor whose block for it
// has another size.
TEST(FactorGraph, RigStatesAreFourWideByKind) {
  EXPECT_EQ(StateSize(StateKind::kRig), 4);
  EXPECT_EQ(StateSize(StateKind::kRig), kMaxStateSize);
  EXPECT_STREQ(ToString(StateKind::kRig), "rig");
  EXPECT_STREQ(ToString(FactorKind::kRigPrior), "rig_prior");
  FactorGraph g(false);
  const double pose[3] = {1.0, 2.0, 0.5};
  const double rig[4] = {0.1, -0.2, 1.5, 5e-4};
  const StateId p = g.AddState(StateKind::kPose, pose);
  const StateId r = g.AddState(StateKind::kRig, rig, 0.0, 2);
  EXPECT_EQ(g.state(r).sensor, 2);
  for (int j = 0; j < 4; ++j) EXPECT_EQ(g.value(r)[j], rig[j]);
  EXPECT_THROW(g.AddFactor(FactorKind::kRigPrior, std::make_unique<SumOfX>(1), nullptr, {r}),
               std::logic_error);  // a 3-wide block on a 4-wide state
  g.AddFactor(FactorKind::kMotion, std::make_unique<SumOfX>(1), nullptr, {p});
  const solver::Problem problem = g.ToProblem({p, r}, g.LiveFactors());
  ASSERT_EQ(problem.num_blocks(), 2);
  EXPECT_EQ(problem.block(1).size, 4);
  EXPECT_EQ(problem.block(1).chart, solver::Chart::kEuclidean);
  EXPECT_EQ(problem.block(1).x, g.value(r));
}

}  // namespace
}  // namespace ofsfuse::graph
