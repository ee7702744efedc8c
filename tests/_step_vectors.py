"""Test vectors of the compiled kinematics and control step, shared by Python and C++.

    .venv/bin/python tests/_step_vectors.py cpp/tests/vectors     # (re)write DIR/step/

Writes into ``DIR/step/``:

* ``SCENE.kinematics.npz`` (``panda-pair``; ``baxter-arms``, whose joint order differs from
  Pinocchio's): the kinematic tree (the arrays of ``runtime.native_step.kinematic_tree``,
  ``n_points`` as a 0-d array), ``q`` (N, n) random configurations and Pinocchio's (the scene
  kinematics') ``phi`` (N, n_feat), ``jac`` (N, n_feat·n, row-major), ``task_pos``
  (N, n_arms·3) and ``task_jac`` (N, n_arms·6·n: linear then angular rows per arm); for
  panda-pair also, for the models ``points`` and ``distances`` of ``DIR``
  (tests/_native_vectors.py), the numpy evaluator's ``gamma_MODEL`` (N,) and ``grad_MODEL``
  (N, n) at q (float64).
* ``limits.npz``: the step with the acceleration and jerk limits along a closed loop from
  rest (:func:`limited_step_vectors`).
* ``panda-pair.step.npz``: the step scene file of panda-pair (``save_step_scene``).
* ``step.npz``: the control step of panda-pair with both models (float64, proxsuite's
  eps_abs 1e-12, each row solved from scratch): the step's settings (``lower``, ``upper``,
  ``velocity``, ``kappa``, ``W``, ``rho``, ``k``, ``delta``, ``push_fraction``, ``eps_abs``),
  ``q`` (N, n), ``xdot`` (N, 2·3), and the Python step's ``qdot`` (N, n), ``gamma`` (N, 2) and
  ``u`` (N, 2) (the Γ rows' bounds), all rows solved.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from multiarm_sca.runtime.controller import SelfCollisionController
from multiarm_sca.runtime.gamma import GammaModel
from multiarm_sca.runtime.model_file import read_model_file
from multiarm_sca.runtime.native_step import kinematic_tree, save_step_scene
from multiarm_sca.scene import load_scene

SCENES = {"panda-pair": "panda-pair", "baxter-arms": "examples/scenes/baxter-arms.toml"}
N_ROWS = 10
SEED = 20261217
STEP_MODELS = ("points", "distances")


def _save(path: Path, arrays: dict) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def models(scene, folder: Path) -> list[GammaModel]:
    """The models of the shared Γ vectors, for ``scene`` (numpy evaluator)."""
    out = []
    for name in STEP_MODELS:
        mf = read_model_file(folder / f"{name}.npz")
        out.append(
            GammaModel(scene, replace(mf, scene_fingerprint=scene.fingerprint), native=False)
        )
    return out


def kinematics_vectors(scene, rng, gamma_models=()) -> dict[str, np.ndarray]:
    """The tree of ``scene`` and Pinocchio's kinematics (and the models' Γ) at random q."""
    tree = kinematic_tree(scene)
    arrays = {k: np.asarray(v) for k, v in tree.items()}
    Q = rng.uniform(scene.lower, scene.upper, size=(N_ROWS, scene.n_active))
    kin = scene.kinematics()
    rows: dict[str, list] = {k: [] for k in ("phi", "jac", "task_pos", "task_jac")}
    for q in Q:
        kin.update(q, jacobians=True)
        rows["phi"].append(kin.features().copy())
        rows["jac"].append(kin.feature_jacobian().ravel().copy())
        rows["task_pos"].append(kin.task_positions().ravel())
        rows["task_jac"].append(kin.task_jacobians(True).ravel().copy())
    arrays.update({k: np.asarray(v) for k, v in rows.items()}, q=Q)
    for name, model in zip(STEP_MODELS, gamma_models, strict=False):
        values = [model.gamma_and_grad(q, "float64") for q in Q]
        arrays[f"gamma_{name}"] = np.array([v[0] for v in values])
        arrays[f"grad_{name}"] = np.array([v[1] for v in values])
    return arrays


def step_vectors(scene, gamma_models, rng) -> dict[str, np.ndarray]:
    """The Python step's q̇ at random states (see the module docstring)."""
    ctrl = SelfCollisionController(
        scene, gamma_models, dt=0.002, precision="float64", eps_abs=1e-12, native=False,
        limits=False,
    )  # fmt: skip
    b = ctrl.bounds
    out: dict[str, list] = {k: [] for k in ("q", "xdot", "qdot", "gamma", "u")}
    while len(out["q"]) < N_ROWS:
        q = rng.uniform(scene.lower, scene.upper)
        xdot = rng.normal(size=(2, 3)) * 0.3
        ctrl.reset()
        res = ctrl.step(q, xdot)
        if res.status != "solved":
            continue
        for k, v in (("q", q), ("xdot", xdot.ravel()), ("qdot", res.qdot), ("gamma", res.gamma)):
            out[k].append(v)
        out["u"].append(ctrl._qp.u[: len(gamma_models)].copy())
    arrays = {k: np.asarray(v) for k, v in out.items()}
    s = ctrl.barrier
    arrays.update(
        lower=b.lower, upper=b.upper, velocity=b.velocity_limit, kappa=b.kappa,
        W=ctrl._qp.H[: scene.n_active, : scene.n_active].copy(), rho=np.array(ctrl.rho),
        k=np.array(s.k), delta=np.array(s.delta), push_fraction=np.array(s.push_fraction),
        eps_abs=np.array(1e-12),
    )  # fmt: skip
    return arrays


#: steps of the limited run (limits.npz)
N_LIMITED = 80


def limited_step_vectors(scene, gamma_models, rng) -> dict[str, np.ndarray]:
    """The Python step with the acceleration and jerk limits along a closed loop from rest:
    per step the state it starts from (``qdot_prev``, ``acc_prev``), ``q``, ``xdot`` and its
    ``qdot`` and Γ rows' bounds ``u``, warm started as in a control loop; the settings of
    :func:`step_vectors` plus ``acceleration``, ``jerk``, ``dt``, ``brake``. Only steps that
    the first solve answers (no relaxed re-solve) are kept as rows (``keep``)."""
    ctrl = SelfCollisionController(
        scene, gamma_models, dt=0.002, precision="float64", eps_abs=1e-12, native=False
    )
    m = ctrl.motion
    assert m is not None
    out: dict[str, list] = {
        k: [] for k in ("q", "xdot", "qdot", "u", "qdot_prev", "acc_prev", "keep")
    }
    q = 0.5 * (scene.lower + scene.upper) + 0.2 * rng.uniform(-1, 1, scene.n_active)
    xdot = rng.normal(size=(2, 3)) * 0.3
    for k in range(N_LIMITED):
        if k % 20 == 0:
            xdot = rng.normal(size=(2, 3)) * (0.3 if k < 40 else 3.0)
        prev, acc = ctrl.previous_command
        res = ctrl.step(q, xdot)
        keep = res.status == "solved" and "without" not in res.solver
        for key, v in (("q", q), ("xdot", xdot.ravel()), ("qdot", res.qdot),
                       ("qdot_prev", prev), ("acc_prev", acc), ("keep", float(keep))):  # fmt: skip
            out[key].append(v)
        out["u"].append(ctrl._qp.u[: len(gamma_models)].copy())
        q = np.clip(q + 0.002 * res.qdot, scene.lower, scene.upper)
    arrays = {k: np.asarray(v) for k, v in out.items()}
    b, s = ctrl.bounds, ctrl.barrier
    arrays.update(
        lower=b.lower, upper=b.upper, velocity=b.velocity_limit, kappa=b.kappa,
        W=ctrl._qp.H[: scene.n_active, : scene.n_active].copy(), rho=np.array(ctrl.rho),
        k=np.array(s.k), delta=np.array(s.delta), push_fraction=np.array(s.push_fraction),
        eps_abs=np.array(1e-12), acceleration=m.acceleration, jerk=m.jerk, dt=np.array(m.dt),
        brake=np.array(s.brake),
    )  # fmt: skip
    return arrays


def write_limits(folder: Path) -> None:
    """Write ``folder/step/limits.npz`` (:func:`limited_step_vectors`)."""
    scene = load_scene("panda-pair")
    rng = np.random.default_rng(SEED + 1)
    _save(folder / "step" / "limits.npz", limited_step_vectors(scene, models(scene, folder), rng))


def write_all(folder: Path) -> None:
    """Write the vectors of the module docstring into ``folder/step``."""
    out = folder / "step"
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(SEED)
    for key, name in SCENES.items():
        scene = load_scene(name)
        gm = models(scene, folder) if key == "panda-pair" else []
        _save(out / f"{key}.kinematics.npz", kinematics_vectors(scene, rng, gm))
    scene = load_scene("panda-pair")
    _save(out / "step.npz", step_vectors(scene, models(scene, folder), rng))
    save_step_scene(scene, out / "panda-pair.step.npz")
    write_limits(folder)


if __name__ == "__main__":
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "cpp/tests/vectors")
    if sys.argv[2:] == ["limits"]:
        write_limits(folder)
    else:
        write_all(folder)
