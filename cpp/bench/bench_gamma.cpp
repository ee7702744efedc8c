// Timing of the Γ evaluator from C++ alone, and the arithmetic limit it is compared with.
//
//   bench_gamma [N_SV=3000] [N_FEAT=72] [REPEATS=20000]
//
// Γ + ∂Γ/∂ψ on a synthetic model (random standardised support vectors) in float64 and float32.
// The limit: the evaluation is n_sv·(n_feat+1) multiply-adds for the exponents, as many for
// the gradient and n_sv exponentials. Measured here: the peak rate of multiply-adds (independent
// chains in registers, the best vector width of the machine) and the cost of one exponential
// of the evaluator on data in L1; limit = multiply-adds / peak rate + n_sv × exp cost (no
// memory traffic at all). A plain loop (the same arithmetic on a row-major block, two passes,
// compiled for the baseline) is timed as well.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "multiarm_sca/gamma.hpp"

using clock_type = std::chrono::steady_clock;

namespace {

volatile double sink = 0;

double last_min = 0;  // the fastest run of the last time_us call

template <class F>
std::pair<double, double> time_us(F&& f, int repeats) {
  std::vector<double> t(static_cast<size_t>(repeats));
  for (int i = 0; i < std::min(repeats, 200); ++i) f();  // warm up
  for (int i = 0; i < repeats; ++i) {
    const auto a = clock_type::now();
    f();
    t[size_t(i)] = std::chrono::duration<double, std::micro>(clock_type::now() - a).count();
  }
  std::sort(t.begin(), t.end());
  last_min = t[0];
  return {t[t.size() / 2], t[t.size() * 99 / 100]};
}

// The limit is measured with the instruction set of the kernel's copy in use (the same
// vector width, the same MULTIARM_SCA_KERNEL choice): peak multiply-adds (8 independent
// chains of vectors of B bytes in registers), the kernel's exponential on data in L1, and one
// read of the block.
template <class T, int B>
__attribute__((always_inline)) inline T fma_chains(long iters, T a, T b) {
  using V = typename multiarm_sca::detail::VecOf<T, B>::V;
  V acc[8];
  for (int j = 0; j < 8; ++j) acc[j] = V{} + T(j + 1) * T(1e-3);
  for (long i = 0; i < iters; ++i)
    for (int j = 0; j < 8; ++j) acc[j] = acc[j] * a + b;
  T s = 0;
  for (int j = 0; j < 8; ++j)
    for (int l = 0; l < int(B / sizeof(T)); ++l) s += acc[j][l];
  return s;
}
template <class T, int B>
__attribute__((always_inline)) inline double sum_block(const T* x, long n) {
  using V = typename multiarm_sca::detail::VecOf<T, B>::V;
  constexpr long W = B / sizeof(T);
  V acc[8] = {};
  for (long i = 0; i + 8 * W <= n; i += 8 * W)
    for (int j = 0; j < 8; ++j) acc[j] += multiarm_sca::detail::load<V>(x + i + j * W);
  double s = 0;
  for (auto& a : acc)
    for (long l = 0; l < W; ++l) s += double(a[l]);
  return s;
}
template <class T, int B>
__attribute__((always_inline)) inline void exp_block(T* e, int n) {
  using V = typename multiarm_sca::detail::VecOf<T, B>::V;
  constexpr int W = int(B / sizeof(T));
  for (int l = 0; l < n; l += W)
    multiarm_sca::detail::store(e + l, multiarm_sca::detail::vexp<B>(multiarm_sca::detail::load<V>(e + l), T()));
}
struct LimitCopy {
  float (*fma_f32)(long);
  double (*fma_f64)(long);
  double (*read_f32)(const float*, long);
  double (*read_f64)(const double*, long);
  void (*exp_f32)(float*, int);
  void (*exp_f64)(double*, int);
};
#define BENCH_COPY(NAME, ATTR, B)                                                              \
  ATTR static float NAME##_fma_f32(long n) { return fma_chains<float, B>(n, 0.999f, 1e-4f); }  \
  ATTR static double NAME##_fma_f64(long n) { return fma_chains<double, B>(n, 0.999, 1e-4); }  \
  ATTR static double NAME##_read_f32(const float* x, long n) { return sum_block<float, B>(x, n); } \
  ATTR static double NAME##_read_f64(const double* x, long n) { return sum_block<double, B>(x, n); } \
  ATTR static void NAME##_exp_f32(float* e, int n) { exp_block<float, B>(e, n); }              \
  ATTR static void NAME##_exp_f64(double* e, int n) { exp_block<double, B>(e, n); }            \
  static const LimitCopy NAME{NAME##_fma_f32, NAME##_fma_f64, NAME##_read_f32,                 \
                              NAME##_read_f64,  NAME##_exp_f32, NAME##_exp_f64};
#if defined(MULTIARM_SCA_X86_COPIES)
BENCH_COPY(limit_avx512, __attribute__((target("avx512f,avx2,fma"))), 64)
BENCH_COPY(limit_avx2, __attribute__((target("avx2,fma"))), 32)
BENCH_COPY(limit_baseline, , 16)
const LimitCopy& limit_copy() {
  const std::string& name = multiarm_sca::detail::kernel_choice().name;
  return name == "avx512" ? limit_avx512 : name == "avx2" ? limit_avx2 : limit_baseline;
}
#else
#if defined(__AVX512F__)
BENCH_COPY(limit_build, , 64)
#elif defined(__AVX2__)
BENCH_COPY(limit_build, , 32)
#else
BENCH_COPY(limit_build, , 16)
#endif
const LimitCopy& limit_copy() { return limit_build; }
#endif

template <class T>
double read_us(size_t n, int repeats) {  // µs to read n values that stay in the cache (L2)
  std::vector<T, multiarm_sca::detail::CacheAligned<T>> x(n, T(1));
  const LimitCopy& c = limit_copy();
  auto f = [&] {
    if constexpr (sizeof(T) == 4) sink = sink + c.read_f32(reinterpret_cast<const float*>(x.data()), long(n));
    else sink = sink + c.read_f64(reinterpret_cast<const double*>(x.data()), long(n));
  };
  return time_us(f, repeats).first;
}

template <class T>
double fma_rate(int repeats) {  // multiply-adds per µs
  const LimitCopy& c = limit_copy();
  const long iters = 2000;
  const int lanes = multiarm_sca::detail::kernel_choice().name == "avx512" ? 64 : multiarm_sca::detail::kernel_choice().name == "avx2" ? 32 : 16;
  const double per_call = double(iters) * 8 * double(lanes / int(sizeof(T)));
  auto f = [&] { sink = sink + double(sizeof(T) == 4 ? c.fma_f32(iters) : c.fma_f64(iters)); };
  return per_call / time_us(f, std::max(repeats / 10, 100)).first;
}

template <class T>
double exp_cost(int repeats) {  // µs per exponential (the evaluator's), data in L1
  const LimitCopy& c = limit_copy();
  std::vector<T> x(2048), y(2048);
  for (size_t i = 0; i < x.size(); ++i) x[i] = T(-5.0 + 6.0 * double(i) / double(x.size()));
  auto f = [&] {
    y = x;
    if constexpr (sizeof(T) == 4) c.exp_f32(reinterpret_cast<float*>(y.data()), int(y.size()));
    else c.exp_f64(reinterpret_cast<double*>(y.data()), int(y.size()));
    sink = sink + double(y[7]);
  };
  return time_us(f, std::max(repeats / 10, 100)).first / double(x.size());
}

template <class T>
double plain_loop(const std::vector<T>& M, const std::vector<T>& sign, const std::vector<T>& d1,
                  size_t n_sv, size_t nf1, std::vector<T>& e, std::vector<T>& g) {
  for (size_t i = 0; i < n_sv; ++i) {
    T s = 0;
    const T* row = &M[i * nf1];
    for (size_t k = 0; k < nf1; ++k) s += row[k] * d1[k];
    e[i] = s;
  }
  Eigen::Map<Eigen::Matrix<T, Eigen::Dynamic, 1>> em(e.data(), Eigen::Index(n_sv));
  em.array() = em.array().exp();
  double S = 0;
  std::fill(g.begin(), g.end(), T(0));
  for (size_t i = 0; i < n_sv; ++i) {
    const T w = sign[i] * e[i];
    S += double(w);
    const T* row = &M[i * nf1];
    for (size_t k = 0; k < nf1; ++k) g[k] += w * row[k];
  }
  return S + double(g[0]);
}

}  // namespace

int main(int argc, char** argv) {
  const size_t n_sv = argc > 1 ? size_t(std::atol(argv[1])) : 3000;
  const size_t nf = argc > 2 ? size_t(std::atol(argv[2])) : 72;
  const int repeats = argc > 3 ? std::atoi(argv[3]) : 20000;
  std::mt19937_64 rng(7);
  std::normal_distribution<double> normal;
  multiarm_sca::ModelFile m;
  m.n_support = n_sv;
  m.n_features = nf;
  for (size_t i = 0; i < n_sv * nf; ++i) m.support_vectors.push_back(normal(rng));
  for (size_t i = 0; i < n_sv; ++i) m.coef.push_back(normal(rng));
  m.rbf_gamma = 1.0 / double(nf);
  m.bias = 0.1;
  m.feature_mean.assign(nf, 0.0);
  m.feature_scale.assign(nf, 1.0);
  for (size_t k = 0; k < nf; ++k) m.feature_columns.push_back(int64_t(k));
  multiarm_sca::GammaEvaluator ev(m);
  std::vector<double> psi(nf), grad(nf);
  for (double& x : psi) x = 0.5 * normal(rng);

  const auto& kc = multiarm_sca::detail::kernel_choice();
  std::printf("Γ + ∂Γ/∂ψ from C++, %zu support vectors × %zu inputs, %d repeats (median / p99 µs)\n"
              "kernel copy: %s (%s)\n", n_sv, nf, repeats, kc.name.c_str(), kc.reason.c_str());
  for (auto p : {multiarm_sca::Precision::Float64, multiarm_sca::Precision::Float32}) {
    auto [med, p99] = time_us([&] { sink = sink + ev.gamma_psi(psi.data(), grad.data(), p); }, repeats);
    const double fastest = last_min;
    const bool f32 = p == multiarm_sca::Precision::Float32;
    if (f32 && !ev.last_used_float32()) std::printf("(float32 not used for this query)\n");
    // the limit, measured on this machine
    const size_t nf1 = nf + 1;
    const double fma = 2.0 * double(n_sv) * double(nf1);  // exponents + gradient
    const double rate = f32 ? fma_rate<float>(repeats) : fma_rate<double>(repeats);
    const double ecost = f32 ? exp_cost<float>(repeats) : exp_cost<double>(repeats);
    const double compute = fma / rate + double(n_sv) * ecost;
    const double reading = f32 ? read_us<float>(n_sv * nf1, repeats) : read_us<double>(n_sv * nf1, repeats);
    const double limit = std::max(compute, reading);
    double plain_med;
    if (f32) {
      std::vector<float> M(n_sv * nf1), sign(n_sv), d1(nf1, 0.01f), e(n_sv), g(nf1);
      for (auto& x : M) x = float(0.01 * normal(rng));
      for (auto& x : sign) x = normal(rng) > 0 ? 1.f : -1.f;
      plain_med = time_us([&] { sink = sink + plain_loop(M, sign, d1, n_sv, nf1, e, g); }, repeats).first;
    } else {
      std::vector<double> M(n_sv * nf1), sign(n_sv), d1(nf1, 0.01), e(n_sv), g(nf1);
      for (auto& x : M) x = 0.01 * normal(rng);
      for (auto& x : sign) x = normal(rng) > 0 ? 1. : -1.;
      plain_med = time_us([&] { sink = sink + plain_loop(M, sign, d1, n_sv, nf1, e, g); }, repeats).first;
    }
    std::printf(
        "%s: evaluator %.2f / %.2f (fastest %.2f) | plain loop %.2f | arithmetic %.2f (%.2f M "
        "multiply-adds at %.0f per µs + %zu exp at %.2f ns) | reading the block once %.2f (%.0f kB) | "
        "evaluator / max(arithmetic, reading) %.2f\n",
        f32 ? "float32" : "float64", med, p99, fastest, plain_med, compute, fma / 1e6, rate, n_sv,
        ecost * 1e3, reading, double(n_sv * nf1 * (f32 ? 4 : 8)) / 1e3, med / limit);
  }
  return 0;
}
