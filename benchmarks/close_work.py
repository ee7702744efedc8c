"""Close work and the adversarial scenarios with every clearance source, against exact mesh
ground truth, and the control step of each on the very same states.

    .venv/bin/python benchmarks/close_work.py --model M.npz [--clearance-model C.npz]
        [--close 40] [--adversarial 25] [--controllers classifier,near-field,learned,mix,pink]
        [--pink-close 5] [--pink-adversarial 2]
        [--json out.json]

Controllers (all at the control period 2 ms, gain k = 10/s):

* ``none``: no collision constraint (the reference of the close-work success);
* ``classifier``: the Γ model M, ``−∇Γᵀq̇ ≤ k·log(Γ − 1)`` (keeps Γ ≥ 2);
* ``near-field``: the exact near field (convex hulls), ``−∇dᵀq̇ ≤ k·(d − m)``, m = 10 mm
  (the default controller: ``multiarm-sca simulate`` without ``--model``);
* ``near-field-py``: the same near field on its numpy/Pinocchio path (``native=False``);
* ``near-field-pystep``: the compiled near field on the Python step (Pinocchio's forward
  kinematics; ``near-field`` evaluates it inside the compiled step);
* ``learned``: a learned clearance model d̂ (``--clearance-model``), ``−∇d̂ᵀq̇ ≤ k·(d̂ − m)``;
* ``mix``: the classifier's and the near field's rows in one QP;
* ``pink``: pink's ``SelfCollisionBarrier`` (d_min = m) over every pair of the same convex
  hulls, one differential-IK step per period whose frame targets are the current poses moved
  by dt times the desired twist (so it tracks the same DS).

Close work (``close-work``, pose targets, twists): success = episodes reached within 1 cm and
5° among those the unconstrained controller reaches. Adversarial scenarios: swap, same-point,
cross, moving (position targets), ``--adversarial`` seeds each. Reported: success, episodes
with a ground-truth contact, contact steps, final and minimum exact clearance, and the step
time (median, p99) measured inside the episodes and, interleaved on the same recorded states,
side by side.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pinocchio as pin

from multiarm_sca.bench.ik_peers import PinkController
from multiarm_sca.bench.timing import load_average
from multiarm_sca.runtime import SelfCollisionController, load_model
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.runtime.safety import PRESETS, safety_controller
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ADVERSARIAL, ScenarioBuilder
from multiarm_sca.sim.close_work import run_pose_episode
from multiarm_sca.sim.episode import run_episode
from multiarm_sca.sim.scenarios import close_work_episode

MARGIN = 0.01
#: the parts of a step (StepTimings fields); "gamma" holds the near field's evaluation
STEP_PARTS = ("kinematics", "gamma", "qp_update", "solve")


def make_controllers(scene, models: dict, names, twist: bool) -> dict:
    """The named controllers; ``models``: ``classifier`` (a Γ model) and optionally
    ``learned`` (a clearance model). The safety presets (``near-field``, ``classifier``,
    ``mix``: :mod:`multiarm_sca.runtime.safety`) are built by ``safety_controller``; the
    others are variants measured beside them."""
    out = {}
    model, learned = models["classifier"], models.get("learned")
    for name in names:
        if name in PRESETS:
            gamma = [model] if PRESETS[name].gamma else []
            out[name] = safety_controller(scene, name, gamma, twist=twist, margin=MARGIN)
        elif name == "none":
            out[name] = SelfCollisionController(scene, [], twist=twist)
        elif name == "near-field-py":  # the same, on the numpy/Pinocchio path
            out[name] = SelfCollisionController(
                scene, [], twist=twist, near_field=NearField(scene, native=False), margin=MARGIN
            )
        elif name == "near-field-pystep":  # the compiled near field on the Python step
            out[name] = SelfCollisionController(
                scene, [], twist=twist, near_field=NearField(scene), margin=MARGIN, native=False
            )
        elif name == "learned":
            if learned is None:
                raise SystemExit("controller 'learned' needs --clearance-model")
            out[name] = SelfCollisionController(
                scene, [], twist=twist, clearance=[learned], margin=MARGIN
            )
        elif name == "pink":
            out[name] = PinkController(scene, NearField(scene).geom_model, twist)
        else:
            raise SystemExit(f"unknown controller '{name}'")
    return out


def pct(a, p: float) -> float:
    return float(np.percentile(np.asarray(a), p)) if len(a) else float("nan")


def run_close(scene, builder, model, names, n: int, n_pink: int, seed0: int = 0) -> dict:
    eps = [close_work_episode(builder, seed0 + i) for i in range(n)]
    ctrls = make_controllers(scene, model, ["none", *names], twist=True)
    out: dict = {}
    for name, ctrl in ctrls.items():
        todo = eps[:n_pink] if name == "pink" else eps
        recs = []
        t0 = time.perf_counter()
        for ep in todo:
            ctrl.reset()
            recs.append(run_pose_episode(scene, ctrl, ep, ground_truth=builder.gt))
        lat = np.concatenate([r.latency for r in recs]) * 1e6
        out[name] = {
            "episodes": len(recs),
            "reached": [r.reached for r in recs],
            "contact_episodes": int(sum(r.contact_steps > 0 for r in recs)),
            "contact_steps": int(sum(r.contact_steps for r in recs)),
            "final_clearance_mm": [1e3 * r.final_clearance for r in recs],
            "min_clearance_mm": [1e3 * r.min_clearance for r in recs],
            "position_error_mm": [1e3 * float(r.position_error.max()) for r in recs],
            "angle_error_deg": [float(np.degrees(r.angle_error.max())) for r in recs],
            "step_median_us": pct(lat, 50),
            "step_p99_us": pct(lat, 99),
            "wall_s": time.perf_counter() - t0,
        }
        print(
            f"  close-work {name}: {len(recs)} episodes in {out[name]['wall_s']:.0f} s", flush=True
        )
    ref = out["none"]["reached"]
    out["goal_clearance_mm"] = [1e3 * ep.goal_clearance for ep in eps]
    for name in ctrls:
        r = out[name]["reached"]
        base = [i for i in range(len(r)) if ref[i]]
        out[name]["success"] = sum(r[i] for i in base) / max(1, len(base))
        out[name]["base"] = len(base)
    return out


def run_adversarial(scene, builder, model, names, n: int, n_pink: int, seed0: int = 0) -> dict:
    ctrls = make_controllers(scene, model, names, twist=False)
    out: dict = {}
    for scenario in ADVERSARIAL:
        eps = builder.episodes(scenario, n, seed=seed0)
        for name, ctrl in ctrls.items():
            todo = eps[:n_pink] if name == "pink" else eps
            recs = []
            for ep in todo:
                ctrl.reset()
                recs.append(run_episode(scene, ctrl, ep, ground_truth=builder.gt).summary)
            lat = np.concatenate([s["latency"] for s in recs]) * 1e6 if recs else np.zeros(0)
            out.setdefault(name, {})[scenario] = {
                "episodes": len(recs),
                "reached": float(np.mean([s["reached"] for s in recs])) if recs else 0.0,
                "contact_episodes": int(sum(s["collided"] for s in recs)),
                "min_clearance_mm": [1e3 * s["min_clearance"] for s in recs],
                "step_median_us": pct(lat, 50),
                "step_p99_us": pct(lat, 99),
            }
        print(f"  {scenario}: done", flush=True)
    return out


def close_work_states(scene, builder, driver, n_eps: int = 3) -> list[tuple]:
    """(q, twist) of the near-field close-work episodes 1000, 1001, ... driven by ``driver``
    (the states a near-field controller visits: hands near each other; twists at 3 /s,
    capped at 0.3 m/s)."""
    states = []
    for i in range(n_eps):
        ep = close_work_episode(builder, 1000 + i)
        data = scene.model.createData()
        fids = [scene.model.getFrameId(a.task_frame) for a in scene.arms]
        q = ep.q0.copy()
        driver.reset()
        for _ in range(round(ep.duration / 0.002)):
            pin.framesForwardKinematics(scene.model, data, scene.to_pinocchio(q))
            xd = np.empty((2, 6))
            for a, f in enumerate(fids):
                M = data.oMf[f]
                xd[a, :3] = 3.0 * (ep.positions[a] - M.translation)
                xd[a, 3:] = 3.0 * pin.log3(ep.rotations[a] @ M.rotation.T)
                n3 = np.linalg.norm(xd[a, :3])
                if n3 > 0.3:
                    xd[a, :3] *= 0.3 / n3
            states.append((q.copy(), xd))
            q = np.clip(q + 0.002 * driver.step(q, xd).qdot, scene.lower, scene.upper)
    return states


def interleaved_step_times(scene, builder, model, names, n_eps: int = 3) -> dict:
    """Step times [µs] of every controller on the same states: the states of near-field
    close-work episodes (hands near each other), each state stepped by every controller in
    turn (each controller warm-started on its own previous step)."""
    ctrls = make_controllers(scene, model, ["none", *[x for x in names if x != "pink"]], True)
    driver = make_controllers(scene, model, ["near-field"], True)["near-field"]
    states = close_work_states(scene, builder, driver, n_eps)
    times: dict[str, list[float]] = {k: [] for k in ctrls}
    parts: dict[str, list[tuple]] = {k: [] for k in ctrls}
    near: list[int] = []
    for q, xd in states:
        for name, c in ctrls.items():
            t0 = time.perf_counter()
            res = c.step(q, xd)
            times[name].append(time.perf_counter() - t0)
            t = res.timings
            parts[name].append((t.kinematics, t.gamma, t.qp_update, t.solve))
            if name == "near-field":
                near.append(res.near_pairs)
    out = {k: {"median_us": 1e6 * pct(v, 50), "p99_us": 1e6 * pct(v, 99)} for k, v in times.items()}
    for k, v in parts.items():  # where the time goes: medians of the step's parts
        a = 1e6 * np.asarray(v)
        out[k]["parts_median_us"] = dict(
            zip(STEP_PARTS, np.median(a, axis=0).tolist(), strict=True)
        )
        out[k]["parts_p99_us"] = dict(
            zip(STEP_PARTS, np.percentile(a, 99, axis=0).tolist(), strict=True)
        )
        nf = ctrls[k].near_field
        if nf is not None:
            out[k]["exact_pairs_per_state"] = nf.exact_calls / len(states)
    out["states"] = len(states)
    out["near_pairs_mean"] = float(np.mean(near)) if near else 0.0
    out["near_pairs_p99"] = pct(near, 99) if near else 0.0
    out["states_with_pairs"] = float(np.mean(np.asarray(near) > 0)) if near else 0.0
    return out


def report(res: dict) -> str:
    lines = []
    if "steps" in res:
        s = res["steps"]
        lines.append(
            f"\n### Control step on the same {s['states']} close-work states "
            f"(near pairs: mean {s['near_pairs_mean']:.1f}, p99 {s['near_pairs_p99']:.0f}, "
            f"{100 * s['states_with_pairs']:.0f} % of states with any)\n"
        )
        lines.append("| controller | median [µs] | p99 [µs] | × none (median) |")
        lines.append("|---|---:|---:|---:|")
        base = s["none"]["median_us"]
        for k, v in s.items():
            if isinstance(v, dict):
                lines.append(
                    f"| {k} | {v['median_us']:.1f} | {v['p99_us']:.1f} | "
                    f"{v['median_us'] / base:.2f} |"
                )
        lines.append("\nParts of the step, median / p99 [µs] (exact pairs per state)\n")
        lines.append("| controller | " + " | ".join(STEP_PARTS) + " | exact pairs |")
        lines.append("|---|" + "---:|" * (len(STEP_PARTS) + 1))
        for k, v in s.items():
            if isinstance(v, dict) and "parts_median_us" in v:
                m, p = v["parts_median_us"], v["parts_p99_us"]
                cells = " | ".join(f"{m[x]:.1f} / {p[x]:.1f}" for x in STEP_PARTS)
                pairs = v.get("exact_pairs_per_state")
                lines.append(f"| {k} | {cells} | {'' if pairs is None else f'{pairs:.2f}'} |")
    if "close" in res:
        c = res["close"]
        g = np.asarray(c["goal_clearance_mm"])
        lines.append(
            f"\n### Close work ({len(g)} episodes, goal clearance {g.min():.1f}–{g.max():.1f} mm)\n"
        )
        lines.append(
            "| controller | episodes | success | contact episodes (steps) | final clearance "
            "median / min [mm] | min clearance [mm] | step median / p99 [µs] |"
        )
        lines.append("|---|---:|---:|---:|---:|---:|---:|")
        for k, v in c.items():
            if not isinstance(v, dict):
                continue
            fc = np.asarray(v["final_clearance_mm"])
            lines.append(
                f"| {k} | {v['episodes']} | {100 * v['success']:.1f} % of {v['base']} | "
                f"{v['contact_episodes']} ({v['contact_steps']}) | "
                f"{np.median(fc):.1f} / {fc.min():.1f} | {min(v['min_clearance_mm']):.1f} | "
                f"{v['step_median_us']:.0f} / {v['step_p99_us']:.0f} |"
            )
    if "adversarial" in res:
        lines.append("\n### Adversarial scenarios\n")
        lines.append(
            "| controller | scenario | episodes | reached | contact episodes | "
            "min clearance median / min [mm] | step median / p99 [µs] |"
        )
        lines.append("|---|---|---:|---:|---:|---:|---:|")
        for k, per in res["adversarial"].items():
            tot_e = sum(v["episodes"] for v in per.values())
            tot_c = sum(v["contact_episodes"] for v in per.values())
            for sc, v in per.items():
                mc = np.asarray(v["min_clearance_mm"])
                lines.append(
                    f"| {k} | {sc} | {v['episodes']} | {100 * v['reached']:.0f} % | "
                    f"{v['contact_episodes']} | {np.median(mc):.1f} / {mc.min():.1f} | "
                    f"{v['step_median_us']:.0f} / {v['step_p99_us']:.0f} |"
                )
            lines.append(f"| {k} | **all** | {tot_e} | | **{tot_c}** | | |")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", required=True, help="Γ model file of panda-pair (the classifier)")
    p.add_argument("--clearance-model", help="learned clearance model (controller 'learned')")
    p.add_argument("--controllers", default="classifier,near-field,mix,pink")
    p.add_argument("--close", type=int, default=40, help="close-work episodes")
    p.add_argument("--adversarial", type=int, default=25, help="episodes per scenario")
    p.add_argument("--pink-close", type=int, default=5)
    p.add_argument("--pink-adversarial", type=int, default=2)
    p.add_argument("--skip", default="", help="parts to skip: steps,close,adversarial")
    p.add_argument("--json", help="write the raw results here")
    args = p.parse_args()
    scene = load_scene("panda-pair")
    model = {"classifier": load_model(args.model, scene)}
    if args.clearance_model:
        model["learned"] = load_model(args.clearance_model, scene)
    builder = ScenarioBuilder(scene)
    names = [x.strip() for x in args.controllers.split(",") if x.strip()]
    skip = set(args.skip.split(","))
    res: dict = {"model": args.model, "margin_m": MARGIN}
    t0 = time.perf_counter()
    if "steps" not in skip:
        res["steps"] = interleaved_step_times(scene, builder, model, names)
        print(report({"steps": res["steps"]}), flush=True)
    if "close" not in skip and args.close:
        res["close"] = run_close(scene, builder, model, names, args.close, args.pink_close)
    if "adversarial" not in skip and args.adversarial:
        res["adversarial"] = run_adversarial(
            scene, builder, model, names, args.adversarial, args.pink_adversarial
        )
    print(report({k: v for k, v in res.items() if k != "steps"}))
    print(f"\nwall time {time.perf_counter() - t0:.0f} s; load average {load_average()}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
