"""Benchmark library: timing, the closed loop, the peers and the report, shared by
``multiarm-sca bench`` and ``benchmarks/``. Not part of the runtime (it imports the peers)."""

from __future__ import annotations

from multiarm_sca.bench.loop import STEP_FIELDS, STEP_LABELS, ClosedLoop
from multiarm_sca.bench.models import synthetic_model
from multiarm_sca.bench.report import format_report
from multiarm_sca.bench.suite import benchmark_models
from multiarm_sca.bench.timing import machine_note, stats_us, time_calls

__all__ = [
    "STEP_FIELDS",
    "STEP_LABELS",
    "ClosedLoop",
    "benchmark_models",
    "format_report",
    "machine_note",
    "stats_us",
    "synthetic_model",
    "time_calls",
]
