"""``multiarm-sca pipeline``: generate → train → evaluate → simulate → bench, with a report."""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from multiarm_sca.commands.arguments import non_negative_int, positive_int

DESCRIPTION = """\
Run the whole chain on one scene through the same commands a user calls, and write
OUT/report.md (step table, every step's output, the closed-loop table and plots).

presets:
  quick  balanced training set of 60 k points, budget 1000, test sets 20 k uniform / 10 k
         balanced / 2 k boundary, 5 closed-loop episodes per adversarial scenario with and
         without SCA with the classifier, and the same plus close work with the exact
         near field (a few minutes on 2 cores; what `make demo` runs)
  paper  the original's scale: 5.4 M balanced points (reuses datasets/paper-balanced.zarr if it
         exists and matches the scene, n and sampler), budget 3000, test sets reused from
         datasets/test-{uniform,balanced,boundary}.zarr when they match, 100 episodes per
         scenario (hours)
  smoke  tiny sizes and 1 s episodes: checks that the chain runs (seconds), nothing more

Each step starts with a one-line header on stderr (pipeline step k/n: name) and shows its
own progress bars; -q passes --quiet to every step (no headers, no bars), -v passes -v (the
solvers' detail)."""


@dataclass(frozen=True)
class Preset:
    """Sizes of one pipeline run (n: rows; episodes: per adversarial scenario)."""

    train_n: int
    budget: int
    test_n: dict[str, int]
    episodes: int
    jobs: int = 2
    duration: float = 4.0  # episode time limit [s]
    bench_args: list[str] = field(default_factory=list)
    shared_train: str | None = None  # reuse this dataset if it matches
    shared_tests: dict[str, str] = field(default_factory=dict)


PRESETS = {
    "quick": Preset(
        train_n=60_000,
        budget=1000,
        test_n={"uniform": 20_000, "balanced": 10_000, "boundary": 2_000},
        episodes=5,
        bench_args=["--steps", "2000", "--peer-repeats", "50"],
    ),
    # a seconds-long end-to-end check of the chain (used by the tests), not a meaningful model
    "smoke": Preset(
        train_n=2_000,
        budget=100,
        test_n={"uniform": 2_000, "balanced": 1_000, "boundary": 200},
        episodes=1,
        duration=1.0,
        bench_args=["--steps", "200", "--peer-repeats", "0"],
    ),
    "paper": Preset(
        train_n=5_400_000,
        budget=3000,
        test_n={"uniform": 200_000, "balanced": 200_000, "boundary": 50_000},
        episodes=100,
        shared_train="datasets/paper-balanced.zarr",
        shared_tests={k: f"datasets/test-{k}.zarr" for k in ("uniform", "balanced", "boundary")},
    ),
}
TEST_SEEDS = {"uniform": 101, "balanced": 102, "boundary": 103}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "pipeline",
        help="generate, train, evaluate, simulate, bench; writes a markdown report",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scene", default="panda-pair", help="scene (default panda-pair)")
    p.add_argument("--preset", choices=sorted(PRESETS), default="quick", help="default quick")
    p.add_argument("--out", default="pipeline-out", help="output folder (default pipeline-out)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="training-set seed (default 0)")
    p.add_argument("--jobs", type=positive_int, default=None, help="worker processes (default 2)")
    p.set_defaults(func=run)


class _Tee(io.TextIOBase):
    """Writes to the real stdout and keeps a copy."""

    def __init__(self, stream):
        self.stream = stream
        self.buffer_ = io.StringIO()

    def write(self, s: str) -> int:
        self.stream.write(s)
        self.buffer_.write(s)
        return len(s)

    def flush(self) -> None:
        self.stream.flush()


@dataclass
class StepRecord:
    name: str
    argv: list[str]
    seconds: float = 0.0
    rc: int = 0
    output: str = ""
    note: str = ""


def _matches(path: Path, scene, n: int | None, sampler: str) -> str:
    """Empty string if ``path`` is a complete dataset of ``scene`` from ``sampler`` with ``n``
    rows (any number if None) and stored features, else why not."""
    from multiarm_sca.sampling.errors import DatasetError
    from multiarm_sca.sampling.store import open_dataset

    if not path.exists():
        return "absent"
    try:
        ds = open_dataset(path)
    except DatasetError as exc:
        return str(exc)
    a = ds.attrs
    if a.get("scene_fingerprint") != scene.fingerprint:
        return "other scene fingerprint"
    if a.get("sampler") != sampler or (n is not None and int(a.get("n", -1)) != n):
        return f"sampler {a.get('sampler')} n {a.get('n')}, not {sampler} n {n}"
    if not a.get("features"):
        return "no stored features"
    return ""


def _run_step(step: StepRecord) -> StepRecord:
    from multiarm_sca.commands.program import main

    print(f"\n$ multiarm-sca {' '.join(step.argv)}", flush=True)
    tee = _Tee(sys.stdout)
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(tee):
        step.rc = main(step.argv)
    step.seconds = time.perf_counter() - t0
    step.output = tee.buffer_.getvalue()
    return step


def _dataset_step(name, scene_name, sampler, n, seed, out: Path) -> StepRecord:
    argv = ["dataset", "generate", "--scene", scene_name, "--sampler", sampler, "--n", str(n)]
    argv += ["--seed", str(seed), "--features", "--out", str(out)]
    if out.exists():
        argv.append("--resume")
    return StepRecord(name, argv)


def _verbosity_flags(args) -> list[str]:
    """The pipeline's own -q/-v, passed on to every step."""
    if getattr(args, "quiet", False):
        return ["--quiet"]
    return ["-v"] * int(getattr(args, "verbose", 0) or 0)


def run(args) -> int:
    with contextlib.ExitStack() as stack:
        return _run(args, stack)


def _run(args, stack: contextlib.ExitStack) -> int:
    from multiarm_sca.commands.program import build_parser
    from multiarm_sca.progress import progress
    from multiarm_sca.scene import load_scene
    from multiarm_sca.sim.errors import SimulationError

    preset = PRESETS[args.preset]
    jobs = args.jobs or preset.jobs
    scene = load_scene(args.scene)
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    needed = ("dataset", "train", "evaluate", "simulate", "bench")
    missing = [c for c in needed if c not in (sub.choices or {})]
    if missing:
        raise SimulationError(f"pipeline needs the commands {', '.join(missing)}")
    from multiarm_sca.outputs import check_output_dir

    out = check_output_dir(args.out, "--out")
    (out / "datasets").mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    steps: list[StepRecord] = []

    from multiarm_sca.scene.reach import reachable_pairs

    pairs = reachable_pairs(scene)
    # per arm pair: datasets, train, evaluate; then simulate, bench
    n_steps = len(pairs) * (1 + len(preset.test_n) + 2) + 3
    # a header line per step (the steps draw their own bars)
    bar = stack.enter_context(progress(n_steps, "pipeline", unit="step", lines=True))
    flags = _verbosity_flags(args)

    def do(step: StepRecord) -> StepRecord:
        bar.step(step.name)
        step.argv += flags
        steps.append(_run_step(step))
        bar.advance()
        if step.rc:
            _write_report(out, args, preset, steps, time.perf_counter() - t_start)
            raise SimulationError(f"pipeline step '{step.name}' failed (exit {step.rc})")
        return step

    # ---- data and models: one per arm pair that can touch (all of them for two arms)
    for a, b in scene.arm_pairs:
        if (a, b) not in pairs:
            note = f"skipped: arms {scene.arms[a].name} and {scene.arms[b].name} cannot touch"
            print(f"pair {scene.arms[a].name},{scene.arms[b].name} {note}")
            steps.append(
                StepRecord(f"pair {scene.arms[a].name}-{scene.arms[b].name}", [], note=note)
            )
    if not pairs:
        raise SimulationError(f"scene '{scene.name}': no two arms can touch; nothing to learn")
    models = []
    for a, b in pairs:
        tag = "" if len(scene.arms) == 2 else f"{scene.arms[a].name}-{scene.arms[b].name}"
        pair_arg = [] if not tag else ["--pair", f"{scene.arms[a].name},{scene.arms[b].name}"]
        models.append(_pair_steps(args, preset, scene, out, tag, pair_arg, jobs, do, steps, bar))
    # ---- closed loop and latency
    sim = ["simulate", "--scene", args.scene, "--scenario", "all"]
    for model in models:
        sim += ["--model", str(model)]
    sim += ["--episodes", str(preset.episodes), "--duration", str(preset.duration)]
    sim += ["--compare", "--jobs", str(jobs)]
    sim += ["--plot", str(out / "plots"), "--json", str(out / "closed_loop.json"), "--markdown"]
    do(StepRecord("simulate", sim))
    # the default controller, the exact near field (no model): close work and the adversarial four
    near = ["simulate", "--scene", args.scene, "--scenario", "close-work,all"]
    near += ["--episodes", str(preset.episodes), "--duration", str(preset.duration)]
    near += ["--compare", "--jobs", str(jobs), "--markdown"]
    near += ["--json", str(out / "closed_loop_near_field.json")]
    do(StepRecord("simulate (near field)", near))
    bench = ["bench", "--model", str(models[0]), "--json", str(out / "bench.json")]
    do(StepRecord("bench", bench + preset.bench_args))
    path = _write_report(out, args, preset, steps, time.perf_counter() - t_start)
    print(f"\npipeline finished in {time.perf_counter() - t_start:.1f} s; report {path}")
    return 0


def _pair_steps(
    args, preset: Preset, scene, out: Path, tag: str, pair_arg, jobs, do, steps, bar
) -> Path:
    """Training set, test sets, model and evaluation of one arm pair (``tag`` names it in
    file and step names; empty for a two-arm scene); returns the model path."""
    suffix = f" {tag}" if tag else ""
    folder = out / "datasets" / tag if tag else out / "datasets"
    folder.mkdir(parents=True, exist_ok=True)
    train = folder / "train.zarr"
    why = "no shared dataset"
    if preset.shared_train and not tag:
        why = _matches(Path(preset.shared_train), scene, preset.train_n, "balanced")
        if why:
            print(f"not reusing {preset.shared_train}: {why}")
    if preset.shared_train and not tag and not why:
        train = Path(preset.shared_train)
        steps.append(StepRecord("dataset (train)", [], note=f"reused {train}"))
        bar.step(f"dataset (train): reused {train}")
        bar.advance()
    else:
        step = _dataset_step(
            f"dataset (train{suffix})", args.scene, "balanced", preset.train_n, args.seed, train
        )
        step.argv += pair_arg
        do(step)
    tests: dict[str, Path] = {}
    for kind, n in preset.test_n.items():
        shared = preset.shared_tests.get(kind)
        if shared and not tag and not _matches(Path(shared), scene, None, kind):
            tests[kind] = Path(shared)
            steps.append(StepRecord(f"dataset (test {kind})", [], note=f"reused {shared}"))
            bar.step(f"dataset (test {kind}): reused {shared}")
            bar.advance()
            continue
        tests[kind] = folder / f"test-{kind}.zarr"
        step = _dataset_step(
            f"dataset (test {kind}{suffix})", args.scene, kind, n, TEST_SEEDS[kind], tests[kind]
        )
        step.argv += pair_arg
        do(step)
    name = f"{args.preset}-b{preset.budget}" + (f"-{tag}" if tag else "")
    model = out / "models" / f"{name}.npz"
    train_argv = ["train", "--dataset", str(train), "--budget", str(preset.budget)]
    train_argv += ["--out", str(model), "--jobs", str(jobs), "--seed", str(args.seed)]
    do(StepRecord(f"train{suffix}", train_argv))
    ev = ["evaluate", "--model", str(model)]
    for path in tests.values():
        ev += ["--dataset", str(path)]
    ev_name = f"evaluate-{tag}" if tag else "evaluate"
    ev += ["--plots", str(out / ev_name), "--json", str(out / f"{ev_name}.json")]
    do(StepRecord(f"evaluate{suffix}", ev))
    return model


def _write_report(out: Path, args, preset: Preset, steps: list[StepRecord], total: float) -> Path:
    lines = [
        f"# multiarm-sca pipeline report: {args.scene}, preset {args.preset}",
        "",
        f"Generated {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}; total wall time "
        f"{total:.1f} s. Training set {preset.train_n} balanced points, budget {preset.budget}, "
        f"{preset.episodes} closed-loop episodes of {preset.duration:g} s per adversarial "
        "scenario (swap, same-point, cross, moving), each with and without the self-collision "
        "constraint.",
        "",
        "| step | command | wall time [s] | exit |",
        "|---|---|---|---|",
    ]
    for s in steps:
        cmd = f"`multiarm-sca {' '.join(s.argv)}`" if s.argv else s.note
        lines.append(f"| {s.name} | {cmd} | {s.seconds:.1f} | {s.rc} |")
    for s in steps:
        if not s.argv:
            continue
        lines += ["", f"## {s.name}", ""]
        if s.name.startswith("simulate"):
            lines.append(s.output.strip())
            plots = sorted((out / "plots").glob("*.png")) if s.name == "simulate" else []
            lines += [""] + [f"![{p.stem}](plots/{p.name})" for p in plots]
        elif s.name.startswith("evaluate"):
            folder = "evaluate" + s.name[len("evaluate") :].replace(" ", "-")
            lines += ["```", s.output.strip(), "```"]
            plots = sorted((out / folder).glob("*.png"))
            lines += [""] + [f"![{p.stem}]({folder}/{p.name})" for p in plots]
        else:
            lines += ["```", s.output.strip(), "```"]
    from multiarm_sca.files import write_text

    return write_text(out / "report.md", "\n".join(lines) + "\n")
