// What the binding files of multiarm_sca_native share: the one-line argument check, copies
// of arrays into std::vector, and numpy arrays that own a C++ container.
#pragma once

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstddef>
#include <initializer_list>
#include <type_traits>
#include <utility>
#include <vector>

namespace multiarm_sca_py {

namespace nb = nanobind;

/// Raise ValueError(what) unless ok (bad arguments are refused with the problem).
inline void need(bool ok, const char* what) {
  if (!ok) throw nb::value_error(what);
}

/// The elements of a contiguous array `a` (an nb::ndarray) as a std::vector.
template <class A>
std::vector<std::remove_const_t<typename A::Scalar>> to_vector(const A& a) {
  return {a.data(), a.data() + a.size()};
}

/// A numpy array of `shape` over a heap copy (or the moved value) of the contiguous container
/// `c` (std::vector or a dense Eigen object), which the array owns and frees.
template <class C>
nb::ndarray<nb::numpy, typename std::decay_t<C>::value_type> owned(
    C&& c, std::initializer_list<size_t> shape) {
  using T = std::decay_t<C>;
  auto* p = new T(std::forward<C>(c));
  nb::capsule owner(p, [](void* q) noexcept { delete static_cast<T*>(q); });
  return nb::ndarray<nb::numpy, typename T::value_type>(p->data(), shape, owner);
}

}  // namespace multiarm_sca_py
