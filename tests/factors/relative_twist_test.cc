#include "factors/relative_twist.h"

#include <gtest/gtest.h>

#include <cstring>

namespace ofsfuse::factors {
namespace {

bool SameBits(const double* a, const double* b, int n) {
  return std::memcmp(a, b, n * sizeof(double)) == 0;
}

// The cached twist returns what RelativeTwist computes, bit for bit, through the sequence the
// solvers produce: repeated calls on the same poses (hits), other poses, the same address with a
// changed value (an LM step: must miss), a call without Jacobians followed by one with them, and
// -0.0 against +0.0 (equal values, other bits: recomputed, not served from the cache).
TEST(CachedRelativeTwist, AgreesBitForBitWithRelativeTwistThroughHitsAndMisses) {
  double a[3] = {0.1, -0.2, 0.3}, b[3] = {0.104, -0.197, 0.31};
  double c[3] = {0.109, -0.193, 0.33};
  auto check = [](const double* p, const double* q, bool with_j, const char* what) {
    Eigen::Vector3d xi_ref, xi;
    Eigen::Matrix3d Ja_ref, Jb_ref, Ja = Eigen::Matrix3d::Constant(7.0), Jb = Ja;
    RelativeTwist(p, q, &xi_ref, &Ja_ref, &Jb_ref);
    CachedRelativeTwist(p, q, &xi, with_j ? &Ja : nullptr, with_j ? &Jb : nullptr);
    EXPECT_TRUE(SameBits(xi.data(), xi_ref.data(), 3)) << what;
    if (with_j) {
      EXPECT_TRUE(SameBits(Ja.data(), Ja_ref.data(), 9)) << what;
      EXPECT_TRUE(SameBits(Jb.data(), Jb_ref.data(), 9)) << what;
    } else {
      EXPECT_EQ(Ja(0, 0), 7.0) << what;  // not written
    }
  };
  check(a, b, true, "first");
  check(a, b, true, "hit");
  check(a, b, true, "hit again");
  check(b, c, true, "next interval");
  check(a, b, false, "other poses, no Jacobians");
  check(a, b, true, "Jacobians after a call without");
  b[2] += 1e-9;  // same address, new value
  check(a, b, true, "changed value");
  double z[3] = {0.0, 0.0, 0.0}, nz[3] = {-0.0, 0.0, 0.0};
  check(z, b, true, "+0");
  check(nz, b, true, "-0");
}

}  // namespace
}  // namespace ofsfuse::factors
