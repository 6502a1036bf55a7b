// SparseLm::Linearize's inner kernels (graph/solver/sparse_lm.cc only): g_i += w2 J_i^T r and
// the upper part of H_ij += w2 J_i^T J_j for one term's block pair (J row major, nr x s),
// written once generically and instantiated for the smoothers' sizes (residuals 1-3, blocks of
// 1-3) so the compiler unrolls them. The same operations in the same order in every
// instantiation: the sums are bit for bit the generic loop's. col: H's column starts of block
// j's columns; base: block i's first row within them.
#pragma once

namespace ofsfuse::solver::jtj {

template <int NR, int SI>
void AddGradient(const double* Ji, const double* r, double w2, double* gi) {
  for (int q = 0; q < SI; ++q) {
    double acc = 0.0;
    for (int k = 0; k < NR; ++k) acc += Ji[k * SI + q] * r[k];
    gi[q] += w2 * acc;
  }
}

inline void AddGradientAny(int nr, int si, const double* Ji, const double* r, double w2,
                           double* gi) {
  for (int q = 0; q < si; ++q) {
    double acc = 0.0;
    for (int k = 0; k < nr; ++k) acc += Ji[k * si + q] * r[k];
    gi[q] += w2 * acc;
  }
}

template <int NR, int SI, int SJ, bool kSame>
void AddPair(const double* Ji, const double* Jj, double w2, const int* col, int base, double* hv) {
  for (int c = 0; c < SJ; ++c) {
    double* dst = hv + col[c] + base;
    const int n = kSame ? c + 1 : SI;
    for (int q = 0; q < n; ++q) {
      double acc = 0.0;
      for (int k = 0; k < NR; ++k) acc += Ji[k * SI + q] * Jj[k * SJ + c];
      dst[q] += w2 * acc;
    }
  }
}

inline void AddPairAny(int nr, int si, int sj, bool same, const double* Ji, const double* Jj,
                       double w2, const int* col, int base, double* hv) {
  for (int c = 0; c < sj; ++c) {
    double* dst = hv + col[c] + base;
    const int n = same ? c + 1 : si;
    for (int q = 0; q < n; ++q) {
      double acc = 0.0;
      for (int k = 0; k < nr; ++k) acc += Ji[k * si + q] * Jj[k * sj + c];
      dst[q] += w2 * acc;
    }
  }
}

inline void AddGradientSized(int nr, int si, const double* Ji, const double* r, double w2,
                             double* gi) {
#define OFSFUSE_G(NR, SI)               \
  case NR * 4 + SI:                     \
    AddGradient<NR, SI>(Ji, r, w2, gi); \
    return;
  if (nr <= 3 && si <= 3) {
    switch (nr * 4 + si) {
      OFSFUSE_G(1, 1)
      OFSFUSE_G(1, 2) OFSFUSE_G(1, 3) OFSFUSE_G(2, 1) OFSFUSE_G(2, 2) OFSFUSE_G(2, 3)
          OFSFUSE_G(3, 1) OFSFUSE_G(3, 2) OFSFUSE_G(3, 3) default : break;
    }
  }
#undef OFSFUSE_G
  AddGradientAny(nr, si, Ji, r, w2, gi);
}

inline void AddPairSized(int nr, int si, int sj, bool same, const double* Ji, const double* Jj,
                         double w2, const int* col, int base, double* hv) {
#define OFSFUSE_P(NR, SI, SJ)                                 \
  case NR * 16 + SI * 4 + SJ:                                 \
    if constexpr (SI == SJ) {                                 \
      if (same) {                                             \
        AddPair<NR, SI, SJ, true>(Ji, Jj, w2, col, base, hv); \
        return;                                               \
      }                                                       \
    }                                                         \
    AddPair<NR, SI, SJ, false>(Ji, Jj, w2, col, base, hv);    \
    return;
#define OFSFUSE_P3(NR, SI) OFSFUSE_P(NR, SI, 1) OFSFUSE_P(NR, SI, 2) OFSFUSE_P(NR, SI, 3)
  if (nr <= 3 && si <= 3 && sj <= 3) {
    switch (nr * 16 + si * 4 + sj) {
      OFSFUSE_P3(1, 1)
      OFSFUSE_P3(1, 2) OFSFUSE_P3(1, 3) OFSFUSE_P3(2, 1) OFSFUSE_P3(2, 2) OFSFUSE_P3(2, 3)
          OFSFUSE_P3(3, 1) OFSFUSE_P3(3, 2) OFSFUSE_P3(3, 3) default : break;
    }
  }
#undef OFSFUSE_P3
#undef OFSFUSE_P
  AddPairAny(nr, si, sj, same, Ji, Jj, w2, col, base, hv);
}

}  // namespace ofsfuse::solver::jtj
