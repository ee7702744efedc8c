// The control step's settings as the Python side writes them into a vectors file
// (tests/_step_vectors.py, tests/_nearfield_step_vectors.py): barrier, limits, κ, tolerance.
#pragma once

#include "multiarm_sca/step.hpp"
#include "test_util.hpp"

namespace multiarm_sca_test {

/// StepSettings from the arrays k, delta, push_fraction, lower, upper, velocity, kappa and
/// eps_abs of `v` (W diagonal).
inline multiarm_sca::StepSettings step_settings(const Arrays& v) {
  multiarm_sca::StepSettings s;
  s.k = v.scalar("k");
  s.delta = v.scalar("delta");
  s.push_fraction = v.scalar("push_fraction");
  s.lower = v.all("lower");
  s.upper = v.all("upper");
  s.velocity = v.all("velocity");
  s.kappa = v.all("kappa");
  s.eps_abs = v.scalar("eps_abs");
  s.diagonal_hessian = true;
  return s;
}

}  // namespace multiarm_sca_test
