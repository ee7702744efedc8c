// Python bindings (nanobind) of the C++ near field (multiarm_sca/nearfield.hpp): the class
// NearFieldEvaluator of module multiarm_sca_native, used by multiarm_sca.runtime.nearfield.
// Built only when coal's C++ library is found (MULTIARM_SCA_WITH_COAL); without it the module
// has no NearFieldEvaluator and the near field runs its Python path.
#include <nanobind/nanobind.h>
#include <nanobind/stl/optional.h>
#include <nanobind/ndarray.h>

#include "binding_util.hpp"

#ifdef MULTIARM_SCA_WITH_COAL
#include <nanobind/stl/vector.h>

#include "multiarm_sca/nearfield.hpp"
#ifdef MULTIARM_SCA_WITH_STEP
#include "multiarm_sca/nearfield_step.hpp"
#endif
#endif

namespace nb = nanobind;

#ifdef MULTIARM_SCA_WITH_COAL
namespace {

using multiarm_sca::NearFieldEvaluator;
using AnyMat = nb::ndarray<const double, nb::ndim<2>, nb::device::cpu>;
using Mat = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Vec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using IVec = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using IMat = nb::ndarray<const int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using OutVec = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutMat = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using OutIVec = nb::ndarray<int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using AnyVec = nb::ndarray<const double, nb::ndim<1>, nb::device::cpu>;
using OutAnyMat = nb::ndarray<double, nb::ndim<2>, nb::device::cpu>;
using OutAnyVec = nb::ndarray<double, nb::ndim<1>, nb::device::cpu>;

using multiarm_sca_py::need;
using multiarm_sca_py::owned;
using multiarm_sca_py::to_vector;

// The evaluator with the output buffers it writes (the NearFieldState arrays of Python).
struct PyNearField {
  std::unique_ptr<NearFieldEvaluator> ev;
  OutVec distance, value;
  OutMat grad;
  OutIVec pair, arm_pair;
  std::vector<double> margin;  // per row, from its arm pair
  bool bound = false;
#ifdef MULTIARM_SCA_WITH_STEP
  multiarm_sca::NearFieldCounts last;  // counts of the last evaluation by an attached step
  std::vector<OutMat> placements;      // the hull placements the attached steps write
#endif
};

}  // namespace
#endif

void register_nearfield(nb::module_& mod) {
#ifdef MULTIARM_SCA_WITH_COAL
  nb::class_<PyNearField>(mod, "NearFieldEvaluator")
      .def(
          "__init__",
          [](PyNearField* self, const std::vector<Mat>& hulls, Mat centres, Vec radii, IMat pairs,
             IVec pair_arm, Mat support, IVec perm, double activation, int max_rows) {
            const size_t n = hulls.size();
            need(centres.shape(0) == n && centres.shape(1) == 3, "centres must have shape (n_hulls, 3)");
            need(radii.shape(0) == n, "radii must have one entry per hull");
            need(support.shape(0) == n, "support must have one row per hull");
            need(pairs.shape(1) == 2, "pairs must have shape (n_pairs, 2)");
            need(pair_arm.shape(0) == pairs.shape(0), "pair_arm must have one entry per pair");
            std::vector<std::vector<coal::Vec3s>> pts(n);
            std::vector<Eigen::Vector3d> c(n);
            const std::vector<double> r = to_vector(radii);
            for (size_t k = 0; k < n; ++k) {
              need(hulls[k].shape(1) == 3, "hull vertices must have shape (k, 3)");
              for (size_t i = 0; i < hulls[k].shape(0); ++i)
                pts[k].emplace_back(hulls[k](i, 0), hulls[k](i, 1), hulls[k](i, 2));
              c[k] = Eigen::Vector3d(centres(k, 0), centres(k, 1), centres(k, 2));
            }
            std::vector<std::pair<int, int>> pr;
            for (size_t p = 0; p < pairs.shape(0); ++p) pr.emplace_back(int(pairs(p, 0)), int(pairs(p, 1)));
            Eigen::MatrixXd s(Eigen::Index(n), Eigen::Index(support.shape(1)));
            for (size_t k = 0; k < n; ++k)
              for (size_t j = 0; j < support.shape(1); ++j) s(Eigen::Index(k), Eigen::Index(j)) = support(k, j);
            const std::vector<int64_t> pa = to_vector(pair_arm);
            const std::vector<int64_t> pm = to_vector(perm);
            auto* obj = new (self) PyNearField();
            try {
              obj->ev = std::make_unique<NearFieldEvaluator>(pts, c, r, pr, pa, s, pm, activation, max_rows);
            } catch (const std::invalid_argument& e) {
              throw nb::value_error(e.what());
            }
          },
          nb::arg("hulls"), nb::arg("centres"), nb::arg("radii"), nb::arg("pairs"),
          nb::arg("pair_arm"), nb::arg("support"), nb::arg("perm"), nb::arg("activation"),
          nb::arg("max_rows"),
          "Hull vertices (geometry frames), bounding spheres, checked pairs, support masks (n_hulls, nv), "
          "scene-order permutation, activation distance [m] and row capacity.")
      .def(
          "bind",
          [](PyNearField& s, OutVec distance, OutMat grad, OutIVec pair, OutIVec arm_pair,
             OutVec value) {
            const size_t r = size_t(s.ev->max_rows());
            need(distance.shape(0) == r && pair.shape(0) == r && arm_pair.shape(0) == r &&
                     value.shape(0) == r,
                 "distance, pair, arm_pair and value must have max_rows entries");
            need(grad.shape(0) == r && grad.shape(1) == size_t(s.ev->n_active()),
                 "grad must have shape (max_rows, n_active)");
            s.distance = distance;
            s.grad = grad;
            s.pair = pair;
            s.arm_pair = arm_pair;
            s.value = value;
            s.bound = true;
          },
          nb::arg("distance"), nb::arg("grad"), nb::arg("pair"), nb::arg("arm_pair"),
          nb::arg("value"),
          "The output buffers every evaluate writes (kept referenced).")
      .def(
          "set_gjk",
          [](PyNearField& s, double tol, size_t iters, bool cached_guess) {
            need(tol > 0 && iters > 0, "GJK tolerance and iterations must be > 0");
            s.ev->set_gjk(tol, iters, cached_guess);
          },
          nb::arg("tolerance"), nb::arg("max_iterations"), nb::arg("cached_guess"))
      .def(
          "set_smoothing",
          [](PyNearField& s, double fade, double witness) {
            try {
              s.ev->set_smoothing(fade, witness);
            } catch (const std::invalid_argument& e) {
              throw nb::value_error(e.what());
            }
          },
          nb::arg("fade"), nb::arg("witness"),
          "Fade width [m] of the rows below the activation distance and the witness smoothing "
          "delta [m] (0: off).")
      .def(
          "evaluate",
          [](PyNearField& s, AnyMat placements, AnyMat J) {
            need(s.bound, "bind the output buffers first");
            need(placements.shape(0) == s.ev->n_hulls() && placements.shape(1) == 12,
                 "placements must have shape (n_hulls, 12)");
            need(J.shape(0) == 6 && J.shape(1) == size_t(s.ev->nv()), "J must have shape (6, nv)");
            multiarm_sca::StridedView P{placements.data(), placements.stride(0), placements.stride(1)};
            multiarm_sca::StridedView JV{J.data(), J.stride(0), J.stride(1)};
            multiarm_sca::NearFieldOutput out{s.distance.data(), s.grad.data(), s.pair.data(),
                                              s.arm_pair.data(), s.value.data()};
            const auto c = s.ev->evaluate(P, JV, out);
            return nb::make_tuple(c.count, c.overflow, c.exact);
          },
          nb::arg("placements"), nb::arg("J"),
          "Rows at the hull placements (n_hulls, 12: rotation column-major, translation) and the "
          "world joint Jacobians J (6, nv): (count, overflow, exact pairs).")
      .def(
          "fill_rows",
          [](PyNearField& s, int count, OutAnyMat C, OutAnyVec u, AnyVec lo, AnyVec hi,
             AnyVec margins, double k, double push, std::optional<AnyVec> accel, double brake,
             std::optional<AnyVec> outer_lo, std::optional<AnyVec> outer_hi) {
            need(s.bound, "bind the output buffers first");
            const int cap = s.ev->max_rows();
            const int n = s.ev->n_active();
            need(count >= 0 && count <= cap, "count must be in 0..max_rows");
            need(C.shape(0) == size_t(cap) && C.shape(1) == size_t(n), "C must have shape (max_rows, n_active)");
            need(u.shape(0) == size_t(cap), "u must have max_rows entries");
            need(lo.shape(0) == size_t(n) && hi.shape(0) == size_t(n), "lo and hi must have n_active entries");
            need(lo.stride(0) == 1 && hi.stride(0) == 1, "lo and hi must be contiguous");
            need(margins.stride(0) == 1, "margins must be contiguous");
            const double* acc = nullptr;
            if (accel) {
              need(accel->shape(0) == size_t(n) && accel->stride(0) == 1,
                   "accel must have n_active contiguous entries");
              acc = accel->data();
            }
            const double* olo = outer_lo ? outer_lo->data() : nullptr;
            const double* ohi = outer_hi ? outer_hi->data() : nullptr;
            need(!outer_lo || (outer_lo->shape(0) == size_t(n) && outer_lo->stride(0) == 1),
                 "outer_lo must have n_active contiguous entries");
            need(!outer_hi || (outer_hi->shape(0) == size_t(n) && outer_hi->stride(0) == 1),
                 "outer_hi must have n_active contiguous entries");
            // the margin of each row from its arm pair
            s.margin.resize(size_t(cap));
            const int64_t* ap = s.arm_pair.data();
            for (int r = 0; r < count; ++r) {
              need(ap[r] >= 0 && size_t(ap[r]) < margins.shape(0), "arm pair index outside margins");
              s.margin[size_t(r)] = margins.data()[ap[r]];
            }
            const bool finite = multiarm_sca::clearance_rows(
                count, cap, n, s.value.data(), s.grad.data(), s.margin.data(), lo.data(),
                hi.data(), k, push, C.data(), C.stride(0), C.stride(1), u.data(), u.stride(0),
                acc, brake, olo, ohi);
            s.ev->apply_fade(count, s.distance.data(), s.margin.data(), lo.data(), hi.data(),
                             C.data(), C.stride(0), C.stride(1), u.data(), u.stride(0));
            return finite;
          },
          nb::arg("count"), nb::arg("C"), nb::arg("u"), nb::arg("lo"), nb::arg("hi"),
          nb::arg("margins"), nb::arg("k"), nb::arg("push"), nb::arg("accel").none() = nb::none(),
          nb::arg("brake") = 0.5, nb::arg("outer_lo").none() = nb::none(),
          nb::arg("outer_hi").none() = nb::none(),
          "The clearance rows of the first count rows (margins per arm pair) into C and u; the "
          "rest inactive. Returns whether all are finite.")
      .def("hull_vertices",
           [](PyNearField& s, size_t k) {
             need(k < s.ev->n_hulls(), "hull index out of range");
             const auto& h = s.ev->hull(k);
             const auto& pts = *h.points;
             std::vector<double> buf;
             for (const auto& p : pts) buf.insert(buf.end(), {p[0], p[1], p[2]});
             return owned(std::move(buf), {pts.size(), 3});
           })
#ifdef MULTIARM_SCA_WITH_STEP
      .def(
          "attach_step",
          [](PyNearField& s, multiarm_sca::ControlStep& step, IVec hull_joint, Mat hull_placement,
             OutMat placements, Vec pair_margin, double k, double push, int64_t row) {
            need(s.bound, "bind the output buffers first");
            const size_t n = s.ev->n_hulls();
            need(hull_joint.shape(0) == n && hull_placement.shape(0) == n &&
                     hull_placement.shape(1) == 12,
                 "hull_joint must have n_hulls entries and hull_placement shape (n_hulls, 12)");
            need(placements.shape(0) == n && placements.shape(1) == 12,
                 "placements must have shape (n_hulls, 12)");
            const std::vector<int64_t> hj = to_vector(hull_joint);
            const std::vector<double> hp = to_vector(hull_placement);
            const std::vector<double> pm = to_vector(pair_margin);
            multiarm_sca::NearFieldOutput out{s.distance.data(), s.grad.data(), s.pair.data(),
                                              s.arm_pair.data(), s.value.data()};
            try {
              auto rows = std::make_shared<multiarm_sca::NearFieldRows>(
                  *s.ev, step.kinematics(), hj, hp, out, placements.data(), pm, k, push,
                  Eigen::Index(row), step.n_inequalities());
              PyNearField* self = &s;  // kept alive by the step (keep_alive below)
              step.set_extra_rows([rows, self](multiarm_sca::ControlStep& st) {
                const bool ok = multiarm_sca::fill_near_field_rows(*rows, st);
                self->last = rows->counts();
                return ok;
              });
              s.placements.push_back(placements);
            } catch (const std::invalid_argument& e) {
              throw nb::value_error(e.what());
            }
          },
          nb::arg("step"), nb::arg("hull_joint"), nb::arg("hull_placement"),
          nb::arg("placements"), nb::arg("pair_margin"), nb::arg("k"), nb::arg("push"),
          nb::arg("row"), nb::keep_alive<2, 1>(),
          "Let the control step evaluate this near field from its own kinematics and fill its "
          "rows (from `row`, max_rows of them) in every evaluate: hull joints and placements in "
          "their joints' frames (rotation row-major, translation), the buffer the hull "
          "placements are written to, the margin [m] per arm pair, the barrier's k and push.")
      .def_prop_ro("last_counts",
                   [](const PyNearField& s) {
                     const auto& c = s.last;
                     return nb::make_tuple(c.count, c.overflow, c.exact);
                   },
                   "(count, overflow, exact pairs) of the last evaluation by an attached step.")
#endif
      .def_prop_ro("exact_calls", [](const PyNearField& s) { return s.ev->exact_calls(); })
      .def_prop_ro("n_pairs", [](const PyNearField& s) { return s.ev->n_pairs(); });
#else
  (void)mod;
#endif
}
