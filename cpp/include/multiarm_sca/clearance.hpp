// The learned clearance d̂(q) of one arm pair and its exact gradient, support geometry
// (multiarm_sca.runtime.clearance, files with hull points): the same pruning, support-gap
// search, residuals, calibration map and gradient as the numpy path, from the body
// placements and Pinocchio's world joint Jacobians of one configuration.
//
// Units: metres; the gradient is in Pinocchio's velocity order (the caller maps it to the
// scene's joint order).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>

namespace multiarm_sca {

// The stored arrays of a support-geometry clearance model (row-major, float64; shapes as in
// multiarm_sca.runtime.clearance_file; M basis functions per pair, 13 inputs).
struct ClearanceData {
  std::size_t n_bodies = 0, n_pairs = 0, n_basis = 0, n_hull = 0, n_stages = 0, n_cone = 0;
  std::size_t nv = 0;                  // velocity dimension of the Pinocchio model
  std::vector<double> segments;        // (B, 2, 3)
  std::vector<double> radius;          // (B,)
  std::vector<double> points;          // (B, 4, 3)
  std::vector<double> hull;            // (B, V, 3)
  std::vector<double> mask;            // (B, nv): 1 where a velocity moves the body
  std::vector<int64_t> pairs;          // (P, 2)
  std::vector<double> centres;         // (P, M, 13)
  std::vector<double> weights;         // (P, M + 14)
  std::vector<double> input_mean;      // (P, 13)
  std::vector<double> input_scale;     // (P, 13)
  std::vector<double> residual_bounds; // (P, 2)
  std::vector<double> support_bounds;  // (P, 2)
  std::vector<double> cones;           // (S, U, 3)
  std::vector<double> knots;           // (K, 2)
  double rbf_gamma = 0.0, cap = 0.0, cap_raw = 0.0;
};

class ClearanceEvaluator {
 public:
  static constexpr int kInputs = 13;

  explicit ClearanceEvaluator(ClearanceData d) : d_(std::move(d)) {
    const auto B = d_.n_bodies, P = d_.n_pairs;
    if (B == 0 || P == 0 || d_.n_hull == 0 || d_.n_stages == 0 || d_.n_cone == 0)
      throw std::invalid_argument("clearance model: empty bodies, pairs, hulls or cones");
    if (d_.knots.size() < 4 || d_.knots.size() % 2)
      throw std::invalid_argument("clearance model: calibration knots must be (K >= 2, 2)");
    for (std::size_t k = 0; k < 2 * P; ++k)
      if (d_.pairs[k] < 0 || std::size_t(d_.pairs[k]) >= B)
        throw std::invalid_argument("clearance model: pair index outside the bodies");
    centre_.resize(3 * B);
    sphere_.resize(B);
    for (std::size_t b = 0; b < B; ++b) {
      const double* s = &d_.segments[6 * b];
      double half2 = 0.0;
      for (int c = 0; c < 3; ++c) {
        centre_[3 * b + c] = 0.5 * (s[c] + s[3 + c]);
        half2 += (s[3 + c] - s[c]) * (s[3 + c] - s[c]);
      }
      sphere_[b] = 0.5 * std::sqrt(half2) + d_.radius[b];
    }
    const std::size_t K = d_.knots.size() / 2;
    for (std::size_t k = 0; k + 1 < K; ++k)
      kslope_.push_back((d_.knots[2 * k + 3] - d_.knots[2 * k + 1]) /
                        (d_.knots[2 * k + 2] - d_.knots[2 * k]));
    wc_.resize(3 * B);
    dist_.resize(P);
    cand_.reserve(P);
    // hulls as x, y, z columns per body, without the padding (repeats of the first vertex
    // at the end; the first index of a maximum is never a repeat, as in numpy's argmax)
    const std::size_t V = d_.n_hull;
    hoff_.resize(B + 1, 0);
    for (std::size_t b = 0; b < B; ++b) {
      const double* h = &d_.hull[3 * V * b];
      std::size_t n = V;
      while (n > 1 && h[3 * (n - 1)] == h[0] && h[3 * (n - 1) + 1] == h[1] && h[3 * (n - 1) + 2] == h[2]) --n;
      hoff_[b + 1] = hoff_[b] + n;
      for (std::size_t v = 0; v < n; ++v) {
        hx_.push_back(h[3 * v]);
        hy_.push_back(h[3 * v + 1]);
        hz_.push_back(h[3 * v + 2]);
      }
    }
  }

  std::size_t n_pairs() const { return d_.n_pairs; }
  std::size_t nv() const { return d_.nv; }

  // d̂ [m] from the body placements R (B, 3, 3) and t (B, 3) of one configuration; with J
  // (Pinocchio's data.J, 6 × nv, element strides js0, js1) and grad (nv), also ∇d̂.
  // calibrated = false: the raw minimum, clipped at the cap.
  double evaluate(const double* R, const double* t, const double* J, std::ptrdiff_t js0,
                  std::ptrdiff_t js1, double* grad, bool calibrated = true) {
    const auto P = d_.n_pairs, B = d_.n_bodies;
    if (grad) std::fill(grad, grad + d_.nv, 0.0);
    const double cap_raw = calibrated ? d_.cap_raw : d_.cap;
    for (std::size_t b = 0; b < B; ++b) mat_vec_add(&R[9 * b], &centre_[3 * b], &t[3 * b], &wc_[3 * b]);
    // spheres
    double best_upper = cap_raw;
    for (std::size_t k = 0; k < P; ++k) {
      const auto i = pi(k), j = pj(k);
      dist_[k] = norm3(&wc_[3 * i], &wc_[3 * j]);
      const double rr = d_.radius[i] + d_.radius[j];
      best_upper = std::min(best_upper, dist_[k] - rr + hi_all(k));
    }
    cand_.clear();
    for (std::size_t k = 0; k < P; ++k) {
      const double reach = sphere_[pi(k)] + sphere_[pj(k)];
      if (dist_[k] - reach + lo_all(k) <= best_upper) cand_.push_back(k);
    }
    if (cand_.empty()) return d_.cap;
    // capsules
    capd_.resize(cand_.size());
    double upper = cap_raw;
    for (std::size_t n = 0; n < cand_.size(); ++n) {
      const auto k = cand_[n];
      capd_[n] = capsule_distance(R, t, pi(k), pj(k));
      upper = std::min(upper, capd_[n] + hi_all(cand_[n]));
    }
    keep_.clear();
    for (std::size_t n = 0; n < cand_.size(); ++n)
      if (capd_[n] + lo_all(cand_[n]) <= upper) keep_.push_back(cand_[n]);
    if (keep_.empty()) return d_.cap;
    // start directions (the centres'), the one-direction gate
    const std::size_t n_keep = keep_.size();
    u0_.resize(3 * n_keep);
    sa_.resize(n_keep);
    sb_.resize(n_keep);
    g0_.resize(n_keep);
    for (std::size_t a = 0; a < n_keep; ++a) {
      const auto i = pi(keep_[a]), j = pj(keep_[a]);
      const double dist = std::max(dist_[keep_[a]], 1e-12);
      for (int c = 0; c < 3; ++c) u0_[3 * a + c] = (wc_[3 * j + c] - wc_[3 * i + c]) / dist;
      if (dist_[keep_[a]] <= 1e-12) u0_[3 * a] = u0_[3 * a + 1] = 0.0, u0_[3 * a + 2] = 1.0;
      g0_[a] = gap_along(R, t, i, j, &u0_[3 * a], sa_[a], sb_[a]);
    }
    if (n_keep > 1) {
      double top = cap_raw;
      for (std::size_t a = 0; a < n_keep; ++a) {
        double pa[3], pb[3];
        vertex(R, t, pi(keep_[a]), sa_[a], pa);
        vertex(R, t, pj(keep_[a]), sb_[a], pb);
        top = std::min(top, norm3(pa, pb) + hi(keep_[a]));
      }
      std::size_t w = 0;
      for (std::size_t a = 0; a < n_keep; ++a)
        if (g0_[a] + lo(keep_[a]) <= top) {
          keep_[w] = keep_[a], g0_[w] = g0_[a];
          std::copy_n(&u0_[3 * a], 3, &u0_[3 * w]);
          ++w;
        }
      keep_.resize(w);
      if (keep_.empty()) return d_.cap;
    }
    // the support-gap search, in increasing order of the gate's lower bound, until no pair
    // left can be the minimum (the others would not be among the live pairs below)
    const std::size_t S = d_.n_stages;
    const std::size_t nk = keep_.size();
    geo_.assign(nk, std::numeric_limits<double>::infinity());
    dir_.resize(3 * nk);
    chosen_.resize(S * nk);
    searched_.assign(nk, 0);
    order_.resize(nk);
    for (std::size_t a = 0; a < nk; ++a) order_[a] = a;
    std::sort(order_.begin(), order_.end(), [&](std::size_t x, std::size_t y) {
      return g0_[x] + lo(keep_[x]) < g0_[y] + lo(keep_[y]);
    });
    double up = std::numeric_limits<double>::infinity();
    for (const auto n : order_) {
      if (g0_[n] + lo(keep_[n]) > up) break;
      search(R, t, n);
      searched_[n] = 1;
      up = std::min(up, geo_[n] + hi(keep_[n]));
    }
    // residuals of the pairs that can still be the minimum
    double best = std::numeric_limits<double>::infinity();
    std::size_t m = 0;
    std::array<double, kInputs> x{}, gx{}, gbest{};
    for (std::size_t n = 0; n < keep_.size(); ++n) {
      const auto k = keep_[n];
      if (!searched_[n] || geo_[n] + lo(k) > up) continue;
      inputs(R, t, k, geo_[n], x.data());
      const double r = residual(k, x.data(), gx.data());
      const double dk = geo_[n] + r;
      if (dk < best) best = dk, m = n, gbest = gx;
    }
    double value = best, slope = 1.0;
    if (calibrated) calibrate(best, value, slope);
    if (value >= d_.cap) {
      if (grad) std::fill(grad, grad + d_.nv, 0.0);
      return d_.cap;
    }
    if (grad) gradient(R, t, J, js0, js1, m, gbest.data(), slope, grad);
    return value;
  }

 private:
  ClearanceData d_;
  std::vector<double> centre_, sphere_, kslope_, wc_, dist_, capd_, g0_, geo_, dir_, u0_;
  std::vector<std::size_t> cand_, keep_, sa_, sb_, chosen_, order_, hoff_;
  std::vector<char> searched_;
  std::vector<double> hx_, hy_, hz_;

  // world position of hull vertex v of body b
  void vertex(const double* R, const double* t, std::size_t b, std::size_t v, double* out) const {
    const double h[3] = {hx_[hoff_[b] + v], hy_[hoff_[b] + v], hz_[hoff_[b] + v]};
    mat_vec_add(&R[9 * b], h, &t[3 * b], out);
  }

  // sign·Rᵀ D: the direction D (world) in the frame of a body of rotation R (row-major)
  static void local_direction(const double* R, const double* D, double sign, double* l) {
    l[0] = sign * (R[0] * D[0] + R[3] * D[1] + R[6] * D[2]);
    l[1] = sign * (R[1] * D[0] + R[4] * D[1] + R[7] * D[2]);
    l[2] = sign * (R[2] * D[0] + R[5] * D[1] + R[8] * D[2]);
  }

  // max (sign = +1) or −min (sign = −1) over the hull of body b of D·x, and its vertex:
  // D·(R h + t) = (Rᵀ D)·h + D·t
  double support(const double* R, const double* t, std::size_t b, const double* D, double sign,
                 std::size_t& arg) const {
    double l[3];
    local_direction(&R[9 * b], D, sign, l);
    const double l0 = l[0], l1 = l[1], l2 = l[2];
    const std::size_t o = hoff_[b], n = hoff_[b + 1] - o;
    const double *x = &hx_[o], *y = &hy_[o], *z = &hz_[o];
    double best = -std::numeric_limits<double>::infinity();
    std::size_t k = 0;
    for (std::size_t v = 0; v < n; ++v) {
      const double p = l0 * x[v] + l1 * y[v] + l2 * z[v];
      if (p > best) best = p, k = v;
    }
    arg = k;
    return best + sign * dot3(D, &t[3 * b]);
  }

  // support() without the vertex: four independent maxima (the maximum is exact, whatever the
  // order)
  double support_value(const double* R, const double* t, std::size_t b, const double* D,
                       double sign) const {
    double l[3];
    local_direction(&R[9 * b], D, sign, l);
    const double l0 = l[0], l1 = l[1], l2 = l[2];
    const std::size_t o = hoff_[b], n = hoff_[b + 1] - o;
    const double *x = &hx_[o], *y = &hy_[o], *z = &hz_[o];
    constexpr double inf = std::numeric_limits<double>::infinity();
    double m0 = -inf, m1 = -inf, m2 = -inf, m3 = -inf;
    std::size_t v = 0;
    for (; v + 4 <= n; v += 4) {
      const double p0 = l0 * x[v] + l1 * y[v] + l2 * z[v];
      const double p1 = l0 * x[v + 1] + l1 * y[v + 1] + l2 * z[v + 1];
      const double p2 = l0 * x[v + 2] + l1 * y[v + 2] + l2 * z[v + 2];
      const double p3 = l0 * x[v + 3] + l1 * y[v + 3] + l2 * z[v + 3];
      m0 = p0 > m0 ? p0 : m0;
      m1 = p1 > m1 ? p1 : m1;
      m2 = p2 > m2 ? p2 : m2;
      m3 = p3 > m3 ? p3 : m3;
    }
    for (; v < n; ++v) {
      const double p = l0 * x[v] + l1 * y[v] + l2 * z[v];
      m0 = p > m0 ? p : m0;
    }
    return std::max(std::max(m0, m1), std::max(m2, m3)) + sign * dot3(D, &t[3 * b]);
  }

  // the gap along D of pair (i, j) and its support vertices
  double gap_along(const double* R, const double* t, std::size_t i, std::size_t j, const double* D,
                   std::size_t& ia, std::size_t& ib) const {
    const double pa = support(R, t, i, D, 1.0, ia);
    const double mb = support(R, t, j, D, -1.0, ib);
    return -mb - pa;
  }

  std::size_t pi(std::size_t k) const { return std::size_t(d_.pairs[2 * k]); }
  std::size_t pj(std::size_t k) const { return std::size_t(d_.pairs[2 * k + 1]); }
  double lo(std::size_t k) const { return d_.residual_bounds[2 * k]; }
  double hi(std::size_t k) const { return d_.residual_bounds[2 * k + 1]; }
  double lo_all(std::size_t k) const { return d_.support_bounds[2 * k] + lo(k); }
  double hi_all(std::size_t k) const { return d_.support_bounds[2 * k + 1] + hi(k); }

  static double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  static double norm3(const double* a, const double* b) {
    const double x = a[0] - b[0], y = a[1] - b[1], z = a[2] - b[2];
    return std::sqrt(x * x + y * y + z * z);
  }
  static void mat_vec_add(const double* R, const double* p, const double* t, double* out) {
    for (int r = 0; r < 3; ++r) out[r] = R[3 * r] * p[0] + R[3 * r + 1] * p[1] + R[3 * r + 2] * p[2] + t[r];
  }
  static double unit(double x) { return std::min(std::max(x, 0.0), 1.0); }
  static void cross(const double* a, const double* b, double* out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
  }

  double capsule_distance(const double* R, const double* t, std::size_t i, std::size_t j) const {
    constexpr double eps = 1e-12;
    double a0[3], a1[3], b0[3], b1[3];
    mat_vec_add(&R[9 * i], &d_.segments[6 * i], &t[3 * i], a0);
    mat_vec_add(&R[9 * i], &d_.segments[6 * i + 3], &t[3 * i], a1);
    mat_vec_add(&R[9 * j], &d_.segments[6 * j], &t[3 * j], b0);
    mat_vec_add(&R[9 * j], &d_.segments[6 * j + 3], &t[3 * j], b1);
    double d1[3], d2[3], r[3];
    for (int c = 0; c < 3; ++c) d1[c] = a1[c] - a0[c], d2[c] = b1[c] - b0[c], r[c] = a0[c] - b0[c];
    const double a = dot3(d1, d1), e = dot3(d2, d2), f = dot3(d2, r), cc = dot3(d1, r), b = dot3(d1, d2);
    const double den = a * e - b * b;
    double s = den > eps ? unit((b * f - cc * e) / std::max(den, eps)) : 0.0;
    const double tt = unit((b * s + f) / std::max(e, eps));
    s = unit((b * tt - cc) / std::max(a, eps));
    double w[3];
    for (int c = 0; c < 3; ++c) w[c] = (b0[c] + tt * d2[c]) - (a0[c] + s * d1[c]);
    return std::sqrt(dot3(w, w)) - d_.radius[i] - d_.radius[j];
  }

  static int axis_of(const double* u) {
    const double x = std::abs(u[0]), y = std::abs(u[1]), z = std::abs(u[2]);
    if (x <= y && x <= z) return 0;
    return y <= z ? 1 : 2;
  }

  // e1 = unit(u × e_axis), e2 = u × e1 (as support_gap.orthonormal_frame)
  static void frame(const double* u, double* e1, double* e2) {
    const int ax = axis_of(u);
    double a[3] = {0.0, 0.0, 0.0};
    a[ax] = 1.0;
    cross(u, a, e1);
    const double n = std::sqrt(dot3(e1, e1));
    for (int c = 0; c < 3; ++c) e1[c] /= n;
    cross(u, e1, e2);
  }

  void search(const double* R, const double* t, std::size_t n) {
    const std::size_t U = d_.n_cone, S = d_.n_stages;
    const auto i = pi(keep_[n]), j = pj(keep_[n]);
    double u[3] = {u0_[3 * n], u0_[3 * n + 1], u0_[3 * n + 2]};
    double best_f = 0.0;
    std::size_t best_a = 0, best_b = 0;
    // each stage's first direction is the current one, whose gap is known (the gate's, then
    // the previous stage's best); repeats of it (the padding of a stage) never win
    double fbest_prev = g0_[n];
    for (std::size_t s = 0; s < S; ++s) {
      double e1[3], e2[3];
      frame(u, e1, e2);
      const double* c0 = &d_.cones[3 * (U * s)];
      const bool centre_first = c0[0] == 0.0 && c0[1] == 0.0 && c0[2] == 1.0;
      double fbest = -std::numeric_limits<double>::infinity(), ubest[3] = {0, 0, 0};
      std::size_t kbest = 0;
      if (centre_first) fbest = fbest_prev, std::copy_n(u, 3, ubest);
      for (std::size_t k = centre_first ? 1 : 0; k < U; ++k) {
        const double* c = &d_.cones[3 * (U * s + k)];
        if (centre_first && c[0] == 0.0 && c[1] == 0.0 && c[2] == 1.0) continue;
        double D[3];
        for (int q = 0; q < 3; ++q) D[q] = c[0] * e1[q] + c[1] * e2[q] + c[2] * u[q];
        const double f = -support_value(R, t, j, D, -1.0) - support_value(R, t, i, D, 1.0);
        if (f > fbest) {
          fbest = f, kbest = k;
          std::copy_n(D, 3, ubest);
        }
      }
      chosen_[S * n + s] = kbest;
      std::copy_n(ubest, 3, u);
      best_f = fbest_prev = fbest;
    }
    gap_along(R, t, i, j, u, best_a, best_b);  // the support vertices of the final direction
    geo_[n] = best_f;
    std::copy_n(u, 3, &dir_[3 * n]);
    sa_[n] = best_a;
    sb_[n] = best_b;
  }

  void inputs(const double* R, const double* t, std::size_t k, double g, double* x) const {
    const auto i = pi(k), j = pj(k);
    const double* Ri = &R[9 * i];
    for (int l = 0; l < 4; ++l) {
      double p[3], d[3];
      mat_vec_add(&R[9 * j], &d_.points[3 * (4 * j + l)], &t[3 * j], p);
      for (int c = 0; c < 3; ++c) d[c] = p[c] - t[3 * i + c];
      for (int c = 0; c < 3; ++c)  // R_iᵀ (P − t_i)
        x[3 * l + c] = Ri[c] * d[0] + Ri[3 + c] * d[1] + Ri[6 + c] * d[2];
    }
    x[12] = g;
  }

  // r_k(x) and ∂r/∂x (into gx)
  double residual(std::size_t k, const double* x, double* gx) const {
    const std::size_t M = d_.n_basis;
    const double* W = &d_.weights[k * (M + kInputs + 1)];
    const double* mean = &d_.input_mean[k * kInputs];
    const double* scale = &d_.input_scale[k * kInputs];
    double z[kInputs], gz[kInputs];
    for (int c = 0; c < kInputs; ++c) z[c] = (x[c] - mean[c]) * (1.0 / scale[c]);
    double raw = W[M + kInputs];
    for (int c = 0; c < kInputs; ++c) raw += W[M + c] * z[c], gz[c] = W[M + c];
    for (std::size_t m = 0; m < M; ++m) {
      if (W[m] == 0.0) continue;  // padding
      const double* C = &d_.centres[(k * M + m) * kInputs];
      double diff[kInputs], s2 = 0.0;
      for (int c = 0; c < kInputs; ++c) diff[c] = z[c] - C[c], s2 += diff[c] * diff[c];
      const double wk = W[m] * std::exp(-d_.rbf_gamma * s2);
      raw += wk;
      for (int c = 0; c < kInputs; ++c) gz[c] -= 2.0 * d_.rbf_gamma * wk * diff[c];
    }
    const double lo_ = lo(k), hi_ = hi(k);
    const bool inside = raw > lo_ && raw < hi_;
    for (int c = 0; c < kInputs; ++c) gx[c] = inside ? gz[c] * (1.0 / scale[c]) : 0.0;
    return std::min(std::max(raw, lo_), hi_);
  }

  void calibrate(double raw, double& value, double& slope) const {
    const std::size_t K = d_.knots.size() / 2;
    const double* kn = d_.knots.data();
    slope = 1.0;
    if (raw <= kn[0]) { value = raw - kn[0] + kn[1]; return; }
    if (raw >= kn[2 * (K - 1)]) { value = raw - kn[2 * (K - 1)] + kn[2 * K - 1]; return; }
    std::size_t s = 0;
    while (s + 1 < K && kn[2 * (s + 1)] <= raw) ++s;
    value = kn[2 * s + 1] + kslope_[s] * (raw - kn[2 * s]);
    slope = kslope_[s];
  }

  // ∂u/∂p of the search of candidate n (as support_gap.direction_jacobian)
  void direction_jacobian(const double* p, std::size_t n, double* Jout) const {
    const std::size_t S = d_.n_stages, U = d_.n_cone;
    const double norm = std::sqrt(dot3(p, p));
    double u[3] = {0.0, 0.0, 1.0};
    double J[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
    if (norm > 1e-12) {  // else coincident centres: a fixed start, no dependence
      for (int c = 0; c < 3; ++c) u[c] = p[c] / norm;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) J[3 * r + c] = ((r == c ? 1.0 : 0.0) - u[r] * u[c]) / norm;
    }
    for (std::size_t s = 0; s < S; ++s) {
      const double* cv = &d_.cones[3 * (U * s + chosen_[S * n + s])];
      const int ax = axis_of(u);
      double a[3] = {0.0, 0.0, 0.0};
      a[ax] = 1.0;
      double v[3], e1[3], e2[3];
      cross(u, a, v);
      const double nv = std::sqrt(dot3(v, v));
      for (int c = 0; c < 3; ++c) e1[c] = v[c] / nv;
      cross(u, e1, e2);
      // de1 = (I − e1 e1ᵀ)/nv · (−[a]×); de2 = −[e1]× + [u]× de1
      const double ax_[9] = {0, -a[2], a[1], a[2], 0, -a[0], -a[1], a[0], 0};
      double P_[9], de1[9], de2[9];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) P_[3 * r + c] = ((r == c ? 1.0 : 0.0) - e1[r] * e1[c]) / nv;
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          double acc = 0.0;
          for (int q = 0; q < 3; ++q) acc += P_[3 * r + q] * -ax_[3 * q + c];
          de1[3 * r + c] = acc;
        }
      const double e1x[9] = {0, -e1[2], e1[1], e1[2], 0, -e1[0], -e1[1], e1[0], 0};
      const double ux[9] = {0, -u[2], u[1], u[2], 0, -u[0], -u[1], u[0], 0};
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          double acc = -e1x[3 * r + c];
          for (int q = 0; q < 3; ++q) acc += ux[3 * r + q] * de1[3 * q + c];
          de2[3 * r + c] = acc;
        }
      double St[9], Jn[9];
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
          St[3 * r + c] = cv[0] * de1[3 * r + c] + cv[1] * de2[3 * r + c] + cv[2] * (r == c ? 1.0 : 0.0);
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
          double acc = 0.0;
          for (int q = 0; q < 3; ++q) acc += St[3 * r + q] * J[3 * q + c];
          Jn[3 * r + c] = acc;
        }
      std::copy_n(Jn, 9, J);
      double un[3];
      for (int c = 0; c < 3; ++c) un[c] = cv[0] * e1[c] + cv[1] * e2[c] + cv[2] * u[c];
      std::copy_n(un, 3, u);
    }
    std::copy_n(J, 9, Jout);
  }

  // grad += w · (J_body(p)) for a world point p moving with body b: J_v + ω × p, masked
  void add_point(const double* J, std::ptrdiff_t s0, std::ptrdiff_t s1, std::size_t b,
                 const double* p, const double* w, double sign, double* grad) const {
    const double* mask = &d_.mask[b * d_.nv];
    for (std::size_t v = 0; v < d_.nv; ++v) {
      if (mask[v] == 0.0) continue;
      const double* col = J + std::ptrdiff_t(v) * s1;
      const double lin[3] = {col[0], col[s0], col[2 * s0]};
      const double om[3] = {col[3 * s0], col[4 * s0], col[5 * s0]};
      double vel[3];
      cross(om, p, vel);
      grad[v] += sign * (w[0] * (lin[0] + vel[0]) + w[1] * (lin[1] + vel[1]) + w[2] * (lin[2] + vel[2]));
    }
  }

  void gradient(const double* R, const double* t, const double* J, std::ptrdiff_t s0,
                std::ptrdiff_t s1, std::size_t n, const double* gx, double slope, double* grad) const {
    const auto k = keep_[n];
    const auto i = pi(k), j = pj(k);
    const double gc = (1.0 + gx[12]) * slope;
    double wa[3], wb[3];
    vertex(R, t, i, sa_[n], wa);
    vertex(R, t, j, sb_[n], wb);
    const double* u = &dir_[3 * n];
    double w[3];
    for (int c = 0; c < 3; ++c) w[c] = gc * u[c];
    add_point(J, s0, s1, j, wb, w, 1.0, grad);
    add_point(J, s0, s1, i, wa, w, -1.0, grad);
    // the search direction's dependence on the centres' direction
    double p[3], Jd[9], ab[3], vdir[3];
    for (int c = 0; c < 3; ++c) p[c] = wc_[3 * j + c] - wc_[3 * i + c], ab[c] = wb[c] - wa[c];
    direction_jacobian(p, n, Jd);
    for (int c = 0; c < 3; ++c) vdir[c] = gc * (Jd[c] * ab[0] + Jd[3 + c] * ab[1] + Jd[6 + c] * ab[2]);
    add_point(J, s0, s1, j, &wc_[3 * j], vdir, 1.0, grad);
    add_point(J, s0, s1, i, &wc_[3 * i], vdir, -1.0, grad);
    // the residual's key-point inputs x_l = R_iᵀ (P_l − t_i)
    const double* Ri = &R[9 * i];
    for (int l = 0; l < 4; ++l) {
      double P[3], gw[3];
      mat_vec_add(&R[9 * j], &d_.points[3 * (4 * j + l)], &t[3 * j], P);
      for (int r = 0; r < 3; ++r)
        gw[r] = slope * (Ri[3 * r] * gx[3 * l] + Ri[3 * r + 1] * gx[3 * l + 1] + Ri[3 * r + 2] * gx[3 * l + 2]);
      add_point(J, s0, s1, j, P, gw, 1.0, grad);
      add_point(J, s0, s1, i, P, gw, -1.0, grad);
    }
  }
};

}  // namespace multiarm_sca
