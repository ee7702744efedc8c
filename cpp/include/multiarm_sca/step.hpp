// The control step of SelfCollisionController (src/multiarm_sca/runtime/controller.py) in
// C++: velocity box, forward kinematics, Γ and ∇Γ of every model, the control QP refilled in
// place and solved, with the numerics of runtime/limits.py, runtime/qp.py and
// runtime/barrier.py. The solve: the QP reduced to q̇ (the slacks s = J q̇ − ẋ_des eliminated:
// 14 variables for two Pandas, no equalities) by the dual active set of dense_qp.hpp, exact
// and from scratch; where it does not end solved (infeasible, or its iteration limit),
// proxsuite's dense solver on the full QP (warm started), whose status the caller then reads.
//
// The control QP (z = [q̇; s], n joints, m task rows, p Γ rows, r extra rows):
//
//   min ½ q̇ᵀW q̇ + ½ρ‖s‖²   s.t.  J q̇ − s = ẋ_des,
//                               −∇Γᵢᵀ/‖∇Γᵢ‖ q̇ ≤ bᵢ/‖∇Γᵢ‖  (i < p),   extra rows (i ≥ p),
//                               q̇_min ≤ q̇ ≤ q̇_max
//
//   bᵢ = max(r(Γᵢ), −η Γ̇ᵢ_max),  r(Γ) = k log(Γ − 1) (tangent below Γ − 1 = δ),
//   Γ̇_max = Σⱼ ∇Γⱼ (q̇_max,ⱼ if ∇Γⱼ > 0 else q̇_min,ⱼ)
//   q̇_max = min(max(κ (q_upper − q), 0), v),  q̇_min = min(max(κ (q_lower − q), −v), 0)
//
// The caller writes ẋ_des into b() and the extra rows (clearance rows, say) into C() and u()
// (after evaluate(), which computes the box they may need, or from a set_extra_rows function
// that evaluate() calls); H, g, the slack columns of A and
// l are set once by configure(). The solution is only a candidate: the caller accepts it only
// if status() is PROXQP_SOLVED, x is finite and primal_residual() is within its tolerance
// (and otherwise resets and uses its fallback).
#pragma once

#include <Eigen/Core>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <proxsuite/proxqp/dense/dense.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "multiarm_sca/dense_qp.hpp"
#include "multiarm_sca/gamma.hpp"
#include "multiarm_sca/kinematics.hpp"

namespace multiarm_sca {

/// Parameters of the step (see the header comment; units: s, rad, m).
struct StepSettings {
  double k = 10.0, delta = 0.05, push_fraction = 0.5;  ///< barrier (runtime/barrier.py)
  std::vector<double> lower, upper;                     ///< (n) position limits
  std::vector<double> velocity;                         ///< (n) velocity limits v > 0
  std::vector<double> kappa;                            ///< (n) min(v / margin, gain / dt)
  bool twist = false;                                   ///< 6 task rows per arm, else 3
  int64_t extra_rows = 0;                               ///< rows after the Γ rows
  double eps_abs = 1e-9;                                ///< proxsuite tolerance
  int64_t max_iter = 100;                               ///< proxsuite iteration limit
  bool diagonal_hessian = false;                        ///< W diagonal
  /// solve the QP reduced to q̇ (s = J q̇ − ẋ_des eliminated) with the dual active-set solver
  /// (dense_qp.hpp), proxsuite only where it does not end solved; false: proxsuite always
  bool active_set = true;
};

/// One control step (owns its QP, its kinematics and copies of the evaluators).
class ControlStep {
 public:
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using QP = proxsuite::proxqp::dense::QP<double>;

  /// Durations of the last evaluate() and solve() [s].
  struct Timings {
    double kinematics = 0, gamma = 0, qp_update = 0, solve = 0;
  };

  /// `kinematics` (copied, with its limits) of the scene, the Γ evaluators (copied) and per
  /// model whether it evaluates in float32.
  ControlStep(const SceneKinematics& kinematics, const std::vector<GammaEvaluator>& models,
              const std::vector<bool>& float32, const StepSettings& s)
      : kin_(kinematics), models_(models), f32_(float32), s_(s) {
    n_ = kin_.n_q();
    const auto need = [](bool ok, const std::string& what) {
      if (!ok) throw std::invalid_argument("control step: " + what);
    };
    need(f32_.size() == models_.size(), "one float32 flag per model");
    for (const auto& m : models_)
      need(m.max_column() < kin_.n_features(), "a model reads features the scene does not have");
    need(s.lower.size() == size_t(n_) && s.upper.size() == size_t(n_) &&
             s.velocity.size() == size_t(n_) && s.kappa.size() == size_t(n_),
         "lower, upper, velocity and kappa need one entry per joint");
    need(s.k > 0 && s.delta > 0 && s.delta < 1 && s.push_fraction > 0 && s.push_fraction <= 1,
         "barrier settings out of range");
    need(s.extra_rows >= 0 && s.max_iter > 0 && s.eps_abs > 0, "solver settings out of range");
    p_ = Eigen::Index(models_.size());
    m_ = kin_.n_tasks() * (s.twist ? 6 : 3);
    nz_ = n_ + m_;
    n_in_ = p_ + Eigen::Index(s.extra_rows);
    H_ = RowMat::Zero(nz_, nz_);
    g_ = Eigen::VectorXd::Zero(nz_);
    A_ = RowMat::Zero(m_, nz_);
    b_ = Eigen::VectorXd::Zero(m_);
    C_ = RowMat::Zero(n_in_, nz_);
    l_ = Eigen::VectorXd::Constant(n_in_, -std::numeric_limits<double>::infinity());
    u_ = Eigen::VectorXd::Zero(n_in_);
    u_.tail(n_in_ - p_).setOnes();  // inactive extra rows
    l_box_ = Eigen::VectorXd::Constant(nz_, -std::numeric_limits<double>::infinity());
    u_box_ = Eigen::VectorXd::Constant(nz_, std::numeric_limits<double>::infinity());
    gammas_ = Eigen::VectorXd::Zero(p_);
    grads_ = RowMat::Zero(p_, n_);
    x_ = Eigen::VectorXd::Zero(nz_);
    configure(Eigen::VectorXd::Constant(n_, 1e-3).asDiagonal().toDenseMatrix(), 1.0);
  }

  /// H = diag(W, ρ I), g = 0, the slack columns of A = −I (W: n × n symmetric positive
  /// definite, ρ > 0); the next solve starts from scratch.
  void configure(const Eigen::MatrixXd& W, double rho) {
    if (W.rows() != n_ || W.cols() != n_ || !(rho > 0))
      throw std::invalid_argument("control step: W must be n × n and rho > 0");
    H_.setZero();
    H_.topLeftCorner(n_, n_) = W;
    H_.bottomRightCorner(m_, m_).diagonal().setConstant(rho);
    g_.setZero();
    A_.rightCols(m_) = -Eigen::MatrixXd::Identity(m_, m_);
    reset();
  }

  Eigen::Index n_q() const { return n_; }
  Eigen::Index n_models() const { return p_; }
  Eigen::Index n_task_rows() const { return m_; }
  Eigen::Index n_variables() const { return nz_; }
  Eigen::Index n_inequalities() const { return n_in_; }

  // The QP (row-major; the caller may write b, the extra rows of C and u, and H, g, A's
  // slack columns and l before a solve from scratch).
  RowMat& H() { return H_; }
  Eigen::VectorXd& g() { return g_; }
  RowMat& A() { return A_; }
  Eigen::VectorXd& b() { return b_; }
  RowMat& C() { return C_; }
  Eigen::VectorXd& l() { return l_; }
  Eigen::VectorXd& u() { return u_; }
  Eigen::VectorXd& l_box() { return l_box_; }
  Eigen::VectorXd& u_box() { return u_box_; }
  /// Γᵢ and ∇Γᵢ (p × n) of the last evaluate().
  Eigen::VectorXd& gammas() { return gammas_; }
  RowMat& grads() { return grads_; }
  SceneKinematics& kinematics() { return kin_; }
  const Timings& timings() const { return t_; }
  /// Whether every Γᵢ and ‖∇Γᵢ‖ of the last evaluate() is finite.
  bool finite() const { return finite_; }

  /// The velocity box, forward kinematics, task Jacobians, Γ rows at q (n, scene order,
  /// within the limits: not checked here). Returns finite().
  bool evaluate(const double* q) {
    const auto t0 = Clock::now();
    for (Eigen::Index j = 0; j < n_; ++j) {
      const size_t js = size_t(j);
      l_box_[j] = std::min(std::max((s_.lower[js] - q[j]) * s_.kappa[js], -s_.velocity[js]), 0.0);
      u_box_[j] = std::min(std::max((s_.upper[js] - q[j]) * s_.kappa[js], 0.0), s_.velocity[js]);
    }
    kin_.update(q, true);
    kin_.task_jacobian_into(A_.data(), nz_, s_.twist);
    const auto t1 = Clock::now();
    const double* phi = kin_.features().data();
    const double* jac = kin_.feature_jacobian().data();
    for (Eigen::Index i = 0; i < p_; ++i)
      gammas_[i] = models_[size_t(i)].gamma_scene(
          phi, jac, n_, grads_.row(i).data(),
          f32_[size_t(i)] ? Precision::Float32 : Precision::Float64);
    const auto t2 = Clock::now();
    finite_ = true;
    for (Eigen::Index i = 0; i < p_; ++i) {
      const double gamma = gammas_[i];
      double b = log_bound(gamma);
      if (b < 0.0) {
        double best = 0.0;
        for (Eigen::Index j = 0; j < n_; ++j) {
          const double gj = grads_(i, j);
          best += (gj > 0.0 ? u_box_[j] : l_box_[j]) * gj;
        }
        b = std::max(b, -s_.push_fraction * best);
      }
      const double norm = grads_.row(i).norm();
      if (norm > 0.0) {
        const double f = -1.0 / norm;
        for (Eigen::Index j = 0; j < n_; ++j) C_(i, j) = grads_(i, j) * f;
        b /= norm;
      } else {
        C_.row(i).head(n_).setZero();
      }
      u_[i] = b;
      finite_ = finite_ && std::isfinite(gamma) && std::isfinite(norm);
    }
    const auto t3 = Clock::now();
    if (extra_) finite_ = extra_(*this) && finite_;  // e.g. the near field's rows
    const auto t4 = Clock::now();
    t_.kinematics = seconds(t0, t1);
    t_.gamma = seconds(t1, t2) + seconds(t3, t4);
    t_.qp_update = seconds(t2, t3);
    return finite_;
  }

  /// Solve the QP as it stands: warm started from the previous solution (updating A, b, C,
  /// u and the box), or from scratch (init with everything) after reset() or a first call.
  /// Never throws: a proxsuite exception gives status() = -1 and a reset.
  int solve() {
    const auto t0 = Clock::now();
    own_duals_ = false;
    if (s_.active_set && solve_reduced()) {
      t_.solve = seconds(t0, Clock::now());
      return status_;
    }
    try {
      if (!qp_) make_qp();
      if (ready_) {
        qp_->update(proxsuite::nullopt, proxsuite::nullopt, A_, b_, C_, proxsuite::nullopt, u_,
                    l_box_, u_box_);
      } else {
        qp_->init(H_, g_, A_, b_, C_, l_, u_, l_box_, u_box_);
        ready_ = true;
      }
      qp_->solve();
      const auto& info = qp_->results.info;
      status_ = int(info.status);
      iterations_ = int64_t(info.iter);
      primal_residual_ = info.pri_res;
      x_ = qp_->results.x;
    } catch (const std::exception& e) {
      error_ = e.what();
      status_ = -1;
      iterations_ = 0;
      primal_residual_ = std::numeric_limits<double>::infinity();
      x_.setConstant(std::numeric_limits<double>::quiet_NaN());
      reset();
    }
    t_.solve = seconds(t0, Clock::now());
    return status_;
  }

  /// evaluate(q), then (if finite) solve(), from scratch if `reset_first` or if q lies
  /// further than the jump distance (set_jump) from the q of the last solve (or is NaN).
  /// Returns -1 if not finite (nothing solved), 0 for a solve from scratch, 1 warm started.
  int step(const double* q, bool reset_first) {
    if (!evaluate(q)) return -1;
    bool near = q_prev_.size() == size_t(n_);
    for (Eigen::Index j = 0; j < n_ && near; ++j)
      near = std::abs(q[j] - q_prev_[size_t(j)]) <= jump_;  // (NaN: false)
    if (reset_first || !near) reset();
    q_prev_.assign(q, q + n_);
    const bool warm = ready_;
    solve();
    return warm ? 1 : 0;
  }

  /// A function that fills extra rows of C and u at the end of every evaluate() (after the
  /// kinematics, the box and the Γ rows; it returns whether what it wrote is finite), or none.
  using ExtraRows = std::function<bool(ControlStep&)>;
  void set_extra_rows(ExtraRows fill) { extra_ = std::move(fill); }

  /// The largest joint distance [rad or m] between the q of two solves over which step()
  /// keeps the warm start (default: always reset).
  void set_jump(double jump) { jump_ = jump; }

  /// Forget the warm start: the next solve starts on a new proxsuite object.
  void reset() {
    qp_.reset();
    ready_ = false;
  }

  /// proxsuite's QPSolverOutput of the last solve (0: PROXQP_SOLVED), -1 for an exception.
  int status() const { return status_; }
  int64_t iterations() const { return iterations_; }
  double primal_residual() const { return primal_residual_; }
  const std::string& error() const { return error_; }
  /// The last solution z = [q̇; s] (candidate only: see the header comment).
  const Eigen::VectorXd& x() const { return x_; }
  /// Multipliers of the last solve (proxsuite's convention: Hz + g + Aᵀy + Cᵀz[:n_in] +
  /// z[n_in:] = 0), empty before the first.
  const Eigen::VectorXd& y() const { return own_duals_ ? y_own_ : qp_ ? qp_->results.y : empty_; }
  const Eigen::VectorXd& z() const { return own_duals_ ? z_own_ : qp_ ? qp_->results.z : empty_; }
  const StepSettings& settings() const { return s_; }
  /// Solve with the dual active set (true, the default) or with proxsuite always.
  void set_active_set(bool on) {
    s_.active_set = on;
    reset();
  }
  /// Whether the last solve was the dual active set's (else proxsuite's).
  bool active_set_solved() const { return own_duals_; }

 private:
  using Clock = std::chrono::steady_clock;
  static double seconds(Clock::time_point a, Clock::time_point b) {
    return std::chrono::duration<double>(b - a).count();
  }

  double log_bound(double gamma) const {
    const double u = gamma - 1.0, d = s_.delta;
    if (u >= d) return s_.k * std::log(u);
    return s_.k * (std::log(d) + (u - d) / d);
  }

  /// The QP reduced to q̇: with s = J q̇ − b, min ½q̇ᵀ(W + JᵀR J)q̇ + (g_q + Jᵀg_s − JᵀR b)ᵀq̇
  /// under the rows and the box of q̇ (R: H's slack block). Solved by the dual active set
  /// when the QP has that shape (A's slack block −I, no cross terms in H, one-sided rows
  /// without slack columns, no bound on s); true if it ended solved (x, duals and the
  /// residual set; proxsuite's warm start is dropped), false to leave it to proxsuite.
  bool solve_reduced() {
    const Eigen::Index n = n_, m = m_;
    if (n > DualActiveSetQP::kMaxN) return false;
    constexpr double inf = std::numeric_limits<double>::infinity();
    for (Eigen::Index i = 0; i < m; ++i)
      for (Eigen::Index j = 0; j < m; ++j)
        if (A_(i, n + j) != (i == j ? -1.0 : 0.0)) return false;
    if (H_.topRightCorner(n, m).cwiseAbs().maxCoeff() != 0.0 ||
        H_.bottomLeftCorner(m, n).cwiseAbs().maxCoeff() != 0.0)
      return false;
    for (Eigen::Index i = 0; i < n_in_; ++i)
      if (l_[i] != -inf) return false;
    if (n_in_ > 0 && C_.rightCols(m).cwiseAbs().maxCoeff() != 0.0) return false;
    for (Eigen::Index j = n; j < nz_; ++j)
      if (l_box_[j] != -inf || u_box_[j] != inf) return false;
    const auto J = A_.leftCols(n);
    const auto R = H_.bottomRightCorner(m, m);
    RJ_.noalias() = R * J;
    G_.noalias() = J.transpose() * RJ_;
    G_ += H_.topLeftCorner(n, n);
    c_ = g_.head(n) + J.transpose() * g_.tail(m);
    c_.noalias() -= RJ_.transpose() * b_;
    const auto st = as_.solve(G_, c_, C_.leftCols(n), u_, l_box_.head(n), u_box_.head(n),
                              s_.eps_abs, int(4 * (n + n_in_) + 20));
    if (st != DualActiveSetQP::Solved) return false;
    x_.head(n) = as_.x();
    x_.tail(m).noalias() = J * x_.head(n);
    x_.tail(m) -= b_;
    status_ = 0;  // PROXQP_SOLVED
    iterations_ = as_.iterations();
    primal_residual_ = DualActiveSetQP::violation(C_.leftCols(n), u_, l_box_.head(n),
                                                  u_box_.head(n), as_.x());
    y_own_.noalias() = R * x_.tail(m);
    y_own_ += g_.tail(m);
    z_own_.setZero(n_in_ + nz_);
    for (Eigen::Index i = 0; i < n_in_; ++i) z_own_[i] = as_.lambda_rows()[size_t(i)];
    for (Eigen::Index j = 0; j < n; ++j) z_own_[n_in_ + j] = as_.lambda_box()[size_t(j)];
    own_duals_ = true;
    ready_ = false;  // a later proxsuite solve starts from scratch
    return true;
  }

  void make_qp() {
    using namespace proxsuite::proxqp;
    qp_ = std::make_unique<QP>(nz_, m_, n_in_, true,
                               s_.diagonal_hessian ? HessianType::Diagonal : HessianType::Dense,
                               DenseBackend::PrimalDualLDLT);
    auto& st = qp_->settings;
    st.eps_abs = s_.eps_abs;
    st.eps_rel = 0.0;
    st.eps_primal_inf = s_.eps_abs;
    st.max_iter = s_.max_iter;
    st.verbose = false;
    st.initial_guess = InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
  }

  SceneKinematics kin_;
  std::vector<GammaEvaluator> models_;
  std::vector<bool> f32_;
  StepSettings s_;
  Eigen::Index n_ = 0, p_ = 0, m_ = 0, nz_ = 0, n_in_ = 0;
  RowMat H_, A_, C_, grads_;
  Eigen::VectorXd g_, b_, l_, u_, l_box_, u_box_, gammas_, x_, empty_;
  std::unique_ptr<QP> qp_;
  DualActiveSetQP as_;
  RowMat G_, RJ_;
  Eigen::VectorXd c_, y_own_, z_own_;
  bool own_duals_ = false;
  ExtraRows extra_;
  std::vector<double> q_prev_;
  double jump_ = -1.0;
  bool ready_ = false, finite_ = true;
  int status_ = 5;  // PROXQP_NOT_RUN
  int64_t iterations_ = 0;
  double primal_residual_ = 0.0;
  std::string error_;
  Timings t_;
};

}  // namespace multiarm_sca
