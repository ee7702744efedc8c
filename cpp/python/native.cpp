// Python bindings (nanobind) of the C++ Γ evaluator: module multiarm_sca_native, used by
// multiarm_sca.runtime.native. Arrays are taken without copies (float64, C-contiguous).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include "binding_util.hpp"
#include "multiarm_sca/gamma.hpp"

namespace nb = nanobind;
void register_clearance(nb::module_& mod);  // clearance_bindings.cpp

#ifdef MULTIARM_SCA_WITH_STEP
void register_step(nb::module_& mod);  // step_bindings.cpp: Kinematics, Step
#endif
using multiarm_sca::GammaEvaluator;
using multiarm_sca::ModelFile;
using multiarm_sca::Precision;

using Vec = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using OutVec = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using Mat = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using IVec = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using IMat = nb::ndarray<const int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

namespace {

using multiarm_sca_py::need;
using multiarm_sca_py::owned;

Precision precision(bool f32) { return f32 ? Precision::Float32 : Precision::Float64; }

nb::dict model_dict(const ModelFile& m) {
  nb::dict d;
  d["format_version"] = m.format_version;
  d["support_vectors"] = owned(m.support_vectors, {m.n_support, m.n_features});
  d["coef"] = owned(m.coef, {m.n_support});
  d["rbf_gamma"] = m.rbf_gamma;
  d["bias"] = m.bias;
  d["offset"] = m.offset;
  d["feature_mean"] = owned(m.feature_mean, {m.n_features});
  d["feature_scale"] = owned(m.feature_scale, {m.n_features});
  d["feature_columns"] = owned(m.feature_columns, {m.feature_columns.size()});
  d["distance_pairs"] = owned(m.distance_pairs, {m.n_pairs(), 2});
  d["proximity_length"] = m.proximity_length;
  d["arms"] = nb::make_tuple(m.arms[0], m.arms[1]);
  d["scene_fingerprint"] = m.scene_fingerprint;
  d["metadata"] = m.metadata;
  d["checksum"] = m.checksum;
  return d;
}

}  // namespace

void register_nearfield(nb::module_& mod);  // nearfield_bindings.cpp

NB_MODULE(multiarm_sca_native, mod) {
  register_nearfield(mod);
  mod.doc() = "Compiled Γ evaluator of multiarm-sca (see multiarm_sca.runtime.native)";
  mod.def(
      "kernel",
      [] {
        const auto& k = multiarm_sca::detail::kernel_choice();
        return nb::make_tuple(k.name, k.reason);
      },
      "(name, reason) of the Γ kernel's copy in use: avx512 | avx2 | baseline | neon");
  nb::exception<multiarm_sca::ModelFormatError>(mod, "ModelFormatError", PyExc_ValueError);
  register_clearance(mod);
#ifdef MULTIARM_SCA_WITH_STEP
  register_step(mod);
#endif

  mod.def(
      "read_model_file",
      [](const std::string& path) { return model_dict(multiarm_sca::read_model_file(path)); },
      nb::arg("path"),
      "Read and validate a model file with the C++ reader; its fields as a dict.");

  nb::class_<GammaEvaluator>(mod, "Evaluator")
      .def_static(
          "from_file",
          [](const std::string& path, const std::string& fingerprint) {
            return multiarm_sca::load_evaluator(path, fingerprint);
          },
          nb::arg("path"), nb::arg("fingerprint") = "",
          "Read a model file (checking its scene fingerprint if given) and build the evaluator.")
      .def(
          "__init__",
          [](GammaEvaluator* self, Mat sv, Vec coef, double rbf_gamma, double bias, double offset,
             Vec mean, Vec scale, IVec columns, IMat pairs, double proximity_length) {
            ModelFile m;
            m.n_support = sv.shape(0);
            m.n_features = sv.shape(1);
            need(coef.shape(0) == m.n_support, "coef must have one entry per support vector");
            need(mean.shape(0) == m.n_features && scale.shape(0) == m.n_features,
                 "feature_mean and feature_scale must have n_features entries");
            need(pairs.shape(1) == 2, "distance_pairs must have shape (k, 2)");
            need(proximity_length >= 0, "proximity_length must be >= 0");
            need(proximity_length > 0 ? pairs.shape(0) == m.n_features && pairs.shape(0) > 0
                                      : columns.shape(0) + pairs.shape(0) == m.n_features,
                 "feature_columns and distance_pairs must make n_features inputs");
            need(m.n_support > 0 && rbf_gamma > 0, "the model needs support vectors and rbf_gamma > 0");
            for (size_t k = 0; k < pairs.shape(0) * 2; ++k)
              need(pairs.data()[k] >= 0 && size_t(pairs.data()[k]) < columns.shape(0) / 3,
                   "distance_pairs index points outside the key points");
            for (size_t k = 0; k < columns.shape(0); ++k)
              need(columns.data()[k] >= 0, "feature_columns must be non-negative");
            for (size_t k = 0; k < m.n_features; ++k)
              need(scale.data()[k] > 0, "feature_scale must be > 0");
            m.support_vectors.assign(sv.data(), sv.data() + sv.size());
            m.coef.assign(coef.data(), coef.data() + coef.size());
            m.rbf_gamma = rbf_gamma;
            m.bias = bias;
            m.offset = offset;
            m.feature_mean.assign(mean.data(), mean.data() + mean.size());
            m.feature_scale.assign(scale.data(), scale.data() + scale.size());
            m.feature_columns.assign(columns.data(), columns.data() + columns.size());
            m.distance_pairs.assign(pairs.data(), pairs.data() + pairs.size());
            m.proximity_length = proximity_length;
            new (self) GammaEvaluator(m);
          },
          nb::arg("support_vectors"), nb::arg("coef"), nb::arg("rbf_gamma"), nb::arg("bias"),
          nb::arg("offset"), nb::arg("feature_mean"), nb::arg("feature_scale"),
          nb::arg("feature_columns"), nb::arg("distance_pairs"), nb::arg("proximity_length") = 0.0)
      .def_prop_ro("n_support", &GammaEvaluator::n_support)
      .def_prop_ro("n_features", &GammaEvaluator::n_features)
      .def_prop_ro("n_inputs", &GammaEvaluator::n_inputs)
      .def_prop_ro("float32_possible", &GammaEvaluator::float32_possible)
      .def_prop_ro("last_used_float32", &GammaEvaluator::last_used_float32)
      .def(
          "gamma",
          [](GammaEvaluator& e, Vec phi, bool f32) {
            need(int64_t(phi.shape(0)) > e.max_column(), "phi is shorter than the model's columns");
            return e.gamma_scene(phi.data(), nullptr, 0, nullptr, precision(f32));
          },
          nb::arg("phi"), nb::arg("float32") = false, "Γ from the scene features φ.")
      .def(
          "gamma_and_grad",
          [](GammaEvaluator& e, Vec phi, Mat jac, OutVec out, bool f32) {
            need(int64_t(phi.shape(0)) > e.max_column(), "phi is shorter than the model's columns");
            need(jac.shape(0) == phi.shape(0), "jac must have one row per feature of phi");
            need(out.shape(0) == jac.shape(1), "out must have one entry per column of jac");
            return e.gamma_scene(phi.data(), jac.data(), Eigen::Index(jac.shape(1)), out.data(),
                                 precision(f32));
          },
          nb::arg("phi"), nb::arg("jac"), nb::arg("out"), nb::arg("float32") = false,
          "Γ from φ and ∂φ/∂q (row-major); ∇Γ is written into out.")
      .def(
          "gamma_psi",
          [](GammaEvaluator& e, Vec psi, OutVec out, bool f32) {
            need(int64_t(psi.shape(0)) == e.n_features(), "psi must have n_features entries");
            need(int64_t(out.shape(0)) == e.n_features(), "out must have n_features entries");
            return e.gamma_psi(psi.data(), out.data(), precision(f32));
          },
          nb::arg("psi"), nb::arg("out"), nb::arg("float32") = false,
          "Γ and ∂Γ/∂ψ (into out) at the model input ψ.");
}
