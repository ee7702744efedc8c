// The inner loop of the Γ evaluator: exponents, exponentials and gradient of the kernel sum
// over panels of support vectors, written as plain loops over the lanes of a panel so that
// the compiler vectorises them for the instruction set of the machine.
//
// Layout: the (n_sv × n_in1) block [A | a] is cut into panels of P support vectors; panel p
// stores T[k·P + l] = block(p·P + l, k) (feature-major), so that the exponents of a panel are
// n_in1 multiply-adds of P-lane vectors and the gradient accumulates W-lane partial sums
// G[k·W + l] without horizontal reductions. Padding lanes have sign 0.
//
// On x86-64 Linux with GCC or Clang the two entry points are compiled for AVX-512, AVX2 and the
// baseline (SSE2), and the loader picks the one the processor supports (target_clones); define
// MULTIARM_SCA_NO_CLONES to compile only for the flags of the build.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <new>
#include <type_traits>
#include <vector>

#if defined(__x86_64__) && defined(__linux__) && (defined(__GNUC__) || defined(__clang__)) && \
    !defined(MULTIARM_SCA_NO_CLONES)
#define MULTIARM_SCA_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define MULTIARM_SCA_CLONES
#endif

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // 64-byte vectors passed between inlined functions
#endif

namespace multiarm_sca {
namespace detail {

/// An allocator of 64-byte aligned memory (a cache line, an AVX-512 vector): the kernel's
/// 64-byte loads of the panels then never straddle two cache lines (the heap gives 16 bytes).
template <class T>
struct CacheAligned {
  using value_type = T;
  CacheAligned() = default;
  template <class U>
  CacheAligned(const CacheAligned<U>&) {}
  T* allocate(size_t n) {
    return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t(64)));
  }
  void deallocate(T* p, size_t) { ::operator delete(p, std::align_val_t(64)); }
  template <class U>
  bool operator==(const CacheAligned<U>&) const { return true; }
  template <class U>
  bool operator!=(const CacheAligned<U>&) const { return false; }
};
/// A vector whose data starts on a cache line.
template <class T>
using AlignedVector = std::vector<T, CacheAligned<T>>;

/// Vector of 64 bytes (16 floats, 8 doubles) in the compiler's vector extension: one AVX-512
/// register, two AVX2 or four SSE2 registers, as the clone compiles it.
typedef float vf16 __attribute__((vector_size(64)));
typedef double vd8 __attribute__((vector_size(64)));
typedef int32_t vi16 __attribute__((vector_size(64)));
typedef int64_t vl8 __attribute__((vector_size(64)));
template <class T>
struct Vec64Of;
template <>
struct Vec64Of<float> {
  using V = vf16;
  using I = vi16;
};
template <>
struct Vec64Of<double> {
  using V = vd8;
  using I = vl8;
};
template <class T>
using Vec64 = typename Vec64Of<T>::V;
template <class T>
using IVec64 = typename Vec64Of<T>::I;

template <class T>
__attribute__((always_inline)) inline Vec64<T> load(const T* p) {
  Vec64<T> v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class T>
__attribute__((always_inline)) inline void store(T* p, Vec64<T> v) {
  std::memcpy(p, &v, sizeof v);
}

/// exp of every lane, float (Cephes expf: |relative error| ≲ 2e-7 on [−87, 88], clamped
/// outside).
__attribute__((always_inline)) inline Vec64<float> vexp(Vec64<float> x) {
  using V = Vec64<float>;
  using I = IVec64<float>;
  x = x < -87.0f ? V{} - 87.0f : x;
  x = x > 88.0f ? V{} + 88.0f : x;
  const float magic = 12582912.0f;  // 1.5·2²³: adding it rounds to an integer
  const V t = x * 1.44269504088896341f + magic;
  const V n = t - magic;
  I ti, mi = I{} + 0x4B400000;  // the bits of magic
  std::memcpy(&ti, &t, sizeof t);
  const I bits = (ti - mi + 127) << 23;
  V pow2;
  std::memcpy(&pow2, &bits, sizeof pow2);
  const V r = x - n * 0.693359375f - n * -2.12194440e-4f;
  V y = V{} + 1.9875691500e-4f;
  y = y * r + 1.3981999507e-3f;
  y = y * r + 8.3334519073e-3f;
  y = y * r + 4.1665795894e-2f;
  y = y * r + 1.6666665459e-1f;
  y = y * r + 5.0000001201e-1f;
  y = y * r * r + r + 1.0f;
  return y * pow2;
}

/// exp of every lane, double (Cephes exp, Padé form: |relative error| ≲ 3e-16 on
/// [−708, 709], clamped outside).
__attribute__((always_inline)) inline Vec64<double> vexp(Vec64<double> x) {
  using V = Vec64<double>;
  using I = IVec64<double>;
  x = x < -708.0 ? V{} - 708.0 : x;
  x = x > 709.0 ? V{} + 709.0 : x;
  const double magic = 6755399441055744.0;  // 1.5·2⁵²
  const V t = x * 1.4426950408889634073599 + magic;
  const V n = t - magic;
  I ti, mi = I{} + 0x4338000000000000LL;  // the bits of magic
  std::memcpy(&ti, &t, sizeof t);
  const I bits = (ti - mi + 1023) << 52;
  V pow2;
  std::memcpy(&pow2, &bits, sizeof pow2);
  const V r = x - n * 6.93145751953125e-1 - n * 1.42860682030941723212e-6;
  const V xx = r * r;
  const V px =
      r * ((1.26177193074810590878e-4 * xx + 3.02994407707441961300e-2) * xx +
           9.99999999999999999910e-1);
  const V qx = ((3.00198505138664455042e-6 * xx + 2.52448340349684104192e-3) * xx +
                2.27265548208155028766e-1) * xx + 2.00000000000000000009e0;
  return (1.0 + 2.0 * px / (qx - px)) * pow2;
}

/// exp of n values in place (n a multiple of the vector length).
template <class T>
__attribute__((always_inline)) inline void exp_lanes(T* e, int n) {
  constexpr int W = int(64 / sizeof(T));
  for (int l = 0; l < n; l += W) store(e + l, vexp(load(e + l)));
}

/// One pass over the panels (P = 4 vectors of support vectors each): returns
/// S = Σ σᵢ exp(eᵢ), eᵢ = block row i · x1 − shift, and with `grad` adds σᵢ exp(eᵢ) · block
/// row i into the vector-wide sums G (n_in1 × W, W lanes per feature, zeroed here). The four
/// exponent vectors of a panel stay in registers over the n_in1 multiply-adds; the gradient
/// of a feature is one multiply-add chain into its G vector. `e` (P) and `sacc` (P doubles)
/// are scratch.
template <class T>
__attribute__((always_inline)) inline double panel_pass(const T* __restrict panels,
                                                        const T* __restrict sign,
                                                        const T* __restrict x1, long n_in1,
                                                        long n_panels, T shift, bool grad,
                                                        T* __restrict G, T* __restrict e,
                                                        double* __restrict sacc) {
  using V = Vec64<T>;
  constexpr int W = int(64 / sizeof(T)), P = 4 * W;
  for (int l = 0; l < P; ++l) sacc[l] = 0.0;
  if (grad)
    for (long i = 0; i < n_in1 * W; ++i) G[i] = T(0);
  for (long p = 0; p < n_panels; ++p) {
    const T* __restrict Tp = panels + p * n_in1 * P;
    // two sets of four accumulators (even and odd features): eight independent chains
    V e0 = V{} - shift, e1 = e0, e2 = e0, e3 = e0, f0 = V{}, f1 = f0, f2 = f0, f3 = f0;
    long k = 0;
    for (; k + 1 < n_in1; k += 2) {
      const T xk = x1[k], xj = x1[k + 1];
      const T* row = Tp + k * P;
      e0 += load(row) * xk;
      e1 += load(row + W) * xk;
      e2 += load(row + 2 * W) * xk;
      e3 += load(row + 3 * W) * xk;
      f0 += load(row + P) * xj;
      f1 += load(row + P + W) * xj;
      f2 += load(row + P + 2 * W) * xj;
      f3 += load(row + P + 3 * W) * xj;
    }
    if (k < n_in1) {
      const T xk = x1[k];
      const T* row = Tp + k * P;
      e0 += load(row) * xk;
      e1 += load(row + W) * xk;
      e2 += load(row + 2 * W) * xk;
      e3 += load(row + 3 * W) * xk;
    }
    e0 += f0;
    e1 += f1;
    e2 += f2;
    e3 += f3;
    const T* sp = sign + p * P;
    e0 = vexp(e0) * load(sp);
    e1 = vexp(e1) * load(sp + W);
    e2 = vexp(e2) * load(sp + 2 * W);
    e3 = vexp(e3) * load(sp + 3 * W);
    store(e, e0);
    store(e + W, e1);
    store(e + 2 * W, e2);
    store(e + 3 * W, e3);
    for (int l = 0; l < P; ++l) sacc[l] += double(e[l]);
    if (grad)
      for (long k = 0; k < n_in1; ++k) {
        const T* row = Tp + k * P;
        if (p + 1 < n_panels)  // the next panel: from L2 while this gradient runs in L1
          for (int c = 0; c < P * int(sizeof(T)); c += 64)
            __builtin_prefetch(reinterpret_cast<const char*>(row + n_in1 * P) + c);
        V g = load(G + k * W);
        g += load(row) * e0;
        g += load(row + W) * e1;
        g += load(row + 2 * W) * e2;
        g += load(row + 3 * W) * e3;
        store(G + k * W, g);
      }
  }
  double S = 0.0;
  for (int l = 0; l < P; ++l) S += sacc[l];
  return S;
}

/// support vectors per panel (4 vectors of 64 bytes) and lanes of the gradient sums
inline constexpr int kLanes32 = 64, kLanes64 = 32, kWidth32 = 16, kWidth64 = 8;

MULTIARM_SCA_CLONES static inline double kernel_f32(const float* panels, const float* sign,
                                                    const float* x1, long n_in1, long n_panels,
                                                    bool grad, float* G, float* e,
                                                    double* sacc) {
  return panel_pass<float>(panels, sign, x1, n_in1, n_panels, 0.0f, grad, G, e, sacc);
}

MULTIARM_SCA_CLONES static inline double kernel_f64(const double* panels, const double* sign,
                                                    const double* x1, long n_in1, long n_panels,
                                                    double shift, bool grad, double* G,
                                                    double* e, double* sacc) {
  return panel_pass<double>(panels, sign, x1, n_in1, n_panels, shift, grad, G, e,
                                      sacc);
}

}  // namespace detail
}  // namespace multiarm_sca

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
