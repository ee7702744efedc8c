"""What a real arm executes: close work and the adversarial scenarios of panda-pair with the
default controller (exact near field, margin 10 mm, 2 ms) with the acceleration and jerk
limits off (before) and on (after), beside the unconstrained controller (no collision rows),
on the same episodes; then the compiled step with and without the limits, interleaved on the
states of one episode.

    .venv/bin/python benchmarks/limits.py [--close 30] [--adversarial 5] [--timing 2000]
        [--activation 0.1] [--json out.json]   (--timing: close-work episodes timed)

Reported per controller (sim.metrics): close-work success (reached among the seeds the
unconstrained controller reaches), contacts, peak |q̈| and |jerk| per episode (median, max),
acceleration sign changes per joint per second (median, worst episode), the share of steps
within every joint's velocity, acceleration and jerk limits.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ADVERSARIAL, ScenarioBuilder
from multiarm_sca.sim.close_work import pose_summary, run_pose_episode
from multiarm_sca.sim.episode import run_episode
from multiarm_sca.sim.metrics import aggregate
from multiarm_sca.sim.scenarios import close_work_episode

KEYS = (
    "collisions",
    "peak_acceleration_median",
    "peak_acceleration_max",
    "peak_jerk_median",
    "peak_jerk_max",
    "acc_sign_changes_per_s_median",
    "acc_sign_changes_per_s_max",
    "within_limits",
    "latency_median_us",
)


#: the near field's activation distance [m] of the controllers (--activation)
ACTIVATION = {"value": None}


def _near_field(scene) -> NearField:
    a = ACTIVATION["value"]
    return NearField(scene) if a is None else NearField(scene, activation=a)


def controllers(scene, twist: bool) -> dict:
    def nf(limits: bool) -> SelfCollisionController:
        return SelfCollisionController(
            scene, [], twist=twist, near_field=_near_field(scene), limits=limits
        )

    return {
        "none (limits off)": SelfCollisionController(scene, [], twist=twist, limits=False),
        "none (limits on)": SelfCollisionController(scene, [], twist=twist),
        "near-field (limits off)": nf(False),
        "near-field (limits on)": nf(True),
    }


def close_work(scene, n: int) -> dict:
    builder = ScenarioBuilder(scene)
    episodes = [close_work_episode(builder, seed) for seed in range(n)]
    ctrls = controllers(scene, twist=True)
    out: dict = {}
    runs: dict = {name: [] for name in ctrls}
    for ep in episodes:  # interleaved: each episode with every controller
        for name, c in ctrls.items():
            c.reset()
            rec = run_pose_episode(scene, c, ep, ground_truth=builder.gt)
            runs[name].append(pose_summary(rec, sca=not name.startswith("none")))
    ref = {s["seed"] for s in runs["none (limits off)"] if s["reached"]}
    for name, summaries in runs.items():
        agg = aggregate(summaries)
        reached = sum(s["reached"] for s in summaries if s["seed"] in ref)
        out[name] = {"success": f"{reached}/{len(ref)}", **{k: agg.get(k) for k in KEYS}}
        out[name]["compiled"] = ctrls[name].compiled
    return out


def adversarial(scene, n: int) -> dict:
    builder = ScenarioBuilder(scene)
    ctrls = {k: v for k, v in controllers(scene, twist=False).items() if "near" in k}
    runs: dict = {name: [] for name in ctrls}
    for scenario in ADVERSARIAL:
        for ep in builder.episodes(scenario, n):
            for name, c in ctrls.items():
                c.reset()
                runs[name].append(run_episode(scene, c, ep, ground_truth=builder.gt).summary)
    return {name: {k: aggregate(s).get(k) for k in KEYS} for name, s in runs.items()}


class _Recorder:
    """A controller that records the (q, command) of every step it forwards."""

    def __init__(self, ctrl):
        self.ctrl, self.states = ctrl, []

    def step(self, q, xdot):
        self.states.append((q.copy(), np.array(xdot, dtype=float)))
        return self.ctrl.step(q, xdot)


def timing(scene, episodes: int) -> dict:
    """The step with and without the limits on the states of close-work episodes (q and
    command recorded with the limits on), interleaved step by step, each controller keeping
    its own state; medians [µs] and solver iterations."""
    builder = ScenarioBuilder(scene)
    rec = _Recorder(SelfCollisionController(scene, [], twist=True, near_field=NearField(scene)))
    for seed in range(episodes):
        rec.ctrl.reset()
        run_pose_episode(scene, rec, close_work_episode(builder, seed), ground_truth=builder.gt)
    on = SelfCollisionController(scene, [], twist=True, near_field=NearField(scene))
    off = SelfCollisionController(scene, [], twist=True, near_field=NearField(scene), limits=False)
    t = {"on": [], "off": []}
    it = {"on": [], "off": []}
    for q, x in rec.states:  # interleaved
        for key, c in (("on", on), ("off", off)):
            t0 = time.perf_counter()
            r = c.step(q, x)
            t[key].append(time.perf_counter() - t0)
            it[key].append(r.iterations)
    a, b = 1e6 * np.median(t["on"]), 1e6 * np.median(t["off"])
    return {
        "compiled": [on.compiled, off.compiled],
        "steps": len(rec.states),
        "median_on_us": a,
        "median_off_us": b,
        "p99_on_us": 1e6 * float(np.percentile(t["on"], 99)),
        "p99_off_us": 1e6 * float(np.percentile(t["off"], 99)),
        "ratio": a / b,
        "iterations_median": [float(np.median(it["on"])), float(np.median(it["off"]))],
    }


def penetration(scene, n: int) -> dict:
    """From ``n`` configurations in contact (an unconstrained approach of the hands, sampled
    along its contact steps), a zero command with the limits on: the configurations freed
    within 1 s (500 steps) and the steps that break a limit, per controller (near field, the
    shipped classifier, both)."""
    from multiarm_sca.runtime.shipped import shipped_models
    from multiarm_sca.sim.ground_truth import GroundTruth

    gt = GroundTruth(scene)
    builder = ScenarioBuilder(scene)
    free = SelfCollisionController(scene, [], limits=False)
    starts: list = []
    seed = 0
    while len(starts) < n:
        q = close_work_episode(builder, seed).q0.copy()
        seed += 1
        kin = scene.kinematics()
        inside = []
        for _ in range(1500):
            kin.update(q)
            X = kin.task_positions()
            u = (X[1] - X[0]) / np.linalg.norm(X[1] - X[0])
            q = np.clip(q + 0.002 * free.step(q, np.stack([0.2 * u, -0.2 * u])).qdot,
                        scene.lower, scene.upper)  # fmt: skip
            if gt.collided(q):
                inside.append(q.copy())
        starts += inside[:: max(1, len(inside) // 4)][:4]
    starts = starts[:n]
    models = shipped_models(scene)
    ctrls = {
        "near-field": lambda: SelfCollisionController(scene, [], near_field=NearField(scene)),
        "classifier": lambda: SelfCollisionController(scene, models),
        "mix": lambda: SelfCollisionController(scene, models, near_field=NearField(scene)),
    }
    out = {}
    for name, make in ctrls.items():
        freed, broken, worst = 0, 0, 0.0
        for start in starts:
            c, q = make(), start.copy()
            t_free = None
            for k in range(500):
                r = c.step(q, np.zeros((len(scene.arms), 3)))
                broken += r.limits_relaxed != ""
                q = np.clip(q + 0.002 * r.qdot, scene.lower, scene.upper)
                if t_free is None and not gt.collided(q):
                    t_free = (k + 1) * 0.002
            freed += t_free is not None and not gt.collided(q)
            worst = max(worst, t_free if t_free is not None else np.inf)
        out[name] = {"freed": f"{freed}/{len(starts)}", "latest_free_s": worst,
                     "steps_breaking_a_limit": broken, "steps": 500 * len(starts)}  # fmt: skip
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--close", type=int, default=30)
    p.add_argument("--adversarial", type=int, default=5, help="episodes per scenario")
    p.add_argument("--timing", type=int, default=2, help="close-work episodes timed")
    p.add_argument("--skip", default="", help="parts to skip: close,adversarial,timing")
    p.add_argument("--activation", type=float, help="near-field activation [m] (default 0.03)")
    p.add_argument("--penetration", type=int, default=0, help="configurations in contact")
    p.add_argument("--json")
    args = p.parse_args()
    ACTIVATION["value"] = args.activation
    scene = load_scene("panda-pair")
    result: dict = {}
    if "timing" not in args.skip:
        result["timing"] = timing(scene, args.timing)
        print(json.dumps(result["timing"], indent=1), flush=True)
    if "close" not in args.skip:
        result["close_work"] = close_work(scene, args.close)
        print(json.dumps(result["close_work"], indent=1), flush=True)
    if "adversarial" not in args.skip:
        result["adversarial"] = adversarial(scene, args.adversarial)
        print(json.dumps(result["adversarial"], indent=1), flush=True)
    if args.penetration:
        result["penetration"] = penetration(scene, args.penetration)
        print(json.dumps(result["penetration"], indent=1), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=1)


if __name__ == "__main__":
    main()
