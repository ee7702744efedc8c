"""Test vectors of the exact near field inside the compiled control step
(``cpp/include/multiarm_sca/nearfield_step.hpp``), shared by Python and C++.

    .venv/bin/python tests/_nearfield_step_vectors.py cpp/tests/vectors   # (re)write the file

Writes ``DIR/step/nearfield_step.npz``: the Python step (``SelfCollisionController``,
``native=False``, with ``NearField(native=False)``: Pinocchio's kinematics and coal's Python
bindings) of panda-pair along a closed-loop path that drives the two hands into each other,
each step solved from scratch (proxsuite's eps_abs 1e-12, GJK tolerance 1e-12):

* the near field: ``hull_points`` (Σk, 3) and ``hull_sizes`` (n_hulls,) (the vertices each hull
  is built from), ``centres``, ``radii``, ``pairs``, ``pair_arm``, ``support``, ``perm``,
  ``activation``, ``max_rows`` (:meth:`NearField.evaluator_arrays`), ``gjk_tolerance``,
  ``gjk_max_iterations``, ``cached_guess`` (0: every GJK from the same start), ``fade`` and
  ``witness_smoothing`` [m]; ``hull_joint``, ``hull_placement``
  (:meth:`NearField.hull_frames`), ``pair_margin`` (per arm pair [m]) and ``row`` (the first
  near-field row of the QP);
* the step's settings as in ``step.npz`` (tests/_step_vectors.py; no Γ model, twist tasks);
* per step i: ``q`` (N, n), ``xdot`` (N, 2·6), and the Python step's ``count`` (N,) near-field
  rows, ``distance`` (N, max_rows), ``grad`` (N, max_rows·n), ``pair`` (N, max_rows), the
  QP rows ``C`` (N, max_rows·n) and ``u`` (N, max_rows) of the near field (inactive rows: zero,
  bound 1) and ``qdot`` (N, n); every step solved. (2-D arrays, rows row-major: the C++ reader
  reads no more dimensions.)

The C++ test replays the q in order (the near field's cached bound sees the same history).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from multiarm_sca.runtime.controller import SelfCollisionController
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import load_scene
from multiarm_sca.sim.scenarios import ScenarioBuilder, close_work_episode

N_STEPS = 60
#: q advances by this many control periods per recorded step (reaches contact in N_STEPS)
STRIDE = 6.0
FILE = "nearfield_step.npz"


def _hands_together(kin, q: np.ndarray) -> np.ndarray:
    """Twists that drive the two hands into each other at 0.3 m/s (and turn them)."""
    kin.update(q)
    p = kin.task_positions()
    x = np.zeros((2, 6))
    u = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    x[0, :3], x[1, :3] = 0.3 * u, -0.3 * u  # [m/s]
    x[0, 5], x[1, 3] = 0.2, -0.2  # [rad/s]
    return x


def controller(scene, native: bool = False) -> SelfCollisionController:
    """The Python step with the Python near field (the truth of the vectors), or (``native``)
    the compiled step with the compiled near field."""
    nf = NearField(scene, native=native, activation=0.03)  # (as the vectors were written)
    nf.set_gjk(1e-12, 1000)
    return SelfCollisionController(
        scene, [], near_field=nf, margin=0.01, twist=True, dt=0.002, precision="float64",
        eps_abs=1e-12, native=native, limits=False,
    )  # fmt: skip


def replay(ctrl: SelfCollisionController, q: np.ndarray, xdot: np.ndarray) -> dict:
    """One step from scratch at (q, ẋ): the result and the near field's rows and state."""
    ctrl.reset()
    res = ctrl.step(q, xdot)
    st, rows = ctrl.near_field.state, ctrl._near_rows
    n = ctrl.scene.n_active
    return {
        "status": str(res.status), "qdot": res.qdot, "count": st.count,
        "distance": st.distance.copy(), "grad": st.grad.ravel().copy(), "pair": st.pair.copy(),
        "C": ctrl._qp.C[rows, :n].ravel().copy(), "u": ctrl._qp.u[rows].copy(),
    }  # fmt: skip


def path_vectors() -> dict[str, np.ndarray]:
    """The arrays of the module docstring."""
    scene = load_scene("panda-pair")
    ctrl = controller(scene)
    nf = ctrl.near_field
    assert nf is not None
    kin = scene.kinematics()
    q = close_work_episode(ScenarioBuilder(scene), 0).q0
    keys = ("q", "xdot", "qdot", "count", "distance", "grad", "pair", "C", "u")
    out: dict[str, list] = {k: [] for k in keys}
    for _ in range(N_STEPS):
        x = _hands_together(kin, q)
        r = replay(ctrl, q, x)
        if r["status"] != "solved":
            raise RuntimeError(f"the path's step is {r['status']}")
        out["q"].append(q.copy())
        out["xdot"].append(x.ravel())
        for k in keys[2:]:
            out[k].append(r[k])
        q = np.clip(q + STRIDE * ctrl.dt * r["qdot"], scene.lower, scene.upper)
    arrays = {k: np.asarray(v) for k, v in out.items()}
    ev = nf.evaluator_arrays()
    hulls = ev.pop("hulls")
    joints, placement = nf.hull_frames()
    req = nf.geom_data.distanceRequests[0]
    b, s = ctrl.bounds, ctrl.barrier
    n = scene.n_active
    arrays.update(
        hull_points=np.concatenate(hulls), hull_sizes=np.array([len(h) for h in hulls]),
        **{k: np.asarray(v) for k, v in ev.items()},
        gjk_tolerance=np.array(float(req.gjk_tolerance)),
        gjk_max_iterations=np.array(int(req.gjk_max_iterations)),
        cached_guess=np.array(0), fade=np.array(nf.fade),
        witness_smoothing=np.array(nf.witness_smoothing), hull_joint=joints,
        hull_placement=placement, pair_margin=np.asarray(ctrl._pair_margin, dtype=float),
        row=np.array(ctrl._near_rows.start),
        lower=b.lower, upper=b.upper, velocity=b.velocity_limit, kappa=b.kappa,
        W=ctrl._qp.H[:n, :n].copy(), rho=np.array(ctrl.rho), k=np.array(s.k),
        delta=np.array(s.delta), push_fraction=np.array(s.push_fraction),
        eps_abs=np.array(1e-12),
    )  # fmt: skip
    return arrays


def write(folder: Path) -> Path:
    """Write ``folder/step/nearfield_step.npz``."""
    out = folder / "step" / FILE
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as fh:
        np.savez(fh, **path_vectors())
    return out


if __name__ == "__main__":
    write(Path(sys.argv[1] if len(sys.argv) > 1 else "cpp/tests/vectors"))
