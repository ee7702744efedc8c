"""The real-time settings of the benchmarks (multiarm_sca.bench.realtime.RealTime): applied or
refused with the reason, and the previous settings restored on exit."""

from __future__ import annotations

import gc
import os

import pytest

from multiarm_sca.bench.realtime import RealTime


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no POSIX scheduling")
def test_realtime_applies_or_says_why_and_restores():
    affinity = os.sched_getaffinity(0)
    policy = os.sched_getscheduler(0)
    cpu = min(affinity)
    with RealTime(cpu=cpu, priority=10, lock_memory=True, freeze_gc=True) as rt:
        assert "gc.freeze" in rt.applied and gc.get_freeze_count() > 0
        for part, reason, applied in (
            ("pinned", "affinity", os.sched_getaffinity(0) == {cpu}),
            ("SCHED_FIFO", "SCHED_FIFO", os.sched_getscheduler(0) == os.SCHED_FIFO),
        ):
            said = [a for a in rt.applied if a.startswith(part)]
            refused = [r for r in rt.refused if r.startswith(reason)]
            assert bool(said) == applied and (applied or refused), (part, rt.describe())
        assert ("mlockall" in rt.applied) != any(r.startswith("mlockall") for r in rt.refused)
        assert rt.describe().startswith("gc.freeze")
    assert os.sched_getaffinity(0) == affinity
    assert os.sched_getscheduler(0) == policy
    assert gc.get_freeze_count() == 0


def test_realtime_refuses_a_priority_out_of_range():
    with pytest.raises(ValueError, match=r"priority must be in 1\.\.99"):
        RealTime(priority=0)
