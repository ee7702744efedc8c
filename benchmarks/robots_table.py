"""The scenes table of docs/robots.md from ``multiarm-sca pipeline --preset quick`` outputs.

Usage::

    multiarm-sca pipeline --scene examples/scenes/ur5-pair.toml --preset quick --out runs/ur5-pair
    ...
    .venv/bin/python benchmarks/robots_table.py runs/ur5-pair runs/panda-ur5 ...

For each run folder: active joints and checked geometry pairs of the scene, the base collision
rate and the labels per second of the balanced training set (all pairs of configurations the
sampler labelled, over its wall time), and per model the accuracy on the balanced test set,
the balanced accuracy and missed-collision rate on the uniform test set, and the contacts of
the closed loop (all adversarial scenarios, with / without the constraint).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from multiarm_sca.sampling.store import open_dataset


def row(run: Path) -> list[str]:
    from multiarm_sca.scene.record import scene_from_record

    lines = []
    trains = sorted(run.glob("datasets/**/train.zarr"))
    first = open_dataset(trains[0])
    a = first.attrs
    scene = scene_from_record(a["scene"], a.get("scene_record"), a["scene_fingerprint"], "run")
    rates, speeds = [], []
    for t in trains:
        at = open_dataset(t).attrs
        rates.append(f"{100 * at['base_collision_rate']:.2f} %")
        speeds.append(f"{at['n_seen'] / at['generation_seconds']:,.0f}")
    evals = sorted(run.glob("evaluate*.json"))
    acc, bal, missed = [], [], []
    for e in evals:
        m = json.loads(e.read_text())["models"][0]["metrics"]
        u = next(v for k, v in m.items() if k.startswith("uniform"))
        b = next(v for k, v in m.items() if k.startswith("balanced"))
        acc.append(f"{b['accuracy']:.4f}")
        bal.append(f"{1 - (u['missed_collision_rate'] + u['false_alarm_rate']) / 2:.4f}")
        missed.append(f"{u['missed_collision_rate']:.4f}")
    closed = run / "closed_loop.json"
    mark = ""
    if not closed.exists() and (run / "closed_loop_partial.json").exists():
        # a separate `simulate --json closed_loop_partial.json` on fewer scenarios
        closed, mark = run / "closed_loop_partial.json", " (partial)"
    contacts = "-"
    if closed.exists():
        rows = json.loads(closed.read_text())
        on = next(r for r in rows if r["scenario"] == "all" and r["sca"])
        off = next((r for r in rows if r["scenario"] == "all" and not r["sca"]), None)
        contacts = f"{on['collisions']} / {on['episodes']}"
        if off is not None:
            contacts += f" (off: {off['collisions']} / {off['episodes']})"
        contacts += mark
    n_models = f"{len(evals)} of {len(scene.arm_pairs)}"
    lines = [
        scene.name,
        " + ".join(str(len(arm.joints)) for arm in scene.arms),
        str(len(scene.collision_pairs)),
        n_models,
        ", ".join(rates),
        ", ".join(speeds),
        ", ".join(acc),
        ", ".join(bal),
        ", ".join(missed),
        contacts,
    ]
    del first
    return lines


def main(argv: list[str]) -> int:
    head = [
        "scene",
        "joints",
        "geometry pairs",
        "models (pairs)",
        "base collision rate",
        "labels/s",
        "accuracy (balanced test)",
        "balanced accuracy (uniform test)",
        "missed (uniform test)",
        "closed-loop contacts, SCA on",
    ]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for run in argv:
        print("| " + " | ".join(row(Path(run))) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
