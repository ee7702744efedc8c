// The exact near field in C++: bounding-sphere broad phase, exact convex-convex distances (coal's
// GJK/EPA, signed) with witness points, and the gradient rows ∂d/∂q = nᵀ(J_pB − J_pA), for the
// hull pairs of multiarm_sca.runtime.nearfield.NearField. Same inputs, same algorithm and the
// same coal calls as that Python path, so both give the same rows.
//
// Broad phase: the bounding-sphere bound of every pair, then a cached bound (each hull's travel
// since the pair's last exact distance, see multiarm_sca.runtime.nearfield) that skips pairs
// still beyond the activation distance.
//
// Inputs per evaluation: the world placements of the hulls (Pinocchio's GeometryData::oMg after
// updateGeometryPlacements: 12 doubles a hull, the rotation column-major then the translation)
// and the world joint Jacobians (Data::J, 6 × nv). Units: metres and radians.
#pragma once

#include <coal/collision_data.h>
#include <coal/distance.h>
#include <coal/shape/geometric_shapes.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <numeric>
#include <stdexcept>
#include <vector>

namespace multiarm_sca {

/// Slack [m] of the cached bound below: covers the GJK tolerance of the reference distance.
constexpr double kBoundSlack = 1e-5;
/// Rows are full (not faded) at least up to this distance above their margin [m].
constexpr double kFullAboveMargin = 0.005;

/// The weight w ∈ [0, 1] of a near-field row at distance d [m] with margin m [m]
/// (multiarm_sca.runtime.nearfield.fade_weight): 1 up to activation − f, 0 from the activation
/// distance on, s²(3 − 2s) between (s = (activation − d)/f, C¹), f = min(fade, activation − m −
/// 5 mm) clipped at 0 (f = 0: 1 below the activation distance, else 0).
inline double fade_weight(double d, double m, double activation, double fade) {
  const double f = std::min(fade, std::max(activation - m - kFullAboveMargin, 0.0));
  double s = f > 0.0 ? (activation - d) / f : (d < activation ? 1.0 : 0.0);
  s = std::min(std::max(s, 0.0), 1.0);
  return s * s * (3.0 - 2.0 * s);
}

/// World vertices R·v + t of a hull (R: 9 doubles column-major, t: 3) into `world`.
inline void world_vertices(const std::vector<coal::Vec3s>& local, const double* R, const double* t,
                           std::vector<Eigen::Vector3d>& world) {
  world.resize(local.size());
  for (size_t i = 0; i < local.size(); ++i) {
    const coal::Vec3s& v = local[i];
    for (int r = 0; r < 3; ++r)
      world[i][r] = R[r] * v[0] + R[3 + r] * v[1] + R[6 + r] * v[2] + t[r];
  }
}

/// The soft support of world vertices V along the unit u (multiarm_sca.runtime.nearfield.
/// soft_support): side 0 the soft maximum, 1 the soft minimum, with the weights' mean point p and
/// covariance cov. Returns S [m].
inline double soft_support(const std::vector<Eigen::Vector3d>& V, const Eigen::Vector3d& u,
                           int side, double delta, std::vector<double>& w, Eigen::Vector3d& p,
                           Eigen::Matrix3d& cov) {
  const size_t k = V.size();
  w.resize(k);
  double m = side == 0 ? -std::numeric_limits<double>::infinity()
                       : std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < k; ++i) {
    w[i] = V[i].dot(u);
    m = side == 0 ? std::max(m, w[i]) : std::min(m, w[i]);
  }
  double total = 0.0;
  p.setZero();
  for (size_t i = 0; i < k; ++i) {
    w[i] = std::exp(side == 0 ? (w[i] - m) / delta : (m - w[i]) / delta);
    total += w[i];
    p += w[i] * V[i];
  }
  p /= total;
  cov.setZero();
  for (size_t i = 0; i < k; ++i) {
    const Eigen::Vector3d x = V[i] - p;
    cov.noalias() += (w[i] / total) * (x * x.transpose());
  }
  return side == 0 ? m + delta * std::log(total) : m - delta * std::log(total);
}

/// Newton steps of the soft support gap's direction (multiarm_sca.runtime.nearfield).
constexpr int kSoftGapSteps = 4;
/// A step may lower the soft gap by this much [m] (round-off).
constexpr double kSoftGapSlack = 1e-12;

/// The soft support gap S_B(u) − S_A(u) maximised over the unit u from n by kSoftGapSteps
/// Newton steps on the sphere, each kept only if it raises the gap
/// (multiarm_sca.runtime.nearfield.soft_gap): u is updated in place,
/// pa and pb are the soft witnesses at the final u. Returns the gap [m].
inline double soft_gap(const std::vector<Eigen::Vector3d>& VA,
                       const std::vector<Eigen::Vector3d>& VB, Eigen::Vector3d& u, double delta,
                       std::vector<double>& w, Eigen::Vector3d& pa, Eigen::Vector3d& pb) {
  Eigen::Matrix3d ca, cb, da, db;
  Eigen::Vector3d qa, qb;
  double SA = soft_support(VA, u, 0, delta, w, pa, ca);
  double SB = soft_support(VB, u, 1, delta, w, pb, cb);
  for (int it = 0; it < kSoftGapSteps; ++it) {
    const Eigen::Vector3d g = pb - pa;
    Eigen::Vector3d e1 = u.cross(Eigen::Vector3d(1, 0, 0));
    if (e1.dot(e1) < 0.01) e1 = u.cross(Eigen::Vector3d(0, 1, 0));
    e1 /= e1.norm();
    const Eigen::Vector3d e2 = u.cross(e1);
    const Eigen::Matrix3d H = -(ca + cb) / delta;
    const double ug = u.dot(g);
    const double h11 = e1.dot(H * e1) - ug;
    const double h22 = e2.dot(H * e2) - ug;
    const double h12 = e1.dot(H * e2);
    const double det = h11 * h22 - h12 * h12;
    if (!(h11 < 0.0 && det > 0.0)) break;
    const double g1 = e1.dot(g), g2 = e2.dot(g);
    const double s1 = -(h22 * g1 - h12 * g2) / det;
    const double s2 = -(h11 * g2 - h12 * g1) / det;
    Eigen::Vector3d v = u + s1 * e1 + s2 * e2;
    v /= v.norm();
    const double tA = soft_support(VA, v, 0, delta, w, qa, da);
    const double tB = soft_support(VB, v, 1, delta, w, qb, db);
    if (!(tB - tA > SB - SA - kSoftGapSlack)) break;  // ascent (to round-off) only
    u = v;
    SA = tA;
    SB = tB;
    pa = qa;
    pb = qb;
    ca = da;
    cb = db;
  }
  return SB - SA;
}

/// Relax the rows C q̇ ≤ u by their weights w (multiarm_sca.runtime.nearfield.fade_rows):
/// u_r += (1 − w_r)·max(R_r − u_r, 0), R_r = Σ_j max(C_rj hi_j, C_rj lo_j) the largest value of
/// row r in the velocity box. C(r, j) at C[r * c0 + j * c1], u_r at u[r * u0].
inline void fade_rows(int count, int n, const double* w, const double* lo, const double* hi,
                      const double* C, int64_t c0, int64_t c1, double* u, int64_t u0) {
  for (int r = 0; r < count; ++r) {
    const double* row = C + int64_t(r) * c0;
    double best = 0.0;
    for (int j = 0; j < n; ++j) {
      const double c = row[j * c1];
      best += std::max(c * hi[j], c * lo[j]);
    }
    u[r * u0] += (1.0 - w[r]) * std::max(best - u[r * u0], 0.0);
  }
}

/// A strided read-only view of doubles: element (i, j) at data[i * s0 + j * s1].
struct StridedView {
  const double* data;
  int64_t s0, s1;
  double operator()(int64_t i, int64_t j) const { return data[i * s0 + j * s1]; }
};

/// Rows of the near field at one configuration, written into caller-owned buffers.
struct NearFieldOutput {
  double* distance;   // (max_rows,) signed distances [m]
  double* grad;       // (max_rows, n_active) ∂d/∂q [m/rad], scene order, row-major
  int64_t* pair;      // (max_rows,) pair index
  int64_t* arm_pair;  // (max_rows,) arm-pair index
  double* value = nullptr;  // (max_rows,) the distance each row keeps [m] (d, or its smooth
                            // lower bound with witness smoothing); null: kept inside
};

/// Result counts of one evaluation.
struct NearFieldCounts {
  int count = 0;     // rows written
  int overflow = 0;  // pairs below the activation distance beyond max_rows (dropped, farthest)
  int exact = 0;     // exact pair distances computed
};

class NearFieldEvaluator {
 public:
  /// hulls: vertices of each convex hull in its geometry frame (its convex hull is rebuilt with
  /// qhull, as coal.Convex.convexHull(points, False, "Qt") does in Python); centres (n_hulls, 3)
  /// and radii (n_hulls) of the bounding spheres in the geometry frames; pairs (n_pairs, 2)
  /// hull indices and the arm pair of each; support (n_hulls, nv) 1 where a joint velocity
  /// moves the hull's body, else 0; perm (n_active): scene column k is Pinocchio column
  /// perm[k].
  NearFieldEvaluator(const std::vector<std::vector<coal::Vec3s>>& hulls,
                     const std::vector<Eigen::Vector3d>& centres, const std::vector<double>& radii,
                     const std::vector<std::pair<int, int>>& pairs,
                     const std::vector<int64_t>& pair_arm, const Eigen::MatrixXd& support,
                     const std::vector<int64_t>& perm, double activation, int max_rows)
      : activation_(activation),
        max_rows_(max_rows),
        nv_(int(support.cols())),
        perm_(perm),
        centres_(centres),
        pair_arm_(pair_arm),
        pairs_(pairs),
        support_(support) {
    const size_t n = hulls.size();
    if (centres.size() != n || radii.size() != n || size_t(support.rows()) != n)
      throw std::invalid_argument("one centre, radius and support row per hull are needed");
    if (pair_arm.size() != pairs.size())
      throw std::invalid_argument("one arm pair per hull pair is needed");
    if (max_rows < 1) throw std::invalid_argument("max_rows must be >= 1");
    if (!(activation > 0) || !std::isfinite(activation))
      throw std::invalid_argument("activation must be a distance > 0");
    for (int64_t k : perm)
      if (k < 0 || k >= nv_) throw std::invalid_argument("perm index outside 0..nv-1");
    for (const auto& v : hulls) {
      if (v.size() < 4) throw std::invalid_argument("a hull needs at least 4 vertices");
      auto pts = std::make_shared<std::vector<coal::Vec3s>>(v);
      hulls_.emplace_back(coal::ConvexBase::convexHull(pts, unsigned(pts->size()), false, "Qt"));
    }
    for (const auto& [a, b] : pairs) {
      if (a < 0 || b < 0 || size_t(a) >= n || size_t(b) >= n)
        throw std::invalid_argument("pair index outside the hulls");
      functors_.push_back(
          std::make_unique<coal::ComputeDistance>(hulls_[size_t(a)].get(), hulls_[size_t(b)].get()));
      const double r = radii[size_t(a)] + radii[size_t(b)] + activation;
      reach2_.push_back(r * r);
    }
    radii_ = radii;
    travel_.assign(n, 0.0);
    prev_R_.assign(9 * n, 0.0);
    prev_c_.resize(n);
    ref_d_.assign(pairs.size(), 0.0);
    ref_ok_.assign(pairs.size(), 0);
    requests_.resize(pairs.size());
    for (auto& req : requests_) {
      req.enable_signed_distance = true;
      req.gjk_initial_guess = coal::GJKInitialGuess::CachedGuess;  // reset before every call
    }
    world_centres_.resize(n);
    tf_.resize(n);
    tf_ready_.assign(n, 0);
    candidates_.reserve(pairs.size());
    dist_.resize(pairs.size());
    pa_.resize(pairs.size());
    pb_.resize(pairs.size());
    normal_.resize(pairs.size());
    keep_.reserve(pairs.size());
    value_.assign(size_t(max_rows), 0.0);
    gpin_.resize(nv_);
  }

  /// GJK settings of every exact distance (coal's DistanceRequest fields). Every GJK starts
  /// from the guess (1, 0, 0) and support vertex 0, whatever ran before (cached_guess true: each
  /// pair's GJK starts from its own previous result instead, as Pinocchio's GeometryData does;
  /// the distances then depend on the evaluation history).
  void set_gjk(double tolerance, size_t max_iterations, bool cached_guess) {
    warm_ = cached_guess;
    for (auto& req : requests_) {
      req.gjk_tolerance = tolerance;
      req.gjk_max_iterations = max_iterations;
      COAL_COMPILER_DIAGNOSTIC_PUSH
      COAL_COMPILER_DIAGNOSTIC_IGNORED_DEPRECECATED_DECLARATIONS
      req.enable_cached_gjk_guess = cached_guess;
      COAL_COMPILER_DIAGNOSTIC_POP
    }
  }

  /// Fade width [m] of the rows below the activation distance (fade_weight; 0: none) and the
  /// witness smoothing δ [m] (soft_gap on free rows; 0: coal's witness points).
  void set_smoothing(double fade, double witness) {
    if (!(fade >= 0.0) || !std::isfinite(fade) || !(witness >= 0.0) || !std::isfinite(witness))
      throw std::invalid_argument("fade and witness smoothing must be >= 0");
    fade_ = fade;
    witness_ = witness;
  }
  double activation() const { return activation_; }
  double fade() const { return fade_; }
  double witness_smoothing() const { return witness_; }

  /// The fade of rows 0..count−1 written by clearance_rows into C and u, by the exact
  /// distances of the last evaluation (the activation's criterion) and the margins per row;
  /// nothing when the fade width is 0.
  void apply_fade(int count, const double* distance, const double* margin, const double* lo,
            const double* hi, const double* C, int64_t c0, int64_t c1, double* u,
            int64_t u0) {
    if (!(fade_ > 0.0) || count <= 0) return;
    weight_.resize(size_t(count));
    for (int r = 0; r < count; ++r)
      weight_[size_t(r)] = fade_weight(distance[r], margin[r], activation_, fade_);
    fade_rows(count, n_active(), weight_.data(), lo, hi, C, c0, c1, u, u0);
  }

  size_t n_pairs() const { return pairs_.size(); }
  size_t n_hulls() const { return hulls_.size(); }
  int max_rows() const { return max_rows_; }
  int n_active() const { return int(perm_.size()); }
  int nv() const { return nv_; }
  int64_t exact_calls() const { return exact_calls_; }
  /// The row distances of the last evaluation when the output had no value buffer.
  const double* values() const { return value_.data(); }

  /// Vertices (k, 3) of the hull rebuilt here (for checks against the Python hulls).
  const coal::ConvexBase& hull(size_t k) const { return *hulls_.at(k); }

  /// The near field at the hull placements P (n_hulls × 12) and joint Jacobians J (6 × nv).
  NearFieldCounts evaluate(const StridedView& P, const StridedView& J, const NearFieldOutput& out) {
    NearFieldCounts c;
    const size_t n = hulls_.size();
    for (size_t k = 0; k < n; ++k) {  // bounding-sphere centres in the world
      const Eigen::Vector3d& v = centres_[k];
      Eigen::Vector3d w;
      for (int i = 0; i < 3; ++i)
        w[i] = P(k, i) * v[0] + P(k, 3 + i) * v[1] + P(k, 6 + i) * v[2] + P(k, 9 + i);
      if (seen_) {  // the cached bound: the largest motion of any point of hull k
        double dc = 0.0, dr = 0.0;
        for (int i = 0; i < 3; ++i) {
          const double x = w[i] - prev_c_[k][i];
          dc += x * x;
        }
        for (int i = 0; i < 9; ++i) {
          const double x = P(int64_t(k), i) - prev_R_[9 * k + size_t(i)];
          dr += x * x;
        }
        travel_[k] += std::sqrt(dc) + std::sqrt(dr) * radii_[k];
      }
      for (int i = 0; i < 9; ++i) prev_R_[9 * k + size_t(i)] = P(int64_t(k), i);
      prev_c_[k] = w;
      world_centres_[k] = w;
      tf_ready_[k] = 0;
    }
    seen_ = true;
    candidates_.clear();
    for (size_t p = 0; p < pairs_.size(); ++p) {
      const Eigen::Vector3d d = world_centres_[size_t(pairs_[p].first)] -
                                world_centres_[size_t(pairs_[p].second)];
      if (d.squaredNorm() - reach2_[p] < 0.0) candidates_.push_back(p);
    }
    if (candidates_.empty()) return c;
    keep_.clear();
    for (size_t p : candidates_) {
      const auto [a, b] = pairs_[p];
      if (ref_ok_[p] &&
          ref_d_[p] - (travel_[size_t(a)] + travel_[size_t(b)]) >= activation_ + kBoundSlack)
        continue;  // still farther than the activation distance: no row, no exact distance
      coal::DistanceResult res;
      if (!warm_) {  // the same start every time: a function of the placements alone
        requests_[p].cached_gjk_guess = coal::Vec3s(1, 0, 0);
        requests_[p].cached_support_func_guess = coal::support_func_guess_t::Zero();
      }
      const double d =
          (*functors_[p])(transform(P, size_t(a)), transform(P, size_t(b)), requests_[p], res);
      ++c.exact;
      dist_[p] = d;
      ref_ok_[p] = 1;
      ref_d_[p] = d + (travel_[size_t(a)] + travel_[size_t(b)]);
      if (d < activation_) {
        keep_.push_back(p);
        pa_[p] = res.nearest_points[0];
        pb_[p] = res.nearest_points[1];
        normal_[p] = res.normal;
      }
    }
    exact_calls_ += c.exact;
    if (int(keep_.size()) > max_rows_) {  // the closest max_rows, back in pair order
      c.overflow = int(keep_.size()) - max_rows_;
      std::stable_sort(keep_.begin(), keep_.end(),
                       [this](size_t x, size_t y) { return dist_[x] < dist_[y]; });
      keep_.resize(size_t(max_rows_));
      std::sort(keep_.begin(), keep_.end());
    }
    const int n_act = n_active();
    for (size_t r = 0; r < keep_.size(); ++r) {
      const size_t p = keep_[r];
      const double d = dist_[p];
      const coal::Vec3s& A = pa_[p];
      const coal::Vec3s& B = pb_[p];
      Eigen::Vector3d nrm;  // unit normal from A to B: p_B − p_A = d·n; coal's where d ≈ 0
      if (std::abs(d) > 1e-9) {
        for (int i = 0; i < 3; ++i) nrm[i] = (B[i] - A[i]) / d;
      } else {
        nrm = normal_[p];
      }
      const int ha = pairs_[p].first, hb = pairs_[p].second;
      coal::Vec3s As = A, Bs = B;
      double value = d;
      if (witness_ > 0.0 && d > 0.0) {  // free rows: the soft support gap, best direction
        double Ra[12], Rb[12];
        for (int i = 0; i < 12; ++i) {
          Ra[i] = P(ha, i);
          Rb[i] = P(hb, i);
        }
        world_vertices(*hulls_[size_t(ha)]->points, Ra, Ra + 9, world_);
        world_vertices(*hulls_[size_t(hb)]->points, Rb, Rb + 9, world_b_);
        Eigen::Vector3d u = nrm, pa, pb;
        value = std::min(soft_gap(world_, world_b_, u, witness_, dots_, pa, pb), d);
        nrm = u;
        As = pa;
        Bs = pb;
      }
      double wa[6], wb[6];  // (n, p × n) of both witness points
      wrench(As, nrm, wa);
      wrench(Bs, nrm, wb);
      for (int col = 0; col < nv_; ++col) {
        double ga = 0.0, gb = 0.0;
        for (int i = 0; i < 6; ++i) {
          const double j = J(i, col);
          ga += wa[i] * j;
          gb += wb[i] * j;
        }
        gpin_[size_t(col)] = gb * support_(hb, col) - ga * support_(ha, col);
      }
      double* g = out.grad + int64_t(r) * n_act;
      for (int k = 0; k < n_act; ++k) g[k] = gpin_[size_t(perm_[size_t(k)])];
      out.distance[r] = d;
      (out.value ? out.value : value_.data())[r] = value;
      out.pair[r] = int64_t(p);
      out.arm_pair[r] = pair_arm_[p];
    }
    c.count = int(keep_.size());
    return c;
  }

 private:
  const coal::Transform3s& transform(const StridedView& P, size_t k) {
    if (!tf_ready_[k]) {
      coal::Matrix3s R;
      for (int col = 0; col < 3; ++col)
        for (int i = 0; i < 3; ++i) R(i, col) = P(int64_t(k), 3 * col + i);
      tf_[k] = coal::Transform3s(R, coal::Vec3s(P(int64_t(k), 9), P(int64_t(k), 10), P(int64_t(k), 11)));
      tf_ready_[k] = 1;
    }
    return tf_[k];
  }

  static void wrench(const coal::Vec3s& p, const Eigen::Vector3d& n, double* w) {
    w[0] = n[0];
    w[1] = n[1];
    w[2] = n[2];
    w[3] = p[1] * n[2] - p[2] * n[1];
    w[4] = p[2] * n[0] - p[0] * n[2];
    w[5] = p[0] * n[1] - p[1] * n[0];
  }

  double activation_;
  double fade_ = 0.0, witness_ = 0.0;
  bool warm_ = false;
  std::vector<double> weight_, dots_, value_;
  std::vector<Eigen::Vector3d> world_, world_b_;
  int max_rows_;
  int nv_;
  std::vector<int64_t> perm_;
  std::vector<Eigen::Vector3d> centres_;
  std::vector<int64_t> pair_arm_;
  std::vector<std::pair<int, int>> pairs_;
  Eigen::MatrixXd support_;
  std::vector<coal::DistanceRequest> requests_;
  std::vector<std::shared_ptr<coal::ConvexBase>> hulls_;
  std::vector<std::unique_ptr<coal::ComputeDistance>> functors_;
  std::vector<double> reach2_;
  std::vector<double> radii_;
  // the cached bound: per hull the travel τ (sum over evaluations of the largest motion of
  // any of its points) and its last pose; per pair d₀ + τ_A₀ + τ_B₀ of its last exact distance
  std::vector<double> travel_, prev_R_, ref_d_;
  std::vector<Eigen::Vector3d> prev_c_;
  std::vector<char> ref_ok_;
  bool seen_ = false;
  std::vector<Eigen::Vector3d> world_centres_;
  std::vector<coal::Transform3s> tf_;
  std::vector<char> tf_ready_;
  std::vector<size_t> candidates_, keep_;
  std::vector<double> dist_;
  std::vector<coal::Vec3s> pa_, pb_;
  std::vector<Eigen::Vector3d> normal_;
  std::vector<double> gpin_;
  int64_t exact_calls_ = 0;
};

/// runtime/barrier.py SAFETY_FLOOR: with the acceleration limits, a clearance row never allows
/// an approach faster than full deceleration can stop at this fraction of its margin.
constexpr double kSafetyFloor = 0.5;

/// The clearance rows of multiarm_sca.runtime.qp.fill_clearance_rows for finite distances:
/// row r is −∇d_rᵀ/‖∇d_r‖ q̇ ≤ b_r/‖∇d_r‖ with b_r = k·(d_r − m_r), raised below the margin to
/// −η·Σ_j max(∇d_rj·hi_j, ∇d_rj·lo_j) at the least (the box's best rate); a zero gradient gives a
/// zero row with bound max(b_r, 0). Rows count..capacity−1 become inactive (zero, bound 1).
/// C(r, j) is at C[r * c0 + j * c1], u_r at u[r * u0]. Returns whether every value written is
/// finite. With the joint acceleration limits `accel` (n, or null) the bound is braked
/// (runtime/barrier.py): max(min(k·(d − m), √(2β·a_d·(d − m)) above m), −c), a_d = Σⱼ |gⱼ| aⱼ,
/// c = min(η·max(ḋ_max of the velocity box outer_lo/outer_hi, 0), max(ḋ_max, −√(2·a_d·(d −
/// m_f)))), m_f = kSafetyFloor·m (β = brake).
inline bool clearance_rows(int count, int capacity, int n, const double* distance,
                           const double* grad, const double* margin, const double* lo,
                           const double* hi, double k, double push, double* C, int64_t c0,
                           int64_t c1, double* u, int64_t u0, const double* accel = nullptr,
                           double brake = 0.0, const double* outer_lo = nullptr,
                           const double* outer_hi = nullptr) {
  double check = 0.0;
  for (int r = 0; r < count; ++r) {
    const double* g = grad + int64_t(r) * n;
    double b = k * (distance[r] - margin[r]);
    double norm2 = 0.0;
    for (int j = 0; j < n; ++j) norm2 += g[j] * g[j];
    if (accel) {
      const double* olo = outer_lo ? outer_lo : lo;
      const double* ohi = outer_hi ? outer_hi : hi;
      double best = 0.0, outer = 0.0, a_d = 0.0;
      for (int j = 0; j < n; ++j) {
        best += (g[j] > 0.0 ? hi[j] : lo[j]) * g[j];
        outer += (g[j] > 0.0 ? ohi[j] : olo[j]) * g[j];
        a_d += std::abs(g[j]) * accel[j];
      }
      const double room = std::max(b, 0.0) / k;
      if (room > 0.0) b = std::min(b, std::sqrt(2.0 * brake * a_d * room));
      // never slower braking than full deceleration stopping at the floor (barrier.py)
      const double floor = kSafetyFloor * margin[r];
      best = std::max(best, -std::sqrt(2.0 * a_d * std::max(distance[r] - floor, 0.0)));
      b = std::max(b, -std::min(push * std::max(outer, 0.0), best));
    } else if (b < 0.0) {
      double best = 0.0;
      for (int j = 0; j < n; ++j) best += (g[j] > 0.0 ? hi[j] : lo[j]) * g[j];
      b = std::max(b, -push * best);
    }
    const double norm = std::sqrt(norm2);
    double* row = C + int64_t(r) * c0;
    if (norm > 0.0) {
      for (int j = 0; j < n; ++j) row[j * c1] = g[j] / -norm;
      u[r * u0] = b / norm;
    } else {
      for (int j = 0; j < n; ++j) row[j * c1] = 0.0;
      u[r * u0] = std::max(b, 0.0);
    }
    check += u[r * u0];
    for (int j = 0; j < n; ++j) check += row[j * c1];
  }
  for (int r = count; r < capacity; ++r) {
    double* row = C + int64_t(r) * c0;
    for (int j = 0; j < n; ++j) row[j * c1] = 0.0;
    u[r * u0] = 1.0;
  }
  return std::isfinite(check);
}

}  // namespace multiarm_sca
