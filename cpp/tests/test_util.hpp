// What the C++ tests share: the failure count, a check, the arrays of a vectors file (.npz
// written by the Python side) and the largest differences.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "multiarm_sca/kernel.hpp"
#include "multiarm_sca/npz.hpp"

namespace multiarm_sca_test {

using multiarm_sca::NpyArray;

inline int failures = 0;

/// CTest's code of a skipped test (SKIP_RETURN_CODE)
inline constexpr int kSkipped = 77;

/// Whether the Γ kernel's copy that MULTIARM_SCA_KERNEL asks for is the one in use (true when
/// none is asked for); prints why not. A test run under a copy the processor cannot run is
/// then skipped, not passed on another copy.
inline bool requested_kernel_in_use() {
  const char* want = std::getenv("MULTIARM_SCA_KERNEL");
  const auto& k = multiarm_sca::detail::kernel_choice();
  std::cout << "kernel copy: " << k.name << " (" << k.reason << ")\n";
  if (want && *want && k.name != want) {
    std::cout << "skipped: this processor does not run the " << want << " copy\n";
    return false;
  }
  return true;
}

inline void check(bool ok, const std::string& what) {
  if (!ok) {
    ++failures;
    std::cerr << "FAIL: " << what << "\n";
  }
}

/// The arrays of one .npz file of test vectors, read as doubles.
struct Arrays {
  std::map<std::string, NpyArray> a;
  explicit Arrays(const std::string& path)
      : a(multiarm_sca::read_npz(multiarm_sca::read_file_bytes(path))) {}
  std::vector<double> all(const std::string& k) const {
    const NpyArray& x = a.at(k);
    std::vector<double> out(x.size());
    for (size_t i = 0; i < out.size(); ++i) out[i] = x.number(i);
    return out;
  }
  std::vector<int64_t> ints(const std::string& k) const {
    const auto v = all(k);
    return std::vector<int64_t>(v.begin(), v.end());
  }
  /// Row i of a 2-D array (a 1-D array: its element i).
  std::vector<double> row(const std::string& k, size_t i) const {
    const NpyArray& x = a.at(k);
    const size_t n = x.ndim() == 2 ? x.shape[1] : 1;
    std::vector<double> out(n);
    for (size_t j = 0; j < n; ++j) out[j] = x.number(i * n + j);
    return out;
  }
  size_t rows(const std::string& k) const { return a.at(k).shape[0]; }
  double scalar(const std::string& k) const { return a.at(k).number(0); }
  bool has(const std::string& k) const { return a.count(k) > 0; }
};

inline double max_abs(const std::vector<double>& v) {
  double m = 0;
  for (double x : v) m = std::max(m, std::abs(x));
  return m;
}

/// The largest |a[i] − b[i]| over the first n elements.
template <class A, class B>
double max_diff(const A& a, const B& b, size_t n) {
  double m = 0;
  for (size_t i = 0; i < n; ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

inline double max_diff(const std::vector<double>& a, const std::vector<double>& b) {
  return max_diff(a, b, a.size());
}

}  // namespace multiarm_sca_test
