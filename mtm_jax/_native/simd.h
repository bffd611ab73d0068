// Several doubles at a time, with GCC/Clang vector extensions (the compiler's auto-vectorizer
// does not take the kernel's loops, with their reductions and selects, on its own). IEEE
// semantics throughout; loads and stores by memcpy (no alignment assumed).
#ifndef MTM_JAX_NATIVE_SIMD_H_
#define MTM_JAX_NATIVE_SIMD_H_

#include <cstdint>
#include <cstring>

namespace mtm {
namespace simd {

// W doubles at a time (2: SSE2, 4: AVX2). The functions are templates so that the same source
// compiles to either width inside a function of the matching target (kernel.cc).
template <int W>
struct Types;
template <>
struct Types<2> {
  typedef double V __attribute__((vector_size(16)));
  typedef int64_t M __attribute__((vector_size(16)));  // a comparison's lanes: -1 or 0
};
template <>
struct Types<4> {
  typedef double V __attribute__((vector_size(32)));
  typedef int64_t M __attribute__((vector_size(32)));
};

template <int W>
struct Pack {
  using V = typename Types<W>::V;
  using M = typename Types<W>::M;
  static constexpr int kWidth = W;

  static V Load(const double* p) {
    V v;
    std::memcpy(&v, p, sizeof v);
    return v;
  }
  static void Store(double* p, V v) { std::memcpy(p, &v, sizeof v); }
  static V Splat(double a) {
    V v;
    for (int i = 0; i < W; ++i) v[i] = a;
    return v;
  }
  static V Iota(double a) {  // a, a + 1, ..., a + W - 1
    V steps;
    for (int i = 0; i < W; ++i) steps[i] = static_cast<double>(i);
    return Splat(a) + steps;
  }
  static M False() {
    M m;
    for (int i = 0; i < W; ++i) m[i] = 0;
    return m;
  }
  static V Select(M m, V a, V b) { return m ? a : b; }
  static V Abs(V a) {  // the sign bit cleared
    M bits = (M)a;
    bits &= ~(int64_t{1} << 63);
    return (V)bits;
  }
  // max / min that keep the first argument where a lane of the second is NaN (NaN is tracked
  // separately where it matters).
  static V Max(V a, V b) { return Select(b > a, b, a); }
  static V Min(V a, V b) { return Select(b < a, b, a); }
  static bool Any(M m) {
    int64_t r = 0;
    for (int i = 0; i < W; ++i) r |= m[i];
    return r != 0;
  }
  static unsigned Bits(M m) {  // lane i's mask as bit i
    unsigned bits = 0;
    for (int i = 0; i < W; ++i) bits |= static_cast<unsigned>(m[i] & 1) << i;
    return bits;
  }
  static double HMax(V a) {
    double r = a[0];
    for (int i = 1; i < W; ++i) r = a[i] > r ? a[i] : r;
    return r;
  }
  static double HMin(V a) {
    double r = a[0];
    for (int i = 1; i < W; ++i) r = a[i] < r ? a[i] : r;
    return r;
  }
  // The lanes of a mask as bytes 0 / 1.
  static void StoreBytes(uint8_t* p, M m) {
    typedef int8_t B __attribute__((vector_size(W)));
    const B b = __builtin_convertvector(m, B) & 1;
    std::memcpy(p, &b, W);
  }
  static double HSum(V a) {
    double r = a[0];
    for (int i = 1; i < W; ++i) r += a[i];
    return r;
  }
};

#if defined(__x86_64__) && defined(__GNUC__)
// One instruction each (the generic loop takes about ten); the AVX one is inlined only into
// code built for AVX (solve.cc's SolveWide).
template <>
inline unsigned Pack<2>::Bits(M m) {
  return static_cast<unsigned>(__builtin_ia32_movmskpd(reinterpret_cast<V>(m)));
}
template <>
__attribute__((target("avx"))) inline unsigned Pack<4>::Bits(M m) {
  return static_cast<unsigned>(__builtin_ia32_movmskpd256(reinterpret_cast<V>(m)));
}
#endif

}  // namespace simd
}  // namespace mtm

#endif  // MTM_JAX_NATIVE_SIMD_H_
