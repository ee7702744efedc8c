// The dual active-set solver (dense_qp.hpp) on random QPs of the control step's sizes: its
// solution satisfies the KKT conditions (stationarity, feasibility, λ ≥ 0, complementarity)
// to rounding and equals proxsuite's to proxsuite's tolerance; infeasible QPs are reported
// infeasible; a QP whose minimum is inside gives −G⁻¹c with no active constraint.
//
//   test_dense_qp
#include <Eigen/Dense>
#include <cstdio>
#include <iostream>
#include <proxsuite/proxqp/dense/dense.hpp>
#include <random>

#include "multiarm_sca/dense_qp.hpp"
#include "test_util.hpp"

using multiarm_sca::DualActiveSetQP;
using multiarm_sca_test::check;
using multiarm_sca_test::failures;
using RowMat = DualActiveSetQP::RowMat;

int main() {
  std::mt19937_64 rng(20261223);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  const double inf = std::numeric_limits<double>::infinity();
  double worst_kkt = 0, worst_x = 0;
  int solved = 0, infeasible = 0, max_active = 0;
  DualActiveSetQP as;
  for (int trial = 0; trial < 400; ++trial) {
    const int n = 14, m = int(uni(rng) * 12), mt = 12;
    // G = W + JᵀJ as in the step (W = 1e-3 I), c = −Jᵀẋ
    RowMat J(mt, n);
    for (int i = 0; i < mt; ++i)
      for (int j = 0; j < n; ++j) J(i, j) = normal(rng) * 0.3;
    RowMat G = 1e-3 * RowMat::Identity(n, n) + J.transpose() * J;
    Eigen::VectorXd xd(mt);
    for (auto& v : xd) v = normal(rng) * 0.5;
    Eigen::VectorXd c = -J.transpose() * xd;
    RowMat C(m, n);
    Eigen::VectorXd u(m);
    for (int i = 0; i < m; ++i) {
      for (int j = 0; j < n; ++j) C(i, j) = normal(rng);
      C.row(i).normalize();
      // some rows nearly parallel (touching pairs of the near field), some pushing out (u < 0)
      if (i > 0 && uni(rng) < 0.3) C.row(i) = (C.row(i - 1) + 1e-3 * C.row(i)).normalized();
      u[i] = normal(rng) * 0.3;
      if (uni(rng) < 0.2) u[i] = inf;  // an inactive row
    }
    Eigen::VectorXd lo(n), hi(n);
    for (int j = 0; j < n; ++j) {
      hi[j] = 0.2 + 2.0 * uni(rng);
      lo[j] = -0.2 - 2.0 * uni(rng);
      if (uni(rng) < 0.1) hi[j] = 0.0;  // at a position limit
    }
    const auto st = as.solve(G, c, C, u, lo, hi, 1e-9, 400);
    // proxsuite on the same QP
    proxsuite::proxqp::dense::QP<double> qp(n, 0, m, true);
    qp.settings.eps_abs = 1e-10;
    qp.settings.eps_rel = 0;
    qp.settings.eps_primal_inf = 1e-10;
    qp.settings.max_iter = 10000;
    qp.settings.verbose = false;
    Eigen::VectorXd l = Eigen::VectorXd::Constant(m, -inf), uu = u;
    for (int i = 0; i < m; ++i)
      if (!(u[i] < inf)) uu[i] = 1e20;
    Eigen::MatrixXd Gd = G, Cd = C;
    qp.init(Gd, c, proxsuite::nullopt, proxsuite::nullopt, Cd, l, uu, lo, hi);
    qp.solve();
    const bool px_solved = qp.results.info.status == proxsuite::proxqp::QPSolverOutput::PROXQP_SOLVED;
    if (st == DualActiveSetQP::Infeasible) {
      ++infeasible;
      check(!px_solved, "trial " + std::to_string(trial) + ": infeasible but proxsuite solved it");
      continue;
    }
    check(st == DualActiveSetQP::Solved, "trial " + std::to_string(trial) + ": status " +
                                             std::to_string(int(st)));
    if (st != DualActiveSetQP::Solved) continue;
    ++solved;
    const Eigen::VectorXd x = as.x();
    Eigen::VectorXd lr(m), lb(n);
    int active = 0;
    for (int i = 0; i < m; ++i) lr[i] = as.lambda_rows()[size_t(i)], active += lr[i] > 0;
    for (int j = 0; j < n; ++j) lb[j] = as.lambda_box()[size_t(j)], active += lb[j] != 0;
    max_active = std::max(max_active, active);
    // KKT: G x + c + Cᵀλ + λ_box = 0, feasible, λ ≥ 0, λᵢ (Cx − u)ᵢ = 0, box sides likewise
    double kkt = (G * x + c + C.transpose() * lr + lb).cwiseAbs().maxCoeff();
    kkt = std::max(kkt, DualActiveSetQP::violation(C, u, lo, hi, x));
    for (int i = 0; i < m; ++i) {
      kkt = std::max(kkt, -lr[i]);
      if (u[i] < inf) kkt = std::max(kkt, std::abs(lr[i] * (C.row(i).dot(x) - u[i])));
    }
    for (int j = 0; j < n; ++j)
      kkt = std::max(kkt, std::abs(lb[j] > 0 ? lb[j] * (x[j] - hi[j]) : lb[j] * (lo[j] - x[j])));
    worst_kkt = std::max(worst_kkt, kkt);
    check(kkt < 1e-8, "trial " + std::to_string(trial) + ": KKT residual " + std::to_string(kkt));
    check(px_solved, "trial " + std::to_string(trial) + ": proxsuite did not solve it");
    if (px_solved) worst_x = std::max(worst_x, (x - qp.results.x).cwiseAbs().maxCoeff());
  }
  // the minimum inside: no active constraint
  {
    RowMat G = RowMat::Identity(3, 3), C(1, 3);
    C << 1, 0, 0;
    Eigen::VectorXd c(3), u(1), lo = Eigen::VectorXd::Constant(3, -1), hi = -lo;
    c << 0.1, -0.2, 0.3;
    u << 1.0;
    check(as.solve(G, c, C, u, lo, hi) == DualActiveSetQP::Solved && as.iterations() == 0 &&
              (as.x() + c).cwiseAbs().maxCoeff() == 0.0,
          "unconstrained minimum");
    // contradictory rows: x0 ≤ −0.5 and −x0 ≤ −0.5
    RowMat C2(2, 3);
    C2 << 1, 0, 0, -1, 0, 0;
    Eigen::VectorXd u2(2);
    u2 << -0.5, -0.5;
    check(as.solve(G, c, C2, u2, lo, hi) == DualActiveSetQP::Infeasible, "contradictory rows");
  }
  std::printf("dense QP: %d solved (KKT residual ≤ %.2e, |x − proxsuite's| ≤ %.2e, up to %d "
              "active), %d infeasible\n", solved, worst_kkt, worst_x, max_active, infeasible);
  // proxsuite stops at a residual of 1e-10; rows 1e-3 apart amplify it by their conditioning
  check(worst_x < 1e-5, "solutions differ from proxsuite's by " + std::to_string(worst_x));
  check(solved > 300, "too few feasible trials");
  if (failures) std::cerr << failures << " failure(s)\n";
  return failures ? 1 : 0;
}
