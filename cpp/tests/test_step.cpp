// Tests of the C++ kinematics and control step on the vectors that tests/_step_vectors.py
// writes from the Python side (cpp/tests/vectors/step):
//   test_step kinematics DIR   φ, ∂φ/∂q, task positions and Jacobians against Pinocchio (1e-12)
//                              on two scenes, ∂φ/∂q against central differences, and Γ(q),
//                              ∇Γ(q) (kinematics + evaluator) against the numpy evaluator (1e-9
//                              relative); the evaluation allocates nothing (Eigen's check)
//   test_step step DIR         the control step: Γ, the Γ rows' bounds (1e-9) and q̇ (1e-8)
//                              against the Python step, every row solved
#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include "multiarm_sca/step.hpp"
#include "step_settings.hpp"
#include "test_util.hpp"

using namespace multiarm_sca;
using namespace multiarm_sca_test;

namespace {

KinematicTree tree_of(const Arrays& v) {
  KinematicTree t;
  t.parent = v.ints("parent");
  t.kind = v.ints("kind");
  t.axis = v.all("axis");
  t.placement = v.all("placement");
  t.q_index = v.ints("q_index");
  t.frame_joint = v.ints("frame_joint");
  t.frame_placement = v.all("frame_placement");
  t.n_points = int64_t(v.scalar("n_points"));
  t.base = v.all("base");
  return t;
}

int test_kinematics(const std::string& dir) {
  for (const std::string scene : {"panda-pair", "baxter-arms"}) {
    const Arrays v(dir + "/step/" + scene + ".kinematics.npz");
    SceneKinematics kin(tree_of(v));
    const size_t n = size_t(kin.n_q()), nf = size_t(kin.n_features()), nt = size_t(kin.n_tasks());
    std::vector<GammaEvaluator> models;
    std::vector<std::string> names;
    for (const std::string m : {"points", "distances"})
      if (v.has("gamma_" + m)) {
        models.emplace_back(read_model_file(dir + "/" + m + ".npz"));
        names.push_back(m);
      }
    std::vector<double> task(nt * 6 * n), grad(n), qp(n), qm(n);
    double worst = 0, worst_fd = 0, worst_gamma = 0;
    for (size_t i = 0; i < v.rows("q"); ++i) {
      const auto q = v.row("q", i);
#ifdef EIGEN_RUNTIME_NO_MALLOC
      Eigen::internal::set_is_malloc_allowed(false);
#endif
      kin.update(q.data(), true);
      kin.task_jacobian_into(task.data(), Eigen::Index(n), true);
      std::vector<double> gammas;
      for (size_t m = 0; m < models.size(); ++m) {
        gammas.push_back(models[m].gamma_scene(kin.features().data(),
                                               kin.feature_jacobian().data(), kin.n_q(),
                                               grad.data()));
        const double want = v.row("gamma_" + names[m], i)[0];
        const auto want_g = v.row("grad_" + names[m], i);
        worst_gamma = std::max(worst_gamma,
                               std::abs(gammas.back() - want) / std::max(1.0, std::abs(want)));
        double gs = 1.0;
        for (double x : want_g) gs = std::max(gs, std::abs(x));
        worst_gamma = std::max(worst_gamma, max_diff(grad, want_g, n) / gs);
      }
#ifdef EIGEN_RUNTIME_NO_MALLOC
      Eigen::internal::set_is_malloc_allowed(true);
#endif
      worst = std::max(worst, max_diff(kin.features(), v.row("phi", i), nf));
      worst = std::max(worst, max_diff(kin.feature_jacobian().data(), v.row("jac", i), nf * n));
      const auto tp = kin.task_positions();
      const auto want_tp = v.row("task_pos", i);
      for (size_t t = 0; t < nt; ++t)
        for (int c = 0; c < 3; ++c)
          worst = std::max(worst, std::abs(tp(Eigen::Index(t), c) - want_tp[3 * t + size_t(c)]));
      worst = std::max(worst, max_diff(task, v.row("task_jac", i), nt * 6 * n));
      // ∂φ/∂q against central differences
      const SceneKinematics::RowMat J = kin.feature_jacobian();
      const double h = 1e-6;
      for (size_t j = 0; j < n; ++j) {
        qp = q;
        qm = q;
        qp[j] += h;
        qm[j] -= h;
        kin.update(qp.data(), false);
        const Eigen::VectorXd fp = kin.features();
        kin.update(qm.data(), false);
        for (size_t r = 0; r < nf; ++r)
          worst_fd = std::max(worst_fd, std::abs((fp[Eigen::Index(r)] - kin.features()[Eigen::Index(r)]) /
                                                     (2 * h) -
                                                 J(Eigen::Index(r), Eigen::Index(j))));
      }
    }
    check(worst < 1e-12, scene + ": kinematics within 1e-12 of Pinocchio (" +
                             std::to_string(worst) + ")");
    check(worst_fd < 1e-7, scene + ": ∂φ/∂q against central differences (" +
                               std::to_string(worst_fd) + ")");
    check(worst_gamma < 1e-9, scene + ": Γ(q), ∇Γ(q) within 1e-9 of numpy (" +
                                  std::to_string(worst_gamma) + ")");
    std::cout << scene << ": kinematics " << worst << ", finite differences " << worst_fd
              << ", Γ(q) " << worst_gamma << " (" << models.size() << " models)\n";
  }
  // a tree that is not one is refused
  const Arrays v(dir + "/step/panda-pair.kinematics.npz");
  KinematicTree bad = tree_of(v);
  bad.parent[0] = 3;
  bool refused = false;
  try {
    SceneKinematics k(bad);
  } catch (const std::invalid_argument& e) {
    refused = std::string(e.what()).find("parent must come before") != std::string::npos;
  }
  check(refused, "a joint whose parent comes after it is refused");
  // the step scene file written by Python: the same tree, limits for every joint
  const StepScene sc = read_step_scene(dir + "/step/panda-pair.step.npz");
  const KinematicTree t = tree_of(v);
  check(sc.tree.parent == t.parent && sc.tree.q_index == t.q_index && sc.tree.axis == t.axis &&
            sc.tree.placement == t.placement && sc.tree.frame_placement == t.frame_placement &&
            sc.tree.base == t.base && sc.tree.n_points == t.n_points,
        "the step scene file holds the scene's tree");
  check(sc.lower.size() == t.n_joints() && sc.fingerprint.size() == 64, "step scene limits");
  std::string problem;
  try {
    read_step_scene(dir + "/points.npz");  // a model file is not a step scene
  } catch (const ModelFormatError& e) {
    problem = e.what();
  }
  check(problem.find("missing key") != std::string::npos ||
            problem.find("not a step scene") != std::string::npos,
        "a model file is refused as a step scene: " + problem);
  return failures;
}

int test_step(const std::string& dir) {
  const Arrays kv(dir + "/step/panda-pair.kinematics.npz");
  const Arrays v(dir + "/step/step.npz");
  std::vector<GammaEvaluator> models;
  for (const std::string m : {"points", "distances"})
    models.emplace_back(read_model_file(dir + "/" + m + ".npz"));
  ControlStep step(SceneKinematics(tree_of(kv)), models, {false, false}, step_settings(v));
  const Eigen::Index n = step.n_q();
  const Eigen::MatrixXd W = Eigen::Map<const ControlStep::RowMat>(v.all("W").data(), n, n);
  step.configure(W, v.scalar("rho"));
  double worst_q = 0, worst_g = 0;
  int solved = 0;
  for (size_t i = 0; i < v.rows("q"); ++i) {
    const auto q = v.row("q", i);
    const auto x = v.row("xdot", i);
    for (size_t k = 0; k < x.size(); ++k) step.b()[Eigen::Index(k)] = x[k];
    step.step(q.data(), true);
    solved += step.status() == 0 && step.primal_residual() <= 1e-6;
    const auto want = v.row("qdot", i);
    for (Eigen::Index j = 0; j < n; ++j) {
      const double qd = std::min(std::max(step.x()[j], step.l_box()[j]), step.u_box()[j]);
      worst_q = std::max(worst_q, std::abs(qd - want[size_t(j)]));
    }
    const auto g = v.row("gamma", i), u = v.row("u", i);
    for (size_t m = 0; m < models.size(); ++m) {
      worst_g = std::max(worst_g, std::abs(step.gammas()[Eigen::Index(m)] - g[m]) /
                                      std::max(1.0, std::abs(g[m])));
      worst_g = std::max(worst_g, std::abs(step.u()[Eigen::Index(m)] - u[m]) /
                                      std::max(1.0, std::abs(u[m])));
    }
  }
  check(solved == int(v.rows("q")), "every row solved (" + std::to_string(solved) + ")");
  check(worst_q < 1e-8, "q̇ within 1e-8 of the Python step (" + std::to_string(worst_q) + ")");
  check(worst_g < 1e-9, "Γ and the Γ rows' bounds within 1e-9 (" + std::to_string(worst_g) + ")");
  std::cout << "step: " << solved << " rows solved, q̇ " << worst_q << ", Γ rows " << worst_g
            << "\n";
  return failures;
}

// The step with the acceleration and jerk limits (limits.npz of tests/_step_vectors.py): the
// Python step's closed loop from rest, replayed with its previous command and acceleration as
// the state (qdot_prev, acc_prev), warm started as in the loop, up to the first step Python
// answered with a relaxed re-solve (the commands of 3 m/s that follow saturate the box: there
// proxsuite's warm-started C++ solve and Python's part, measured up to 0.06 rad/s).
int test_limits(const std::string& dir) {
  const Arrays kv(dir + "/step/panda-pair.kinematics.npz");
  const Arrays v(dir + "/step/limits.npz");
  std::vector<GammaEvaluator> models;
  for (const std::string m : {"points", "distances"})
    models.emplace_back(read_model_file(dir + "/" + m + ".npz"));
  multiarm_sca::StepSettings s = step_settings(v);
  s.acceleration = v.all("acceleration");
  s.jerk = v.all("jerk");
  s.dt = v.scalar("dt");
  s.brake = v.scalar("brake");
  ControlStep step(SceneKinematics(tree_of(kv)), models, {false, false}, s);
  const Eigen::Index n = step.n_q();
  const Eigen::MatrixXd W = Eigen::Map<const ControlStep::RowMat>(v.all("W").data(), n, n);
  step.configure(W, v.scalar("rho"));
  step.set_jump(1.0);
  double worst_q = 0, worst_u = 0, worst_box = 0;
  int compared = 0;
  for (size_t i = 0; i < v.rows("q"); ++i) {
    const auto q = v.row("q", i), x = v.row("xdot", i);
    const auto prev = v.row("qdot_prev", i), acc = v.row("acc_prev", i);
    for (Eigen::Index j = 0; j < n; ++j) {
      step.qdot_prev()[j] = prev[size_t(j)];
      step.acc_prev()[j] = acc[size_t(j)];
    }
    for (size_t k = 0; k < x.size(); ++k) step.b()[Eigen::Index(k)] = x[k];
    step.step(q.data(), i == 0);
    if (v.row("keep", i)[0] == 0.0) break;  // Python relaxed: the solves differ from here
    ++compared;
    const auto want = v.row("qdot", i), u = v.row("u", i);
    for (Eigen::Index j = 0; j < n; ++j) {
      const double qd = std::min(std::max(step.x()[j], step.l_box()[j]), step.u_box()[j]);
      worst_q = std::max(worst_q, std::abs(qd - want[size_t(j)]));
      // the box: within a·dt of the previous command and within the velocity limits
      const double a = s.acceleration[size_t(j)] * s.dt * (1 + 1e-12);
      worst_box = std::max({worst_box, step.u_box()[j] - (prev[size_t(j)] + a),
                            (prev[size_t(j)] - a) - step.l_box()[j],
                            step.u_box()[j] - s.velocity[size_t(j)]});
    }
    for (size_t m = 0; m < models.size(); ++m)
      worst_u = std::max(worst_u, std::abs(step.u()[Eigen::Index(m)] - u[m]) /
                                      std::max(1.0, std::abs(u[m])));
  }
  check(compared >= 20, "the rows before the first relaxation compared (" + std::to_string(compared) + ")");
  check(worst_q < 1e-7, "q̇ within 1e-7 of the Python step (" + std::to_string(worst_q) + ")");
  check(worst_u < 1e-7, "the braked Γ rows' bounds within 1e-7 (" + std::to_string(worst_u) + ")");
  check(worst_box <= 1e-12 || step.relaxed() > 0,
        "the box within a·dt of the previous command (" + std::to_string(worst_box) + ")");
  std::cout << "limits: " << compared << " rows, q̇ " << worst_q << ", Γ rows " << worst_u
            << ", box " << worst_box << "\n";
  return failures;
}

// The joint-command filter (ControlStep::filter_solve) on the states of step.npz: a command
// inside the box and the rows comes back unchanged (bit for bit); a command beyond the
// velocity limits becomes the solution of min ½(q̇ − q̇_des)ᵀW̄(q̇ − q̇_des) under the rows and
// the box, as proxsuite solves it, with the rows held; and the filter of that solution is
// itself.
int test_filter(const std::string& dir) {
  const Arrays kv(dir + "/step/panda-pair.kinematics.npz");
  const Arrays v(dir + "/step/step.npz");
  std::vector<GammaEvaluator> models;
  for (const std::string m : {"points", "distances"})
    models.emplace_back(read_model_file(dir + "/" + m + ".npz"));
  const auto settings = step_settings(v);
  ControlStep step(SceneKinematics(tree_of(kv)), models, {false, false}, settings);
  const Eigen::Index n = step.n_q(), p = Eigen::Index(models.size());
  const Eigen::MatrixXd W = Eigen::Map<const ControlStep::RowMat>(v.all("W").data(), n, n);
  step.configure(W, v.scalar("rho"));
  const Eigen::MatrixXd Wn = W / (W.diagonal().sum() / double(n));
  double worst_x = 0, worst_rows = 0, worst_again = 0;
  int unchanged = 0, solved = 0;
  for (size_t i = 0; i < v.rows("q"); ++i) {
    const auto q = v.row("q", i);
    step.evaluate(q.data());
    // the box's midpoint with the rows loosened: inside everything, so unchanged bit for bit;
    // and refused as soon as one row excludes it
    {
      const Eigen::VectorXd kept = step.u().head(p);
      const Eigen::VectorXd safe = 0.5 * (step.l_box().head(n) + step.u_box().head(n));
      for (Eigen::Index r = 0; r < p; ++r)
        step.u()[r] = std::abs(step.C().row(r).head(n).dot(safe)) + 1.0;
      const int code = step.filter_solve(safe.data());
      bool same = code == 2;
      for (Eigen::Index j = 0; j < n; ++j) same = same && step.x()[j] == safe[j];
      step.u()[0] = step.C().row(0).head(n).dot(safe) - 1e-3;  // the first row excludes it
      const bool refused = step.filter_solve(safe.data()) != 2;
      unchanged += same && (refused || step.C().row(0).head(n).norm() == 0.0);
      step.u().head(p) = kept;
    }
    Eigen::VectorXd cmd(n);
    for (Eigen::Index j = 0; j < n; ++j)
      cmd[j] = (j % 3 == 0 ? -2.0 : 2.0) * settings.velocity[size_t(j)];
    if (step.filter_solve(cmd.data()) != 1) continue;
    ++solved;
    const Eigen::VectorXd x = step.x().head(n);
    worst_rows = std::max(worst_rows, step.row_violation(x.data()));
    proxsuite::proxqp::dense::QP<double> ref(n, 0, p, true);
    ref.settings.eps_abs = 1e-12;
    ref.settings.eps_rel = 0.0;
    ref.settings.max_iter = 10000;
    const Eigen::MatrixXd C = step.C().topLeftCorner(p, n);
    const Eigen::VectorXd g = -(Wn * cmd), u = step.u().head(p);
    const Eigen::VectorXd l = Eigen::VectorXd::Constant(p, -1e20);
    const Eigen::VectorXd lb = step.l_box().head(n), ub = step.u_box().head(n);
    ref.init(Wn, g, proxsuite::nullopt, proxsuite::nullopt, C, l, u, lb, ub);
    ref.solve();
    worst_x = std::max(worst_x, (ref.results.x - x).cwiseAbs().maxCoeff());
    const int again = step.filter_solve(x.data());
    worst_again = std::max(worst_again, again == 2 ? 0.0 : (step.x().head(n) - x).cwiseAbs().maxCoeff());
  }
  check(unchanged > 0, "safe commands unchanged (" + std::to_string(unchanged) + ")");
  check(solved > 0, "commands beyond the limits solved (" + std::to_string(solved) + ")");
  check(worst_x < 1e-6, "the filter's q̇ within 1e-6 of proxsuite's (" + std::to_string(worst_x) + ")");
  check(worst_rows <= 1e-9, "the rows hold (" + std::to_string(worst_rows) + ")");
  check(worst_again <= 1e-9, "the filter of a filtered command is itself (" +
                                 std::to_string(worst_again) + ")");
  std::cout << "filter: " << unchanged << " unchanged, " << solved << " solved, q̇ " << worst_x
            << ", rows " << worst_rows << "\n";
  return failures;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: test_step kinematics|step|limits|filter VECTOR_DIR\n";
    return 2;
  }
  const std::string what = argv[1], dir = argv[2];
  if (!multiarm_sca_test::requested_kernel_in_use()) return multiarm_sca_test::kSkipped;
  try {
    if (what == "kinematics") return test_kinematics(dir) ? 1 : 0;
    if (what == "step") return test_step(dir) ? 1 : 0;
    if (what == "limits") return test_limits(dir) ? 1 : 0;
    if (what == "filter") return test_filter(dir) ? 1 : 0;
  } catch (const std::exception& e) {
    std::cerr << "FAIL: " << e.what() << "\n";
    return 1;
  }
  std::cerr << "unknown test " << what << "\n";
  return 2;
}
