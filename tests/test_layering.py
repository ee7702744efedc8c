"""Layer rule: the runtime imports numpy, pinocchio and proxsuite only (and the scene).

Checked twice: dynamically (a fresh interpreter imports ``multiarm_sca.runtime``, loads a model
file and steps a controller, then inspects ``sys.modules``) and statically (no module of
``runtime/`` imports a forbidden package, even lazily inside a function).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import multiarm_sca.runtime

FORBIDDEN = ("sklearn", "zarr", "joblib", "dask", "matplotlib", "scipy", "fcl", "mujoco", "mink")
FORBIDDEN_PROJECT = ("multiarm_sca.sampling", "multiarm_sca.learning", "multiarm_sca.sim")
# multiarm_sca_native: the project's own optional compiled evaluator (cpp/); coal: shipped
# with pinocchio (the exact near field)
ALLOWED_THIRD_PARTY = {"numpy", "pinocchio", "proxsuite", "coal", "multiarm_sca_native"}

SCRIPT = """
import json, sys, tempfile
import numpy as np
from multiarm_sca.scene import load_scene
from multiarm_sca.runtime import (
    GammaModel, ModelFile, SelfCollisionController, load_model, save_model,
)
scene = load_scene("panda-pair")
rng = np.random.default_rng(0)
Q = rng.uniform(scene.lower, scene.upper, size=(50, scene.n_active))
cols = scene.feature_columns(["left", "right"])
F = scene.features(Q)[:, cols]
mf = ModelFile(
    support_vectors=F, coef=rng.normal(size=50), rbf_gamma=0.5, bias=1.0, offset=0.0,
    feature_mean=np.zeros(len(cols)), feature_scale=np.ones(len(cols)), feature_columns=cols,
    arms=("left", "right"), scene_fingerprint=scene.fingerprint,
    metadata={"feature_spec": scene.feature_spec()},
)
with tempfile.TemporaryDirectory() as tmp:
    model = load_model(save_model(tmp + "/m.npz", mf), scene)
ctrl = SelfCollisionController(scene, [model])
res = ctrl.step(scene.home, np.zeros((2, 3)))
assert res.status in ("solved", "fallback", "zero")
print(json.dumps(sorted(sys.modules)))
"""


def _top(name: str) -> str:
    return name.split(".", 1)[0]


def test_importing_and_stepping_the_runtime_loads_no_forbidden_module():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120, check=True
    )
    modules = json.loads(out.stdout.strip().splitlines()[-1])
    bad = [m for m in modules if _top(m) in FORBIDDEN or m.startswith(FORBIDDEN_PROJECT)]
    assert bad == []
    assert "multiarm_sca.runtime.controller" in modules and "proxsuite" in modules


def test_runtime_sources_import_only_allowed_packages():
    root = Path(multiarm_sca.runtime.__file__).parent
    stdlib = set(sys.stdlib_module_names)
    offenders = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = _top(name)
                if name.startswith(FORBIDDEN_PROJECT) or (
                    top not in stdlib and top not in ALLOWED_THIRD_PARTY and top != "multiarm_sca"
                ):
                    offenders.append(f"{path.relative_to(root)}: {name}")
    assert offenders == []
