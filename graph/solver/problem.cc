#include "graph/solver/problem.h"

#include "core/se2.h"

namespace ofsfuse::solver {

Eigen::VectorXd BlockMinus(Chart chart, const double* x, const Eigen::VectorXd& x_bar) {
  Eigen::VectorXd d = Eigen::Map<const Eigen::VectorXd>(x, x_bar.size()) - x_bar;
  if (chart == Chart::kSe2) d(2) = WrapAngle(d(2));
  return d;
}

void BlockPlus(Chart chart, int size, const double* d, double* x) {
  for (int k = 0; k < size; ++k) x[k] += d[k];
  if (chart == Chart::kSe2) x[2] = WrapAngle(x[2]);
}

}  // namespace ofsfuse::solver
