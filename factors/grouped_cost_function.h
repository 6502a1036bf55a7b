// The interface of a cost function whose residual rows fall into groups (the solvers in
// graph/solver/ read it; factors/ofs_epoch_factor.h implements it).
#pragma once

#include <ceres/cost_function.h>

namespace ofsfuse::factors {

// A cost function whose residual rows fall into groups, each a unit of its own for the robust
// loss and for the sparsity pattern: group g is rows [first_row, first_row + rows) and reads only
// the term's blocks whose bit is set in block_mask (bit i: the term's i-th block); its Jacobian
// rows are zero for the other blocks. The solvers apply the term's loss to each group's |r|^2
// separately and add each group's J^T J only over its own blocks, so a grouped term is the same
// problem, summed in the same order, as one term per group (factors/ofs_epoch_factor.h: the
// readings of one epoch in one cost function, one twist instead of one per reading).
class GroupedCostFunction : public ceres::CostFunction {
 public:
  struct Group {
    int first_row = 0, rows = 0;
    unsigned block_mask = 0;
  };
  virtual int num_groups() const = 0;
  virtual Group group(int g) const = 0;
  // Group g alone (what a solver that takes one residual block per group evaluates; Ceres):
  // its rows' residuals, and per term block i in the group a rows x size(i) Jacobian into
  // jacobians[i] when that is non-null (jacobians may be null; entries of blocks outside the
  // group are not read). parameters: all the term's blocks. The same values as Evaluate's rows.
  virtual bool EvaluateGroup(int g, double const* const* parameters, double* residuals,
                             double** jacobians) const = 0;
};

}  // namespace ofsfuse::factors
