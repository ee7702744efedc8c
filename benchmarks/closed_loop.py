"""Closed-loop done criterion: adversarial episodes with and without the self-collision
constraint, on the very same episodes, against exact mesh ground truth.

    .venv/bin/python benchmarks/closed_loop.py --model models/m.npz [--episodes 125] [--quick]

First measures the per-step costs (controller with/without constraint, ground-truth collision
check, exact clearance), then runs ``--episodes`` seeds of each adversarial scenario (swap,
same-point, cross, moving) in both modes and prints the side-by-side table, ratios SCA-on /
SCA-off, and, for every episode that still collides with the constraint, its seed and a
diagnosis at the first contact (Γ of the model there, solver status, Γ drop).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from multiarm_sca.runtime import SelfCollisionController, load_model
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ADVERSARIAL, ScenarioBuilder
from multiarm_sca.sim.metrics import format_table, metrics_table
from multiarm_sca.sim.runner import RunSettings, run_episodes


def step_costs(scene_name: str, model_path: str, n: int = 400) -> dict[str, float]:
    """Median cost [µs] of each part of one closed-loop step, on the states of one episode."""
    scene = load_scene(scene_name)
    model = load_model(model_path, scene)
    builder = ScenarioBuilder(scene)
    ep = builder.episode("swap", 0)
    ds = ep.make_ds()
    kin = scene.kinematics()
    ctrl = {
        True: SelfCollisionController(scene, [model]),
        False: SelfCollisionController(scene, []),
    }
    out: dict[str, list[float]] = {"ctrl_sca": [], "ctrl_nosca": [], "ground_truth": [], "ds": []}
    clear: list[float] = []
    q = ep.q0.copy()
    for k in range(n):
        kin.update(q)
        X = kin.task_positions()
        t0 = time.perf_counter()
        xd = ds(X, k * 0.002)
        out["ds"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ctrl[False].step(q, xd)
        out["ctrl_nosca"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = ctrl[True].step(q, xd)
        out["ctrl_sca"].append(time.perf_counter() - t0)
        q = np.clip(q + 0.002 * res.qdot, scene.lower, scene.upper)
        t0 = time.perf_counter()
        builder.gt.collided(q)
        out["ground_truth"].append(time.perf_counter() - t0)
        if k % 25 == 0:
            t0 = time.perf_counter()
            builder.gt.clearance(q)
            clear.append(time.perf_counter() - t0)
    costs = {k: 1e6 * float(np.median(v)) for k, v in out.items()}
    costs["clearance"] = 1e6 * float(np.median(clear))
    return costs


def diagnose(rec) -> str:
    """Why an SCA episode touched: Γ, status and Γ history at the first contact."""
    k = int(np.flatnonzero(rec.collided)[0])
    g = rec.gamma[: k + 1].min(axis=1)
    g_k = float(g[-1])
    g0 = float(g[0])
    floor = min(g0, 2.0)
    status = str(rec.status[k])
    if g_k > 1.0:
        cause = "model error: Γ > 1 at a contact configuration (missed collision)"
    elif status != "solved":
        cause = f"controller status {status} at contact"
    elif g.min() < floor - 0.05:
        cause = "Γ fell below min(Γ(0), 2): discretisation of the barrier"
    else:
        cause = "Γ ≤ 1 at contact while the constraint held"
    return (
        f"{rec.scenario} seed {rec.seed}: first contact t={rec.t[k]:.3f} s, Γ={g_k:.3f} "
        f"(Γ(0)={g0:.3f}, min so far {g.min():.3f}), status {status}, "
        f"{int(rec.collided.sum())} contact steps -> {cause}"
    )


def replay(scene_name: str, model_paths, spec: str, duration: float) -> list[str]:
    """Re-run the SCA episodes ``scenario:seed,seed,...`` and diagnose each contact (with the
    Γ and exact clearance at the first contact configuration)."""
    from multiarm_sca.sim import run_episode

    scenario, seeds = spec.split(":")
    scene = load_scene(scene_name)
    models = [load_model(p, scene) for p in model_paths]
    builder = ScenarioBuilder(scene, duration=duration)
    ctrl = SelfCollisionController(scene, models)
    out = []
    for seed in (int(s) for s in seeds.split(",")):
        ctrl.reset()
        rec = run_episode(
            scene, ctrl, builder.episode(scenario, seed), models=models, ground_truth=builder.gt
        )
        if not rec.collided.any():
            out.append(f"{scenario} seed {seed}: no contact")
            continue
        q = rec.q[int(np.flatnonzero(rec.collided)[0]) + 1]
        depth = builder.gt.min_clearance(q)
        out.append(f"{diagnose(rec)}; clearance there {1e6 * depth:.1f} µm")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--model", action="append", required=True, help="Γ model, one per arm pair")
    p.add_argument("--scene", default="panda-pair")
    p.add_argument("--episodes", type=int, default=125, help="per scenario (4 scenarios)")
    p.add_argument("--seed", type=int, default=1000, help="first seed")
    p.add_argument("--duration", type=float, default=4.0, help="episode time limit [s]")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--quick", action="store_true", help="3 episodes per scenario")
    p.add_argument("--json", help="write the rows, costs and diagnoses as JSON")
    p.add_argument(
        "--replay",
        metavar="SCENARIO:SEEDS",
        help="only re-run these SCA episodes (e.g. same-point:0,4) and diagnose their contacts",
    )
    args = p.parse_args(argv)
    if args.replay:
        for line in replay(args.scene, args.model, args.replay, args.duration):
            print(line)
        return 0
    episodes = 3 if args.quick else args.episodes

    costs = step_costs(args.scene, args.model[0])
    print("per-step cost, median [µs] (one process, same states):")
    for k, v in costs.items():
        print(f"  {k:<14} {v:8.1f}")
    print(
        f"  clearance is recorded every 25 steps: {costs['clearance'] / 25:.1f} µs per step; "
        f"SCA / no-SCA controller cost ratio {costs['ctrl_sca'] / costs['ctrl_nosca']:.2f}"
    )

    settings = RunSettings(scene=args.scene, models=tuple(args.model), duration=args.duration)
    t0 = time.perf_counter()
    summaries, records = run_episodes(
        settings,
        ADVERSARIAL,
        episodes,
        seed=args.seed,
        modes=(True, False),
        n_jobs=args.jobs,
        keep="collided",
    )
    wall = time.perf_counter() - t0
    rows = metrics_table(summaries)
    total = len(summaries) // 2
    print(
        f"\n{total} episodes x 2 modes ({', '.join(ADVERSARIAL)}; {episodes} seeds each from "
        f"{args.seed}; {args.duration:g} s at 2 ms) in {wall:.0f} s with {args.jobs} workers; "
        f"model {', '.join(args.model)}\n"
    )
    print(format_table(rows, markdown=True))
    on = next(r for r in rows if r["scenario"] == "all" and r["sca"])
    off = next(r for r in rows if r["scenario"] == "all" and not r["sca"])
    print(
        f"\nSCA on vs off: collided {on['collisions']} vs {off['collisions']} of {total}; "
        f"goal reached {on['goal_reached_rate']:.3f} vs {off['goal_reached_rate']:.3f} "
        f"(ratio {on['goal_reached_rate'] / max(off['goal_reached_rate'], 1e-12):.2f}); "
        f"stalls {on['stalls']} vs {off['stalls']}; step p99 {on['latency_p99_us']:.0f} vs "
        f"{off['latency_p99_us']:.0f} µs (ratio "
        f"{on['latency_p99_us'] / off['latency_p99_us']:.2f})"
    )
    diagnoses = [diagnose(r) for r in records if r.sca and r.collided.any()]
    print(f"\nepisodes with ground-truth contact under SCA: {len(diagnoses)}")
    for d in diagnoses:
        print("  " + d)
    done = on["collisions"] == 0 and off["collision_rate"] >= 0.5 and total >= 500
    print(f"\ndone criterion (0 contacts in >= 500 episodes, unconstrained >= 50 %): {done}")
    if args.json:
        Path(args.json).write_text(
            json.dumps({"costs": costs, "rows": rows, "diagnoses": diagnoses}, default=str)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
