"""The compiled evaluator (cpp/, module multiarm_sca_native) and the numpy path agree, on the
shared vectors of cpp/tests/vectors and on GammaModel; the C++ tests run under CTest."""

from __future__ import annotations

import os
import platform
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from _native_vectors import MODELS, reference, write_corrupt
from _runtime_helpers import synthetic_model_file
from _tolerance import assert_sums_close, sum_tolerance
from multiarm_sca.runtime import native
from multiarm_sca.runtime.gamma import GammaModel
from multiarm_sca.runtime.model_file import read_model_file
from multiarm_sca.scene.distances import with_distances
from multiarm_sca.scene.inputs import ModelInput

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "cpp" / "tests" / "vectors"
needs_native = pytest.mark.skipif(not native.available(), reason="multiarm_sca_native not built")


def _vectors(name: str) -> dict[str, np.ndarray]:
    with np.load(VECTORS / f"{name}.vectors.npz") as npz:
        return {k: npz[k] for k in npz.files}


def _rel(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))


@pytest.mark.parametrize("name", MODELS)
def test_committed_vectors_are_the_python_truth(panda_pair, name):
    """The committed expected values are what the current numpy evaluator and the defining
    formula give on the committed inputs (so the C++ tests check against today's Python)."""
    mf = read_model_file(VECTORS / f"{name}.npz")
    v = _vectors(name)
    g, grad = reference(mf, v["psi"])
    assert _rel(g, v["gamma_psi"]) < 1e-12 and _rel(grad, v["grad_psi"]) < 1e-12
    model = GammaModel(
        panda_pair, replace(mf, scene_fingerprint=panda_pair.fingerprint), native=False
    )
    n_q = v["grad_q"].shape[1]
    for i, phi in enumerate(v["phi"]):
        jac = v["jac"][i].reshape(len(phi), n_q)
        # the committed values were computed on another machine: equal to the rounding bound
        # of the sums behind them (tests/_tolerance.py), Σ|cᵢ|kᵢ over the support vectors and
        # the chain rule over the features
        n_sv = int(np.count_nonzero(mf.coef))
        value, grad_q = model.gamma_and_grad_from_features(phi, jac, precision="float64")
        tol_g = 4 * sum_tolerance(n_sv + len(phi), max(1.0, v["terms"][i]))
        assert abs(value - v["gamma_q"][i]) <= tol_g
        assert_sums_close(grad_q, v["grad_q"][i], n_sv * len(phi), what="∇Γ float64",
                          magnitude=np.abs(v["grad_q"][i]).max() + v["terms"][i])  # fmt: skip
        value32, grad32 = model.gamma_and_grad_from_features(phi, jac, precision="float32")
        tol32 = 4 * sum_tolerance(n_sv + len(phi), max(1.0, v["terms"][i]), np.float32)
        assert abs(value32 - v["gamma_q32"][i]) <= tol32
        assert_sums_close(grad32, v["grad_q32"][i], n_sv * len(phi), dtype=np.float32,
                          magnitude=np.abs(v["grad_q32"][i]).max() + v["terms"][i],
                          what="∇Γ float32")  # fmt: skip
    psi = ModelInput(
        mf.feature_columns, mf.distance_pairs, len(v["phi"][0]), mf.proximity_length
    ).batch(v["phi"])
    np.testing.assert_allclose(psi[:-2], v["psi"][:-2], rtol=0, atol=1e-15)


def test_corrupted_files_are_refused_by_python_as_listed(tmp_path):
    """The corrupted files, written afresh, are refused with the listed problems; the committed
    list is the same."""
    cases = write_corrupt(tmp_path, VECTORS / "corrupt" / "good.npz")
    listed = (VECTORS / "corrupt" / "expected.tsv").read_text().splitlines()
    assert [f"{f}\t{e}" for f, e in cases] == listed


@needs_native
@pytest.mark.parametrize("name", MODELS)
def test_native_agrees_with_the_shared_vectors(name):
    """C++ through Python: 1e-9 relative in float64; float32 within its stated bounds (Γ within
    1e-6·max(1, Σ|cᵢ|kᵢ), ∇Γ within 1e-4 of its largest entry) and where Python uses it."""
    mf = read_model_file(VECTORS / f"{name}.npz")
    ev = native.NativeGamma(mf)
    assert ev.n_support == int(np.count_nonzero(mf.coef))
    v = _vectors(name)
    for i, psi in enumerate(v["psi"]):
        g, grad = ev.gamma_psi(psi)
        assert abs(g - v["gamma_psi"][i]) <= 1e-9 * max(1.0, abs(v["gamma_psi"][i]))
        assert _rel(grad, v["grad_psi"][i]) <= 1e-9
    n_q = v["grad_q"].shape[1]
    out = np.empty(n_q)
    for i, phi in enumerate(v["phi"]):
        jac = v["jac"][i].reshape(len(phi), n_q)
        g = ev.gamma_and_grad(phi, jac, out, float32=False)
        assert abs(g - v["gamma_q"][i]) <= 1e-9 * max(1.0, abs(v["gamma_q"][i]))
        assert np.abs(out - v["grad_q"][i]).max() <= 1e-9 * np.abs(v["grad_q"][i]).max()
        assert ev.gamma(phi, False) == g
        g32 = ev.gamma_and_grad(phi, jac, out, float32=True)
        assert ev.last_used_float32 == bool(v["used32"][i])
        assert abs(g32 - v["gamma_q"][i]) <= 1e-6 * max(1.0, v["terms"][i])
        assert np.abs(out - v["grad_q"][i]).max() <= 1e-4 * np.abs(v["grad_q"][i]).max()


@needs_native
def test_native_reader_reads_and_refuses_as_python():
    """The C++ reader gives Python's fields for every model and refuses every corrupted or
    foreign file with the problem Python gives (the message names the file)."""
    mod = native.module()
    for name in MODELS:
        py = read_model_file(VECTORS / f"{name}.npz")
        cpp = mod.read_model_file(str(VECTORS / f"{name}.npz"))
        assert cpp["format_version"] == py.format_version
        for key in ("support_vectors", "coef", "feature_mean", "feature_scale"):
            np.testing.assert_array_equal(cpp[key], getattr(py, key))
        np.testing.assert_array_equal(cpp["feature_columns"], py.feature_columns)
        np.testing.assert_array_equal(cpp["distance_pairs"], py.distance_pairs.reshape(-1, 2))
        assert (cpp["rbf_gamma"], cpp["bias"], cpp["offset"]) == (py.rbf_gamma, py.bias, py.offset)
        assert cpp["arms"] == py.arms and cpp["scene_fingerprint"] == py.scene_fingerprint
    lines = (VECTORS / "corrupt" / "expected.tsv").read_text().splitlines()
    assert len(lines) >= 20
    for line in lines:
        fname, expect = line.split("\t")
        with pytest.raises(ValueError) as info:
            mod.read_model_file(str(VECTORS / "corrupt" / fname))
        assert str(info.value).startswith(f"model file {fname}: {expect}"), str(info.value)
    with pytest.raises(ValueError, match="does not match the scene"):
        mod.Evaluator.from_file(str(VECTORS / "points.npz"), "not-this-scene")


@needs_native
@pytest.mark.parametrize("distances", [False, True])
def test_gamma_model_compiled_and_numpy_paths_agree(panda_pair, rng, distances):
    """GammaModel with the compiled path and with numpy: Γ and ∇Γ from q and from features to
    1e-9 (float64) and within the float32 bounds; batches stay numpy."""
    mf = synthetic_model_file(panda_pair, rng, n_sv=300)
    if distances:
        pairs = panda_pair.distance_pairs(["left", "right"])
        Q = rng.uniform(panda_pair.lower, panda_pair.upper, size=(300, panda_pair.n_active))
        F = with_distances(panda_pair.features(Q)[:, mf.feature_columns], pairs)
        mean, scale = F.mean(axis=0), F.std(axis=0) + 0.05
        mf = replace(
            mf,
            support_vectors=(F - mean) / scale,
            feature_mean=mean,
            feature_scale=scale,
            distance_pairs=pairs,
        )
    compiled = GammaModel(panda_pair, mf, native=True)
    numpy_ = GammaModel(panda_pair, mf, native=False)
    assert compiled._native is not None and numpy_._native is None
    for q in rng.uniform(panda_pair.lower, panda_pair.upper, size=(20, panda_pair.n_active)):
        g, grad = compiled.gamma_and_grad(q)
        g_np, grad_np = numpy_.gamma_and_grad(q)
        assert abs(g - g_np) <= 1e-9 * max(1.0, abs(g_np))
        assert np.abs(grad - grad_np).max() <= 1e-9 * np.abs(grad_np).max()
        assert compiled.gamma(q) == g
        g32, grad32 = compiled.gamma_and_grad(q, precision="float32")
        g32_np, grad32_np = numpy_.gamma_and_grad(q, precision="float32")
        assert abs(g32 - g_np) <= 1e-5 * max(1.0, abs(g_np))
        assert np.abs(grad32 - grad_np).max() <= 1e-4 * np.abs(grad_np).max()
        assert abs(g32 - g32_np) <= 1e-5 * max(1.0, abs(g_np))
        assert np.abs(grad32 - grad32_np).max() <= 1e-4 * np.abs(grad_np).max()
    Q = rng.uniform(panda_pair.lower, panda_pair.upper, size=(5, panda_pair.n_active))
    np.testing.assert_array_equal(compiled.gamma_batch(Q), numpy_.gamma_batch(Q))
    # a Fortran-ordered Jacobian and a strided φ give the same values (converted on the way)
    kin = panda_pair.kinematics()
    kin.update(Q[0], jacobians=True)
    phi, jac = kin.features(), kin.feature_jacobian()
    out = np.empty(panda_pair.n_active)
    value = compiled.gamma_and_grad_from_features(phi, np.asfortranarray(jac), out)[0]
    assert value == compiled.gamma_and_grad_from_features(phi.copy(), jac.copy())[0]


def test_switches_select_the_path(panda_pair, rng, monkeypatch):
    """MULTIARM_SCA_NATIVE=0 and native=False give numpy; native=True without the extension
    is refused with ImportError naming it."""
    mf = synthetic_model_file(panda_pair, rng, n_sv=20)
    monkeypatch.setenv(native.ENV, "0")
    assert GammaModel.from_model_file(panda_pair, mf)._native is None
    monkeypatch.setenv(native.ENV, "1")
    assert (GammaModel.from_model_file(panda_pair, mf)._native is not None) == native.available()
    assert GammaModel(panda_pair, mf, native=False)._native is None
    monkeypatch.setattr(native, "_module", None)
    assert GammaModel.from_model_file(panda_pair, mf)._native is None  # falls back to numpy
    with pytest.raises(ImportError, match="multiarm_sca_native is not built"):
        GammaModel(panda_pair, mf, native=True)


def _cmake() -> str | None:
    return shutil.which("cmake")


@pytest.mark.skipif(_cmake() is None, reason="cmake not installed")
def test_cpp_tests_pass_under_ctest(tmp_path):
    """Configure and build the C++ tests of cpp/ and run CTest: the evaluator's tests, the
    kinematics and step (where proxsuite is found) and the near field in the step (and coal),
    and the installed package: find_package from the examples and a user project
    (cmake/test_find_package.cmake)."""
    gen = ["-G", "Ninja"] if shutil.which("ninja") else []
    build = tmp_path / "build"

    def run(*cmd):
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout}\n{proc.stderr}"
        return proc.stdout

    py = f"-DPython_EXECUTABLE={sys.executable}"
    opts = [py, "-DMULTIARM_SCA_BUILD_EXAMPLES=OFF"]
    run("cmake", "-S", ROOT / "cpp", "-B", build, *gen, *opts)
    run("cmake", "--build", build, "--parallel", "2")
    out = run("ctest", "--test-dir", build, "--output-on-failure", "-V")
    # 5 tests of the evaluator and the installed package; 5 of the kinematics, the step, its
    # limits, its joint-command filter and its QP solver where proxsuite is found, 1 of the
    # near field in the step where coal is found too; on x86-64 the vectors (and the step)
    # again under each copy of the kernel, skipped where the processor cannot run it
    x86 = platform.machine().lower() in ("x86_64", "amd64")
    counts = (8, 16, 17) if x86 else (5, 10, 11)
    found = re.search(r"100% tests passed, 0 tests failed out of (\d+)", out)
    assert found and int(found.group(1)) in counts, out[-2000:]
    if x86:
        assert "kernel copy: baseline (MULTIARM_SCA_KERNEL=baseline)" in out
    assert "ok: control_loop against the installed package" in out
    if "step_qp" in out:
        assert "ok: control_step against the installed package" in out
        assert re.search(r"dense QP: \d+ solved", out)
        assert re.search(r"filter: [1-9]\d* unchanged, [1-9]\d* solved", out)
    if "nearfield_step" in out:
        assert "ok: the near field through add_subdirectory" in out
        assert "ok: without coal the near field is refused" in out


SHIPPED = sorted((ROOT / "src" / "multiarm_sca" / "models").glob("*.npz"))


@needs_native
@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_native_reads_the_shipped_models_as_python(panda_pair, rng, path):
    """Every shipped model file: the C++ reader gives Python's arrays and checksum; on the
    panda-pair model the compiled and numpy paths agree to 1e-9 at random configurations."""
    py = read_model_file(path)
    cpp = native.module().read_model_file(str(path))
    for key in ("support_vectors", "coef", "feature_mean", "feature_scale", "feature_columns"):
        np.testing.assert_array_equal(cpp[key], getattr(py, key))
    np.testing.assert_array_equal(cpp["distance_pairs"], py.distance_pairs.reshape(-1, 2))
    assert cpp["scene_fingerprint"] == py.scene_fingerprint and len(cpp["checksum"]) == 64
    if py.scene_fingerprint != panda_pair.fingerprint:
        return
    compiled = GammaModel(panda_pair, py, native=True)
    numpy_ = GammaModel(panda_pair, py, native=False)
    for q in rng.uniform(panda_pair.lower, panda_pair.upper, size=(10, panda_pair.n_active)):
        g, grad = compiled.gamma_and_grad(q)
        g_np, grad_np = numpy_.gamma_and_grad(q)
        assert abs(g - g_np) <= 1e-9 * max(1.0, abs(g_np))
        assert np.abs(grad - grad_np).max() <= 1e-9 * max(1e-12, np.abs(grad_np).max())


#: the copies of the compiled Γ kernel on x86-64 (MULTIARM_SCA_KERNEL)
KERNEL_COPIES = ("avx512", "avx2", "baseline")
#: the numeric tests of the compiled path against numpy, rerun under each copy
FORCED = (
    "tests/test_native.py::test_native_agrees_with_the_shared_vectors",
    "tests/test_native.py::test_gamma_model_compiled_and_numpy_paths_agree",
    "tests/test_native_step.py::test_gamma_from_q_in_one_call_agrees_with_numpy",
    "tests/test_native_step.py::test_compiled_step_gives_the_python_velocity",
)


@needs_native
@pytest.mark.skipif(
    platform.machine().lower() not in ("x86_64", "amd64"), reason="one kernel copy off x86-64"
)
@pytest.mark.parametrize("copy", KERNEL_COPIES)
def test_numerics_hold_under_each_kernel_copy(copy):
    """The compiled path agrees with numpy with the kernel forced to each copy this processor
    runs (MULTIARM_SCA_KERNEL); a copy it cannot run is skipped, named."""
    env = {**os.environ, native.KERNEL_ENV: copy}
    probe = subprocess.run(
        [sys.executable, "-c", "from multiarm_sca.runtime import native; print(*native.kernel())"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert probe.returncode == 0, probe.stderr
    if probe.stdout.split()[0] != copy:
        pytest.skip(f"this processor does not run the {copy} copy: {probe.stdout.strip()}")
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *FORCED],
        capture_output=True, text=True, env=env, timeout=900, cwd=ROOT,
    )  # fmt: skip
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert re.search(r"\d+ passed", run.stdout) and "failed" not in run.stdout
