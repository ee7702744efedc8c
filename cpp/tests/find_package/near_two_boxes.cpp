// Two unit cubes 0.3 m apart along x, one hull pair: the near field of the installed package
// (multiarm_sca::nearfield, linked against coal) gives one row, distance 0.3 m, and the
// gradient of a prismatic x joint moving the second cube (+1 m/m).
#include <cmath>
#include <cstdio>
#include <vector>

#include "multiarm_sca/nearfield.hpp"

int main() {
  using multiarm_sca::NearFieldEvaluator;
  std::vector<coal::Vec3s> cube;
  for (int i = 0; i < 8; ++i) cube.emplace_back(i & 1 ? 0.5 : -0.5, i & 2 ? 0.5 : -0.5, i & 4 ? 0.5 : -0.5);
  Eigen::MatrixXd support(2, 1);
  support << 0.0, 1.0;  // joint 0 moves the second cube
  NearFieldEvaluator ev({cube, cube}, {Eigen::Vector3d::Zero(), Eigen::Vector3d::Zero()},
                        {std::sqrt(0.75), std::sqrt(0.75)}, {{0, 1}}, {0}, support, {0}, 0.5, 4);
  double P[24] = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0.0, 0, 0,   // identity, at the origin
                  1, 0, 0, 0, 1, 0, 0, 0, 1, 1.3, 0, 0};  // identity, 1.3 m along x
  double J[6] = {1, 0, 0, 0, 0, 0};                         // a prismatic joint along x
  double distance[4], grad[4];
  int64_t pair[4], arm_pair[4];
  const auto c = ev.evaluate({P, 12, 1}, {J, 1, 1}, {distance, grad, pair, arm_pair});
  std::printf("rows %d, distance %.6f m, gradient %.6f\n", c.count, distance[0], grad[0]);
  const bool ok = c.count == 1 && std::abs(distance[0] - 0.3) < 1e-6 && std::abs(grad[0] - 1.0) < 1e-6;
  return ok ? 0 : 1;
}
