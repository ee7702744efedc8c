"""The runtime install: ``pip install multiarm-sca`` (no extras) into a fresh virtual environment
from this checkout, then a control step from a shipped model, and no package of the other
layers installed.

The wheels of the runtime's dependencies are downloaded once into a wheelhouse
(``$MULTIARM_SCA_WHEELHOUSE``, default ``~/.cache/multiarm-sca/wheelhouse``) by ``pip download``
of the checkout itself, so it holds exactly what the checkout's metadata asks for; the fresh
environment is then installed from it with ``--no-index``: a dependency missing from the
metadata fails the install. Skipped, with the reason, when pip cannot reach the package index
(or with ``MULTIARM_SCA_SKIP_INSTALL_TEST=1``); ``pytest -m 'not install'`` deselects it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.install

ROOT = Path(__file__).resolve().parents[1]
#: distributions of the data, train, viz and bench layers (and the CLI's progress bars)
OTHER_LAYERS = (
    "scikit-learn",
    "zarr",
    "dask",
    "distributed",
    "joblib",
    "python-fcl",
    "matplotlib",
    "scipy",
    "tqdm",
    "pin-pink",
    "qpsolvers",
)
#: import names of the same
OTHER_MODULES = ("sklearn", "zarr", "dask", "distributed", "joblib", "fcl", "matplotlib", "scipy")
NETWORK_ERRORS = (
    "NewConnectionError",
    "Max retries exceeded",
    "Temporary failure in name resolution",
    "Network is unreachable",
    "No matching distribution found",
    "Could not find a version",
    "ConnectionError",
    "ReadTimeoutError",
)

SCRIPT = """
import json, sys
from importlib import metadata
import numpy as np
from multiarm_sca.runtime import SelfCollisionController, load_model
from multiarm_sca.scene import load_scene
scene = load_scene("panda-pair")
model = load_model("panda-pair", scene)
ctrl = SelfCollisionController(scene, [model])
q = scene.home.copy()
q[0] += 0.6
q[7] += 0.6
res = ctrl.step(q, np.array([[0.0, -0.1, 0.0], [0.0, 0.1, 0.0]]))
from multiarm_sca.runtime import NearField, native
near = SelfCollisionController(scene, [], near_field=NearField(scene), twist=True)
near_res = near.step(q, np.zeros((2, 6)))
installed = sorted({d.metadata["Name"].lower() for d in metadata.distributions()})
requires = {n: metadata.requires(n) or [] for n in ("proxsuite", "pin", "example-robot-data")}
print(json.dumps({
    "status": str(res.status), "qdot": res.qdot.tolist(), "gamma": res.gamma.tolist(),
    "n_support": model.n_support, "file": str(model.path),
    "native": native.available(), "near_compiled": near.compiled,
    "near_reason": near.compiled_reason, "near_status": str(near_res.status),
    "backend": near.backend,
    "installed": installed, "modules": sorted(sys.modules), "requires": requires,
}))
"""


def _run(cmd: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _base_python() -> str:
    """The interpreter this venv was made from (``sys.executable`` if it is not found)."""
    base = Path(sys.base_prefix) / "bin" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    return str(base) if base.exists() else sys.executable


@pytest.fixture(scope="module")
def runtime_env(tmp_path_factory) -> Path:
    if os.environ.get("MULTIARM_SCA_SKIP_INSTALL_TEST"):
        pytest.skip("MULTIARM_SCA_SKIP_INSTALL_TEST is set")
    default = Path.home() / ".cache" / "multiarm-sca" / "wheelhouse"
    wheelhouse = Path(os.environ.get("MULTIARM_SCA_WHEELHOUSE", default))
    wheelhouse.mkdir(parents=True, exist_ok=True)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    constraints = ["-c", str(ROOT / "constraints.txt")]
    # the checkout's runtime dependencies, and the build requirements of its wheel (the
    # compiled extension: buildsys/multiarm_sca_build.py)
    sys.path.insert(0, str(ROOT / "buildsys"))
    try:
        from multiarm_sca_build import NATIVE_REQUIRES
    finally:
        sys.path.pop(0)
    dl = _run([*pip, "download", "-q", *constraints, "-d", str(wheelhouse), str(ROOT),
               "setuptools>=77", "wheel", *NATIVE_REQUIRES])  # fmt: skip
    if dl.returncode:
        text = dl.stdout + dl.stderr
        if any(e in text for e in NETWORK_ERRORS):
            pytest.skip(f"pip cannot reach the package index: {text.strip().splitlines()[-1]}")
        pytest.fail(f"pip download of the checkout failed:\n{text[-3000:]}")
    env = tmp_path_factory.mktemp("runtime") / "venv"
    made = _run([_base_python(), "-m", "venv", str(env)], timeout=300)
    assert made.returncode == 0, made.stderr
    py = env / "bin" / "python"
    inst = _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                 "--no-index", "--find-links", str(wheelhouse), str(ROOT)])  # fmt: skip
    assert inst.returncode == 0, f"runtime install failed:\n{(inst.stdout + inst.stderr)[-3000:]}"
    return env


def test_runtime_install_steps_a_shipped_model_without_the_other_layers(runtime_env):
    out = _run([str(runtime_env / "bin" / "python"), "-c", SCRIPT], timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["status"] in ("solved", "fallback") and len(r["qdot"]) == 14
    assert r["gamma"][0] > 1.0 and r["n_support"] > 0
    assert "site-packages/multiarm_sca/models/" in r["file"]  # package data, not the checkout
    # `pip install .` builds the extension with the control step and the near field
    assert r["native"], r["backend"]
    assert r["near_compiled"], r["near_reason"]
    assert r["near_status"] == "solved" and r["backend"].startswith("compiled step")
    # proxsuite's own metadata requires scipy; the runtime never imports it (below)
    allowed = {"scipy"} if any(q.startswith("scipy") for q in r["requires"]["proxsuite"]) else set()
    installed = set(r["installed"])
    assert {"numpy", "pin", "proxsuite", "example-robot-data", "multiarm-sca"} <= installed
    assert sorted((installed & set(OTHER_LAYERS)) - allowed) == []
    imported = {m.split(".")[0] for m in r["modules"]}
    assert sorted(imported & set(OTHER_MODULES)) == []


def test_runtime_install_cli_names_the_missing_extra(runtime_env):
    exe = str(runtime_env / "bin" / "multiarm-sca")
    version = _run([exe, "--version"], timeout=120)
    assert version.returncode == 0 and version.stdout.strip().startswith("multiarm-sca 0.")
    helped = _run([exe, "train", "--help"], timeout=120)
    assert helped.returncode == 0 and "--dataset" in helped.stdout
    for argv, extra in (
        (["train", "--dataset", "d.zarr", "--out", "m.npz"], "train"),
        (["dataset", "info", "d.zarr"], "data"),
        (["modulation", "demo"], "viz"),
    ):
        res = _run([exe, *argv], timeout=120)
        assert res.returncode == 1, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and f"needs the [{extra}] extra" in lines[0], res.stderr
        assert f"pip install 'multiarm-sca[{extra}]'" in lines[0]
    shown = _run([exe, "scene", "list"], timeout=120)
    assert shown.returncode == 0 and "panda-pair" in shown.stdout
