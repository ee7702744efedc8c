"""How smooth the joint velocities of the near-field controller are on close work, against the
unconstrained controller on the same episodes.

    .venv/bin/python benchmarks/smooth_near_field.py [--episodes 30] [--controllers
        none,near-field] [--json out.json]

Close work on panda-pair (pose targets, twists, control period dt = 2 ms, margin 10 mm,
exact mesh ground truth; :func:`multiarm_sca.sim.close_work.run_pose_episode`). Every q̇ the
controller returns is recorded; per episode:

* peak acceleration ``max_k,j |q̇_k,j − q̇_k−1,j| / dt`` [rad/s²] (k ≥ 1: from the first
  command on);
* acceleration sign changes per joint per second: the signs of ``a_k,j = Δq̇/dt`` where
  ``|a| ≥ 0.1 rad/s²`` (smaller values are solver noise), the changes between consecutive such
  signs summed over the joints, divided by (joints × duration).

Controllers: ``none`` (no collision rows), ``near-field`` (the default near field),
``near-field-py`` (its numpy path), and ``near-field:opt=value,...`` with keyword arguments of
:class:`~multiarm_sca.runtime.nearfield.NearField` (e.g. ``near-field:fade=0``).
Reported: success (reached among the episodes the unconstrained controller reaches), contact
episodes, peak acceleration median / max, sign changes median / worst, step time median.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from multiarm_sca.bench.timing import load_average
from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ScenarioBuilder
from multiarm_sca.sim.close_work import run_pose_episode
from multiarm_sca.sim.episode import run_episode
from multiarm_sca.sim.scenarios import close_work_episode

DT = 0.002
MARGIN = 0.01
#: accelerations below this [rad/s²] carry no sign (solver noise)
ACCEL_FLOOR = 0.1


class Recorder:
    """A controller that records every q̇ it returns (for the acceleration statistics)."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        self.qdots: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(self.ctrl, name)

    def reset(self) -> None:
        self.ctrl.reset()
        self.qdots = []

    def step(self, q, xdot):
        res = self.ctrl.step(q, xdot)
        self.qdots.append(np.array(res.qdot, dtype=float))
        return res


def accel_stats(qdots: np.ndarray, dt: float = DT, floor: float = ACCEL_FLOOR) -> tuple:
    """(peak |Δq̇|/dt [rad/s²], acceleration sign changes per joint per second) of a (K, n)
    velocity trajectory (from its first q̇: the jump from rest to the DS's first command is
    the task's, not the constraint's)."""
    a = np.diff(qdots, axis=0) / dt
    peak = float(np.abs(a).max())
    changes = 0
    for j in range(a.shape[1]):
        s = np.sign(a[np.abs(a[:, j]) >= floor, j])
        changes += int(np.count_nonzero(s[1:] != s[:-1]))
    return peak, changes / (a.shape[1] * len(qdots) * dt)


def make(scene, spec: str, margin: float = MARGIN, twist: bool = True):
    """The controller of a name (see the module docstring)."""
    if spec == "none":
        return SelfCollisionController(scene, [], twist=twist)
    name, _, opts = spec.partition(":")
    kw: dict = {}
    for item in filter(None, opts.split(",")):
        k, _, v = item.partition("=")
        kw[k] = float(v)
    if name == "near-field-py":
        kw["native"] = False
    elif name != "near-field":
        raise SystemExit(f"unknown controller '{spec}'")
    nf = NearField(scene, **kw)
    return SelfCollisionController(scene, [], twist=twist, near_field=nf, margin=margin)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--controllers", default="none,near-field", help="separated by ; or ,")
    p.add_argument("--margin", type=float, default=MARGIN, help="clearance margin [m]")
    p.add_argument("--scenario", default="close-work", help="close-work or an adversarial one")
    p.add_argument("--json")
    args = p.parse_args()
    scene = load_scene("panda-pair")
    builder = ScenarioBuilder(scene)
    pose = args.scenario == "close-work"
    if pose:
        eps = [close_work_episode(builder, args.seed + i) for i in range(args.episodes)]
    else:
        eps = builder.episodes(args.scenario, args.episodes, seed=args.seed)
    names = [x.strip() for x in args.controllers.split(";" if ";" in args.controllers else ",")]
    if "none" not in names:
        names.insert(0, "none")
    res: dict = {}
    t0 = time.perf_counter()
    for name in names:
        rec = Recorder(make(scene, name, args.margin, twist=pose))
        rows = []
        for ep in eps:
            rec.reset()
            if pose:
                r = run_pose_episode(scene, rec, ep, dt=DT, ground_truth=builder.gt)
                out = (r.reached, r.contact_steps > 0, r.min_clearance, r.latency)
            else:
                sm = run_episode(scene, rec, ep, ground_truth=builder.gt).summary
                out = (sm["reached"], sm["collided"], sm["min_clearance"], sm["latency"])
            peak, flips = accel_stats(np.asarray(rec.qdots))
            rows.append(
                {
                    "seed": int(ep.seed),
                    "reached": bool(out[0]),
                    "contact": bool(out[1]),
                    "min_clearance_mm": 1e3 * float(out[2]),
                    "peak_accel": peak,
                    "sign_changes": flips,
                    "step_median_us": 1e6 * float(np.median(out[3])),
                }
            )
        res[name] = rows
        print(f"  {name}: {len(rows)} episodes ({time.perf_counter() - t0:.0f} s)", flush=True)
    ref = [r["reached"] for r in res["none"]]
    print(
        "\n| controller | success | contact episodes | min clearance [mm] | peak |Δq̇|/dt "
        "median / max [rad/s²] | sign changes /joint/s median / worst | step median [µs] |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, rows in res.items():
        base = [i for i, x in enumerate(ref) if x]
        ok = sum(rows[i]["reached"] for i in base) / max(1, len(base))
        pk = np.array([r["peak_accel"] for r in rows])
        fl = np.array([r["sign_changes"] for r in rows])
        st = np.array([r["step_median_us"] for r in rows])
        print(
            f"| {name} | {100 * ok:.0f} % of {len(base)} | {sum(r['contact'] for r in rows)} | "
            f"{min(r['min_clearance_mm'] for r in rows):.1f} | {np.median(pk):.1f} / "
            f"{pk.max():.1f} | {np.median(fl):.2f} / {fl.max():.2f} | {np.median(st):.0f} |"
        )
    print(f"\nwall time {time.perf_counter() - t0:.0f} s; load average {load_average()}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
