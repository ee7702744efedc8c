"""The joint-command filter against the step, on the same states, and its episodes' safety.

    .venv/bin/python benchmarks/filter.py [--episodes 20] [--safe 1000] [--json out.json]

1. **Safety**: ``--episodes`` joint-collide episodes of panda-pair (joint commands at up to
   the velocity limits towards a configuration in contact; the near-field controller, margin
   10 mm, limits on, compiled) run through ``ctrl.filter``: contacts (ground truth after
   every step), the smallest clearance, the steps within the acceleration and jerk limits.
2. **Safe commands**: ``--safe`` commands far from contact and within the limits from the
   previous command: the largest |output − input| (the filter returns a safe command
   unchanged).
3. **Cost**: on the states of the filtered episodes, in one interleaved loop, ``filter(q,
   q̇_des)`` and ``step(q, J(q) q̇_des)`` (the hand velocities the joint command makes) of two
   controllers of the same configuration (which call comes first alternates, three passes);
   median and p99 per call, and the ratio filter / step, compiled and Python.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from multiarm_sca.bench.timing import gc_paused, machine_note, stats_us
from multiarm_sca.runtime import NearField, SelfCollisionController
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ScenarioBuilder
from multiarm_sca.sim.episode import run_episode


def _controller(scene, native):
    return SelfCollisionController(scene, [], near_field=NearField(scene), native=native)


def safety(scene, builder, episodes: int) -> tuple[dict, list[np.ndarray]]:
    ctrl = _controller(scene, None)
    contacts, worst, within, steps, states = 0, np.inf, 0.0, 0, []
    for seed in range(episodes):
        ctrl.reset()
        ep = builder.episode("joint-collide", seed)
        rec = run_episode(scene, ctrl, ep, ground_truth=builder.gt)
        contacts += int(rec.summary["collided"])
        worst = min(worst, rec.summary["min_clearance"])
        m = rec.summary["motion"]
        within += m["steps_within_limits"]
        steps += m["steps"]
        states.append(np.stack([rec.q[:-1].T, rec.qdot.T], axis=0))
    return {
        "episodes": episodes,
        "episodes_with_contact": contacts,
        "min_clearance_mm": 1e3 * worst,
        "steps_within_limits": within / steps,
    }, states


def safe_commands(scene, builder, count: int) -> float:
    ctrl = _controller(scene, None)
    rng = np.random.default_rng(7)
    worst = 0.0
    done = 0
    while done < count:
        q = builder.gt.free_configuration(rng, 0.15)
        v = 0.05 * scene.velocity_limit * rng.uniform(-1, 1, scene.n_active)
        ctrl.reset(v)
        for _ in range(20):
            cmd = v + 1e-4 * rng.uniform(-1, 1, scene.n_active)
            res = ctrl.filter(q, cmd)
            worst = max(worst, float(np.max(np.abs(res.qdot - cmd))))
            q = q + ctrl.dt * res.qdot
            v = cmd
            done += 1
    return worst


def cost(scene, states: list[np.ndarray], native, repeats: int = 3) -> dict:
    filt, step = _controller(scene, native), _controller(scene, native)
    kin = scene.kinematics()
    tf, ts = [], []
    inputs = []
    for s in states:
        episode = []
        for q, qdot in zip(s[0].T, s[1].T, strict=True):
            cmd = qdot * 1.05  # a command the filter has to change near contact
            kin.update(q, jacobians=True)
            episode.append((q, cmd, np.einsum("aij,j->ai", kin.task_jacobians(), cmd)))
        inputs.append(episode)
    with gc_paused():
        for repeat in range(repeats):
            for episode in inputs:
                filt.reset()
                step.reset()
                for k, (q, cmd, xdot) in enumerate(episode):
                    first = (k + repeat) % 2 == 0  # alternate which call comes first
                    for call in (0, 1) if first else (1, 0):
                        t0 = time.perf_counter()
                        if call == 0:
                            filt.filter(q, cmd)
                        else:
                            step.step(q, xdot)
                        (tf if call == 0 else ts).append(time.perf_counter() - t0)
    f, s_ = stats_us(tf), stats_us(ts)
    return {
        "backend": "compiled" if filt.compiled else "Python",
        "filter_us": f,
        "step_us": s_,
        "ratio_median": f["median"] / s_["median"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20, help="joint-collide episodes")
    parser.add_argument("--safe", type=int, default=1000, help="safe commands")
    parser.add_argument("--json", default=None, help="write the numbers as JSON")
    args = parser.parse_args()
    scene = load_scene("panda-pair")
    builder = ScenarioBuilder(scene)
    print(machine_note())
    print(f"backend: {_controller(scene, None).backend}")
    out: dict = {}
    out["safety"], states = safety(scene, builder, args.episodes)
    out["safe_commands_max_change"] = safe_commands(scene, builder, args.safe)
    out["cost"] = [cost(scene, states, native) for native in (None, False)]
    s = out["safety"]
    print(
        f"\njoint-collide, {s['episodes']} episodes: {s['episodes_with_contact']} with contact, "
        f"smallest clearance {s['min_clearance_mm']:.2f} mm, "
        f"{100 * s['steps_within_limits']:.2f} % of steps within the limits"
    )
    print(
        f"{args.safe} safe commands: largest |output − input| "
        f"{out['safe_commands_max_change']:.1e} rad/s"
    )
    print("\n| path | filter median / p99 [µs] | step median / p99 [µs] | filter / step |")
    print("|---|---|---|---|")
    for c in out["cost"]:
        f, st = c["filter_us"], c["step_us"]
        print(
            f"| {c['backend']} | {f['median']:.1f} / {f['p99']:.1f} | "
            f"{st['median']:.1f} / {st['p99']:.1f} | {c['ratio_median']:.2f} |"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
