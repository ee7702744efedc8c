"""Latency of the control step on the machine the tests run on (``pytest -m latency -s``).

Not part of ``make test``: run it on the robot computer. The control period is 2 ms; the step
must stay below it at p99 with a 4000-support-vector model.
"""

from __future__ import annotations

import pytest

from multiarm_sca.bench import STEP_FIELDS, STEP_LABELS, ClosedLoop, synthetic_model

PERIOD_US = 2000.0


@pytest.mark.latency
def test_control_step_p99_below_the_period(panda_pair):
    model = synthetic_model(panda_pair, 4000)
    loop = ClosedLoop(panda_pair, [model], steps=10000)
    loop.run(10000)
    result = loop.result()
    print(f"\ncontrol step, panda-pair, 4000 SVs, {10000} steps [µs]")
    for f in STEP_FIELDS:
        s = result["step"][f]
        print(f"  {STEP_LABELS[f]:<14} median {s['median']:8.1f}  p99 {s['p99']:8.1f}  "
              f"max {s['max']:8.1f}")  # fmt: skip
    c = result["cpu"]
    print(f"  {'step CPU time':<14} median {c['median']:8.1f}  p99 {c['p99']:8.1f}  "
          f"max {c['max']:8.1f}")  # fmt: skip
    if result["step"]["total"]["p99"] > 2 * c["p99"]:
        print("  wall-clock p99 ≫ CPU-time p99: other processes preempted the loop")
    print(f"  statuses {result['status']}")
    assert result["step"]["total"]["p99"] < PERIOD_US
    assert result["status"].get("solved", 0) == 10000
