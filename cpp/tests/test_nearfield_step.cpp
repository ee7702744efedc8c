// The exact near field inside the compiled control step (nearfield_step.hpp) on the vectors
// that tests/_nearfield_step_vectors.py writes from the Python step (cpp/tests/vectors/step/
// nearfield_step.npz): panda-pair driven hands into hands, every step replayed in order (the
// near field's cached bound sees the same history) and solved from scratch. Checked per step,
// 1e-9 relative: the near-field row count and pairs (exactly), distances, gradients, the QP's
// near-field rows C, u and the step's q̇ against the Python step; every step solved; bad
// inputs refused with the problem.
//   test_nearfield_step DIR
#include <cmath>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "multiarm_sca/nearfield_step.hpp"
#include "step_settings.hpp"
#include "test_util.hpp"

using namespace multiarm_sca;
using namespace multiarm_sca_test;

namespace {

/// max |a − b| / max(1, max |b|) over n entries (infinite if any entry is not finite).
template <class A>
double rel_diff(const A& a, const std::vector<double>& b, size_t n) {
  double scale = 1.0;
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(a[i]) || !std::isfinite(b[i])) return INFINITY;
    scale = std::max(scale, std::abs(b[i]));
  }
  return max_diff(a, b, n) / scale;
}

std::unique_ptr<NearFieldEvaluator> evaluator(const Arrays& v) {
  const auto pts = v.all("hull_points");
  const auto sizes = v.ints("hull_sizes");
  std::vector<std::vector<coal::Vec3s>> hulls(sizes.size());
  size_t at = 0;
  for (size_t h = 0; h < sizes.size(); ++h)
    for (int64_t i = 0; i < sizes[h]; ++i, ++at)
      hulls[h].emplace_back(pts[3 * at], pts[3 * at + 1], pts[3 * at + 2]);
  const auto c = v.all("centres");
  std::vector<Eigen::Vector3d> centres;
  for (size_t h = 0; h < sizes.size(); ++h) centres.emplace_back(c[3 * h], c[3 * h + 1], c[3 * h + 2]);
  const auto p = v.ints("pairs");
  std::vector<std::pair<int, int>> pairs;
  for (size_t k = 0; k + 1 < p.size(); k += 2) pairs.emplace_back(int(p[k]), int(p[k + 1]));
  const auto s = v.all("support");
  const Eigen::Index nv = Eigen::Index(s.size() / sizes.size());
  const Eigen::MatrixXd support =
      Eigen::Map<const ControlStep::RowMat>(s.data(), Eigen::Index(sizes.size()), nv);
  auto ev = std::make_unique<NearFieldEvaluator>(hulls, centres, v.all("radii"), pairs,
                                                 v.ints("pair_arm"), support, v.ints("perm"),
                                                 v.scalar("activation"), int(v.scalar("max_rows")));
  ev->set_gjk(v.scalar("gjk_tolerance"), size_t(v.scalar("gjk_max_iterations")),
              v.scalar("cached_guess") != 0);
  ev->set_smoothing(v.scalar("fade"), v.scalar("witness_smoothing"));
  return ev;
}

int test(const std::string& dir) {
  const Arrays v(dir + "/step/nearfield_step.npz");
  const StepScene scene = read_step_scene(dir + "/step/panda-pair.step.npz");
  auto ev = evaluator(v);
  const size_t R = size_t(ev->max_rows());
  StepSettings s = step_settings(v);
  s.twist = true;
  s.extra_rows = int64_t(R);
  ControlStep step(SceneKinematics(scene.tree), {}, {}, s);
  const Eigen::Index n = step.n_q();
  step.configure(Eigen::Map<const ControlStep::RowMat>(v.all("W").data(), n, n), v.scalar("rho"));
  std::vector<double> distance(R), grad(R * size_t(n));
  std::vector<int64_t> pair(R), arm_pair(R);
  const NearFieldOutput out{distance.data(), grad.data(), pair.data(), arm_pair.data()};
  const auto joints = v.ints("hull_joint");
  const auto placement = v.all("hull_placement");
  const auto margins = v.all("pair_margin");
  const Eigen::Index row = Eigen::Index(v.scalar("row"));
  // bad inputs are refused with the problem
  std::string problem;
  try {
    NearFieldRows bad(*ev, step.kinematics(), joints, placement, out, nullptr, margins, s.k,
                      s.push_fraction, row + 1, step.n_inequalities());
  } catch (const std::invalid_argument& e) {
    problem = e.what();
  }
  check(problem == "near field in the step: the near-field rows do not fit in the QP's "
                   "inequality rows",
        "rows beyond the QP are refused: '" + problem + "'");
  problem.clear();
  try {
    std::vector<int64_t> wrong = joints;
    wrong[0] = int64_t(n) + 1;
    NearFieldRows bad(*ev, step.kinematics(), wrong, placement, out, nullptr, margins, s.k,
                      s.push_fraction, row, step.n_inequalities());
  } catch (const std::invalid_argument& e) {
    problem = e.what();
  }
  check(problem.find("outside the kinematic tree") != std::string::npos,
        "a hull on a joint outside the tree is refused: '" + problem + "'");
  auto rows = std::make_shared<NearFieldRows>(*ev, step.kinematics(), joints, placement, out,
                                              nullptr, margins, s.k, s.push_fraction, row,
                                              step.n_inequalities());
  attach_near_field(step, rows);

  double worst_d = 0, worst_g = 0, worst_C = 0, worst_q = 0;
  int solved = 0, near = 0, rows_checked = 0, count_ok = 0;
  const size_t N = v.rows("q");
  for (size_t i = 0; i < N; ++i) {
    const auto q = v.row("q", i);
    const auto x = v.row("xdot", i);
    for (size_t k = 0; k < x.size(); ++k) step.b()[Eigen::Index(k)] = x[k];
    const int code = step.step(q.data(), true);
    const bool ok = code >= 0 && step.status() == 0 && step.primal_residual() <= 1e-6;
    solved += ok;
    if (!ok)
      std::cerr << "step " << i << ": code " << code << ", status " << step.status()
                << ", primal residual " << step.primal_residual() << " " << step.error() << "\n";
    const int count = rows->counts().count;
    const int want = int(v.row("count", i)[0]);
    count_ok += count == want;
    near += want > 0;
    const auto want_pair = v.row("pair", i);
    bool same_pairs = true;
    for (int r = 0; r < std::min(count, want); ++r)
      same_pairs = same_pairs && double(pair[size_t(r)]) == want_pair[size_t(r)];
    check(same_pairs, "step " + std::to_string(i) + ": the near field's pairs");
    const size_t c = size_t(std::min(count, want));
    rows_checked += int(c);
    worst_d = std::max(worst_d, rel_diff(distance, v.row("distance", i), c));
    worst_g = std::max(worst_g, rel_diff(grad, v.row("grad", i), c * size_t(n)));
    // the near field's QP rows (all max_rows of them: inactive ones zero with bound 1)
    const auto want_C = v.row("C", i);
    const auto want_u = v.row("u", i);
    std::vector<double> C(R * size_t(n)), u(R);
    for (size_t r = 0; r < R; ++r) {
      u[r] = step.u()[row + Eigen::Index(r)];
      for (Eigen::Index j = 0; j < n; ++j)
        C[r * size_t(n) + size_t(j)] = step.C()(row + Eigen::Index(r), j);
    }
    worst_C = std::max({worst_C, rel_diff(C, want_C, C.size()), rel_diff(u, want_u, R)});
    std::vector<double> qd(static_cast<size_t>(n));
    for (Eigen::Index j = 0; j < n; ++j)
      qd[size_t(j)] = std::min(std::max(step.x()[j], step.l_box()[j]), step.u_box()[j]);
    worst_q = std::max(worst_q, rel_diff(qd, v.row("qdot", i), size_t(n)));
  }
  check(solved == int(N), "every step solved (" + std::to_string(solved) + " of " +
                              std::to_string(N) + ")");
  check(count_ok == int(N), "the near-field row count of every step (" +
                                std::to_string(count_ok) + " of " + std::to_string(N) + ")");
  check(near >= 10 && rows_checked >= 30, "the path has near-field rows (" +
                                              std::to_string(near) + " steps, " +
                                              std::to_string(rows_checked) + " rows)");
  check(worst_d <= 1e-9, "distances within 1e-9 (" + std::to_string(worst_d) + ")");
  check(worst_g <= 1e-9, "gradients within 1e-9 relative (" + std::to_string(worst_g) + ")");
  check(worst_C <= 1e-9, "QP rows C, u within 1e-9 relative (" + std::to_string(worst_C) + ")");
  check(worst_q <= 1e-9, "q̇ within 1e-9 relative (" + std::to_string(worst_q) + ")");
  std::cout << "near-field step: " << solved << " of " << N << " solved, " << near
            << " steps with " << rows_checked << " near-field rows; distance " << worst_d
            << ", gradient " << worst_g << ", rows " << worst_C << ", q̇ " << worst_q << "\n";
  return failures;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: test_nearfield_step VECTOR_DIR\n";
    return 2;
  }
  try {
    return test(argv[1]) ? 1 : 0;
  } catch (const std::exception& e) {
    std::cerr << "FAIL: " << e.what() << "\n";
    return 1;
  }
}
