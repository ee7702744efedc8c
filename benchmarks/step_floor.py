"""The near-field control step by part, its floor, and its QP solvers side by side.

    .venv/bin/python benchmarks/step_floor.py [--episodes 3] [--json out.json]

On the states of near-field close-work episodes of panda-pair (hands 8–40 mm from contact,
twist targets at 3 /s; the states a near-field controller visits), the near-field controller
(margin 10 mm, compiled step), with the joint acceleration and jerk limits (the default) and
without them, steps every state in turn with the step's QP solved by the dual active set on
the reduced QP (the default, ``dense_qp.hpp``) and by proxsuite on the full QP (warm
started). Reported per solver: the step's wall time from
Python (median, p99), its parts as the compiled step times them (forward kinematics, the near
field's distances and rows, the QP's update, the solve), the rest (the Python around the
step: input checks, the command, the result), and the floor: the sum of the parts' medians
inside the compiled step, the time no wrapper can take away. Also the largest difference of
the two solvers' q̇ (they solve the same QP; proxsuite to its eps_abs).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from close_work import close_work_states
from multiarm_sca.bench.timing import gc_paused, machine_note
from multiarm_sca.runtime import NearField, SelfCollisionController
from multiarm_sca.scene import load_scene
from multiarm_sca.sim.scenarios import ScenarioBuilder

PARTS = ("kinematics", "near field", "QP update", "solve")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3, help="close-work episodes")
    parser.add_argument("--json", default=None, help="write the table's numbers as JSON")
    args = parser.parse_args()
    scene = load_scene("panda-pair")
    # with the joint limits (the default) and without them, each QP solver
    ctrls = {
        f"{solver}, limits {'on' if on else 'off'}": SelfCollisionController(
            scene, [], near_field=NearField(scene), twist=True, limits=on
        )
        for on in (True, False)
        for solver in ("dual active set", "proxsuite")
    }
    for c in ctrls.values():
        if not c.compiled:
            print(f"the compiled step is not available: {c.compiled_reason}")
            return 1
    for name, c in ctrls.items():
        if name.startswith("proxsuite"):
            c._native.impl.active_set = False
    print(machine_note())
    first = "dual active set, limits on"  # the default controller
    print(f"backend: {ctrls[first].backend}")
    driver = SelfCollisionController(scene, [], near_field=NearField(scene), twist=True)
    S = close_work_states(scene, ScenarioBuilder(scene), driver, args.episodes)
    times = {k: np.empty(len(S)) for k in ctrls}
    parts = {k: np.empty((len(S), len(PARTS))) for k in ctrls}
    qdots = {k: np.empty((len(S), scene.n_active)) for k in ctrls}
    near = np.empty(len(S))
    solved_by_active_set = 0
    with gc_paused():
        for i, (q, xd) in enumerate(S):
            for name, c in ctrls.items():
                t0 = time.perf_counter()
                res = c.step(q, xd)
                times[name][i] = time.perf_counter() - t0
                t = res.timings
                parts[name][i] = (t.kinematics, t.gamma, t.qp_update, t.solve)
                qdots[name][i] = res.qdot
                if name == first:
                    near[i] = res.near_pairs
                    solved_by_active_set += bool(c._native.impl.active_set_solved)
    out: dict = {"states": len(S), "near_pairs_mean": float(near.mean())}
    print(
        f"\n### near-field step, {len(S)} close-work states ({args.episodes} episodes; "
        f"{near.mean():.1f} exact pairs per state, {np.mean(near > 0):.0%} of states with "
        f"rows), µs\n"
    )
    print(
        "| QP solver | step median | step p99 | kinematics | near field | QP update | solve | "
        "Python around | floor (sum of parts) | step / floor |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in ctrls:
        med = 1e6 * np.median(times[name])
        p99 = 1e6 * np.percentile(times[name], 99)
        pm = 1e6 * np.median(parts[name], axis=0)
        floor = float(pm.sum())
        rest = 1e6 * np.median(times[name] - parts[name].sum(axis=1))
        print(
            f"| {name} | {med:.1f} | {p99:.1f} | "
            + " | ".join(f"{x:.1f}" for x in pm)
            + f" | {rest:.1f} | {floor:.1f} | {med / floor:.2f} |"
        )
        out[name] = {
            "median_us": med, "p99_us": p99, "floor_us": floor, "rest_us": rest,
            "parts_median_us": dict(zip(PARTS, pm.tolist(), strict=True)),
        }  # fmt: skip
    diff = float(np.abs(qdots[first] - qdots["proxsuite, limits on"]).max())
    share = solved_by_active_set / len(S)
    print(
        f"\nlargest |q̇(active set) − q̇(proxsuite)| {diff:.2e} rad/s; "
        f"{share:.1%} of the steps solved by the dual active set (the rest by proxsuite)"
    )
    out["qdot_difference"] = diff
    out["active_set_share"] = share
    print(machine_note())
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
