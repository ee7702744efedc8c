// A fixed-rate loop around the whole control step in C++, the shape of a ros2_control
// controller's update(): read the scene (its kinematic tree and limits) and a Γ model once,
// then at every period run the step (velocity box, kinematics, Γ rows, proxsuite QP) and use
// its velocity only if the solver says solved within tolerance (else q̇ = 0, which is always
// inside the velocity box).
//
//   control_step SCENE.npz MODEL.npz [RATE_HZ=500] [SECONDS=2]
//
// SCENE.npz comes from the Python side, once per scene:
//   python -c "from multiarm_sca.scene import load_scene; from multiarm_sca.runtime.native_step
//   import save_step_scene; save_step_scene(load_scene('panda-pair'), 'panda-pair.step.npz')"
// The loop integrates its own velocity (no robot) and commands the first two task frames
// towards each other and back (1 Hz, 0.2 m/s).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <vector>

#include "multiarm_sca/step.hpp"

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s SCENE.npz MODEL.npz [RATE_HZ] [SECONDS]\n", argv[0]);
    return 2;
  }
  const double rate = argc > 3 ? std::atof(argv[3]) : 500.0;
  const double seconds = argc > 4 ? std::atof(argv[4]) : 2.0;
  const double dt = 1.0 / rate;
  multiarm_sca::StepScene scene;
  multiarm_sca::ModelFile mf;
  try {
    scene = multiarm_sca::read_step_scene(argv[1]);
    mf = multiarm_sca::read_model_file(argv[2]);
    mf.check_fingerprint(scene.fingerprint, argv[2]);
  } catch (const multiarm_sca::ModelFormatError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 1;
  }
  const size_t n = scene.tree.n_joints();
  multiarm_sca::StepSettings s;  // the defaults of ControllerSettings
  s.lower = scene.lower;
  s.upper = scene.upper;
  s.velocity = scene.velocity;
  for (size_t j = 0; j < n; ++j)  // κ = min(v / limit_margin, limit_gain / dt)
    s.kappa.push_back(std::min(scene.velocity[j] / 0.1, 0.5 / dt));
  s.diagonal_hessian = true;
  multiarm_sca::ControlStep step(multiarm_sca::SceneKinematics(scene.tree),
                                 {multiarm_sca::GammaEvaluator(mf)}, {true}, s);
  step.configure(Eigen::MatrixXd::Identity(Eigen::Index(n), Eigen::Index(n)) * 1e-3, 1.0);
  // keep the warm start while q moves less than ten periods at the fastest joint
  step.set_jump(10.0 * dt * *std::max_element(scene.velocity.begin(), scene.velocity.end()));
  std::vector<double> q(n);
  for (size_t j = 0; j < n; ++j) q[j] = 0.5 * (scene.lower[j] + scene.upper[j]);
  // the direction between the first two task frames at the start
  step.kinematics().update(q.data(), false);
  const auto P = step.kinematics().task_positions();
  Eigen::Vector3d d = (P.row(1) - P.row(0)).transpose();
  d.normalize();
  std::printf("scene %s: %zu joints, %ld task frames; model %s-%s, %ld support vectors, %.0f Hz\n",
              scene.fingerprint.substr(0, 12).c_str(), n, long(step.kinematics().n_tasks()),
              mf.arms[0].c_str(), mf.arms[1].c_str(), long(mf.n_support), rate);

  using clock = std::chrono::steady_clock;
  const auto period = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(dt));
  const long steps = long(rate * seconds);
  std::vector<double> durations(static_cast<size_t>(steps));  // allocated before the loop
  double gamma_min = INFINITY;
  long refused = 0, overruns = 0;
  auto next = clock::now() + period;
  for (long t = 0; t < steps; ++t) {
    const auto start = clock::now();
    const double v = 0.2 * std::sin(2.0 * M_PI * double(t) * dt);
    step.b().setZero();
    step.b().segment<3>(0) = v * d;
    step.b().segment<3>(3) = -v * d;
    const bool finite = step.step(q.data(), false) >= 0;
    const bool ok = finite && step.status() == 0 && step.primal_residual() <= 1e-6 &&
                    step.x().allFinite();
    if (!ok) {
      ++refused;
      step.reset();  // never warm start from a refused solution
    }
    for (size_t j = 0; j < n; ++j) {  // q̇ clipped into the box (0 if refused), integrated
      const Eigen::Index jj = Eigen::Index(j);
      const double qd = ok ? std::min(std::max(step.x()[jj], step.l_box()[jj]), step.u_box()[jj]) : 0.0;
      q[j] = std::min(std::max(q[j] + dt * qd, scene.lower[j]), scene.upper[j]);
    }
    gamma_min = std::min(gamma_min, step.gammas()[0]);
    durations[size_t(t)] = std::chrono::duration<double, std::micro>(clock::now() - start).count();
    if (clock::now() > next) ++overruns;
    std::this_thread::sleep_until(next);
    next += period;
  }
  std::sort(durations.begin(), durations.end());
  std::printf("%ld steps: step median %.2f us, p99 %.2f us, max %.2f us; min Γ %.4f; "
              "%ld refused, %ld deadline overruns\n",
              steps, durations[size_t(steps / 2)], durations[size_t(steps * 99 / 100)],
              durations.back(), gamma_min, refused, overruns);
  return refused == steps;
}
