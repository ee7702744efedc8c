"""The learned clearance d̂ as the controller's clearance source in the adversarial scenarios,
against exact mesh ground truth: one row (the minimum over the body pairs) or one row per
near pair (:class:`~multiarm_sca.runtime.clearance_rows.NearPairs`), with the exact gradient
of d̂ or the envelope gradient (numpy path).

    .venv/bin/python benchmarks/clearance_rows.py --clearance-model models/clr-paper.npz \
        [--episodes 3] [--pairs 4] [--window 0.02]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from multiarm_sca.runtime import SelfCollisionController
from multiarm_sca.runtime.clearance import ClearanceModel, load_clearance_model
from multiarm_sca.runtime.clearance_rows import NearPairs
from multiarm_sca.scene import load_scene
from multiarm_sca.sim import ADVERSARIAL, ScenarioBuilder
from multiarm_sca.sim.episode import run_episode

MARGIN = 0.01


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clearance-model", required=True)
    parser.add_argument("--episodes", type=int, default=3, help="episodes per scenario")
    parser.add_argument("--pairs", type=int, default=4, help="rows of NearPairs")
    parser.add_argument("--window", type=float, default=0.02, help="NearPairs window [m]")
    args = parser.parse_args()
    scene = load_scene("panda-pair")
    mf = load_clearance_model(args.clearance_model, scene).model_file
    builder = ScenarioBuilder(scene)
    episodes = {s: builder.episodes(s, args.episodes, seed=0) for s in ADVERSARIAL}
    print(
        "| d̂ rows | gradient | episodes | contact episodes | min clearance median / min [mm] |"
        "\n|---|---|---:|---:|---:|"
    )
    t0 = time.perf_counter()
    for rows in ("minimum", "near pairs"):
        for envelope in (False, True):
            model = ClearanceModel(scene, mf, native=False, envelope=envelope)
            src = (
                [model]
                if rows == "minimum"
                else NearPairs(model, n=args.pairs, window=args.window).sources()
            )
            ctrl = SelfCollisionController(scene, [], twist=False, clearance=src, margin=MARGIN)
            contacts, mins = 0, []
            for eps in episodes.values():
                for ep in eps:
                    ctrl.reset()
                    s = run_episode(scene, ctrl, ep, ground_truth=builder.gt).summary
                    contacts += int(s["collided"])
                    mins.append(1e3 * s["min_clearance"])
            grad = "envelope" if envelope else "exact"
            print(
                f"| {rows} | {grad} | {len(mins)} | {contacts} | "
                f"{np.median(mins):.1f} / {np.min(mins):.1f} |",
                flush=True,
            )
    print(
        f"\nwall time {time.perf_counter() - t0:.0f} s; load average {os.getloadavg()[0]:.2f}; "
        f"margin {MARGIN * 1e3:.0f} mm, {args.episodes} episodes per scenario "
        f"({', '.join(ADVERSARIAL)})"
    )


if __name__ == "__main__":
    main()
