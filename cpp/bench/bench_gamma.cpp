// Timing of the Γ evaluator from C++ alone, and the arithmetic limit it is compared with.
//
//   bench_gamma [N_SV=3000] [N_FEAT=72] [REPEATS=20000]
//
// Γ + ∂Γ/∂ψ on a synthetic model (random standardised support vectors) in float64 and float32.
// The limit: the evaluation is 2·n_sv·(n_feat+1) multiply-adds for the exponents, as many for
// the gradient and n_sv exponentials. Measured here, on data in the L1 cache: the rate of
// multiply-adds of a dot product (8 independent accumulators) and the cost of one vectorised
// exponential; limit = multiply-adds / rate + n_sv × exp cost. A plain loop (the same
// arithmetic on a row-major block, two passes, no panels) is timed as well.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include "multiarm_sca/gamma.hpp"

using clock_type = std::chrono::steady_clock;

namespace {

volatile double sink = 0;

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
  return {t[t.size() / 2], t[t.size() * 99 / 100]};
}

template <class T>
double dot_rate(int repeats) {  // multiply-adds per µs of a dot product in L1, 8 accumulators
  const size_t n = 4096 / sizeof(T) * 4;  // 16 kB
  std::vector<T> a(n, T(1.0001)), b(n, T(0.9999));
  auto f = [&] {
    T acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (size_t i = 0; i < n; i += 8)
      for (int k = 0; k < 8; ++k) acc[k] += a[i + size_t(k)] * b[i + size_t(k)];
    T s = 0;
    for (T x : acc) s += x;
    sink = sink + double(s);
  };
  return double(n) / time_us(f, repeats).first;
}

template <class T>
double exp_cost(int repeats) {  // µs per exponential, vectorised (Eigen), data in L1
  using V = Eigen::Matrix<T, Eigen::Dynamic, 1>;
  const Eigen::Index n = 2048;
  V x = V::LinSpaced(n, T(-5), T(1)), y(n);
  auto f = [&] {
    y.array() = x.array().exp();
    sink = sink + double(y[7]);
  };
  return time_us(f, repeats).first / double(n);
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

  std::printf("Γ + ∂Γ/∂ψ from C++, %zu support vectors × %zu inputs, %d repeats (median / p99 µs)\n",
              n_sv, nf, repeats);
  for (auto p : {multiarm_sca::Precision::Float64, multiarm_sca::Precision::Float32}) {
    auto [med, p99] = time_us([&] { sink = sink + ev.gamma_psi(psi.data(), grad.data(), p); }, repeats);
    const bool f32 = p == multiarm_sca::Precision::Float32;
    if (f32 && !ev.last_used_float32()) std::printf("(float32 not used for this query)\n");
    // the limit, measured on this machine
    const size_t nf1 = nf + 1;
    const double fma = 2.0 * double(n_sv) * double(nf1);
    const double rate = f32 ? dot_rate<float>(repeats) : dot_rate<double>(repeats);
    const double ecost = f32 ? exp_cost<float>(repeats) : exp_cost<double>(repeats);
    const double limit = fma / rate + double(n_sv) * ecost;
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
        "%s: evaluator %.2f / %.2f | plain loop %.2f | limit %.2f (%.2f M multiply-adds at %.0f "
        "per µs + %zu exp at %.2f ns) | evaluator / limit %.2f\n",
        f32 ? "float32" : "float64", med, p99, plain_med, limit, fma / 1e6, rate, n_sv,
        ecost * 1e3, med / limit);
  }
  return 0;
}
