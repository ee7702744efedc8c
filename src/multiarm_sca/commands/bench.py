"""``multiarm-sca bench``: time the control step of a model, side by side with its peers.

Per-step breakdown (φ and Jacobians, Γ + ∇Γ, QP update, solve, total; median, p99, max) of
:class:`~multiarm_sca.runtime.SelfCollisionController` over a closed-loop trajectory, and in the
same run: ``GammaModel.gamma_and_grad`` (Γ + ∇Γ from q: check, φ, ∂φ/∂q and chain rule; in
the controller's precision, float32 by default, and in float64), the
exact coal distance between the arms for one configuration (meshes and convex hulls), a
scikit-learn ``SVC.decision_function`` on one sample with the same number of support vectors,
and one step of pink's ``SelfCollisionBarrier`` IK on the same scene (convex hulls). The peers
are imported here, lazily (this module is not part of the runtime).

The functions are shared with ``benchmarks/runtime.py`` (sweep over synthetic models).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import gc
import os
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

STEP_FIELDS = ("kinematics", "gamma", "qp_update", "solve", "total")
STEP_LABELS = {
    "kinematics": "φ, J, task J",
    "gamma": "Γ + ∇Γ",
    "qp_update": "QP update",
    "solve": "solve",
    "total": "total step",
}


# ---------------------------------------------------------------------------- measurements
def stats_us(samples: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Median, p99 and max of durations [s], in µs."""
    a = np.asarray(samples, dtype=float) * 1e6
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "n": int(a.size),
    }


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Disable Python's garbage collector inside the block (as a control loop should)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def time_calls(fn: Callable[[], object], repeats: int, warmup: int = 3) -> dict[str, float]:
    """Time ``repeats`` calls of ``fn`` (after ``warmup`` calls); µs statistics."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - t
    return stats_us(out)


def synthetic_model(scene, n_sv: int, seed: int = 0, distances: bool = False):
    """A Γ model of ``n_sv`` support vectors for the first two arms: the scaled inputs of
    random configurations, random signed coefficients (timing only, not a collision model);
    with ``distances`` the input ψ appends the inter-arm key-point distances."""
    from multiarm_sca.runtime import GammaModel
    from multiarm_sca.scene.distances import with_distances

    rng = np.random.default_rng(seed)
    arms = [scene.arms[0].name, scene.arms[1].name]
    cols = scene.feature_columns(arms)
    Q = rng.uniform(scene.lower, scene.upper, size=(max(n_sv, 500), scene.n_active))
    F = scene.features(Q)[:, cols]
    if distances:
        F = with_distances(F, scene.distance_pairs(arms))
    mean, scale = F.mean(axis=0), F.std(axis=0)
    X = (F[:n_sv] - mean) / scale
    gamma = 1.0 / F.shape[1]
    return GammaModel.from_arrays(
        scene, X, rng.normal(size=n_sv) * (8.0 / np.sqrt(n_sv)), gamma, bias=1.5,
        feature_mean=mean, feature_scale=scale, distances=distances,
    )  # fmt: skip


def command(scene, t: float) -> np.ndarray:
    """Desired task velocities [m/s] at time t: a figure per arm (0.3 m/s, 0.25 Hz)."""
    n_arms = len(scene.arms)
    phase = np.arange(n_arms)[:, None] * 2.0
    w = 2 * np.pi * 0.25
    return 0.3 * np.hstack(
        [np.sin(w * t + phase), np.cos(w * t + phase), 0.5 * np.sin(2 * w * t + phase)]
    )


def start_configuration(
    scene, models, n: int = 256, seed: int = 0, level: float = 2.3
) -> np.ndarray:
    """Of ``n`` seeded random configurations, the one whose min Γᵢ is closest above
    ``level`` (free, near the constraint level 2, so that the constraint becomes active on the
    way); the scene's home without models."""
    if not models:
        return scene.home.copy()
    span = scene.upper - scene.lower
    rng = np.random.default_rng(seed)
    Q = rng.uniform(scene.lower + 0.1 * span, scene.upper - 0.1 * span, (n, scene.n_active))
    score = np.min([m.gamma_batch(Q) for m in models], axis=0)
    above = np.where(score > level, score, np.inf)
    return Q[int(np.argmin(above))] if np.isfinite(above).any() else Q[int(np.argmax(score))]


class ClosedLoop:
    """One controller driven in closed loop along :func:`command` from
    :func:`start_configuration`, run in blocks (:meth:`run`) so that several can be
    interleaved; :meth:`result` gives the per-step timings, status counts, Γ range and the
    configurations visited."""

    def __init__(self, scene, models, steps: int, dt: float = 0.002, precision: str = "float32"):
        from multiarm_sca.runtime import SelfCollisionController

        self.scene, self.steps, self.dt = scene, steps, dt
        self.ctrl = SelfCollisionController(scene, models, dt=dt, precision=precision)
        self.q = start_configuration(scene, models)
        self.times = {f: np.empty(steps) for f in STEP_FIELDS}
        self.cpu = np.empty(steps)  # thread CPU time of the step call: excludes preemption
        self.status: dict[str, int] = {}
        self.gammas = np.empty((steps, len(models)))
        self.Q = np.empty((steps, scene.n_active))
        self.host = np.full(steps, np.nan)  # host reference [µs] taken before each block
        self.done = 0
        for _ in range(20):  # warm-up
            self.ctrl.step(self.q, command(scene, 0.0))

    def run(self, n: int, host_reference: float = float("nan")) -> None:
        """The next ``n`` steps (fewer at the end), garbage collector paused; the steps are
        tagged with ``host_reference``."""
        scene, ctrl, dt, q = self.scene, self.ctrl, self.dt, self.q
        self.host[self.done : self.done + n] = host_reference
        with gc_paused():
            for i in range(self.done, min(self.done + n, self.steps)):
                xdot = command(scene, i * dt)
                c0 = time.thread_time()
                res = ctrl.step(q, xdot)
                self.cpu[i] = time.thread_time() - c0
                for f in STEP_FIELDS:
                    self.times[f][i] = getattr(res.timings, f)
                self.status[str(res.status)] = self.status.get(str(res.status), 0) + 1
                self.gammas[i] = res.gamma
                self.Q[i] = q
                q = np.clip(q + dt * res.qdot, scene.lower, scene.upper)
                self.done = i + 1
        self.q = q

    def result(self) -> dict[str, Any]:
        k = self.done
        gammas = self.gammas[:k]
        return {
            "step": {f: stats_us(self.times[f][:k]) for f in STEP_FIELDS},
            "cpu": stats_us(self.cpu[:k]),
            "status": self.status,
            "gamma_min": float(gammas.min()) if gammas.size else float("nan"),
            "gamma_max": float(gammas.max()) if gammas.size else float("nan"),
            "Q": self.Q[:k],
            "host": self.host[:k],
        }


def run_controller(scene, models, steps: int, dt: float = 0.002) -> dict[str, Any]:
    """Closed loop of ``steps`` controller steps (:class:`ClosedLoop`, in one block)."""
    loop = ClosedLoop(scene, models, steps, dt)
    loop.run(steps)
    return loop.result()


def gamma_and_grad_durations(model, Q: np.ndarray, precision: str | None = None) -> np.ndarray:
    """Durations [s] of ``model.gamma_and_grad(q, precision)`` (check, φ, ∂φ/∂q, Γ, ∇Γ) over
    the configurations Q (after 20 untimed calls)."""
    out = np.empty(len(Q))
    for q in Q[:20]:
        model.gamma_and_grad(q, precision)
    with gc_paused():
        for i, q in enumerate(Q):
            t = time.perf_counter()
            model.gamma_and_grad(q, precision)
            out[i] = time.perf_counter() - t
    return out


def convex_scene(scene):
    """The same scene with convex hulls of every collision mesh (a new Scene)."""
    from multiarm_sca.scene import Scene

    spec = dataclasses.replace(
        scene.spec, geometry=dataclasses.replace(scene.spec.geometry, mode="convex")
    )
    return Scene(spec)


def time_coal_distance(scene, q: np.ndarray, pair: tuple[int, int], repeats: int):
    """Exact distances (coal via ``pin.computeDistances``) of every geometry pair between the
    two arms of ``pair`` at q: placements update + distances."""
    import pinocchio as pin

    gm = scene.geom_model.copy()
    gm.removeAllCollisionPairs()
    for k in scene.pair_collision_indices[pair]:
        i, j = scene.collision_pairs[k]
        gm.addCollisionPair(pin.CollisionPair(i, j))
    data = scene.model.createData()
    gdata = pin.GeometryData(gm)
    qp = scene.to_pinocchio(q)

    def call() -> None:
        pin.computeDistances(scene.model, data, gm, gdata, qp)

    stats = time_calls(call, repeats)
    call()
    stats["min_distance"] = float(min(r.min_distance for r in gdata.distanceResults))
    stats["pairs"] = len(gm.collisionPairs)
    return stats


def time_svc(n_sv: int, n_features: int, repeats: int, seed: int = 0) -> dict[str, float]:
    """scikit-learn ``SVC.decision_function`` on one sample, for an RBF SVC with about
    ``n_sv`` support vectors (fitted on random labels so that nearly every point is one)."""
    from sklearn.svm import SVC

    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n_sv, n_features))
    y = np.where(rng.random(n_sv) < 0.5, -1, 1)
    svc = SVC(C=1e3, gamma=1.0 / n_features).fit(X, y)
    x = rng.normal(size=(1, n_features))
    stats = time_calls(lambda: svc.decision_function(x), repeats)
    stats["n_support"] = int(svc.support_vectors_.shape[0])
    return stats


def time_pink(scene_convex, q: np.ndarray, repeats: int, dt: float = 0.002) -> dict[str, Any]:
    """One step of pink IK with ``SelfCollisionBarrier`` over every collision pair of the
    (convex) scene and a position ``FrameTask`` per arm: ``Configuration.update`` (FK,
    collisions, distances) + ``solve_ik``. Uses the QP backend that qpsolvers has."""
    import pinocchio as pin
    import qpsolvers
    from pink import Configuration, solve_ik
    from pink.barriers import SelfCollisionBarrier
    from pink.tasks import FrameTask

    solvers = qpsolvers.available_solvers
    backend = "proxqp" if "proxqp" in solvers else solvers[0]
    model = scene_convex.model
    gm = scene_convex.geom_model
    conf = Configuration(
        model, model.createData(), scene_convex.to_pinocchio(q), collision_model=gm,
        collision_data=pin.GeometryData(gm),
    )  # fmt: skip
    tasks = []
    for arm in scene_convex.arms:
        task = FrameTask(arm.task_frame, position_cost=1.0, orientation_cost=0.0)
        target = conf.get_transform_frame_to_world(arm.task_frame).copy()
        target.translation[2] += 0.05
        task.set_target(target)
        tasks.append(task)
    barrier = SelfCollisionBarrier(n_collision_pairs=len(gm.collisionPairs), d_min=0.02)
    qp = scene_convex.to_pinocchio(q)

    def call() -> None:
        conf.update(qp)
        solve_ik(conf, tasks, dt, solver=backend, barriers=[barrier], safety_break=False)

    stats: dict[str, Any] = dict(time_calls(call, repeats))
    stats["backend"] = backend
    stats["available"] = list(solvers)
    stats["pairs"] = len(gm.collisionPairs)
    return stats


def free_configuration(scene_convex, clearance: float = 0.05, seed: int = 0) -> np.ndarray:
    """The first random configuration (seeded) whose convex hulls are ``clearance`` [m] apart
    (then the meshes are too): a collision-free point for the peers."""
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    model, gm = scene_convex.model, scene_convex.geom_model
    data, gdata = model.createData(), pin.GeometryData(gm)
    for _ in range(1000):
        q = rng.uniform(scene_convex.lower, scene_convex.upper)
        pin.computeDistances(model, data, gm, gdata, scene_convex.to_pinocchio(q))
        if min(r.min_distance for r in gdata.distanceResults) > clearance:
            return q
    raise RuntimeError("no collision-free configuration found in 1000 samples")


def time_peers(scene, n_svs: Sequence[int], repeats: int) -> dict[str, Any]:
    """Every peer of the module docstring, at one collision-free configuration."""
    pair = scene.arm_pairs[0]
    convex = convex_scene(scene)
    q = free_configuration(convex)
    peers: dict[str, Any] = {
        "coal_mesh": time_coal_distance(scene, q, pair, max(5, repeats // 20)),
        "coal_convex": time_coal_distance(convex, q, pair, repeats),
    }
    n_feat = len(scene.feature_columns(list(pair)))
    for n in n_svs:
        peers[f"svc_{n}"] = time_svc(n, n_feat, max(repeats, 200))
    peers["coal_mesh"]["repeats"] = max(5, repeats // 20)
    try:
        peers["pink"] = time_pink(convex, q, max(20, repeats // 4))
    except ImportError as exc:
        peers["pink"] = {"error": f"pink not installed ({exc}); pip install -e '.[bench]'"}
    return peers


# ---------------------------------------------------------------------------- report
def _cell(s: dict[str, float]) -> str:
    return f"{s['median']:.1f} / {s['p99']:.1f} / {s['max']:.0f}"


def _gg_cell(s: dict[str, float]) -> str:
    fast = s.get("fast_host_median")
    return _cell(s) + (f" (host fast: {fast:.1f})" if fast is not None else "")


def _fast_cell(r: dict[str, Any]) -> str:
    fast = r.get("fast_host")
    if not fast or not fast["n"]:
        return "–"
    return f"{_cell(fast)} ({100 * fast['fraction']:.0f} %)"


def format_report(
    scene, results: dict[int, dict[str, Any]], peers: dict[str, Any], reference: int
) -> str:
    """Markdown tables: the step breakdown per model size, then the peers with ratios to our
    step and our Γ + ∇Γ at ``reference`` support vectors."""
    first = next(iter(results.values()))
    steps = first["step"]["total"]["n"]
    host = first.get("host_reference")
    note = f" (host reference before / after: {host[0]:.2f} / {host[1]:.2f} µs" if host else ""
    if host and "fast_host" in first:
        note += f"; host fast: block reference ≤ {first['fast_host']['reference_max']:.2f} µs"
    note += ")" if host else ""
    if len(results) > 1:
        note = f", the models interleaved in blocks of {BLOCK_STEPS} steps{note}"
    lines = [
        f"Control step, scene {scene.name}, {steps} closed-loop steps, dt 2 ms{note} "
        "[µs: median / p99 / max]",
        "",
        "| SVs | "
        + " | ".join(STEP_LABELS[f] for f in STEP_FIELDS)
        + " | step CPU time | total step, host fast (share of steps) | gamma_and_grad(q) in "
        "the step's precision (median, host fast) | the same in float64 | statuses | Γ range |",
        "|---:|" + "---|" * (len(STEP_FIELDS) + 6),
    ]
    for n, r in results.items():
        st = ", ".join(f"{k} {v}" for k, v in sorted(r["status"].items()))
        lines.append(
            f"| {n} | "
            + " | ".join(_cell(r["step"][f]) for f in STEP_FIELDS)
            + f" | {_cell(r['cpu'])} | {_fast_cell(r)} | {_gg_cell(r['gamma_and_grad'])} | "
            f"{_gg_cell(r['gamma_and_grad_f64'])} | {st} | "
            f"{r['gamma_min']:.2f} … {r['gamma_max']:.2f} |"
        )
    if not peers:
        return "\n".join(lines)
    ref = results[reference]
    step_med = ref["step"]["total"]["median"]
    gg_med = ref["gamma_and_grad"]["median"]
    lines += [
        "",
        f"Peers, same run, one configuration [µs]; ratios to our step ({step_med:.1f} µs) and "
        f"our gamma_and_grad ({gg_med:.1f} µs) at {reference} SVs (SVC rows: ours at the same "
        "size)",
        "",
        "| peer | median | p99 | peer / our step | peer / our Γ+∇Γ |",
        "|---|---:|---:|---:|---:|",
    ]

    def row(name: str, s: dict[str, Any], ours: dict[str, Any] = ref) -> None:
        step, gg = ours["step"]["total"]["median"], ours["gamma_and_grad"]["median"]
        lines.append(
            f"| {name} | {s['median']:.1f} | {s['p99']:.1f} | {s['median'] / step:.1f}× "
            f"| {s['median'] / gg:.1f}× |"
        )

    for key, label in (("coal_mesh", "meshes"), ("coal_convex", "convex hulls")):
        if key in peers:
            p = peers[key]
            row(f"coal distance, {p['pairs']} pairs, {label} (d = {p['min_distance']:.3f} m)", p)
    for key, p in peers.items():
        if key.startswith("svc_"):
            ours = results.get(int(key[4:]), ref)
            row(f"sklearn SVC.decision_function, 1 sample, {p['n_support']} SVs (Γ only)", p, ours)
    pink = peers.get("pink")
    if pink is not None and "error" in pink:
        lines.append(f"| pink SelfCollisionBarrier step | {pink['error']} | | | |")
    elif pink is not None:
        row(
            f"pink SelfCollisionBarrier IK step, {pink['pairs']} convex pairs, "
            f"qpsolvers '{pink['backend']}'", pink,
        )  # fmt: skip
    return "\n".join(lines)


def host_reference_us(repeats: int = 2000) -> float:
    """Median time [µs] of a fixed sequence of ten small numpy calls: the speed of this host
    right now. (This shared 2-core host switches, within seconds and for whole processes,
    between two speeds about 1.7× apart: 3.4 µs and 5.6–6.8 µs here. Compare runs by it.)"""
    a, b, out = np.ones(14), np.full(14, 2.0), np.empty(14)

    def sequence() -> None:
        for _ in range(5):
            np.multiply(a, b, out=out)
            np.add(out, a, out=out)

    return time_calls(sequence, repeats, warmup=50)["median"]


def machine_note() -> str:
    load = os.getloadavg()
    return (
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores; "
        f"host reference {host_reference_us():.2f} µs (10 small numpy calls); "
        "gc disabled during the timed loops"
    )


#: closed-loop steps per model before the next model's turn (benchmark_models)
BLOCK_STEPS = 500
#: a block ran with the host in its fast state if its reference was within this factor of the
#: fastest reference of the run
FAST_HOST_FACTOR = 1.25


def benchmark_models(
    scene,
    models: dict[int, Any],
    steps: int,
    peer_repeats: int | None,
    precision: str = "float32",
):
    """Controller (its models evaluated in ``precision``) + gamma_and_grad in that precision
    and in float64 for every model (keyed by its SV count); then the peers. The closed loops of
    the models run interleaved in blocks of ``BLOCK_STEPS`` steps, so that every model sees the
    same mix of the host's speeds (the host reference is taken before every block)."""
    loops = {
        n: ClosedLoop(scene, [model], steps, precision=precision) for n, model in models.items()
    }
    before = host_reference_us(500)
    for _ in range(0, steps, BLOCK_STEPS):
        for loop in loops.values():
            loop.run(BLOCK_STEPS, host_reference_us(200))
    after = host_reference_us(500)
    results = {n: loop.result() for n, loop in loops.items()}
    fastest = min(float(np.nanmin(r["host"])) for r in results.values())
    for n, r in results.items():
        fast = r.pop("host") <= FAST_HOST_FACTOR * fastest
        r["fast_host"] = stats_us(loops[n].times["total"][: loops[n].done][fast]) | {
            "fraction": float(fast.mean()),
            "reference_max": FAST_HOST_FACTOR * fastest,
        }
    # gamma_and_grad on the configurations each loop visited, in the controller's precision and
    # in float64, in the same interleaved blocks
    durations: dict[tuple[int, str], list[np.ndarray]] = {}
    block_refs: list[float] = []
    for start in range(0, steps, BLOCK_STEPS):
        block_refs.append(host_reference_us(200))
        for n, model in models.items():
            Q = results[n]["Q"][start : start + BLOCK_STEPS]
            for key, p in (("gamma_and_grad", precision), ("gamma_and_grad_f64", "float64")):
                durations.setdefault((n, key), []).append(gamma_and_grad_durations(model, Q, p))
    for (n, key), parts in durations.items():
        results[n][key] = stats_us(np.concatenate(parts))
        limit = FAST_HOST_FACTOR * fastest
        fast = [p for p, h in zip(parts, block_refs, strict=True) if h <= limit]
        if fast:
            results[n][key]["fast_host_median"] = float(np.median(np.concatenate(fast))) * 1e6
    for r in results.values():
        r["host_reference"] = (before, after)
        r.pop("Q")
    peers = {}
    if peer_repeats:
        peers = time_peers(scene, list(models), peer_repeats)
    return results, peers


# ---------------------------------------------------------------------------- CLI
def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="time the control step of a model against coal, scikit-learn and pink",
        description=(
            "Run the self-collision controller with MODEL in closed loop for --steps steps "
            "and print the per-step breakdown (φ and Jacobians, Γ + ∇Γ, QP update, solve, "
            "total: median / p99 / max in µs), then the peers in the same run: exact coal "
            "distance between the arms (meshes, convex hulls), scikit-learn "
            "SVC.decision_function with the same number of support vectors, and one pink "
            "SelfCollisionBarrier IK step (needs the 'bench' extra: pin-pink, qpsolvers)."
        ),
    )
    p.add_argument("--model", required=True, type=Path, help="model file (.npz, format v2 or v1)")
    p.add_argument(
        "--scene",
        default=None,
        help="scene name or TOML file (default: the scene named in the model's metadata)",
    )
    p.add_argument(
        "--steps", type=int, default=10000, help="closed-loop controller steps (default: 10000)"
    )
    p.add_argument(
        "--peer-repeats",
        type=int,
        default=200,
        help="timed calls per peer, 0 skips the peers (default: 200)",
    )
    p.add_argument(
        "--precision",
        choices=("float32", "float64"),  # runtime.gamma.PRECISIONS (not imported by --help)
        default="float32",
        help="precision of Γ and ∇Γ in the controller (default float32; gamma_and_grad is "
        "timed in it and in float64)",
    )
    p.add_argument(
        "--json",
        type=Path,
        default=None,
        help="also write the numbers to this JSON file (- for stdout)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from multiarm_sca.commands.common import write_json
    from multiarm_sca.errors import UsageError
    from multiarm_sca.runtime import GammaModel, read_model_file
    from multiarm_sca.scene import load_scene

    if args.steps < 100:
        raise UsageError(f"--steps must be at least 100, got {args.steps}")
    model_file = read_model_file(args.model)  # read once: its metadata names the scene
    scene = load_scene(args.scene or model_file.metadata.get("scene", "panda-pair"))
    model = GammaModel(scene, model_file, args.model)  # what load_model does, without re-reading
    results, peers = benchmark_models(
        scene, {model.n_support: model}, args.steps, args.peer_repeats, args.precision
    )
    print(
        f"model {args.model} ({model.n_support} SVs, arms {model.arms[0]}-{model.arms[1]}; "
        f"controller in {args.precision})"
    )
    print(machine_note())
    print()
    print(format_report(scene, results, peers, model.n_support))
    if args.json:
        write_json(args.json, {"results": results, "peers": peers})
    return 0
