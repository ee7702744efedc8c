// Γ of one arm pair and its gradient, the numerics of src/multiarm_sca/runtime/gamma.py in
// C++ (header-only, Eigen). No allocation after construction.
//
//   x(ψ)  = (ψ − μ) / s,    h(x) = Σᵢ cᵢ exp(−γ ‖x − xᵢ‖²) + bias,    Γ = 1 + h − offset
//   ψ     = [φ_c ; ‖p_i − p_j‖ for (i, j) in distance_pairs]     (φ_c: the model's key points)
//           or [exp(−‖p_i − p_j‖/λ) for (i, j) in distance_pairs] with proximity_length λ > 0
//
// With A = 2γ X / s, aᵢ = log|cᵢ| − γ‖xᵢ‖² and d = ψ − μ, the weighted kernel values are
// wᵢ = |cᵢ| kᵢ = exp(A d + a − γ‖x‖²); h = f·(σ·w) + bias with f = exp(−γ‖x‖²) and σ = sign c,
// and ∂h/∂ψ = f·(Aᵀ(σ·w) − 2γ (σ·w) d / s²). The (n_sv × (n_feat + 1)) block [A | a] is stored
// in panels of rows small enough to stay in the L1 cache, so that one pass over the block
// computes the exponents, the exponentials and the gradient of each panel.
//
// Precision::Float32 evaluates the block in float32 (the exponential too) and sums the kernel
// values in float64, as the Python float32 path; where that could overflow or cancel (γ‖x‖² of
// the query above min(100, 80 − max log|cᵢ|), or a support vector with γ‖xᵢ‖² > 100) the call
// runs in float64.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "multiarm_sca/kernel.hpp"
#include "multiarm_sca/model_file.hpp"

namespace multiarm_sca {

enum class Precision { Float64, Float32 };

/// Γ evaluator of one model (not thread-safe: it owns its buffers).
class GammaEvaluator {
 public:
  /// Support vectors per panel (float64 and float32: about 19 kB each at 73 columns).
  static constexpr Eigen::Index kPanel64 = detail::kLanes64, kPanel32 = detail::kLanes32;
  /// Above this γ‖x‖² the factor exp(−γ‖x‖²) is applied before the exponential.
  static constexpr double kShiftMax = 300.0;
  /// float32 is used while γ‖x‖² of the query and of every support vector stay below this.
  static constexpr double kF32Gx2Max = 100.0;
  /// Largest float32 exponent allowed.
  static constexpr double kF32ExpMax = 80.0;
  /// Distances below this [m] are treated as this in the gradient.
  static constexpr double kMinDistance = 1e-9;

  explicit GammaEvaluator(const ModelFile& m)
      : n_feat_(Eigen::Index(m.n_features)),
        n_in_(Eigen::Index(m.feature_columns.size())),
        n_pairs_(Eigen::Index(m.n_pairs())),
        head_(m.proximity_length > 0 ? 0 : n_in_),
        length_(m.proximity_length),
        gamma_(m.rbf_gamma),
        columns_(m.feature_columns),
        pairs_(m.distance_pairs) {
    const Eigen::Index nf = n_feat_;
    std::vector<Eigen::Index> keep;
    for (size_t i = 0; i < m.n_support; ++i)
      if (m.coef[i] != 0.0) keep.push_back(Eigen::Index(i));
    n_sv_ = Eigen::Index(keep.size());
    mean_ = Eigen::Map<const Eigen::VectorXd>(m.feature_mean.data(), nf);
    inv_s2_.resize(nf);
    Eigen::VectorXd inv_s(nf);
    for (Eigen::Index k = 0; k < nf; ++k) {
      inv_s[k] = 1.0 / m.feature_scale[size_t(k)];
      inv_s2_[k] = inv_s[k] * inv_s[k];
    }
    Eigen::MatrixXd T(n_sv_, nf + 1);  // [A | a]
    sign_.resize(n_sv_);
    double log_c_max = 0.0, sv_gx2_max = 0.0;
    for (Eigen::Index r = 0; r < n_sv_; ++r) {
      const double* x = &m.support_vectors[size_t(keep[size_t(r)]) * size_t(nf)];
      const double c = m.coef[size_t(keep[size_t(r)])];
      double xx = 0.0;
      for (Eigen::Index k = 0; k < nf; ++k) {
        T(r, k) = (2.0 * gamma_) * x[k] * inv_s[k];
        xx += x[k] * x[k];
      }
      const double sv_gx2 = gamma_ * xx, log_c = std::log(std::abs(c));
      T(r, nf) = log_c - sv_gx2;
      sign_[r] = c > 0 ? 1.0 : -1.0;
      log_c_max = r ? std::max(log_c_max, log_c) : log_c;
      sv_gx2_max = r ? std::max(sv_gx2_max, sv_gx2) : sv_gx2;
    }
    f32_gx2_max_ = std::min(kF32Gx2Max, kF32ExpMax - log_c_max);
    f32_ok_ = n_sv_ == 0 || sv_gx2_max <= kF32Gx2Max;
    pack(T, sign_, kPanel64, p64_, s64_);
    pack(Eigen::MatrixXf(T.cast<float>()), Eigen::VectorXf(sign_.cast<float>()), kPanel32, p32_,
         s32_);
    n_panels64_ = (n_sv_ + kPanel64 - 1) / kPanel64;
    n_panels32_ = (n_sv_ + kPanel32 - 1) / kPanel32;
    constant_ = 1.0 + m.bias - m.offset;
    d1_ = Eigen::VectorXd::Ones(nf + 1);
    x1_ = Eigen::VectorXf::Ones(nf + 1);
    v_.resize(nf);
    psi_.resize(nf);
    gpsi_.resize(nf);
    G64_.resize(size_t((nf + 1) * detail::kWidth64));
    G32_.resize(size_t((nf + 1) * detail::kWidth32));
    e64_.resize(size_t(kPanel64));
    e32_.resize(size_t(kPanel32));
    sacc_.resize(size_t(std::max(kPanel64, kPanel32)));
    gphi_.resize(n_in_);
    points_.resize(n_in_);
    diff_.resize(3 * n_pairs_);
    dist_.resize(n_pairs_);
    max_column_ = columns_.empty() ? -1 : *std::max_element(columns_.begin(), columns_.end());
  }

  Eigen::Index n_features() const { return n_feat_; }  ///< length of ψ
  Eigen::Index n_inputs() const { return n_in_; }      ///< length of φ_c (3 per key point)
  Eigen::Index n_support() const { return n_sv_; }     ///< support vectors with cᵢ ≠ 0
  Eigen::Index n_pairs() const { return n_pairs_; }    ///< distances (or proximities) in ψ
  /// λ [m] of a proximity input (ψ = exp(−d/λ) of the pairs alone), 0 otherwise
  double proximity_length() const { return length_; }
  const std::vector<int64_t>& columns() const { return columns_; }
  int64_t max_column() const { return max_column_; }
  bool float32_possible() const { return f32_ok_; }
  /// Whether the last evaluation ran in float32.
  bool last_used_float32() const { return last_f32_; }

  /// Γ and ∂Γ/∂ψ (n_features, if `grad_psi` is not null) at the model input ψ (n_features).
  double gamma_psi(const double* psi, double* grad_psi, Precision p = Precision::Float64) {
    Eigen::Map<const Eigen::VectorXd> x(psi, n_feat_);
    double f, S;
    kernel(x, grad_psi != nullptr, p, f, S);
    if (grad_psi) Eigen::Map<Eigen::VectorXd>(grad_psi, n_feat_) = f * gpsi_;
    return constant_ + f * S;
  }

  /// Γ and ∂Γ/∂φ_c (n_inputs, if `grad_points` is not null) at the key points φ_c (n_inputs).
  double gamma_points(const double* phi_c, double* grad_points, Precision p = Precision::Float64) {
    const double value = points_kernel(phi_c, grad_points != nullptr, p);
    if (grad_points) Eigen::Map<Eigen::VectorXd>(grad_points, n_in_) = last_f_ * gphi_;
    return value;
  }

  /// Γ and ∇Γ from the scene's features φ (n_scene > max column) and their Jacobian ∂φ/∂q
  /// (row-major n_scene × n_q, `jac` may be null with `grad_q`): ∇Γ (n_q) [1/rad or 1/m].
  double gamma_scene(const double* phi, const double* jac, Eigen::Index n_q, double* grad_q,
                     Precision p = Precision::Float64) {
    // φ_c gathered straight into ψ's head for a points input (no copy in points_kernel); a
    // proximity input overwrites ψ from its start, so φ_c goes to points_
    double* phi_c = head_ ? psi_.data() : points_.data();
    for (Eigen::Index k = 0; k < n_in_; ++k) phi_c[k] = phi[columns_[size_t(k)]];
    const bool want = grad_q != nullptr && jac != nullptr;
    const double value = points_kernel(phi_c, want, p);
    if (want) {
      Eigen::Map<Eigen::VectorXd> out(grad_q, n_q);
      out.setZero();
      for (Eigen::Index k = 0; k < n_in_; ++k)
        out += gphi_[k] * Eigen::Map<const Eigen::RowVectorXd>(jac + columns_[size_t(k)] * n_q, n_q)
                              .transpose();
      out *= last_f_;
    }
    return value;
  }

 private:
  /// Cut [A | a] into feature-major panels (see kernel.hpp); padding lanes get sign 0.
  template <class M, class V>
  static void pack(const M& T, const V& sign, Eigen::Index panel,
                   detail::AlignedVector<typename M::Scalar>& out,
                   detail::AlignedVector<typename M::Scalar>& sgn) {
    using S = typename M::Scalar;
    const Eigen::Index n = T.rows(), c = T.cols(), n_p = (n + panel - 1) / panel;
    out.assign(size_t(n_p * panel * c), S(0));
    sgn.assign(size_t(n_p * panel), S(0));
    for (Eigen::Index i = 0; i < n; ++i) {
      const Eigen::Index p = i / panel, l = i % panel;
      for (Eigen::Index k = 0; k < c; ++k) out[size_t((p * c + k) * panel + l)] = T(i, k);
      sgn[size_t(i)] = sign[i];
    }
  }

  /// ψ from φ_c into psi_ (in place when psi_ already holds φ_c), then the kernel; leaves
  /// ∂h/∂φ_c / f in gphi_ when `grad`.
  double points_kernel(const double* phi_c, bool grad, Precision p) {
    if (head_ && phi_c != psi_.data()) std::copy(phi_c, phi_c + n_in_, psi_.data());
    for (Eigen::Index l = 0; l < n_pairs_; ++l) {
      const int64_t i = pairs_[size_t(2 * l)], j = pairs_[size_t(2 * l + 1)];
      double d2 = 0.0;
      for (int c = 0; c < 3; ++c) {
        const double e = phi_c[3 * i + c] - phi_c[3 * j + c];
        diff_[3 * l + c] = e;
        d2 += e * e;
      }
      dist_[l] = std::sqrt(d2);
      psi_[head_ + l] = head_ ? dist_[l] : std::exp(dist_[l] / -length_);
    }
    double f, S;
    kernel(psi_, grad, p, f, S);
    last_f_ = f;
    if (grad) {
      if (head_)
        gphi_ = gpsi_.head(n_in_);
      else
        gphi_.setZero();
      for (Eigen::Index l = 0; l < n_pairs_; ++l) {
        const int64_t i = pairs_[size_t(2 * l)], j = pairs_[size_t(2 * l + 1)];
        // ∂ψ/∂d: 1 for a distance, −exp(−d/λ)/λ for a proximity
        const double dpsi = head_ ? 1.0 : psi_[l] / -length_;
        const double u = gpsi_[head_ + l] * dpsi / std::max(dist_[l], kMinDistance);
        for (int c = 0; c < 3; ++c) {
          gphi_[3 * i + c] += u * diff_[3 * l + c];
          gphi_[3 * j + c] -= u * diff_[3 * l + c];
        }
      }
    }
    return constant_ + f * S;
  }

  /// f = exp(−γ‖x‖²) (or 1 after a shift) and S = σ·w at ψ; with `grad`, gpsi_ = ∂h/∂ψ / f.
  template <class V>
  void kernel(const V& psi, bool grad, Precision p, double& f, double& S) {
    const Eigen::Index nf = n_feat_;
    d1_.head(nf) = psi - mean_;
    v_ = d1_.head(nf).cwiseProduct(inv_s2_);
    const double gx2 = gamma_ * d1_.head(nf).dot(v_);
    last_f32_ = p == Precision::Float32 && f32_ok_ && gx2 <= f32_gx2_max_;
    const long n1 = long(nf + 1);
    if (last_f32_) {
      x1_.head(nf) = d1_.head(nf).cast<float>();
      S = detail::kernel_f32(p32_.data(), s32_.data(), x1_.data(), n1, long(n_panels32_), grad,
                             G32_.data(), e32_.data(), sacc_.data());
      f = std::exp(-gx2);
      if (grad)
        for (Eigen::Index k = 0; k < nf; ++k) {
          float acc = 0.0f;  // summed in float32, as the float32 mat-vec of the Python path
          for (int l = 0; l < detail::kWidth32; ++l) acc += G32_[size_t(k * detail::kWidth32 + l)];
          gpsi_[k] = v_[k] * (-2.0 * gamma_ * S) + double(acc);
        }
      return;
    }
    const bool shift = !(gx2 < kShiftMax);
    S = detail::kernel_f64(p64_.data(), s64_.data(), d1_.data(), n1, long(n_panels64_),
                           shift ? gx2 : 0.0, grad, G64_.data(), e64_.data(), sacc_.data());
    f = shift ? 1.0 : std::exp(-gx2);
    if (grad)
      for (Eigen::Index k = 0; k < nf; ++k) {
        double acc = 0.0;
        for (int l = 0; l < detail::kWidth64; ++l) acc += G64_[size_t(k * detail::kWidth64 + l)];
        gpsi_[k] = acc - (2.0 * gamma_ * S) * v_[k];
      }
  }

  Eigen::Index n_feat_, n_in_, n_pairs_, head_, n_sv_ = 0;  // head_: where ψ's pairs start
  double length_, gamma_, constant_ = 0, f32_gx2_max_ = 0, last_f_ = 1;
  bool f32_ok_ = false, last_f32_ = false;
  std::vector<int64_t> columns_, pairs_;
  int64_t max_column_ = -1;
  Eigen::Index n_panels64_ = 0, n_panels32_ = 0;
  detail::AlignedVector<double> p64_, s64_, G64_, e64_, sacc_;  // panels, signs, lane sums, scratch
  detail::AlignedVector<float> p32_, s32_, G32_, e32_;
  Eigen::VectorXd mean_, inv_s2_, sign_, d1_, v_, psi_, gpsi_, gphi_, points_, diff_, dist_;
  Eigen::VectorXf x1_;
};

/// Read a model file, check its scene fingerprint (if `fingerprint` is not empty) and build
/// its evaluator.
inline GammaEvaluator load_evaluator(const std::string& path, const std::string& fingerprint = "") {
  const ModelFile m = read_model_file(path);
  if (!fingerprint.empty()) m.check_fingerprint(fingerprint, path);
  return GammaEvaluator(m);
}

}  // namespace multiarm_sca
