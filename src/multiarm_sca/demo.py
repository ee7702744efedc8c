"""``make demo``: the quick pipeline on the default scene.

Runs ``multiarm-sca pipeline --scene panda-pair --preset quick --out demo-out`` (generate a
60 k-point balanced dataset and small test sets, train a 1000-vector model, evaluate it, run
5 adversarial closed-loop episodes per scenario with and without the constraint, time the
controller), through the same CLI a user calls; a few minutes on 2 cores (the sizes are the
``quick`` preset of :mod:`multiarm_sca.commands.pipeline`). The report is
``demo-out/report.md``.
"""

from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

from multiarm_sca.cli import main

OUT = Path("demo-out")


def run() -> int:
    t0 = time.perf_counter()
    if OUT.exists():
        shutil.rmtree(OUT)
    steps = [
        ["scene", "show", "panda-pair"],
        ["pipeline", "--scene", "panda-pair", "--preset", "quick", "--out", str(OUT)],
    ]
    for step in steps:
        print(f"\n$ multiarm-sca {' '.join(step)}", flush=True)
        rc = main(step)
        if rc:
            print(f"demo step failed with exit status {rc}", file=sys.stderr)
            return rc
    print(f"\ndemo finished in {time.perf_counter() - t0:.1f} s; report {OUT / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(run())
