"""The runtime benchmark of several models: their closed loops interleaved in blocks, Γ + ∇Γ from
q in both precisions on the configurations visited, and the peers."""

from __future__ import annotations

from typing import Any

import numpy as np

from multiarm_sca.bench.loop import ClosedLoop
from multiarm_sca.bench.peers import time_peers
from multiarm_sca.bench.timing import gamma_and_grad_durations, host_reference_us, stats_us
from multiarm_sca.progress import Progress, progress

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
    same mix of the host's speeds (the host reference is taken before every block). A progress
    bar on stderr counts the blocks (see :mod:`multiarm_sca.progress`)."""
    n_blocks = len(range(0, steps, BLOCK_STEPS))
    total = 2 * n_blocks * len(models) + (1 if peer_repeats else 0)
    with progress(total, "bench", unit="block") as bar:
        results, peers = _run(scene, models, steps, peer_repeats, precision, bar)
    return results, peers


def _run(scene, models, steps, peer_repeats, precision, bar: Progress):
    """:func:`benchmark_models` with its progress bar (advanced between the timed blocks)."""
    loops = {
        n: ClosedLoop(scene, [model], steps, precision=precision) for n, model in models.items()
    }
    before = host_reference_us(500)
    for start in range(0, steps, BLOCK_STEPS):
        for n, loop in loops.items():
            bar.step(f"control loop, {n} SVs, steps {start}+")
            loop.run(BLOCK_STEPS, host_reference_us(200))
            bar.advance()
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
            bar.step(f"Γ + ∇Γ, {n} SVs, steps {start}+")
            Q = results[n]["Q"][start : start + BLOCK_STEPS]
            for key, p in (("gamma_and_grad", precision), ("gamma_and_grad_f64", "float64")):
                durations.setdefault((n, key), []).append(gamma_and_grad_durations(model, Q, p))
            bar.advance()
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
        bar.step("peers (coal, SVC, pink)")
        peers = time_peers(scene, list(models), peer_repeats)
        bar.advance()
    return results, peers
