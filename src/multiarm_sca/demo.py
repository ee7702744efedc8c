"""``make demo``: run the main pipeline on the default scene at a small scale.

Runs as much of the pipeline as the installed package provides, through the same CLI a user
calls; every step prints what it did.
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

from multiarm_sca.cli import build_parser, main

OUT = Path("demo-out")


def _has(command: str) -> bool:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return command in (sub.choices or {})


def run() -> int:
    t0 = time.perf_counter()
    if OUT.exists():
        shutil.rmtree(OUT)
    OUT.mkdir()
    steps: list[list[str]] = [["scene", "show", "panda-pair"]]
    if _has("pipeline"):
        steps.append(["pipeline", "--scene", "panda-pair", "--preset", "quick", "--out", str(OUT)])
    elif _has("dataset"):
        ds = str(OUT / "demo.zarr")
        steps.append(
            [
                "dataset",
                "generate",
                "--scene",
                "panda-pair",
                "--sampler",
                "balanced",
                "--n",
                "20000",
                "--out",
                ds,
                "--seed",
                "0",
            ]
        )
        steps.append(["dataset", "info", ds])
    for step in steps:
        print(f"\n$ multiarm-sca {' '.join(step)}", flush=True)
        rc = main(step)
        if rc:
            print(f"demo step failed with exit status {rc}", file=sys.stderr)
            return rc
    print(f"\ndemo finished in {time.perf_counter() - t0:.1f} s; outputs in {OUT}/")
    return 0


if __name__ == "__main__":
    sys.exit(run())
