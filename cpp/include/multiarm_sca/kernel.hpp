// The inner loop of the Γ evaluator: exponents, exponentials and gradient of the kernel sum
// over panels of support vectors, written as plain loops over the lanes of a vector so that
// the compiler vectorises them for the instruction set of each compiled copy.
//
// Layout: the (n_sv × n_in1) block [A | a] is cut into panels of P support vectors (64 bytes
// × 4 of lanes: 64 floats, 32 doubles, the same on every machine); panel p stores
// T[k·P + l] = block(p·P + l, k) (feature-major), so that the exponents of a panel are n_in1
// multiply-adds of vectors and the gradient accumulates W-lane partial sums G[k·16 + l]
// (float; k·8 + l for double) without horizontal reductions. Padding lanes have sign 0.
//
// Each copy works on vectors of the machine's register width B (64 bytes AVX-512, 32 AVX2,
// 16 SSE2 and NEON) and walks a panel in P·sizeof(T)/(4·B) sub-panels of four registers: the
// eight exponent accumulators of a sub-panel (even and odd features) stay in eight registers
// (a 64-byte vector on AVX2 would take two, and the sixteen would spill). On x86-64 Linux with
// GCC or Clang the copies for AVX-512, AVX2 + FMA and the baseline (SSE2) are all compiled and
// the best the processor runs is chosen at the first call, or the one that
// MULTIARM_SCA_KERNEL (avx512 | avx2 | baseline) names, if the processor runs it (tests run the
// numerics under each). Elsewhere (aarch64: NEON) one copy for the flags of the build; define
// MULTIARM_SCA_NO_CLONES for that on x86-64 too.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <type_traits>
#include <vector>

#if defined(__x86_64__) && defined(__linux__) && (defined(__GNUC__) || defined(__clang__)) && \
    !defined(MULTIARM_SCA_NO_CLONES)
#define MULTIARM_SCA_X86_COPIES 1
#endif

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // wide vectors passed between inlined functions
#endif

namespace multiarm_sca {
namespace detail {

/// An allocator of 64-byte aligned memory (a cache line, an AVX-512 vector): the kernel's
/// loads of the panels then never straddle two cache lines (the heap gives 16 bytes).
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

/// Vectors of B bytes in the compiler's vector extension (one register of the copy that
/// uses them): float and double lanes, and the integers of the same width.
template <class T, int B>
struct VecOf;
template <int B>
struct VecOf<float, B> {
  typedef float V __attribute__((vector_size(B)));
  typedef int32_t I __attribute__((vector_size(B)));
};
template <int B>
struct VecOf<double, B> {
  typedef double V __attribute__((vector_size(B)));
  typedef int64_t I __attribute__((vector_size(B)));
};

template <class V>
__attribute__((always_inline)) inline V load(const void* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class V>
__attribute__((always_inline)) inline void store(void* p, V v) {
  std::memcpy(p, &v, sizeof v);
}

/// exp of every lane, float (Cephes expf: |relative error| ≲ 2e-7 on [−87, 88], clamped
/// outside).
template <int B>
__attribute__((always_inline)) inline typename VecOf<float, B>::V vexp(
    typename VecOf<float, B>::V x, float) {
  using V = typename VecOf<float, B>::V;
  using I = typename VecOf<float, B>::I;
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
template <int B>
__attribute__((always_inline)) inline typename VecOf<double, B>::V vexp(
    typename VecOf<double, B>::V x, double) {
  using V = typename VecOf<double, B>::V;
  using I = typename VecOf<double, B>::I;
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

/// support vectors per panel (4 vectors of 64 bytes) and lanes of the gradient sums
inline constexpr int kLanes32 = 64, kLanes64 = 32, kWidth32 = 16, kWidth64 = 8;

/// One pass over the panels with vectors of B bytes: returns S = Σ σᵢ exp(eᵢ),
/// eᵢ = block row i · x1 − shift, and with `grad` adds σᵢ exp(eᵢ) · block row i into the
/// lane sums G (n_in1 rows of 64/sizeof(T) lanes, the first W = B/sizeof(T) used; zeroed
/// here). A panel is walked in sub-panels of four vectors: their exponents stay in registers
/// over the n_in1 multiply-adds (two sets of four accumulators, even and odd features: eight
/// independent chains), and the gradient of a feature is one multiply-add chain into its G
/// vector. `e` (P) and `sacc` (P doubles) are scratch.
template <class T, int B>
__attribute__((always_inline)) inline double panel_pass(const T* __restrict panels,
                                                        const T* __restrict sign,
                                                        const T* __restrict x1, long n_in1,
                                                        long n_panels, T shift, bool grad,
                                                        T* __restrict G, T* __restrict e,
                                                        double* __restrict sacc) {
  using V = typename VecOf<T, B>::V;
  constexpr int W = int(B / sizeof(T));       // lanes of a vector
  using D = typename VecOf<double, W * 8>::V;  // W doubles
  constexpr int GW = int(64 / sizeof(T));     // row stride of G
  constexpr int P = 4 * GW;                   // support vectors of a panel
  constexpr int S4 = 4 * W;                   // support vectors of a sub-panel
  for (int l = 0; l < P; ++l) sacc[l] = 0.0;
  if (grad)
    for (long i = 0; i < n_in1 * GW; ++i) G[i] = T(0);
  constexpr int NV = P / W;                    // vectors of a panel
  constexpr int NG = NV < 8 ? NV : 8;          // of them held in registers by the gradient
  for (long p = 0; p < n_panels; ++p) {
    const T* __restrict Tp = panels + p * n_in1 * P;
    for (int s = 0; s < P; s += S4) {
      const T* __restrict Ts = Tp + s;
      V e0 = V{} - shift, e1 = e0, e2 = e0, e3 = e0, f0 = V{}, f1 = f0, f2 = f0, f3 = f0;
      long k = 0;
      for (; k + 1 < n_in1; k += 2) {
        const T xk = x1[k], xj = x1[k + 1];
        const T* row = Ts + k * P;
        e0 += load<V>(row) * xk;
        e1 += load<V>(row + W) * xk;
        e2 += load<V>(row + 2 * W) * xk;
        e3 += load<V>(row + 3 * W) * xk;
        f0 += load<V>(row + P) * xj;
        f1 += load<V>(row + P + W) * xj;
        f2 += load<V>(row + P + 2 * W) * xj;
        f3 += load<V>(row + P + 3 * W) * xj;
      }
      if (k < n_in1) {
        const T xk = x1[k];
        const T* row = Ts + k * P;
        e0 += load<V>(row) * xk;
        e1 += load<V>(row + W) * xk;
        e2 += load<V>(row + 2 * W) * xk;
        e3 += load<V>(row + 3 * W) * xk;
      }
      const T* sp = sign + p * P + s;
      e0 = vexp<B>(e0 + f0, T()) * load<V>(sp);
      e1 = vexp<B>(e1 + f1, T()) * load<V>(sp + W);
      e2 = vexp<B>(e2 + f2, T()) * load<V>(sp + 2 * W);
      e3 = vexp<B>(e3 + f3, T()) * load<V>(sp + 3 * W);
      store(e + s, e0);
      store(e + s + W, e1);
      store(e + s + 2 * W, e2);
      store(e + s + 3 * W, e3);
      // the sum in double, lane by lane (vectors of W doubles: converted, not stored)
      double* sa = sacc + s;
      store(sa, load<D>(sa) + __builtin_convertvector(e0, D));
      store(sa + W, load<D>(sa + W) + __builtin_convertvector(e1, D));
      store(sa + 2 * W, load<D>(sa + 2 * W) + __builtin_convertvector(e2, D));
      store(sa + 3 * W, load<D>(sa + 3 * W) + __builtin_convertvector(e3, D));
    }
    if (!grad) continue;
    // the gradient: the weights of NG vectors of the panel in registers, one multiply-add
    // chain per feature into its G vector (read and written once per group, in L1)
    for (int g0 = 0; g0 < NV; g0 += NG) {
      V ev[NG];
      for (int j = 0; j < NG; ++j) ev[j] = load<V>(e + (g0 + j) * W);
      for (long k = 0; k < n_in1; ++k) {
        const T* row = Tp + k * P + g0 * W;
        if (g0 == 0 && p + 1 < n_panels)  // the next panel: from L2 while this one is in L1
          for (int c = 0; c < P * int(sizeof(T)); c += 64)
            __builtin_prefetch(reinterpret_cast<const char*>(Tp + k * P + n_in1 * P) + c);
        V g = load<V>(G + k * GW);
        for (int j = 0; j < NG; ++j) g += load<V>(row + j * W) * ev[j];
        store(G + k * GW, g);
      }
    }
  }
  double S = 0.0;
  for (int l = 0; l < P; ++l) S += sacc[l];
  return S;
}

/// The copies of the kernel: one per instruction set, each with the vectors of its registers.
using KernelF32 = double (*)(const float*, const float*, const float*, long, long, bool, float*,
                             float*, double*);
using KernelF64 = double (*)(const double*, const double*, const double*, long, long, double,
                             bool, double*, double*, double*);

#define MULTIARM_SCA_KERNEL_COPY(NAME, ATTR, B)                                                  \
  ATTR static inline double NAME##_f32(const float* panels, const float* sign, const float* x1, \
                                       long n_in1, long n_panels, bool grad, float* G,          \
                                       float* e, double* sacc) {                                \
    return panel_pass<float, B>(panels, sign, x1, n_in1, n_panels, 0.0f, grad, G, e, sacc);     \
  }                                                                                             \
  ATTR static inline double NAME##_f64(const double* panels, const double* sign,                \
                                       const double* x1, long n_in1, long n_panels,             \
                                       double shift, bool grad, double* G, double* e,           \
                                       double* sacc) {                                          \
    return panel_pass<double, B>(panels, sign, x1, n_in1, n_panels, shift, grad, G, e, sacc);   \
  }

#if defined(MULTIARM_SCA_X86_COPIES)
MULTIARM_SCA_KERNEL_COPY(kernel_avx512, __attribute__((target("avx512f,avx2,fma"))), 64)
MULTIARM_SCA_KERNEL_COPY(kernel_avx2, __attribute__((target("avx2,fma"))), 32)
MULTIARM_SCA_KERNEL_COPY(kernel_baseline, , 16)
#else
#if defined(__AVX512F__)
MULTIARM_SCA_KERNEL_COPY(kernel_build, , 64)
#elif defined(__AVX2__)
MULTIARM_SCA_KERNEL_COPY(kernel_build, , 32)
#else
MULTIARM_SCA_KERNEL_COPY(kernel_build, , 16)
#endif
#endif
#undef MULTIARM_SCA_KERNEL_COPY

/// The copy in use: its name, its two entry points, and why it was chosen.
struct KernelChoice {
  std::string name;    ///< avx512 | avx2 | baseline (x86-64), or the build's (e.g. neon)
  std::string reason;  ///< "best the processor runs", "MULTIARM_SCA_KERNEL=...", ...
  KernelF32 f32;
  KernelF64 f64;
};

/// Choose the copy: MULTIARM_SCA_KERNEL if set and the processor runs it, else the widest the
/// processor runs (made once, at the first call).
inline KernelChoice choose_kernel() {
#if defined(MULTIARM_SCA_X86_COPIES)
  __builtin_cpu_init();
  const bool has512 = __builtin_cpu_supports("avx512f");
  const bool has2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  const char* want = std::getenv("MULTIARM_SCA_KERNEL");
  const std::string w = want ? want : "";
  std::string reason = "the widest this processor runs";
  if (!w.empty()) {
    if (w == "avx512" && has512) return {"avx512", "MULTIARM_SCA_KERNEL=avx512", kernel_avx512_f32, kernel_avx512_f64};
    if (w == "avx2" && has2) return {"avx2", "MULTIARM_SCA_KERNEL=avx2", kernel_avx2_f32, kernel_avx2_f64};
    if (w == "baseline") return {"baseline", "MULTIARM_SCA_KERNEL=baseline", kernel_baseline_f32, kernel_baseline_f64};
    reason = "MULTIARM_SCA_KERNEL=" + w + " is not a copy this processor runs (avx512, avx2, "
             "baseline); the widest it runs";
  }
  if (has512) return {"avx512", reason, kernel_avx512_f32, kernel_avx512_f64};
  if (has2) return {"avx2", reason, kernel_avx2_f32, kernel_avx2_f64};
  return {"baseline", reason, kernel_baseline_f32, kernel_baseline_f64};
#else
#if defined(__aarch64__) || defined(__ARM_NEON)
  const char* isa = "neon";
#elif defined(__AVX512F__)
  const char* isa = "avx512";
#elif defined(__AVX2__)
  const char* isa = "avx2";
#else
  const char* isa = "baseline";
#endif
  return {isa, "the one copy of this build", kernel_build_f32, kernel_build_f64};
#endif
}

/// The copy in use (chosen once per process).
inline const KernelChoice& kernel_choice() {
  static const KernelChoice choice = choose_kernel();
  return choice;
}

inline double kernel_f32(const float* panels, const float* sign, const float* x1, long n_in1,
                         long n_panels, bool grad, float* G, float* e, double* sacc) {
  return kernel_choice().f32(panels, sign, x1, n_in1, n_panels, grad, G, e, sacc);
}

inline double kernel_f64(const double* panels, const double* sign, const double* x1,
                         long n_in1, long n_panels, double shift, bool grad, double* G,
                         double* e, double* sacc) {
  return kernel_choice().f64(panels, sign, x1, n_in1, n_panels, shift, grad, G, e, sacc);
}

}  // namespace detail
}  // namespace multiarm_sca

#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
