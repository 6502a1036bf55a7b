#include "factors/se2_manifold.h"

#include <ceres/manifold_test_utils.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace ofsfuse::factors {
namespace {

using ceres::Vector;
// The matchers of EXPECT_THAT_MANIFOLD_INVARIANTS_HOLD are unqualified.
using namespace ceres;  // NOLINT(build/namespaces)

// Points within 0.1 rad of +-pi are left to the next test: the matchers' numeric Plus
// Jacobian differences ambient values, which jump by 2 pi there. Deltas still cross the wrap.
TEST(Se2Manifold, InvariantsHoldWithDeltasAcrossTheWrap) {
  Se2Manifold manifold;
  const double yaws[] = {0.0, 1.0, -2.5, kPi - 0.1};
  for (double yaw_x : yaws) {
    for (double yaw_y : yaws) {
      Vector x(3), y(3), delta(3);
      x << 0.3, -0.2, yaw_x;
      y << -0.1, 0.5, yaw_y;
      delta << 0.01, -0.02, 0.5;  // crosses +pi for yaw_x near pi
      EXPECT_THAT_MANIFOLD_INVARIANTS_HOLD(manifold, x, delta, y, 1e-12);
    }
  }
}

TEST(Se2Manifold, PlusWrapsYawAndMinusTakesTheShortWay) {
  Se2Manifold m;
  const double x[3] = {1.0, 2.0, kPi - 0.1};
  const double d[3] = {0.5, -0.5, 0.3};
  double y[3];
  m.Plus(x, d, y);
  EXPECT_DOUBLE_EQ(y[0], 1.5);
  EXPECT_DOUBLE_EQ(y[1], 1.5);
  EXPECT_NEAR(y[2], -kPi + 0.2, 1e-14);
  double back[3];
  m.Minus(y, x, back);
  EXPECT_NEAR(back[2], 0.3, 1e-14);  // not 0.3 - 2 pi
}

}  // namespace
}  // namespace ofsfuse::factors
