"""Our controller, mink and pink as peers in the MuJoCo closed loop: the same compiled scene, the
same servo, latency and encoder noise, the very same close-work and adversarial episodes.

    .venv/bin/python benchmarks/physics_peers.py [--scene panda-pair] [--close 5]
        [--adversarial 2] [--controllers ours,mink,pink] [--latency 1] [--noise 0]
        [--control-rate 500] [--json out.json]

Controllers (each behind ``step(q, xdot_des)``, tracking the same task-space DS):

* ``none``: our QP without collision rows (the reference of the close-work success);
* ``ours``: the default controller of ``multiarm-sca simulate`` (the exact near field, margin
  10 mm), given the measured q̇ if its step takes it;
* ``mink``: mink on the scene's MuJoCo model, ``CollisionAvoidanceLimit`` over the arm–arm geom
  pairs (minimum distance 10 mm, detection 15 cm), ``ConfigurationLimit``, ``VelocityLimit``,
  a ``FrameTask`` per hand (:class:`multiarm_sca.bench.ik_peers.MinkController`);
* ``pink``: pink's ``SelfCollisionBarrier`` (d_min 10 mm) over the near field's convex-hull
  pairs on the scene's Pinocchio model (:class:`multiarm_sca.bench.ik_peers.PinkController`).

Columns per controller and episode set: success (close work: reached within 1 cm and 5° among
the episodes ``none`` reaches; adversarial: every hand within 2 cm of its target), episodes with
a contact (MuJoCo: arm–arm contact of the convex hulls; coal: the exact meshes on the true q),
smallest exact clearance, peak |q̈| and |jerk| of the simulated motion (and of the command),
sign changes of q̈ per joint per second (|q̈| ≥ 0.5 rad/s²), step time median / p99 and its
ratio to ours. Peaks include the start transient: the DS commands full speed at t = 0. pink
runs on the first ``--pink-close`` / ``--pink-adversarial`` episodes only (its step takes tens
of milliseconds in close work); its success is over the same episodes of ``none``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from multiarm_sca.bench.ik_peers import MARGIN, MinkController, PinkController
from multiarm_sca.bench.peers import PeerUnavailable
from multiarm_sca.bench.timing import load_average
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ADVERSARIAL, ScenarioBuilder
from multiarm_sca.sim.close_work import pose_summary, run_pose_episode
from multiarm_sca.sim.episode import EpisodeSettings, run_episode
from multiarm_sca.sim.physics import PhysicsModel, PhysicsSettings, PhysicsStepper
from multiarm_sca.sim.runner import RunSettings, build_controller
from multiarm_sca.sim.scenarios import close_work_episode


def make_controller(name: str, scene, physics: PhysicsModel, twist: bool, dt: float):
    if name in ("none", "ours"):
        run = RunSettings(
            scene=scene, near_field=True, controller_options={"margin": MARGIN}, dt=dt
        )
        return build_controller(scene, [], name == "ours", run, twist=twist)
    if name == "mink":
        return MinkController(physics, twist, dt=dt)
    if name == "pink":
        return PinkController(scene, NearField(scene).geom_model, twist, dt=dt)
    raise SystemExit(f"unknown controller '{name}'")


def run_set(scene, builder, physics, names, episodes, twist: bool, dt: float, n_pink: int) -> dict:
    """Summaries of every controller on the same episodes (pose episodes with ``twist``);
    pink on the first ``n_pink`` of them only (its step is the slowest by far)."""
    out: dict = {}
    for name in names:
        todo = episodes[:n_pink] if name == "pink" else episodes
        if not todo:
            continue
        try:
            ctrl = make_controller(name, scene, physics, twist, dt)
        except PeerUnavailable as exc:
            print(f"  {name}: unavailable ({exc})", flush=True)
            continue
        stepper = PhysicsStepper(scene, ctrl, dt, physics=physics)
        summaries = []
        t0 = time.perf_counter()
        for ep in todo:
            reset = getattr(ctrl, "reset", None)
            if callable(reset):
                reset()
            if twist:
                rec = run_pose_episode(
                    scene, ctrl, ep, dt=dt, ground_truth=builder.gt, stepper=stepper
                )
                summaries.append(pose_summary(rec, name != "none"))
            else:
                rec = run_episode(
                    scene, ctrl, ep, EpisodeSettings(dt=dt), sca=name != "none",
                    ground_truth=builder.gt, stepper=stepper,
                )  # fmt: skip
                summaries.append(rec.summary)
        out[name] = summaries
        print(
            f"  {'close-work' if twist else 'adversarial'} {name}: {len(summaries)} episodes in "
            f"{time.perf_counter() - t0:.0f} s",
            flush=True,
        )
    return out


def row(summaries: list[dict], reference: list[dict] | None) -> dict:
    """The columns of one controller on one episode set."""
    lat = np.concatenate([np.asarray(s["latency"]) for s in summaries]) * 1e6
    reached = [bool(s["reached"]) for s in summaries]
    if reference is not None:
        base = [i for i, s in enumerate(reference) if s["reached"]]
        success = sum(reached[i] for i in base) / max(1, len(base))
        n_base = len(base)
    else:
        success, n_base = float(np.mean(reached)), len(reached)

    def peak(key: str) -> float:
        return float(max(s[key] for s in summaries))

    return {
        "episodes": len(summaries),
        "success": success,
        "base": n_base,
        "coal_episodes": int(sum(s["collided"] for s in summaries)),
        "coal_steps": int(sum(s["collision_steps"] for s in summaries)),
        "mujoco_episodes": int(sum(s["mujoco_collided"] for s in summaries)),
        "mujoco_steps": int(sum(s["mujoco_contact_steps"] for s in summaries)),
        "min_clearance_mm": 1e3 * float(min(s["min_clearance"] for s in summaries)),
        "sim_peak_acceleration": peak("sim_peak_acceleration"),
        "sim_peak_jerk": peak("sim_peak_jerk"),
        "cmd_peak_acceleration": peak("cmd_peak_acceleration"),
        "cmd_peak_jerk": peak("cmd_peak_jerk"),
        "sim_sign_changes": float(np.mean([s["sim_sign_changes"] for s in summaries])),
        "cmd_sign_changes": float(np.mean([s["cmd_sign_changes"] for s in summaries])),
        "max_tracking_error": peak("max_tracking_error"),
        "step_median_us": float(np.median(lat)),
        "step_p99_us": float(np.percentile(lat, 99)),
    }


def report(rows: dict, title: str) -> str:
    lines = [
        f"\n### {title}\n",
        "| controller | episodes | success | contacts MuJoCo / coal (episodes) | min clearance "
        "[mm] | peak q̈ sim / cmd [rad/s²] | peak jerk sim / cmd [rad/s³] | q̈ sign changes "
        "sim / cmd [1/(joint·s)] | step median / p99 [µs] | × ours |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    ours = rows.get("ours", {}).get("step_median_us", float("nan"))
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['episodes']} | {100 * r['success']:.0f} % of {r['base']} | "
            f"{r['mujoco_episodes']} / {r['coal_episodes']} | {r['min_clearance_mm']:.1f} | "
            f"{r['sim_peak_acceleration']:.0f} / {r['cmd_peak_acceleration']:.0f} | "
            f"{r['sim_peak_jerk']:.3g} / {r['cmd_peak_jerk']:.3g} | "
            f"{r['sim_sign_changes']:.2f} / {r['cmd_sign_changes']:.2f} | "
            f"{r['step_median_us']:.0f} / {r['step_p99_us']:.0f} | "
            f"{r['step_median_us'] / ours:.1f} |"
        )
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="panda-pair", help="scene name or TOML path")
    p.add_argument("--controllers", default="ours,mink,pink")
    p.add_argument("--close", type=int, default=5, help="close-work episodes")
    p.add_argument("--adversarial", type=int, default=2, help="episodes per adversarial scenario")
    p.add_argument("--pink-close", type=int, default=2, help="close-work episodes of pink")
    p.add_argument(
        "--pink-adversarial", type=int, default=4, help="adversarial episodes of pink (in all)"
    )
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--latency", type=int, default=1, help="command latency [control ticks]")
    p.add_argument("--noise", type=float, default=0.0, help="encoder noise [rad]")
    p.add_argument("--control-rate", type=float, default=500.0, help="[Hz], divides 1000")
    p.add_argument("--json", help="write the rows (and every episode summary) here")
    args = p.parse_args()
    scene = load_scene(args.scene)
    builder = ScenarioBuilder(scene)
    settings = PhysicsSettings(latency=args.latency, noise=args.noise)
    physics = PhysicsModel(scene, settings)
    dt = 1.0 / args.control_rate
    names = [x.strip() for x in args.controllers.split(",") if x.strip()]
    t0 = time.perf_counter()
    res: dict = {
        "scene": scene.name,
        "latency_ticks": args.latency,
        "noise_rad": args.noise,
        "control_rate_hz": args.control_rate,
        "margin_m": MARGIN,
    }
    text = []
    if args.close:
        eps = [close_work_episode(builder, args.seed + i) for i in range(args.close)]
        runs = run_set(scene, builder, physics, ["none", *names], eps, True, dt, args.pink_close)
        rows = {k: row(v, runs["none"][: len(v)] if k != "none" else None) for k, v in runs.items()}
        res["close"] = {"rows": rows}
        text.append(report(rows, f"Close work, {scene.name} ({len(eps)} episodes)"))
    if args.adversarial:
        per = [builder.episodes(sc, args.adversarial, args.seed) for sc in ADVERSARIAL]
        # interleaved (swap 0, same-point 0, ..., swap 1, ...): pink's first episodes cover all
        eps = [group[k] for k in range(args.adversarial) for group in per]
        runs = run_set(
            scene, builder, physics, ["none", *names], eps, False, dt, args.pink_adversarial
        )
        rows = {k: row(v, None) for k, v in runs.items()}
        res["adversarial"] = {"rows": rows}
        text.append(
            report(rows, f"Adversarial ({', '.join(ADVERSARIAL)}), {scene.name} ({len(eps)})")
        )
    print(
        f"\nMuJoCo, physics {1e3 * settings.timestep:g} ms, control {args.control_rate:g} Hz, "
        f"latency {args.latency} tick(s), encoder noise {args.noise:g} rad"
    )
    print("\n".join(text))
    print(f"\nwall time {time.perf_counter() - t0:.0f} s; load average {load_average()}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
