// A dual active-set solver (Goldfarb–Idnani) for the small dense QPs of the control step:
//
//     min ½ xᵀ G x + cᵀ x   s.t.   aᵢᵀ x ≤ bᵢ  (i = 1..m),   G ≻ 0 (n × n, n ≲ 50)
//
// It starts at the unconstrained minimum −G⁻¹c and adds the most violated constraint, one at a
// time, moving x and the multipliers along the directions that keep the active constraints
// tight (dropping one whose multiplier reaches 0 on the way), so that every iterate is
// optimal for the constraints it has made active. It ends when no constraint is violated by
// more than `tol` (solved: x, the multipliers λ ≥ 0 and the active set satisfy the KKT
// conditions to rounding), when a violated constraint can be reached neither by x nor by
// dropping active ones (infeasible), or after `max_iter` additions and drops.
//
// With G = LLᵀ and the active normals N, the directions come from M = L⁻¹N (kept, one
// triangular solve per added constraint) and a QR factorisation of M: for the added
// constraint p with w = L⁻¹aₚ, r = −argmin‖M r + w‖ (dual direction of the active
// multipliers) and z = −L⁻ᵀ(w + M r) (primal direction; zᵀGz = ‖w + Mr‖²). A constraint
// whose normal lies in the span of the active ones (‖w + Mr‖ ≈ 0) is reached by dual steps
// alone. The work of an iteration is O(n·k²) for k active constraints: for the control step
// (n = 14, a few active rows and bounds) a solve is a few microseconds, from scratch, with no
// warm start to go stale.
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Dense>
#include <Eigen/QR>
#include <cmath>
#include <limits>
#include <vector>

namespace multiarm_sca {

/// The QP  min ½xᵀGx + cᵀx  s.t.  C x ≤ u (rows),  lo ≤ x ≤ hi (box), for n ≤ kMaxN: no heap
/// allocation after construction (fixed-capacity Eigen storage).
class DualActiveSetQP {
 public:
  static constexpr int kMaxN = 48;
  enum Status { Solved = 0, Infeasible = 1, MaxIterations = 2, NotPositiveDefinite = 3,
                TooLarge = 4 };
  using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::ColMajor, kMaxN,
                            kMaxN>;
  using Vec = Eigen::Matrix<double, Eigen::Dynamic, 1, Eigen::ColMajor, kMaxN, 1>;
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

  /// Solve; rows with u = +inf and infinite box sides are ignored. `tol` is the violation
  /// accepted [units of the constraint], relative to max(1, |bound|).
  Status solve(const Eigen::Ref<const RowMat>& G, const Eigen::Ref<const Eigen::VectorXd>& c,
               const Eigen::Ref<const RowMat>& C, const Eigen::Ref<const Eigen::VectorXd>& u,
               const Eigen::Ref<const Eigen::VectorXd>& lo,
               const Eigen::Ref<const Eigen::VectorXd>& hi, double tol = 1e-9,
               int max_iter = 200) {
    const Eigen::Index n = G.rows(), m = C.rows();
    iterations_ = 0;
    n_ = n;
    m_ = m;
    if (n > kMaxN || n < 1) return status_ = TooLarge;
    Gm_ = G;
    llt_.compute(Gm_);
    if (llt_.info() != Eigen::Success) return status_ = NotPositiveDefinite;
    x_ = -llt_.solve(Vec(c));
    lambda_rows_.assign(size_t(m), 0.0);
    lambda_box_.assign(size_t(n), 0.0);
    k_ = 0;
    norms_.resize(m);
    for (Eigen::Index i = 0; i < m; ++i) norms_[i] = C.row(i).norm();
    for (;;) {
      // the most violated constraint, by its distance (violation / ‖aᵢ‖): the rows by one
      // product, then the box
      int p = -1;
      double worst = 0.0;
      Cx_.noalias() = C * x_;
      for (Eigen::Index i = 0; i < m; ++i) {
        const double viol = Cx_[i] - u[i];  // (u = +inf: never violated)
        if (viol > tol * std::max(1.0, std::abs(u[i])) && norms_[i] > 0 &&
            viol / norms_[i] > worst && !is_active(int(i))) {
          worst = viol / norms_[i];
          p = int(i);
        }
      }
      for (Eigen::Index j = 0; j < n; ++j) {
        const double up = x_[j] - hi[j], down = lo[j] - x_[j];
        if (up > tol * std::max(1.0, std::abs(hi[j])) && up > worst && !is_active(int(m + j))) {
          worst = up;
          p = int(m + j);
        }
        if (down > tol * std::max(1.0, std::abs(lo[j])) && down > worst &&
            !is_active(int(m + n + j))) {
          worst = down;
          p = int(m + n + j);
        }
      }
      if (p < 0) break;
      double lp = 0.0, bound_p, ax_p, norm_p;
      normal(C, p, a_);
      w_ = llt_.matrixL().solve(a_);
      for (;;) {
        if (++iterations_ > max_iter) return finish(MaxIterations, p, lp);
        if (k_ > 0) {
          qr_.compute(M_.topLeftCorner(n_, k_));
          r_ = -qr_.solve(w_);
          v_ = w_ + M_.topLeftCorner(n_, k_) * r_;
        } else {
          v_ = w_;
        }
        const double curvature = v_.squaredNorm();  // zᵀGz
        // (with n active constraints x is a vertex: p is reached by dropping one, never by x)
        const bool reachable = k_ < n && curvature > 1e-14 * std::max(1.0, w_.squaredNorm());
        row(C, u, lo, hi, p, bound_p, ax_p, norm_p);
        if (ax_p - bound_p <= tol * std::max(1.0, std::abs(bound_p))) {
          // p was met on the way (by rounding: a degenerate vertex of the feasible set)
          if (reachable && k_ < n) {  // tight now: active with the multiplier it has
            active_[size_t(k_)] = p;
            la_[size_t(k_)] = lp;
            M_.col(k_).head(n_) = w_;
            ++k_;
          } else {  // aₚ = −N r: its multiplier passes to the active ones, which stay ≥ 0
            for (int j = 0; j < k_; ++j) la_[size_t(j)] = std::max(0.0, la_[size_t(j)] - lp * r_[j]);
          }
          break;
        }
        double t2 = kInf;
        if (reachable) t2 = (ax_p - bound_p) / curvature;
        double t1 = kInf;
        int drop = -1;
        for (int j = 0; j < k_; ++j)
          if (r_[j] < 0.0) {
            const double tj = -la_[size_t(j)] / r_[j];
            if (tj < t1) {
              t1 = tj;
              drop = j;
            }
          }
        if (!(t1 < kInf) && !(t2 < kInf)) return finish(Infeasible, p, lp);
        const double t = std::min(t1, t2);
        if (reachable) x_ -= t * Vec(llt_.matrixU().solve(v_));
        for (int j = 0; j < k_; ++j) la_[size_t(j)] += t * r_[j];
        lp += t;
        if (t2 <= t1) {  // p becomes active
          active_[size_t(k_)] = p;
          la_[size_t(k_)] = lp;
          M_.col(k_).head(n_) = w_;
          ++k_;
          break;
        }
        // an active multiplier reached 0: drop it, and go on adding p
        for (int j = drop; j + 1 < k_; ++j) {
          active_[size_t(j)] = active_[size_t(j) + 1];
          la_[size_t(j)] = la_[size_t(j) + 1];
          M_.col(j).head(n_) = M_.col(j + 1).head(n_);
        }
        --k_;
      }
    }
    return finish(Solved, -1, 0.0);
  }

  Status status() const { return status_; }
  int iterations() const { return iterations_; }
  /// The solution (the last iterate unless solved).
  const Vec& x() const { return x_; }
  /// Multipliers ≥ 0 of the rows (m) and signed multipliers of the box (n: + upper side
  /// active, − lower side), 0 off the active set: G x + c + Cᵀλ_rows + λ_box = 0.
  const std::vector<double>& lambda_rows() const { return lambda_rows_; }
  const std::vector<double>& lambda_box() const { return lambda_box_; }
  /// Largest violation of the rows and the box at x.
  static double violation(const Eigen::Ref<const RowMat>& C,
                          const Eigen::Ref<const Eigen::VectorXd>& u,
                          const Eigen::Ref<const Eigen::VectorXd>& lo,
                          const Eigen::Ref<const Eigen::VectorXd>& hi, const Vec& x) {
    double worst = 0.0;
    for (Eigen::Index i = 0; i < C.rows(); ++i)
      if (u[i] < kInf) worst = std::max(worst, C.row(i).dot(x) - u[i]);
    for (Eigen::Index j = 0; j < x.size(); ++j) {
      if (hi[j] < kInf) worst = std::max(worst, x[j] - hi[j]);
      if (lo[j] > -kInf) worst = std::max(worst, lo[j] - x[j]);
    }
    return worst;
  }

 private:
  static constexpr double kInf = std::numeric_limits<double>::infinity();

  /// Constraint i: rows 0..m−1, then x_j ≤ hi_j (m + j), then −x_j ≤ −lo_j (m + n + j).
  /// Gives its bound, aᵢᵀx and ‖aᵢ‖; false if it is absent (infinite bound).
  bool row(const Eigen::Ref<const RowMat>& C, const Eigen::Ref<const Eigen::VectorXd>& u,
           const Eigen::Ref<const Eigen::VectorXd>& lo, const Eigen::Ref<const Eigen::VectorXd>& hi,
           int i, double& bound, double& ax, double& norm) const {
    if (i < m_) {
      bound = u[i];
      if (!(bound < kInf)) return false;
      ax = C.row(i).dot(x_);
      norm = C.row(i).norm();
      return true;
    }
    const Eigen::Index j = (i - m_) % n_;
    norm = 1.0;
    if (i < m_ + n_) {
      bound = hi[j];
      ax = x_[j];
      return bound < kInf;
    }
    bound = -lo[j];
    ax = -x_[j];
    return lo[j] > -kInf;
  }

  void normal(const Eigen::Ref<const RowMat>& C, int i, Vec& a) const {
    if (i < m_) {
      a = C.row(i).transpose();
      return;
    }
    a.setZero(n_);
    a[(i - m_) % n_] = i < m_ + n_ ? 1.0 : -1.0;
  }

  bool is_active(int i) const {
    for (int j = 0; j < k_; ++j)
      if (active_[size_t(j)] == i) return true;
    return false;
  }

  Status finish(Status s, int p, double lp) {
    auto put = [&](int i, double l) {
      if (i < m_) lambda_rows_[size_t(i)] = l;
      else if (i < m_ + n_) lambda_box_[size_t(i - m_)] += l;
      else lambda_box_[size_t((i - m_) % n_)] -= l;
    };
    for (int j = 0; j < k_; ++j) put(active_[size_t(j)], la_[size_t(j)]);
    if (p >= 0) put(p, lp);
    return status_ = s;
  }

  Mat Gm_, M_{Mat::Zero(kMaxN, kMaxN)};
  Eigen::LLT<Mat> llt_{kMaxN};
  Eigen::HouseholderQR<Mat> qr_{kMaxN, kMaxN};
  Vec x_, a_, w_, v_, r_;
  Eigen::VectorXd norms_, Cx_;
  std::vector<double> lambda_rows_, lambda_box_, la_ = std::vector<double>(kMaxN);
  std::vector<int> active_ = std::vector<int>(kMaxN);
  Eigen::Index n_ = 0, m_ = 0;
  int k_ = 0;
  Status status_ = Solved;
  int iterations_ = 0;
};

}  // namespace multiarm_sca
