"""The runtime install: ``pip install multiarm-sca`` (no extras) into a fresh virtual environment
from this checkout: its size, a control step of a scene of the user's own URDF, the CLI naming
the extra a command or a built-in scene needs, and no package of the other layers installed;
then with the ``robots`` extra (the robot descriptions of the built-in scenes), a control step
from a shipped model.

The wheels of the runtime's dependencies are downloaded once into a wheelhouse
(``$MULTIARM_SCA_WHEELHOUSE``, default ``~/.cache/multiarm-sca/wheelhouse``) by ``pip download``
of the checkout itself (with its ``robots`` extra), so it holds exactly what the checkout's
metadata asks for; the checkout's wheel is built once from it, and the fresh environments are
installed from it with ``--no-index``: a dependency missing from the metadata fails the
install. Skipped, with the reason, when pip cannot reach the package index (or with
``MULTIARM_SCA_SKIP_INSTALL_TEST=1``); ``pytest -m 'not install'`` deselects it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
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
#: largest disk use [MB] of a fresh virtual environment with the runtime install (no extra):
#: 636 MB measured with pin 4.1.0 (its cmeel-boost alone 185 MB of C++ headers), proxsuite
#: 0.8.0 (which requires scipy, 143 MB, never imported) and numpy 2.4.6 on Python 3.11; the
#: robots extra adds 439 MB, so an install that pulls it again fails this bound
LEAN_MAX_MB = 800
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


PIP = [sys.executable, "-m", "pip", "--disable-pip-version-check"]


def _run(cmd: list[str], timeout: float = 900) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _base_python() -> str:
    """The interpreter this venv was made from (``sys.executable`` if it is not found)."""
    base = Path(sys.base_prefix) / "bin" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    return str(base) if base.exists() else sys.executable


@pytest.fixture(scope="module")
def wheelhouse() -> Path:
    if os.environ.get("MULTIARM_SCA_SKIP_INSTALL_TEST"):
        pytest.skip("MULTIARM_SCA_SKIP_INSTALL_TEST is set")
    default = Path.home() / ".cache" / "multiarm-sca" / "wheelhouse"
    wheelhouse = Path(os.environ.get("MULTIARM_SCA_WHEELHOUSE", default))
    wheelhouse.mkdir(parents=True, exist_ok=True)
    constraints = ["-c", str(ROOT / "constraints.txt")]
    # the checkout's runtime dependencies with the robots extra, and the build requirements
    # of its wheel (the compiled extension: buildsys/multiarm_sca_build.py)
    sys.path.insert(0, str(ROOT / "buildsys"))
    try:
        from multiarm_sca_build import NATIVE_REQUIRES
    finally:
        sys.path.pop(0)
    dl = _run([*PIP, "download", "-q", *constraints, "-d", str(wheelhouse), f"{ROOT}[robots]",
               "setuptools>=77", "wheel", *NATIVE_REQUIRES])  # fmt: skip
    if dl.returncode:
        text = dl.stdout + dl.stderr
        if any(e in text for e in NETWORK_ERRORS):
            pytest.skip(f"pip cannot reach the package index: {text.strip().splitlines()[-1]}")
        pytest.fail(f"pip download of the checkout failed:\n{text[-3000:]}")
    return wheelhouse


@pytest.fixture(scope="module")
def checkout_wheel(wheelhouse, tmp_path_factory) -> Path:
    """The checkout's wheel (with the compiled extension), built once from the wheelhouse."""
    out = tmp_path_factory.mktemp("wheel")
    built = _run([*PIP, "wheel", "-q", "--no-deps", "--no-index", "--find-links",
                  str(wheelhouse), "-w", str(out), str(ROOT)])  # fmt: skip
    assert built.returncode == 0, f"wheel build failed:\n{(built.stdout + built.stderr)[-3000:]}"
    (wheel,) = out.glob("multiarm_sca-*.whl")
    return wheel


def _fresh_env(tmp_path_factory, name: str, requirement: str, wheelhouse: Path) -> Path:
    env = tmp_path_factory.mktemp(name) / "venv"
    made = _run([_base_python(), "-m", "venv", str(env)], timeout=300)
    assert made.returncode == 0, made.stderr
    py = env / "bin" / "python"
    inst = _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                 "--no-index", "--find-links", str(wheelhouse), requirement])  # fmt: skip
    text = (inst.stdout + inst.stderr)[-3000:]
    assert inst.returncode == 0, f"install of {requirement} failed:\n{text}"
    return env


@pytest.fixture(scope="module")
def lean_env(wheelhouse, checkout_wheel, tmp_path_factory) -> Path:
    """``pip install multiarm-sca``: the runtime, no extra."""
    return _fresh_env(tmp_path_factory, "lean", str(checkout_wheel), wheelhouse)


@pytest.fixture(scope="module")
def runtime_env(wheelhouse, checkout_wheel, tmp_path_factory) -> Path:
    """``pip install 'multiarm-sca[robots]'``: the runtime and the built-in scenes' robots."""
    return _fresh_env(tmp_path_factory, "robots", f"{checkout_wheel}[robots]", wheelhouse)


def _disk_mb(root: Path) -> float:
    """Disk usage [MB, 10⁶ bytes] of the files under ``root`` (allocated blocks, as ``du``;
    hard links counted once)."""
    seen: set[tuple[int, int]] = set()
    total = 0
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            st = os.lstat(os.path.join(folder, name))
            if (st.st_dev, st.st_ino) not in seen:
                seen.add((st.st_dev, st.st_ino))
                total += st.st_blocks * 512
    return total / 1e6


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


def test_runtime_install_cli_names_the_missing_extra(lean_env):
    exe = str(lean_env / "bin" / "multiarm-sca")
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


CELL_TOML = """
name = "own-cell"

[[robots]]
name = "r"
urdf = "{urdf}"

[[arms]]
name = "a"
robot = "r"
joints = ["slide_a"]
task_frame = "body_a"
feature_frames = ["body_a"]

[[arms]]
name = "b"
robot = "r"
joints = ["slide_b"]
task_frame = "body_b"
feature_frames = ["body_b"]
"""

CELL_SCRIPT = """
import json, sys
import numpy as np
from multiarm_sca.runtime import (
    CommandWatchdog, JointMap, JointState, NearField, SelfCollisionController, StatusHandler,
)
from multiarm_sca.scene import load_scene
scene = load_scene(sys.argv[1])
# a near field that brakes approaches of 0.4 m/s within the default acceleration limits
near = NearField(scene, activation=0.2)
ctrl = SelfCollisionController(scene, [], near_field=near, dt=0.002, approach_speed=0.4)
jmap, statuses, watchdog = JointMap(scene), StatusHandler(scene.n_active), CommandWatchdog(0.1)
q = np.array([0.3, 0.3])  # the bodies 0.2 m apart (they touch at x_a + x_b = 0.8)
out, closest = [], 0.0
for k in range(700):  # closing in at 0.2 m/s each, commands for 0.8 s, then none
    t = 0.002 * k
    if k < 400:
        watchdog.command(t)
    reading = JointState(["gripper", "b_slide_b", "a_slide_a"], np.array([0.0, q[1], q[0]]), t)
    qs = jmap.to_scene(reading)
    if watchdog.fresh(t):
        res = ctrl.step(qs, np.array([[0.2, 0.0, 0.0], [-0.2, 0.0, 0.0]]))
    else:
        res = watchdog.stop(ctrl, qs)
    qdot = statuses.handle(res, now=t)
    out.append(qdot.tolist())
    q = q + 0.002 * qdot
    closest = max(closest, float(q.sum()))
print(json.dumps({
    "joints": scene.joint_names, "counts": dict(statuses.counts), "q": q.tolist(),
    "qdot": out, "closest": closest, "compiled": ctrl.compiled, "stopping": watchdog.stopping,
    "at_rest": watchdog.at_rest, "modules": sorted(sys.modules),
}))
"""


def test_lean_runtime_install_size_without_the_robot_descriptions(lean_env):
    out = _run([str(lean_env / "bin" / "python"), "-c",
                "import json; from importlib import metadata; print(json.dumps(sorted("
                "{d.metadata['Name'].lower() for d in metadata.distributions()})))"])  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    installed = set(json.loads(out.stdout.strip().splitlines()[-1]))
    assert {"numpy", "pin", "proxsuite", "multiarm-sca"} <= installed
    assert "example-robot-data" not in installed
    share = "lib/python*/site-packages/cmeel.prefix/share/example-robot-data"
    assert not list(lean_env.glob(share))
    size = _disk_mb(lean_env)
    assert size <= LEAN_MAX_MB, f"the runtime install takes {size:.0f} MB (> {LEAN_MAX_MB})"


def test_lean_runtime_install_steps_a_cell_of_the_users_own_urdf(lean_env, tmp_path):
    """A scene TOML naming a URDF by its file path: no example-robot-data needed. Two bodies
    driven at each other stop short of contact (near field, compiled step); the loop helpers
    map the joints, and stop the bodies when the commands stop."""
    robots = tmp_path / "my robots"
    robots.mkdir()
    shutil.copy(ROOT / "tests" / "data" / "two_boxes.urdf", robots / "cell.urdf")
    scene_file = tmp_path / "cell.toml"
    scene_file.write_text(CELL_TOML.format(urdf=(robots / "cell.urdf").as_posix()))
    out = _run([str(lean_env / "bin" / "python"), "-c", CELL_SCRIPT, str(scene_file)], timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["joints"] == ["a/slide_a", "b/slide_b"] and r["compiled"]
    assert set(r["counts"]) <= {"solved", "fallback"} and r["counts"].get("solved", 0) > 0
    qdot = np.array(r["qdot"])
    assert qdot[:400].max() > 0.1  # they moved towards each other
    assert 0.7 < r["closest"] < 0.8  # up to the near field's margin, never touching
    assert r["stopping"] and r["at_rest"] and np.abs(qdot[-1]).max() <= 1e-9
    imported = {m.split(".")[0] for m in r["modules"]}
    assert sorted(imported & set(OTHER_MODULES)) == []


def test_lean_runtime_install_names_the_robots_extra_for_a_builtin_scene(lean_env):
    exe = str(lean_env / "bin" / "multiarm-sca")
    res = _run([exe, "scene", "show", "panda-pair"], timeout=120)
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "[robots] extra" in lines[0], res.stderr
    assert "pip install 'multiarm-sca[robots]'" in lines[0]
