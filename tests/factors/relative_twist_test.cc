#include "factors/relative_twist.h"

#include <gtest/gtest.h>

#include <cstdint>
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

// The smoothers' pattern (three readings on (k-1, k), then the motion factor on (k-2, k-1) and
// (k-1, k)) and a random sequence over more intervals than the cache holds, with values changed
// in place between passes (LM steps): every call returns RelativeTwist's bits, hit or miss.
TEST(CachedRelativeTwist, SeveralEntriesAgreeBitForBitOnRandomSequences) {
  constexpr int kPoses = 9;
  double pose[kPoses][3];
  uint64_t state = 12345;
  auto next_unit = [&state] {  // a fixed LCG: the same sequence on every build
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(state >> 11) / 9007199254740992.0;
  };
  for (int k = 0; k < kPoses; ++k) {
    pose[k][0] = 0.01 * k + 0.001 * next_unit();
    pose[k][1] = -0.02 * k + 0.001 * next_unit();
    pose[k][2] = 0.3 * next_unit() - 0.15;
  }
  int calls = 0;
  auto check = [&](int a, int b, bool with_j) {
    Eigen::Vector3d xi_ref, xi;
    Eigen::Matrix3d Ja_ref, Jb_ref, Ja, Jb;
    RelativeTwist(pose[a], pose[b], &xi_ref, &Ja_ref, &Jb_ref);
    CachedRelativeTwist(pose[a], pose[b], &xi, with_j ? &Ja : nullptr, with_j ? &Jb : nullptr);
    ++calls;
    ASSERT_TRUE(SameBits(xi.data(), xi_ref.data(), 3)) << a << " " << b;
    if (with_j) {
      ASSERT_TRUE(SameBits(Ja.data(), Ja_ref.data(), 9)) << a << " " << b;
      ASSERT_TRUE(SameBits(Jb.data(), Jb_ref.data(), 9)) << a << " " << b;
    }
  };
  for (int pass = 0; pass < 3; ++pass) {
    for (int k = 2; k < kPoses; ++k) {
      for (int s = 0; s < 3; ++s) check(k - 1, k, true);
      check(k - 2, k - 1, true);
      check(k - 1, k, true);
    }
    for (int n = 0; n < 200; ++n) {
      const int a = static_cast<int>(next_unit() * (kPoses - 1));
      check(a, a + 1 + static_cast<int>(next_unit() * (kPoses - 1 - a)), next_unit() < 0.7);
    }
    for (int k = 0; k < kPoses; ++k) pose[k][2] += 1e-7 * (next_unit() - 0.5);  // a step
  }
  EXPECT_EQ(calls, 3 * (7 * 5 + 200));
}

}  // namespace
}  // namespace ofsfuse::factors
