// Python bindings (nanobind) of the C++ kinematics and control step: the classes Kinematics
// and Step of multiarm_sca_native, used by multiarm_sca.runtime.native_step. Registered from
// native.cpp. The QP and result buffers of a Step are returned as numpy views of its memory
// (valid while the Step lives; the views keep it alive).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "binding_util.hpp"
#include "multiarm_sca/step.hpp"

namespace nb = nanobind;
using multiarm_sca::ControlStep;
using multiarm_sca::GammaEvaluator;
using multiarm_sca::KinematicTree;
using multiarm_sca::Precision;
using multiarm_sca::SceneKinematics;

namespace {

using Vec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutVec = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Mat = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using OutMat = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using IVec = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using View1 = nb::ndarray<nb::numpy, double, nb::ndim<1>>;
using View2 = nb::ndarray<nb::numpy, double, nb::ndim<2>>;

using multiarm_sca_py::need;
using multiarm_sca_py::owned;
using multiarm_sca_py::to_vector;

View1 view(Eigen::VectorXd& v) { return View1(v.data(), {size_t(v.size())}, nb::handle()); }
View1 view(const Eigen::VectorXd& v) {
  return View1(const_cast<double*>(v.data()), {size_t(v.size())}, nb::handle());
}
View2 view(ControlStep::RowMat& m) {
  return View2(m.data(), {size_t(m.rows()), size_t(m.cols())}, nb::handle());
}

/// A numpy copy of v (owned by the array).
auto copy(const Eigen::VectorXd& v) { return owned(v, {size_t(v.size())}); }

constexpr auto internal = nb::rv_policy::reference_internal;

}  // namespace

void register_step(nb::module_& mod) {
  nb::class_<SceneKinematics>(mod, "Kinematics")
      .def(
          "__init__",
          [](SceneKinematics* self, IVec parent, IVec kind, Vec axis, Vec placement,
             IVec q_index, IVec frame_joint, Vec frame_placement, int64_t n_points, Vec base) {
            KinematicTree t;
            t.parent = to_vector(parent);
            t.kind = to_vector(kind);
            t.axis = to_vector(axis);
            t.placement = to_vector(placement);
            t.q_index = to_vector(q_index);
            t.frame_joint = to_vector(frame_joint);
            t.frame_placement = to_vector(frame_placement);
            t.n_points = n_points;
            t.base = to_vector(base);
            try {
              new (self) SceneKinematics(t);
            } catch (const std::invalid_argument& e) {
              throw nb::value_error(e.what());
            }
          },
          nb::arg("parent"), nb::arg("kind"), nb::arg("axis"), nb::arg("placement"),
          nb::arg("q_index"), nb::arg("frame_joint"), nb::arg("frame_placement"),
          nb::arg("n_points"), nb::arg("base"),
          "The kinematic tree (flat arrays, see kinematics.hpp).")
      .def(
          "set_limits",
          [](SceneKinematics& k, Vec mid, Vec half) {
            need(int64_t(mid.shape(0)) == k.n_q() && int64_t(half.shape(0)) == k.n_q(),
                 "mid and half need one entry per joint");
            k.set_limits(mid.data(), half.data());
          },
          nb::arg("mid"), nb::arg("half"),
          "The valid joint vectors: |q − mid| ≤ half (gamma_q and gamma_and_grad_q refuse others).")
      .def(
          "within",
          [](SceneKinematics& k, Vec q) {
            return int64_t(q.shape(0)) == k.n_q() && k.within_limits(q.data());
          },
          nb::arg("q"), "Whether q has one entry per joint and is within the limits.")
      .def_prop_ro("n_q", &SceneKinematics::n_q)
      .def_prop_ro("n_features", &SceneKinematics::n_features)
      .def_prop_ro("n_tasks", &SceneKinematics::n_tasks)
      .def(
          "update",
          [](SceneKinematics& k, Vec q, bool jacobians) {
            need(int64_t(q.shape(0)) == k.n_q(), "q must have one entry per joint");
            k.update(q.data(), jacobians);
          },
          nb::arg("q"), nb::arg("jacobians") = false, "Forward kinematics at q (scene order).")
      .def(
          "features",
          [](SceneKinematics& k) { return view(k.features()); }, internal,
          "φ (a view that the next update overwrites).")
      .def(
          "feature_jacobian",
          [](SceneKinematics& k) {
            auto& J = const_cast<SceneKinematics::RowMat&>(k.feature_jacobian());
            return View2(J.data(), {size_t(J.rows()), size_t(J.cols())}, nb::handle());
          },
          internal, "∂φ/∂q (a view that the next update overwrites).")
      .def(
          "task_positions",
          [](SceneKinematics& k) {
            Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> P = k.task_positions();
            const size_t rows = size_t(P.rows());
            return owned(std::move(P), {rows, 3});
          },
          "Task-frame origins (n_tasks, 3), world (a copy).")
      .def(
          "task_jacobian_into",
          [](SceneKinematics& k, OutMat out, bool twist) {
            need(int64_t(out.shape(0)) == k.n_tasks() * (twist ? 6 : 3) &&
                     int64_t(out.shape(1)) == k.n_q(),
                 "out must have shape (n_tasks * (6 if twist else 3), n_q)");
            k.task_jacobian_into(out.data(), k.n_q(), twist);
          },
          nb::arg("out"), nb::arg("twist") = false, "The stacked task Jacobians into out.");

  mod.def(
      "gamma_and_grad_q",
      [](GammaEvaluator& e, SceneKinematics& k, Vec q, OutVec out, bool f32) {
        need(int64_t(q.shape(0)) == k.n_q() && int64_t(out.shape(0)) == k.n_q(),
             "q and out must have one entry per joint");
        need(e.max_column() < k.n_features(), "the model reads features the scene does not have");
        need(k.within_limits(q.data()), "q is outside the joint limits");
        k.update(q.data(), true);
        return e.gamma_scene(k.features().data(), k.feature_jacobian().data(), k.n_q(),
                             out.data(), f32 ? Precision::Float32 : Precision::Float64);
      },
      nb::arg("evaluator"), nb::arg("kinematics"), nb::arg("q"), nb::arg("out"),
      nb::arg("float32") = false, "Γ(q), ∇Γ(q) into out: forward kinematics and Γ in one call.");
  mod.def(
      "gamma_q",
      [](GammaEvaluator& e, SceneKinematics& k, Vec q, bool f32) {
        need(int64_t(q.shape(0)) == k.n_q(), "q must have one entry per joint");
        need(e.max_column() < k.n_features(), "the model reads features the scene does not have");
        need(k.within_limits(q.data()), "q is outside the joint limits");
        k.update(q.data(), false);
        return e.gamma_scene(k.features().data(), nullptr, k.n_q(), nullptr,
                             f32 ? Precision::Float32 : Precision::Float64);
      },
      nb::arg("evaluator"), nb::arg("kinematics"), nb::arg("q"), nb::arg("float32") = false,
      "Γ(q): forward kinematics and Γ in one call.");

  nb::class_<ControlStep>(mod, "Step")
      .def(
          "__init__",
          [](ControlStep* self, const SceneKinematics& kin, std::vector<GammaEvaluator*> models,
             std::vector<bool> float32, double k, double delta, double push_fraction, Vec lower,
             Vec upper, Vec velocity, Vec kappa, bool twist, int64_t extra_rows,
             double eps_abs, int64_t max_iter, bool diagonal_hessian,
             std::vector<double> acceleration, std::vector<double> jerk, double dt,
             double brake) {
            std::vector<GammaEvaluator> copies;
            for (auto* m : models) copies.push_back(*m);
            multiarm_sca::StepSettings s;
            s.k = k;
            s.delta = delta;
            s.push_fraction = push_fraction;
            s.lower = to_vector(lower);
            s.upper = to_vector(upper);
            s.velocity = to_vector(velocity);
            s.kappa = to_vector(kappa);
            s.twist = twist;
            s.extra_rows = extra_rows;
            s.eps_abs = eps_abs;
            s.max_iter = max_iter;
            s.diagonal_hessian = diagonal_hessian;
            s.acceleration = std::move(acceleration);
            s.jerk = std::move(jerk);
            s.dt = dt;
            s.brake = brake;
            try {
              new (self) ControlStep(kin, copies, float32, s);
            } catch (const std::invalid_argument& e) {
              throw nb::value_error(e.what());
            }
          },
          nb::arg("kinematics"), nb::arg("models"), nb::arg("float32"), nb::arg("k"),
          nb::arg("delta"), nb::arg("push_fraction"), nb::arg("lower"), nb::arg("upper"),
          nb::arg("velocity"), nb::arg("kappa"), nb::arg("twist"), nb::arg("extra_rows"),
          nb::arg("eps_abs"), nb::arg("max_iter"), nb::arg("diagonal_hessian"),
          nb::arg("acceleration") = std::vector<double>{}, nb::arg("jerk") = std::vector<double>{},
          nb::arg("dt") = 0.0, nb::arg("brake") = 0.5,
          "The control step (copies of the kinematics and the evaluators); with acceleration "
          "and jerk limits (n each, empty: off) and the period dt the box is bounded from "
          "qdot_prev and acc_prev.")
      .def(
          "configure",
          [](ControlStep& s, Mat W, double rho) {
            need(int64_t(W.shape(0)) == s.n_q() && int64_t(W.shape(1)) == s.n_q(),
                 "W must have shape (n, n)");
            Eigen::MatrixXd Wm = Eigen::Map<const ControlStep::RowMat>(
                W.data(), Eigen::Index(W.shape(0)), Eigen::Index(W.shape(1)));
            s.configure(Wm, rho);
          },
          nb::arg("W"), nb::arg("rho"), "H = diag(W, ρI), g = 0, A's slack columns −I.")
      .def_prop_ro("n_variables", &ControlStep::n_variables)
      .def_prop_ro("n_inequalities", &ControlStep::n_inequalities)
      .def_prop_ro("H", [](ControlStep& s) { return view(s.H()); }, internal)
      .def_prop_ro("g", [](ControlStep& s) { return view(s.g()); }, internal)
      .def_prop_ro("A", [](ControlStep& s) { return view(s.A()); }, internal)
      .def_prop_ro("b", [](ControlStep& s) { return view(s.b()); }, internal)
      .def_prop_ro("C", [](ControlStep& s) { return view(s.C()); }, internal)
      .def_prop_ro("l", [](ControlStep& s) { return view(s.l()); }, internal)
      .def_prop_ro("u", [](ControlStep& s) { return view(s.u()); }, internal)
      .def_prop_ro("l_box", [](ControlStep& s) { return view(s.l_box()); }, internal)
      .def_prop_ro("u_box", [](ControlStep& s) { return view(s.u_box()); }, internal)
      .def_prop_ro("gammas", [](ControlStep& s) { return view(s.gammas()); }, internal)
      .def_prop_ro("grads", [](ControlStep& s) { return view(s.grads()); }, internal)
      .def_prop_ro("x", [](ControlStep& s) { return view(s.x()); }, internal)
      .def_prop_ro("qdot_prev", [](ControlStep& s) { return view(s.qdot_prev()); }, internal,
                   "The previous command [rad/s] the limited box starts from (a writable view).")
      .def_prop_ro("acc_prev", [](ControlStep& s) { return view(s.acc_prev()); }, internal,
                   "Its acceleration [rad/s²] (a writable view).")
      .def_prop_ro("relaxed", &ControlStep::relaxed,
                   "Relaxation of the last box: 0 none, 1 jerk, 2 acceleration.")
      .def("duals", [](ControlStep& s) { return nb::make_tuple(copy(s.y()), copy(s.z())); },
           "(y, z) of the last solve: equality, then inequality and box multipliers (copies)")
      .def("evaluate",
           [](ControlStep& s, Vec q) {
             need(int64_t(q.shape(0)) == s.n_q(), "q must have one entry per joint");
             nb::gil_scoped_release release;
             return s.evaluate(q.data());
           },
           nb::arg("q"), "Velocity box, kinematics, task Jacobians and Γ rows at q; finite.")
      .def("solve",
           [](ControlStep& s) {
             nb::gil_scoped_release release;
             return s.solve();
           },
           "Solve the QP (warm started unless reset); proxsuite's status code.")
      .def("step",
           [](ControlStep& s, Vec q, bool reset_first) {
             need(int64_t(q.shape(0)) == s.n_q(), "q must have one entry per joint");
             nb::gil_scoped_release release;
             return s.step(q.data(), reset_first);
           },
           nb::arg("q"), nb::arg("reset"),
           "evaluate(q), then (if finite) solve(); -1 not finite, 0 from scratch, 1 warm.")
      .def("row_violation",
           [](ControlStep& s, Vec qdot) {
             need(int64_t(qdot.shape(0)) == s.n_q(), "qdot must have one entry per joint");
             return s.row_violation(qdot.data());
           },
           nb::arg("qdot"), "The largest violation of the rows C q̇ ≤ u at qdot (inf: not finite).")
      .def("filter_solve",
           [](ControlStep& s, Vec qdot_des) {
             need(int64_t(qdot_des.shape(0)) == s.n_q(), "qdot_des must have one entry per joint");
             nb::gil_scoped_release release;
             return s.filter_solve(qdot_des.data());
           },
           nb::arg("qdot_des"),
           "The joint-command filter on the last evaluate()'s rows and box: 2 unchanged (safe), "
           "1 solved by the dual active set, 0 not solved.")
      .def("filter",
           [](ControlStep& s, Vec q, Vec qdot_des) {
             need(int64_t(q.shape(0)) == s.n_q(), "q must have one entry per joint");
             need(int64_t(qdot_des.shape(0)) == s.n_q(), "qdot_des must have one entry per joint");
             nb::gil_scoped_release release;
             return s.filter(q.data(), qdot_des.data());
           },
           nb::arg("q"), nb::arg("qdot_des"),
           "evaluate(q), then (if finite) filter_solve(qdot_des); -1 not finite.")
      .def("set_jump", &ControlStep::set_jump, nb::arg("jump"),
           "Joint distance between solves above which step() drops the warm start.")
      .def("reset", &ControlStep::reset, "Forget the warm start.")
      .def(
          "within",
          [](ControlStep& s, Vec q) {
            return int64_t(q.shape(0)) == s.n_q() && s.kinematics().within_limits(q.data());
          },
          nb::arg("q"), "Whether q has one entry per joint and is within the limits.")
      .def_prop_rw(
          "active_set",
          [](ControlStep& s) { return s.settings().active_set; },
          [](ControlStep& s, bool on) { s.set_active_set(on); },
          "Solve with the dual active set on the reduced QP (proxsuite where it does not end "
          "solved); False: proxsuite always.")
      .def_prop_ro("active_set_solved", &ControlStep::active_set_solved,
                   "Whether the last solve was the dual active set's.")
      .def_prop_ro("status", &ControlStep::status)
      .def_prop_ro("iterations", &ControlStep::iterations)
      .def_prop_ro("primal_residual", &ControlStep::primal_residual)
      .def_prop_ro("error", &ControlStep::error)
      .def_prop_ro("timings", [](ControlStep& s) {
        const auto& t = s.timings();
        return nb::make_tuple(t.kinematics, t.gamma, t.qp_update, t.solve);
      });
}
