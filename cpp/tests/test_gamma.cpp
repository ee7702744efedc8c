// Tests of the C++ model reader and Γ evaluator on the vectors that tests/_native_vectors.py
// writes from the Python side (cpp/tests/vectors):
//   test_gamma vectors DIR   Γ, ∂Γ/∂ψ, ∇Γ(q) against Python (1e-9 relative, float64; the float32
//                            bounds of the Python float32 path), gradients against finite
//                            differences
//   test_gamma corrupt DIR   every file of DIR/corrupt is refused with the problem Python gives
//   test_gamma noalloc DIR   evaluations allocate nothing (Eigen's runtime malloc check)
//   test_gamma sha256 DIR    SHA-256 of known messages
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "multiarm_sca/gamma.hpp"
#include "test_util.hpp"

using namespace multiarm_sca;
using namespace multiarm_sca_test;

namespace {

const char* const kModels[] = {"points", "distances", "v2", "v1", "v3", "proximities"};

int test_vectors(const std::string& dir) {
  for (const char* name : kModels) {
    const std::string path = dir + "/" + name + ".npz";
    const ModelFile mf = read_model_file(path);
    const std::string n = name;
    check(mf.format_version == (n == "v1" ? 1 : n == "v2" ? 2 : n == "v3" ? 3 : 4), n + ": version");
    check((mf.n_pairs() > 0) == (n == "distances" || n == "proximities"), n + ": pairs");
    check((mf.proximity_length > 0) == (n == "proximities"), n + ": proximity length");
    GammaEvaluator ev(mf);
    check(ev.n_support() == Eigen::Index(mf.n_support) - 1, "zero coefficient dropped");
    const Arrays v(dir + "/" + name + ".vectors.npz");
    const size_t nf = mf.n_features;
    double worst_psi = 0, worst_q = 0, worst_fd = 0, worst32 = 0, worst_g32 = 0;
    for (size_t i = 0; i < v.rows("psi"); ++i) {
      const auto psi = v.row("psi", i);
      const double want = v.row("gamma_psi", i)[0];
      const auto want_g = v.row("grad_psi", i);
      std::vector<double> g(nf);
      const double got = ev.gamma_psi(psi.data(), g.data());
      worst_psi = std::max(worst_psi, std::abs(got - want) / std::max(1.0, std::abs(want)));
      const double gscale = std::max(max_abs(want_g), 1e-300);
      worst_psi = std::max(worst_psi, max_diff(g, want_g) / std::max(gscale, 1e-12));
      // the gradient against central differences (rows near the data)
      if (max_abs(want_g) > 1e-3) {
        std::vector<double> fd(nf), x = psi;
        for (size_t k = 0; k < nf; ++k) {
          const double h = 1e-6 * mf.feature_scale[k];
          x[k] = psi[k] + h;
          const double up = ev.gamma_psi(x.data(), nullptr);
          x[k] = psi[k] - h;
          const double down = ev.gamma_psi(x.data(), nullptr);
          x[k] = psi[k];
          fd[k] = (up - down) / (2 * h);
        }
        worst_fd = std::max(worst_fd, max_diff(fd, g) / max_abs(g));
      }
    }
    const size_t n_scene = v.a.at("phi").shape[1];
    const size_t n_q = v.a.at("grad_q").shape[1];
    for (size_t i = 0; i < v.rows("phi"); ++i) {
      const auto phi = v.row("phi", i), jac = v.row("jac", i);
      const double want = v.row("gamma_q", i)[0];
      const auto want_g = v.row("grad_q", i);
      std::vector<double> g(n_q);
      const double got = ev.gamma_scene(phi.data(), jac.data(), Eigen::Index(n_q), g.data());
      check(!ev.last_used_float32(), "float64 asked: float64 used");
      worst_q = std::max(worst_q, std::abs(got - want) / std::max(1.0, std::abs(want)));
      worst_q = std::max(worst_q, max_diff(g, want_g) / max_abs(want_g));
      check(std::abs(ev.gamma_scene(phi.data(), nullptr, 0, nullptr) - got) == 0.0,
            "Γ alone equals Γ with the gradient");
      // float32: within the Python float32 path's bounds of float64
      std::vector<double> g32(n_q);
      const double got32 =
          ev.gamma_scene(phi.data(), jac.data(), Eigen::Index(n_q), g32.data(), Precision::Float32);
      check(ev.last_used_float32() == (v.row("used32", i)[0] != 0),
            std::string(name) + ": float32 used where Python uses it");
      const double terms = v.row("terms", i)[0];
      worst32 = std::max(worst32, std::abs(got32 - want) / std::max(1.0, terms));
      worst_g32 = std::max(worst_g32, max_diff(g32, want_g) / max_abs(want_g));
      (void)n_scene;
    }
    std::printf("%-9s psi rel %.2e  q rel %.2e  fd rel %.2e  f32: Γ %.2e of max(1, Σ|c|k), ∇Γ %.2e\n",
                name, worst_psi, worst_q, worst_fd, worst32, worst_g32);
    check(worst_psi <= 1e-9, std::string(name) + ": Γ/∂Γ/∂ψ within 1e-9 of the formula");
    check(worst_q <= 1e-9, std::string(name) + ": Γ/∇Γ within 1e-9 of Python");
    check(worst_fd <= 1e-6, std::string(name) + ": gradient matches finite differences");
    check(worst32 <= 1e-6, std::string(name) + ": float32 Γ within 1e-6·max(1, Σ|c|k)");
    check(worst_g32 <= 1e-4, std::string(name) + ": float32 ∇Γ within 1e-4 of its largest entry");
    // the fingerprint check
    bool refused = false;
    try {
      mf.check_fingerprint("0000000000000000");
    } catch (const ModelFormatError& e) {
      refused = std::string(e.what()).find("does not match") != std::string::npos;
    }
    check(refused, "a foreign scene fingerprint is refused");
    mf.check_fingerprint(mf.scene_fingerprint);
  }
  return failures;
}

int test_corrupt(const std::string& dir) {
  std::ifstream list(dir + "/corrupt/expected.tsv");
  check(bool(list), "corrupt/expected.tsv exists");
  std::string line;
  int n = 0;
  while (std::getline(list, line)) {
    const size_t tab = line.find('\t');
    const std::string file = line.substr(0, tab), expect = line.substr(tab + 1);
    ++n;
    try {
      read_model_file(dir + "/corrupt/" + file);
      check(false, file + ": accepted");
    } catch (const ModelFormatError& e) {
      const bool ok = e.problem().compare(0, expect.size(), expect) == 0;
      check(ok, file + ": refused with '" + e.problem() + "', expected '" + expect + "…'");
      check(std::string(e.what()).find("model file " + file + ": ") == 0, file + ": names the file");
    }
  }
  check(n >= 20, "at least 20 corrupted files");
  try {
    read_model_file(dir + "/does-not-exist.npz");
    check(false, "a missing file is accepted");
  } catch (const ModelFormatError& e) {
    check(e.problem() == "no such file", "a missing file: no such file");
  }
  std::printf("%d corrupted or foreign files refused as in Python\n", n);
  return failures;
}

int test_noalloc(const std::string& dir) {
  for (const char* name : kModels) {
    GammaEvaluator ev(read_model_file(dir + "/" + name + ".npz"));
    const Arrays v(dir + "/" + std::string(name) + ".vectors.npz");
    const auto phi = v.row("phi", 0), jac = v.row("jac", 0), psi = v.row("psi", 0);
    const Eigen::Index n_q = Eigen::Index(v.a.at("grad_q").shape[1]);
    std::vector<double> g(static_cast<size_t>(n_q)), gp(psi.size());
#ifdef EIGEN_RUNTIME_NO_MALLOC
    Eigen::internal::set_is_malloc_allowed(false);
#endif
    double s = 0;
    for (Precision p : {Precision::Float64, Precision::Float32}) {
      s += ev.gamma_scene(phi.data(), jac.data(), n_q, g.data(), p);
      s += ev.gamma_psi(psi.data(), gp.data(), p);
      s += ev.gamma_points(psi.data(), nullptr, p);
    }
#ifdef EIGEN_RUNTIME_NO_MALLOC
    Eigen::internal::set_is_malloc_allowed(true);
#endif
    check(std::isfinite(s), "finite values");
  }
#ifndef EIGEN_RUNTIME_NO_MALLOC
  check(false, "built without EIGEN_RUNTIME_NO_MALLOC: the check did not run");
#endif
  return failures;
}

int test_sha256() {
  Sha256 a;
  check(a.hexdigest() == "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855", "sha256('')");
  Sha256 b;
  b.update(std::string("abc"));
  check(b.hexdigest() == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad", "sha256(abc)");
  Sha256 c;
  const std::string m = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
  for (char ch : m) c.update(&ch, 1);  // byte by byte across block boundaries
  check(c.hexdigest() == "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1", "sha256(448 bits)");
  return failures;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: test_gamma vectors|corrupt|noalloc|sha256 VECTOR_DIR\n";
    return 2;
  }
  const std::string mode = argv[1], dir = argv[2];
  if (!multiarm_sca_test::requested_kernel_in_use()) return multiarm_sca_test::kSkipped;
  try {
    if (mode == "vectors") test_vectors(dir);
    else if (mode == "corrupt") test_corrupt(dir);
    else if (mode == "noalloc") test_noalloc(dir);
    else if (mode == "sha256") test_sha256();
    else {
      std::cerr << "unknown mode " << mode << "\n";
      return 2;
    }
  } catch (const std::exception& e) {
    std::cerr << "FAIL: " << e.what() << "\n";
    return 1;
  }
  if (failures) std::cerr << failures << " failure(s)\n";
  return failures ? 1 : 0;
}
