"""Compiled evaluator against numpy, in the same run: Γ + ∇Γ at 1000–4000 support vectors for
both model inputs (key points; key points + inter-arm distances), from the features (φ and
∂φ/∂q given) and from q (check, kinematics, Γ, ∇Γ; compiled: one call into the C++
kinematics and evaluator), in float64 and float32, and the whole control step of
``SelfCollisionController`` (float32, closed loop, median / p99): in Python with the numpy
evaluator, in Python with the compiled evaluator, and compiled (``native=True``: C++
kinematics, Γ and the proxsuite solve; also its thread CPU time, which leaves out the time the
step is preempted on a loaded host), beside a fixed piece of numpy work of about the compiled
step's length timed in the same blocks (the host's own jitter: its p99 is the floor of any
loop's p99 here).

    .venv/bin/python benchmarks/compiled.py            # 1000, 2000, 3000, 4000 support vectors
    .venv/bin/python benchmarks/compiled.py --quick    # 1000 and 3000, fewer calls
    .venv/bin/python benchmarks/compiled.py --cpp BUILD/bench_gamma   # and the C++-only timing
    .venv/bin/python benchmarks/compiled.py --realtime --sizes 3000   # and under real-time settings

``--realtime`` adds, for the compiled step and the fixed work, what a real-time deployment
does (``multiarm_sca.bench.realtime.RealTime``): one loop whose blocks take in turn the default
scheduling, pinned to one core, and pinned under SCHED_FIFO 50 (the process's memory locked
and the garbage collector's objects frozen after set-up, for all three); and for every step
loop the steps at the start of a block (the first five, after another loop's block has run:
cold caches) apart from the rest.

Measurements of the two paths alternate in blocks so that both see the same load of this
shared host; each table gives medians and p99 in µs and the ratio numpy / compiled. The C++
benchmark binary is built by ``cmake -S cpp -B BUILD && cmake --build BUILD``.
"""

from __future__ import annotations

import argparse
import subprocess
import time

import numpy as np

from multiarm_sca.bench.loop import ClosedLoop
from multiarm_sca.bench.models import synthetic_model
from multiarm_sca.bench.realtime import RealTime
from multiarm_sca.bench.timing import gc_paused, machine_note, stats_us
from multiarm_sca.runtime import native
from multiarm_sca.runtime.gamma import GammaModel
from multiarm_sca.scene import load_scene

BLOCK = 250
#: steps at the start of each block counted as cold (another loop's block ran before)
COLD = 5


class FixedWork:
    """The host's own jitter: a fixed piece of numpy work (matrix-vector products, about as
    long as a compiled step), timed in the same blocks as the steps. Its p99 / median is what
    this host adds to any loop of that length (timer interrupts, the hypervisor), whatever the
    code."""

    def __init__(self, steps: int, products: int = 8):
        rng = np.random.default_rng(0)
        self.a, self.b, self.products = rng.random((200, 200)), rng.random(200), products
        self.times = np.empty(steps)
        self.done = 0

    def run(self, n: int) -> None:
        a, b = self.a, self.b
        with gc_paused():
            for i in range(self.done, min(self.done + n, len(self.times))):
                t0 = time.perf_counter()
                for _ in range(self.products):
                    a @ b
                self.times[i] = time.perf_counter() - t0
                self.done = i + 1

    def result(self) -> dict:
        return stats_us(self.times[: self.done])


def interleaved(calls: dict[str, list], repeats: int) -> dict[str, dict[str, float]]:
    """Durations of each named list of zero-argument calls (cycled), alternating blocks of
    :data:`BLOCK` calls between the names; µs statistics per name."""
    out = {name: np.empty(repeats) for name in calls}
    for fns in calls.values():
        for fn in fns[:20]:
            fn()
    with gc_paused():
        for start in range(0, repeats, BLOCK):
            for name, fns in calls.items():
                d = out[name]
                for i in range(start, min(start + BLOCK, repeats)):
                    fn = fns[i % len(fns)]
                    t = time.perf_counter()
                    fn()
                    d[i] = time.perf_counter() - t
    return {name: stats_us(d) for name, d in out.items()}


def evaluation_rows(scene, sizes, distances: bool, repeats: int) -> list[str]:
    """Table rows: Γ + ∇Γ from the features and from q, both precisions, both paths."""
    rng = np.random.default_rng(0)
    Q = rng.uniform(scene.lower, scene.upper, size=(200, scene.n_active))
    kin = scene.kinematics()
    feats = []
    for q in Q:
        kin.update(q, jacobians=True)
        feats.append((kin.features().copy(), kin.feature_jacobian().copy()))
    out = np.empty(scene.n_active)
    rows = []
    for n in sizes:
        compiled = synthetic_model(scene, n, seed=n, distances=distances)
        numpy_ = GammaModel(scene, compiled.model_file, native=False)
        for prec in ("float64", "float32"):
            for what in ("features", "q"):

                def calls(m, prec=prec, what=what):
                    if what == "q":
                        return [lambda q=q, m=m: m.gamma_and_grad(q, prec) for q in Q]
                    return [
                        lambda p=p, j=j, m=m: m.gamma_and_grad_from_features(p, j, out, prec)
                        for p, j in feats
                    ]

                r = interleaved({"numpy": calls(numpy_), "compiled": calls(compiled)}, repeats)
                c, p = r["compiled"], r["numpy"]
                rows.append(
                    f"| {n} × {compiled.n_features} | {what} | {prec} | {p['median']:.1f} / "
                    f"{p['p99']:.1f} | {c['median']:.1f} / {c['p99']:.1f} | "
                    f"{p['median'] / c['median']:.2f} |"
                )
    return rows


def step_rows(scene, sizes, distances: bool, steps: int) -> list[str]:
    """Table rows: the closed-loop control step (float32) in Python with the numpy evaluator,
    in Python with the compiled evaluator, and the compiled step (C++ kinematics, Γ, QP)."""
    rows = []
    for n in sizes:
        compiled = synthetic_model(scene, n, seed=n, distances=distances)
        numpy_ = GammaModel(scene, compiled.model_file, native=False)
        loops = {
            "numpy": ClosedLoop(scene, [numpy_], steps),
            "evaluator": ClosedLoop(scene, [compiled], steps, native=False),
            "step": ClosedLoop(scene, [compiled], steps, native=True),
        }
        work = FixedWork(steps)
        for _ in range(0, steps, BLOCK):
            for loop in (*loops.values(), work):
                loop.run(BLOCK)
        res = {k: v.result()["step"] for k, v in loops.items()}
        w = work.result()
        cpu = loops["step"].result()["cpu"]  # thread CPU time of the loop's step call
        p, e, c = (res[k]["total"] for k in ("numpy", "evaluator", "step"))
        cold, warm = block_split(loops["step"].times["total"][: loops["step"].done])
        rows.append(
            f"| {n} × {compiled.n_features} | {p['median']:.1f} / {p['p99']:.1f} | "
            f"{e['median']:.1f} / {e['p99']:.1f} | {c['median']:.1f} / {c['p99']:.1f} | "
            f"{cpu['median']:.1f} / {cpu['p99']:.1f} | {p['median'] / c['median']:.2f} | "
            f"{res['step']['solve']['median']:.1f} | {w['median']:.1f} / {w['p99']:.1f} | "
            f"{cold['median']:.1f} / {warm['median']:.1f} / {warm['p99']:.1f} |"
        )
    return rows


def block_split(times: np.ndarray) -> tuple[dict, dict]:
    """µs statistics of the first :data:`COLD` steps of every block and of the rest (the
    steps of a loop run in blocks of :data:`BLOCK` from index 0)."""
    cold = cold_steps(len(times))
    return stats_us(times[cold]), stats_us(times[~cold])


def cold_steps(n: int) -> np.ndarray:
    """Mask (n,) of the first :data:`COLD` steps of every block of :data:`BLOCK` steps."""
    return (np.arange(n) % BLOCK) < COLD


#: the scheduling of the blocks of :func:`realtime_rows`, in turn
MODES = {
    "default": None,
    "pinned": {"priority": None},
    "pinned, SCHED_FIFO 50": {"priority": 50},
}


def realtime_rows(
    scene, sizes, distances: bool, steps: int, rate: float = 0.0
) -> tuple[list[str], str]:
    """Table rows: the compiled step (float32, closed loop) and the fixed work under each of
    :data:`MODES`, with the cold / warm split. One loop and one piece of fixed work serve all
    modes: their blocks take the modes in turn (so that the same memory, trajectory and cache
    history are compared; only the scheduling differs). The process's memory is locked and
    the garbage collector's objects frozen for the whole run. ``rate`` [Hz] > 0: the loop runs
    at that fixed rate (sleeping between steps), else back to back."""
    rows, note = [], ""
    period = 1.0 / rate if rate > 0 else 0.0
    modes = list(MODES.items())
    total = len(modes) * steps
    for n in sizes:
        compiled = synthetic_model(scene, n, seed=n, distances=distances)
        loop = ClosedLoop(scene, [compiled], total, native=True)
        work = FixedWork(total)
        mode_of = np.zeros(total, dtype=int)  # per step: the mode of its block
        with RealTime(priority=None, lock_memory=True, freeze_gc=True, pin=False) as whole:
            notes = []
            for b, start in enumerate(range(0, total, BLOCK)):
                m = b % len(modes)
                mode_of[start : start + BLOCK] = m
                settings = modes[m][1]
                if settings is None:
                    loop.run(BLOCK, period=period)
                    work.run(BLOCK)
                    continue
                with RealTime(**settings, lock_memory=False, freeze_gc=False) as r:
                    loop.run(BLOCK, period=period)
                    work.run(BLOCK)
                if len(notes) < len(modes) - 1:
                    notes.append(r.describe())
            note = f"whole run: {whole.describe()}; blocks: {' / '.join(notes)}"
        t = loop.times["total"][: loop.done]
        cold = cold_steps(len(t))
        for m, (label, _) in enumerate(modes):
            mask = mode_of[: len(t)] == m
            c, k, w = stats_us(t[mask]), stats_us(t[mask & cold]), stats_us(t[mask & ~cold])
            cpu = stats_us(loop.cpu[: loop.done][mask])
            ws = stats_us(work.times[: work.done][mask[: work.done]])
            rows.append(
                f"| {n} × {compiled.n_features} | {label} | {c['median']:.1f} / {c['p99']:.1f} | "
                f"{k['median']:.1f} / {w['median']:.1f} / {w['p99']:.1f} | "
                f"{cpu['median']:.1f} / {cpu['p99']:.1f} | {ws['median']:.1f} / {ws['p99']:.1f} |"
            )
    return rows, note


def python_parts(scene, n: int = 3000) -> list[str]:
    """Table rows: the Python side of one compiled step at a fixed configuration (warm, best
    of five timeit repeats), part by part, beside the whole step and its C++ call [µs]."""
    import math
    import timeit

    from multiarm_sca.bench.loop import command, start_configuration
    from multiarm_sca.runtime import SelfCollisionController

    model = synthetic_model(scene, n, seed=n, distances=True)
    ctrl = SelfCollisionController(scene, [model], dt=0.002, precision="float32", native=True)
    q, x = start_configuration(scene, [model]), command(scene, 0.0)
    for _ in range(50):
        ctrl.step(q, x)
    impl, solver, qp = ctrl._native.impl, ctrl._solver, ctrl._qp
    lo, hi, k = ctrl._lo, ctrl._hi, scene.n_active
    res = solver.finish(True)
    qdot = np.minimum(np.maximum(res.x[:k], lo), hi)

    def checks() -> None:
        v = qp.b.tolist()
        math.isfinite(sum(v)) and max(map(abs, v))

    parts = {
        "whole step (ctrl.step)": lambda: ctrl.step(q, x),
        "its C++ call (Step.step)": lambda: impl.step(q, False),
        "q check (Step.within)": lambda: ctrl._native.valid(q),
        "command checks": checks,
        "acceptance (solver.finish)": lambda: solver.finish(True),
        "clip into the box": lambda: np.minimum(np.maximum(res.x[:k], lo, out=qdot), hi, out=qdot),
        "collision-row check": lambda: ctrl._collision_ok(qdot),
    }
    rows = []
    for name, fn in parts.items():
        number = 5000 if name.startswith(("whole", "its")) else 20000
        t = min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6
        rows.append(f"| {name} | {t:.2f} |")
    return rows


def continuous_rows(scene, sizes, steps: int, runs: int = 3) -> list[str]:
    """Table rows: the compiled step (3000 × 72 style ψ model, float32) in one uninterrupted
    closed loop of ``steps`` steps per mode, as a deployed controller runs (no other loop's
    blocks in between to evict its caches): default scheduling, then the same under
    :class:`~multiarm_sca.bench.realtime.RealTime` (SCHED_FIFO, pinned, memory locked, gc
    frozen); ``runs`` times each, alternating."""
    rows = []
    for n in sizes:
        model = synthetic_model(scene, n, seed=n, distances=True)
        for k in range(runs):
            cells = []
            for realtime in (False, True):
                loop = ClosedLoop(scene, [model], steps, native=True)
                if realtime:
                    with RealTime():
                        loop.run(steps)
                else:
                    loop.run(steps)
                r = loop.result()["step"]["total"]
                cells.append(f"{r['median']:.1f} / {r['p99']:.1f}")
            rows.append(f"| {n} × {model.n_features} | {k + 1} | {cells[0]} | {cells[1]} |")
    return rows


#: the copies of the compiled Γ kernel on x86-64 (MULTIARM_SCA_KERNEL)
COPIES = ("avx512", "avx2", "baseline")


def copy_rows(cpp: str | None, n: int = 3000, repeats: int = 2000) -> list[str]:
    """One row per copy of the Γ kernel this processor runs: Γ + ∇Γ from q at n × 72
    (key points + distances), float32, numpy and compiled (this script in a subprocess with
    MULTIARM_SCA_KERNEL set), and with ``cpp`` the C++ evaluator against its limit measured
    with the same copy (bench_gamma)."""
    import json
    import os
    import sys

    rows = []
    for copy in COPIES:
        env = {**os.environ, native.KERNEL_ENV: copy}
        one = subprocess.run(
            [sys.executable, __file__, "--one-copy", str(n), "--repeats", str(repeats)],
            capture_output=True, text=True, env=env,
        )  # fmt: skip
        if one.returncode != 0:
            rows.append(f"| {copy} | failed: {one.stderr.strip().splitlines()[-1:]} |||||")
            continue
        r = json.loads(one.stdout.strip().splitlines()[-1])
        if r["kernel"] != copy:
            rows.append(f"| {copy} | not run by this processor ||||||")
            continue
        limit = ""
        if cpp:
            out = subprocess.run(
                [cpp, str(n), "72", "3000"], capture_output=True, text=True, env=env
            ).stdout
            line = next((x for x in out.splitlines() if x.startswith("float32")), "")
            parts = line.split("evaluator / max(arithmetic, reading) ")
            ev = line.split("evaluator ")[1].split(" /")[0] if "evaluator " in line else "?"
            limit = f"{ev} | {parts[1].strip() if len(parts) > 1 else '?'}"
        else:
            limit = "– | –"
        rows.append(
            f"| {copy} | {r['numpy']:.1f} | {r['compiled']:.1f} | "
            f"{r['numpy'] / r['compiled']:.2f} | {limit} |"
        )
    return rows


def one_copy(n: int, repeats: int) -> int:
    """(subprocess of :func:`copy_rows`) Γ + ∇Γ from q, float32, both paths: JSON line."""
    import json

    scene = load_scene("panda-pair")
    rng = np.random.default_rng(0)
    Q = rng.uniform(scene.lower, scene.upper, size=(200, scene.n_active))
    compiled = synthetic_model(scene, n, seed=n, distances=True)
    numpy_ = GammaModel(scene, compiled.model_file, native=False)
    r = interleaved(
        {
            "numpy": [lambda q=q: numpy_.gamma_and_grad(q, "float32") for q in Q],
            "compiled": [lambda q=q: compiled.gamma_and_grad(q, "float32") for q in Q],
        },
        repeats,
    )
    print(json.dumps({"kernel": native.kernel()[0], "numpy": r["numpy"]["median"],
                      "compiled": r["compiled"]["median"]}))  # fmt: skip
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="1000 and 3000 SVs, fewer calls")
    parser.add_argument("--cpp", default=None, help="path of the bench_gamma binary to run too")
    parser.add_argument(
        "--realtime", action="store_true", help="also the step under SCHED_FIFO, pinned, mlockall"
    )
    parser.add_argument(
        "--sizes", default=None, help="comma-separated support-vector counts (default by --quick)"
    )
    parser.add_argument(
        "--only-realtime", action="store_true", help="with --realtime: skip the other tables"
    )
    parser.add_argument(
        "--parts", action="store_true", help="only the Python side of one compiled step, by part"
    )
    parser.add_argument(
        "--rate", type=float, default=0.0, help="with --realtime: also the loop at this rate [Hz]"
    )
    parser.add_argument(
        "--continuous",
        type=int,
        default=0,
        metavar="N",
        help="only the compiled step in one uninterrupted loop of N steps per mode (default "
        "scheduling, then real-time), three times",
    )
    parser.add_argument(
        "--copies",
        action="store_true",
        help="only Γ + ∇Γ at 3000 × 72 float32 under each copy of the compiled kernel this "
        "processor runs (MULTIARM_SCA_KERNEL), numpy beside it; with --cpp also the C++ "
        "evaluator against its limit per copy",
    )
    parser.add_argument("--one-copy", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--repeats", type=int, default=2000, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if not native.available():
        print("multiarm_sca_native is not built (pip install ./cpp): nothing to compare")
        return 1
    if args.one_copy:
        return one_copy(args.one_copy, args.repeats)
    print(f"backend: {native.backend()}")
    if args.copies:
        print("\n### Γ + ∇Γ from q, 3000 × 72 (key points + distances), float32, per kernel copy")
        print("(µs, median; C++ alone: evaluator median and its ratio to the limit measured "
              "with the same copy)\n")  # fmt: skip
        print("| copy | numpy | compiled | numpy / compiled | C++ evaluator | C++ / limit |")
        print("|---|---|---|---|---|---|")
        print("\n".join(copy_rows(args.cpp)))
        print(machine_note())
        return 0
    sizes = (1000, 3000) if args.quick else (1000, 2000, 3000, 4000)
    if args.sizes:
        sizes = tuple(int(x) for x in args.sizes.split(","))
    repeats, steps = (1000, 1000) if args.quick else (4000, 4000)
    scene = load_scene("panda-pair")
    print(machine_note())
    if args.continuous > 0:
        print(
            f"\n### compiled step (float32, key points + distances), one loop of "
            f"{args.continuous} steps per mode (µs, median / p99)\n"
        )
        print("| size | run | default scheduling | SCHED_FIFO, pinned, mlockall, gc frozen |")
        print("|---|---|---|---|")
        print("\n".join(continuous_rows(scene, sizes if args.sizes else (3000,), args.continuous)))
        print(machine_note())
        return 0
    if args.parts:
        print("\n### the Python side of one compiled step (3000 × 72, float32, warm), µs\n")
        print("| part | µs |\n|---|---:|")
        print("\n".join(python_parts(scene)))
        print(machine_note())
        return 0
    if args.realtime:
        print(
            f"\n### compiled step (float32, key points + distances), normal and real-time "
            f"(µs, median / p99; cold: the first {COLD} steps of each block of {BLOCK})\n"
        )
        header = (
            "| size | scheduling | step | cold median / warm median / warm p99 | "
            "thread CPU | fixed numpy work (host jitter) |\n|---|---|---|---|---|---|"
        )
        print(header)
        rows, note = realtime_rows(scene, sizes, True, steps)
        print("\n".join(rows))
        print(f"\nreal-time settings: {note}")
        if args.rate > 0:
            print(f"\nthe same at a fixed rate of {args.rate:g} Hz (sleeping between steps):\n")
            print(header)
            rows, _ = realtime_rows(scene, sizes, True, steps, args.rate)
            print("\n".join(rows))
        if args.only_realtime:
            print(machine_note())
            return 0
    for distances in (False, True):
        name = "key points + distances" if distances else "key points"
        print(f"\n### Γ + ∇Γ, model input: {name} (µs, median / p99; ratio of medians)\n")
        print("| size | from | precision | numpy | compiled | numpy / compiled |")
        print("|---|---|---|---|---|---|")
        print("\n".join(evaluation_rows(scene, sizes, distances, repeats)))
        print(f"\n### control step (float32), model input: {name}\n")
        print(
            "| size | Python step, numpy Γ | Python step, compiled Γ | compiled step | "
            "compiled step, thread CPU | numpy / compiled step | compiled solve | "
            "fixed numpy work (host jitter) | compiled step: cold median / warm median / "
            "warm p99 |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        print("\n".join(step_rows(scene, sizes, distances, steps)))
    if args.cpp:
        print("\n### the C++ evaluation from C++ alone\n")
        for n in sizes:
            print(
                subprocess.run(
                    [args.cpp, str(n), "72", "5000"], capture_output=True, text=True
                ).stdout
            )
    print(machine_note())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
