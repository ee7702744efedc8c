// Python bindings of the C++ clearance evaluator (support geometry): registered into
// multiarm_sca_native by native.cpp, used by multiarm_sca.runtime.clearance.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include "binding_util.hpp"
#include "multiarm_sca/clearance.hpp"

namespace nb = nanobind;
using multiarm_sca::ClearanceData;
using multiarm_sca::ClearanceEvaluator;

namespace {

using Arr = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using IArr = nb::ndarray<const int64_t, nb::c_contig, nb::device::cpu>;
using AnyMat = nb::ndarray<const double, nb::ndim<2>, nb::device::cpu>;
using OutVec = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

using multiarm_sca_py::need;
using multiarm_sca_py::to_vector;

}  // namespace

void register_clearance(nb::module_& mod) {
  nb::class_<ClearanceEvaluator>(mod, "ClearanceEvaluator")
      .def(
          "__init__",
          [](ClearanceEvaluator* self, Arr segments, Arr radius, Arr points, Arr hull, Arr mask,
             IArr pairs, Arr centres, Arr weights, Arr mean, Arr scale, Arr rbounds, Arr sbounds,
             Arr cones, Arr knots, double rbf_gamma, double cap, double cap_raw) {
            ClearanceData d;
            need(segments.ndim() == 3 && hull.ndim() == 3 && centres.ndim() == 3 &&
                     cones.ndim() == 3 && mask.ndim() == 2 && pairs.ndim() == 2,
                 "clearance arrays have the wrong number of dimensions");
            d.n_bodies = segments.shape(0);
            d.n_pairs = pairs.shape(0);
            d.n_basis = centres.shape(1);
            d.n_hull = hull.shape(1);
            d.n_stages = cones.shape(0);
            d.n_cone = cones.shape(1);
            d.nv = mask.shape(1);
            const auto B = d.n_bodies, P = d.n_pairs, M = d.n_basis;
            need(radius.size() == B && points.size() == 12 * B && hull.shape(0) == B &&
                     mask.shape(0) == B && pairs.shape(1) == 2,
                 "clearance body arrays disagree in size");
            need(centres.shape(0) == P && centres.shape(2) == 13 && weights.size() == P * (M + 14) &&
                     mean.size() == 13 * P && scale.size() == 13 * P && rbounds.size() == 2 * P &&
                     sbounds.size() == 2 * P,
                 "clearance pair arrays disagree in size");
            need(knots.ndim() == 2 && knots.shape(1) == 2, "calibration knots must be (K, 2)");
            d.segments = to_vector(segments);
            d.radius = to_vector(radius);
            d.points = to_vector(points);
            d.hull = to_vector(hull);
            d.mask = to_vector(mask);
            d.pairs = to_vector(pairs);
            d.centres = to_vector(centres);
            d.weights = to_vector(weights);
            d.input_mean = to_vector(mean);
            d.input_scale = to_vector(scale);
            d.residual_bounds = to_vector(rbounds);
            d.support_bounds = to_vector(sbounds);
            d.cones = to_vector(cones);
            d.knots = to_vector(knots);
            d.rbf_gamma = rbf_gamma;
            d.cap = cap;
            d.cap_raw = cap_raw;
            try {
              new (self) ClearanceEvaluator(std::move(d));
            } catch (const std::invalid_argument& e) {
              throw nb::value_error(e.what());
            }
          },
          nb::arg("segments"), nb::arg("radius"), nb::arg("points"), nb::arg("hull"),
          nb::arg("mask"), nb::arg("pairs"), nb::arg("centres"), nb::arg("weights"),
          nb::arg("input_mean"), nb::arg("input_scale"), nb::arg("residual_bounds"),
          nb::arg("support_bounds"), nb::arg("cones"), nb::arg("knots"), nb::arg("rbf_gamma"),
          nb::arg("cap"), nb::arg("cap_raw"))
      .def_prop_ro("n_pairs", &ClearanceEvaluator::n_pairs)
      .def(
          "clearance",
          [](ClearanceEvaluator& e, Arr R, Arr t, bool calibrated) {
            need(R.size() == 9 * (t.size() / 3) && t.size() % 3 == 0, "R and t disagree");
            return e.evaluate(R.data(), t.data(), nullptr, 0, 0, nullptr, calibrated);
          },
          nb::arg("R"), nb::arg("t"), nb::arg("calibrated") = true,
          "d̂ [m] from the body placements R (B, 3, 3) and t (B, 3).")
      .def(
          "clearance_and_grad",
          [](ClearanceEvaluator& e, Arr R, Arr t, AnyMat J, OutVec out) {
            need(R.size() == 9 * (t.size() / 3) && t.size() % 3 == 0, "R and t disagree");
            need(J.shape(0) == 6 && J.shape(1) == e.nv() && out.shape(0) == e.nv(),
                 "J must be (6, nv) and out (nv,)");
            return e.evaluate(R.data(), t.data(), J.data(), J.stride(0), J.stride(1), out.data(),
                              true);
          },
          nb::arg("R"), nb::arg("t"), nb::arg("J"), nb::arg("out"),
          "d̂ [m] and ∇d̂ (into out, Pinocchio velocity order) from the body placements and "
          "the world joint Jacobians data.J (6, nv).");
}
