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
// With acceleration and jerk limits (StepSettings::acceleration non-empty; runtime/limits.py
// MotionLimits), from the previous command q̇ₚ and its acceleration aₚ (qdot_prev(),
// acc_prev(), kept by the caller), per joint:
//
//   B = the box above with the speed towards a limit ≤ f(s) = √((a'τ)² + 2a's) − a'τ,
//       a' = a/2, τ = dt + a/J (s the distance to the limit)
//   box = B ∩ [q̇ₚ ± a·dt] ∩ (q̇ₚ + dt·aₚ ± J·dt²), relaxed per joint when empty: jerk first
//         (B ∩ [q̇ₚ ± a·dt]), then acceleration (the point of B nearest q̇ₚ); relaxed() says
//         which (0, 1, 2)
//
// and the bounds of the rows (runtime/barrier.py) are, with a_Γ = Σⱼ |∇Γⱼ| aⱼ and β = brake,
//   bᵢ = max(min(r(Γᵢ), √(2β a_Γ (Γᵢ − 2)) where Γᵢ > 2), −c),  c = η Γ̇_max if Γ̇_max ≥ 0,
//   else Γ̇_max (the box need not contain 0).
//
// The joint-command filter (filter(), filter_solve()) uses the same rows and box with the
// objective ½(q̇ − q̇_des)ᵀW(q̇ − q̇_des) instead of the task (see filter_solve()).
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
  std::vector<double> acceleration, jerk;  ///< (n) limits [rad/s², rad/s³]; empty: off
  double dt = 0.0;                         ///< control period [s] (with the limits)
  double brake = 0.5;                      ///< β of the braking bound (with the limits)
  /// solve the QP reduced to q̇ (s = J q̇ − ẋ_des eliminated) with the dual active-set solver
  /// (dense_qp.hpp), proxsuite only where it does not end solved; false: proxsuite always
  bool active_set = true;
};

/// The duality-gap tolerance of the solves with the limits (runtime/solver.py DUALITY_GAP): a
/// warm start from the previous command's solution can satisfy proxsuite's primal and dual
/// residuals with its old box multipliers where the box has moved (not optimal).
constexpr double kDualityGap = 1e-7;

/// f(s) of the header comment: the speed [rad/s] from which a joint that keeps going for τ
/// and then brakes at a2 stops within s ≥ 0 (a2tau = a2·τ).
inline double braking_speed(double s, double a2, double a2tau) {
  return std::sqrt(a2tau * a2tau + 2.0 * a2 * std::max(s, 0.0)) - a2tau;
}

/// The bound of a barrier row (runtime/barrier.py) given its unlimited bound b, the room
/// h − h* above its level, the guaranteed deceleration a_h = Σⱼ |∇hⱼ| aⱼ and the box's best
/// rate `best` and that of the velocity box B `outer_best`: max(min(b, √(2β a_h room)) where
/// room > 0, −c), c = min(η·max(outer_best, 0), best): push or brake as hard as the limited box
/// allows, up to η of what the velocity box allows.
inline double braked_bound(double b, double room, double a_h, double best, double outer_best,
                           double push, double brake) {
  if (room > 0.0) b = std::min(b, std::sqrt(2.0 * brake * a_h * room));
  return std::max(b, -std::min(push * std::max(outer_best, 0.0), best));
}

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
    limits_ = !s.acceleration.empty();
    if (limits_) {
      need(s.acceleration.size() == size_t(n_) && s.jerk.size() == size_t(n_),
           "acceleration and jerk need one entry per joint");
      need(s.dt > 0 && s.brake > 0 && s.brake <= 1, "dt must be > 0 and brake in (0, 1]");
      for (size_t j = 0; j < size_t(n_); ++j) {
        const double a = s.acceleration[j], jk = s.jerk[j];
        need(a > 0 && jk > 0 && std::isfinite(a) && std::isfinite(jk),
             "acceleration and jerk limits must be finite and > 0");
        step_acc_.push_back(a * s.dt);
        step_jerk_.push_back(jk * s.dt * s.dt);
        a2_.push_back(0.5 * a);
        a2tau_.push_back(0.5 * a * (s.dt + a / jk));
      }
      outer_lo_.assign(size_t(n_), 0.0);
      outer_hi_.assign(size_t(n_), 0.0);
    }
    qdot_prev_ = Eigen::VectorXd::Zero(n_);
    acc_prev_ = Eigen::VectorXd::Zero(n_);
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
  /// The previous command q̇ₚ [rad/s] and its acceleration aₚ [rad/s²] the box starts from
  /// (with the limits; the caller keeps them).
  Eigen::VectorXd& qdot_prev() { return qdot_prev_; }
  Eigen::VectorXd& acc_prev() { return acc_prev_; }
  /// Whether the acceleration and jerk limits are on; their acceleration limits (n) or null.
  bool limits() const { return limits_; }
  const double* acceleration() const { return limits_ ? s_.acceleration.data() : nullptr; }
  /// The velocity and position box B of the last evaluate() (with the limits; else null).
  const double* outer_lo() const { return limits_ ? outer_lo_.data() : nullptr; }
  const double* outer_hi() const { return limits_ ? outer_hi_.data() : nullptr; }
  double brake() const { return s_.brake; }
  /// Relaxation of the last evaluate()'s box: 0 none, 1 jerk, 2 acceleration (some joint).
  int relaxed() const { return relaxed_; }

  /// The velocity box, forward kinematics, task Jacobians, Γ rows at q (n, scene order,
  /// within the limits: not checked here). Returns finite().
  bool evaluate(const double* q) {
    const auto t0 = Clock::now();
    for (Eigen::Index j = 0; j < n_; ++j) {
      const size_t js = size_t(j);
      l_box_[j] = std::min(std::max((s_.lower[js] - q[j]) * s_.kappa[js], -s_.velocity[js]), 0.0);
      u_box_[j] = std::min(std::max((s_.upper[js] - q[j]) * s_.kappa[js], 0.0), s_.velocity[js]);
    }
    relaxed_ = 0;
    if (limits_) limit_box(q);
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
      if (limits_) {
        double best = 0.0, outer = 0.0, a_h = 0.0;
        for (Eigen::Index j = 0; j < n_; ++j) {
          const double gj = grads_(i, j);
          best += (gj > 0.0 ? u_box_[j] : l_box_[j]) * gj;
          outer += (gj > 0.0 ? outer_hi_[size_t(j)] : outer_lo_[size_t(j)]) * gj;
          a_h += std::abs(gj) * s_.acceleration[size_t(j)];
        }
        b = braked_bound(b, gamma - 2.0, a_h, best, outer, s_.push_fraction, s_.brake);
      } else if (b < 0.0) {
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

  /// The joint-command filter on the rows and the box of the last evaluate(): the safe joint
  /// velocity nearest q̇_des (n) in W's norm. Returns 2 when q̇_des itself lies in the box
  /// and satisfies every row (x = q̇_des, unchanged), 1 when the dual active set solved
  ///   min ½(q̇ − q̇_des)ᵀ W̄ (q̇ − q̇_des)  under the rows and the box  (W̄ = W / mean Wⱼⱼ),
  /// 0 when it did not (infeasible, its iteration limit, a joint pinned by its box: the caller
  /// solves it otherwise). x() is [q̇; 0]; status() 0 and primal_residual() set for 1 and 2.
  int filter_solve(const double* qdot_des) {
    const auto t0 = Clock::now();
    const Eigen::Index n = n_;
    const Eigen::Map<const Eigen::VectorXd> cmd(qdot_des, n);
    own_duals_ = false;
    x_.setZero();
    bool inside = cmd.allFinite();
    for (Eigen::Index j = 0; j < n && inside; ++j)
      inside = l_box_[j] <= cmd[j] && cmd[j] <= u_box_[j];
    for (Eigen::Index i = 0; i < n_in_ && inside; ++i)
      inside = C_.row(i).head(n).dot(cmd) <= u_[i];
    int code = 0;
    if (inside) {
      x_.head(n) = cmd;
      status_ = 0;
      iterations_ = 0;
      primal_residual_ = 0.0;
      code = 2;
    } else {
      status_ = 5;  // PROXQP_NOT_RUN unless solved below
      iterations_ = 0;
      primal_residual_ = std::numeric_limits<double>::infinity();
      bool pinned = n > DualActiveSetQP::kMaxN;
      for (Eigen::Index j = 0; j < n && !pinned; ++j)
        pinned = !(u_box_[j] - l_box_[j] > 1e-12 * std::max(1.0, std::abs(u_box_[j])));
      if (!pinned) {
        const auto W = H_.topLeftCorner(n, n);
        G_ = W / (W.diagonal().sum() / double(n));
        c_.noalias() = -(G_ * cmd);
        const auto st = as_.solve(G_, c_, C_.leftCols(n), u_, l_box_.head(n), u_box_.head(n),
                                  std::max(s_.eps_abs, 1e-9), int(4 * (n + n_in_) + 20));
        iterations_ = as_.iterations();
        if (st == DualActiveSetQP::Solved) {
          x_.head(n) = as_.x();
          status_ = 0;
          primal_residual_ = DualActiveSetQP::violation(C_.leftCols(n), u_, l_box_.head(n),
                                                        u_box_.head(n), as_.x());
          code = 1;
        }
      }
    }
    t_.solve = seconds(t0, Clock::now());
    return code;
  }

  /// The largest violation max(0, maxᵢ Cᵢ q̇ − uᵢ) of the rows at q̇ (n) [the rows' units];
  /// +inf when q̇ or a row gives a non-finite value (the caller's check of a velocity).
  double row_violation(const double* qdot) const {
    const Eigen::Map<const Eigen::VectorXd> v(qdot, n_);
    double worst = 0.0;
    for (Eigen::Index i = 0; i < n_in_; ++i) {
      const double r = C_.row(i).head(n_).dot(v) - u_[i];
      if (!std::isfinite(r)) return std::numeric_limits<double>::infinity();
      worst = std::max(worst, r);
    }
    return worst;
  }

  /// evaluate(q), then (if finite) filter_solve(q̇_des); -1 if not finite (nothing solved).
  int filter(const double* q, const double* qdot_des) {
    if (!evaluate(q)) return -1;
    return filter_solve(qdot_des);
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

  /// The acceleration and jerk bounds into the box (see the header comment).
  void limit_box(const double* q) {
    for (Eigen::Index j = 0; j < n_; ++j) {
      const size_t js = size_t(j);
      double lo = std::max(l_box_[j], -braking_speed(q[j] - s_.lower[js], a2_[js], a2tau_[js]));
      double hi = std::min(u_box_[j], braking_speed(s_.upper[js] - q[j], a2_[js], a2tau_[js]));
      outer_lo_[js] = lo;
      outer_hi_[js] = hi;
      const double qp = qdot_prev_[j];
      const double alo = std::max(lo, qp - step_acc_[js]);
      const double ahi = std::min(hi, qp + step_acc_[js]);
      const double base = qp + s_.dt * acc_prev_[j];
      const double jlo = std::max(alo, base - step_jerk_[js]);
      const double jhi = std::min(ahi, base + step_jerk_[js]);
      if (jlo <= jhi) {
        lo = jlo;
        hi = jhi;
      } else if (alo <= ahi) {
        lo = alo;
        hi = ahi;
        relaxed_ = std::max(relaxed_, 1);
      } else {
        lo = hi = std::min(std::max(qp, lo), hi);
        relaxed_ = 2;
      }
      l_box_[j] = lo;
      u_box_[j] = hi;
    }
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
    // a joint pinned by its box (both sides equal, as the limits' relaxation can make them)
    // gives two opposite constraints the active set would cycle on: proxsuite takes those
    for (Eigen::Index j = 0; j < n; ++j)
      if (!(u_box_[j] - l_box_[j] > 1e-12 * std::max(1.0, std::abs(u_box_[j])))) return false;
    const auto J = A_.leftCols(n);
    const auto R = H_.bottomRightCorner(m, m);
    RJ_.noalias() = R * J;
    G_.noalias() = J.transpose() * RJ_;
    G_ += H_.topLeftCorner(n, n);
    c_ = g_.head(n) + J.transpose() * g_.tail(m);
    c_.noalias() -= RJ_.transpose() * b_;
    // violations below 1e-9 [rad/s, or the rows' m/s] are rounding, not constraints to add:
    // at a degenerate vertex (the limits' capped rows) a tighter test turns them infeasible
    const auto st = as_.solve(G_, c_, C_.leftCols(n), u_, l_box_.head(n), u_box_.head(n),
                              std::max(s_.eps_abs, 1e-9), int(4 * (n + n_in_) + 20));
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
    own_duals_ = true;  // (proxsuite keeps its own state: a later solve of it warm starts)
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
    if (limits_) {  // the box moves every step: a stale warm start can pass the residuals
      st.check_duality_gap = true;
      st.eps_duality_gap_abs = kDualityGap;
      st.eps_duality_gap_rel = 0.0;
    }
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
  bool ready_ = false, finite_ = true, limits_ = false;
  int relaxed_ = 0;
  Eigen::VectorXd qdot_prev_, acc_prev_;
  std::vector<double> step_acc_, step_jerk_, a2_, a2tau_, outer_lo_, outer_hi_;
  int status_ = 5;  // PROXQP_NOT_RUN
  int64_t iterations_ = 0;
  double primal_residual_ = 0.0;
  std::string error_;
  Timings t_;
};

}  // namespace multiarm_sca
