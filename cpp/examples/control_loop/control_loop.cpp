// A minimal fixed-rate loop around the Γ evaluator, the shape of a ros2_control controller's
// update(): load and check the model once (allocation, file reading: outside the loop), then at
// every period evaluate Γ and ∇Γ without allocating.
//
//   control_loop MODEL.npz [FINGERPRINT] [RATE_HZ=1000] [SECONDS=2]     (FINGERPRINT "-": none)
//
// A controller gets the key points φ and their Jacobian ∂φ/∂q from its robot's kinematics (the
// frames of the model's feature_spec); this example has no kinematics, so it moves the key
// points along a small periodic path around the model's mean input and uses ∂φ_c/∂φ_c = I.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "multiarm_sca/gamma.hpp"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s MODEL.npz [FINGERPRINT] [RATE_HZ] [SECONDS]\n", argv[0]);
    return 2;
  }
  std::string fingerprint = argc > 2 ? argv[2] : "";  // "" or "-": not checked
  if (fingerprint == "-") fingerprint.clear();
  const double rate = argc > 3 ? std::atof(argv[3]) : 1000.0;
  const double seconds = argc > 4 ? std::atof(argv[4]) : 2.0;
  multiarm_sca::ModelFile mf;
  try {
    mf = multiarm_sca::read_model_file(argv[1]);
    if (!fingerprint.empty()) mf.check_fingerprint(fingerprint, argv[1]);
  } catch (const multiarm_sca::ModelFormatError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
  }
  multiarm_sca::GammaEvaluator gamma(mf);
  const Eigen::Index n = gamma.n_inputs();
  const size_t nn = static_cast<size_t>(n);
  std::vector<double> phi(nn), grad(nn), base(nn);
  for (Eigen::Index k = 0; k < n; ++k) base[size_t(k)] = mf.feature_mean[size_t(k)];
  std::printf("model %s-%s: %ld support vectors, %ld inputs (%ld distances), %.0f Hz\n",
              mf.arms[0].c_str(), mf.arms[1].c_str(), long(gamma.n_support()),
              long(gamma.n_features()), long(gamma.n_pairs()), rate);

  using clock = std::chrono::steady_clock;
  const auto period = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(1.0 / rate));
  const long steps = long(rate * seconds);
  std::vector<double> durations(static_cast<size_t>(steps));  // allocated before the loop
  double gamma_min = INFINITY;
  long overruns = 0;
  auto next = clock::now() + period;
  for (long t = 0; t < steps; ++t) {
    const auto start = clock::now();
    const double phase = 2.0 * M_PI * double(t) / rate;  // 1 Hz periodic motion, ±2 cm
    for (Eigen::Index k = 0; k < n; ++k)
      phi[size_t(k)] = base[size_t(k)] + 0.02 * std::sin(phase + 0.3 * double(k));
    const double g = gamma.gamma_points(phi.data(), grad.data(), multiarm_sca::Precision::Float32);
    gamma_min = std::min(gamma_min, g);
    // a controller would now build its QP row -∇Γᵀ q̇ ≤ k log(Γ − 1) from grad and the Jacobian
    durations[size_t(t)] = std::chrono::duration<double, std::micro>(clock::now() - start).count();
    if (clock::now() > next) ++overruns;
    std::this_thread::sleep_until(next);
    next += period;
  }
  std::sort(durations.begin(), durations.end());
  std::printf("%ld steps: evaluation median %.2f us, p99 %.2f us, max %.2f us; min Γ %.4f; "
              "%ld deadline overruns\n",
              steps, durations[size_t(steps / 2)], durations[size_t(steps * 99 / 100)],
              durations.back(), gamma_min, overruns);
  return 0;
}
