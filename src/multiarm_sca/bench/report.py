"""The markdown tables of a runtime benchmark: the step breakdown per model, then the peers with
their ratios to our step and to our Γ + ∇Γ."""

from __future__ import annotations

from typing import Any

from multiarm_sca.bench.loop import STEP_FIELDS, STEP_LABELS
from multiarm_sca.bench.suite import BLOCK_STEPS


def _cell(s: dict[str, float]) -> str:
    return f"{s['median']:.1f} / {s['p99']:.1f} / {s['max']:.0f}"


def _gg_cell(s: dict[str, float]) -> str:
    fast = s.get("fast_host_median")
    return _cell(s) + (f" (host fast: {fast:.1f})" if fast is not None else "")


def _fast_cell(r: dict[str, Any]) -> str:
    fast = r.get("fast_host")
    if not fast or not fast["n"]:
        return "–"
    return f"{_cell(fast)} ({100 * fast['fraction']:.0f} %)"


def format_report(
    scene, results: dict[int, dict[str, Any]], peers: dict[str, Any], reference: int
) -> str:
    """Markdown tables: the step breakdown per model size, then the peers with ratios to our
    step and our Γ + ∇Γ at ``reference`` support vectors."""
    first = next(iter(results.values()))
    steps = first["step"]["total"]["n"]
    host = first.get("host_reference")
    note = f" (host reference before / after: {host[0]:.2f} / {host[1]:.2f} µs" if host else ""
    if host and "fast_host" in first:
        note += f"; host fast: block reference ≤ {first['fast_host']['reference_max']:.2f} µs"
    note += ")" if host else ""
    if len(results) > 1:
        note = f", the models interleaved in blocks of {BLOCK_STEPS} steps{note}"
    lines = [
        f"Control step, scene {scene.name}, {steps} closed-loop steps, dt 2 ms{note} "
        "[µs: median / p99 / max]",
        "",
        "| SVs | "
        + " | ".join(STEP_LABELS[f] for f in STEP_FIELDS)
        + " | step CPU time | total step, host fast (share of steps) | gamma_and_grad(q) in "
        "the step's precision (median, host fast) | the same in float64 | statuses | Γ range |",
        "|---:|" + "---|" * (len(STEP_FIELDS) + 6),
    ]
    for n, r in results.items():
        st = ", ".join(f"{k} {v}" for k, v in sorted(r["status"].items()))
        lines.append(
            f"| {n} | "
            + " | ".join(_cell(r["step"][f]) for f in STEP_FIELDS)
            + f" | {_cell(r['cpu'])} | {_fast_cell(r)} | {_gg_cell(r['gamma_and_grad'])} | "
            f"{_gg_cell(r['gamma_and_grad_f64'])} | {st} | "
            f"{r['gamma_min']:.2f} … {r['gamma_max']:.2f} |"
        )
    if not peers:
        return "\n".join(lines)
    ref = results[reference]
    step_med = ref["step"]["total"]["median"]
    gg_med = ref["gamma_and_grad"]["median"]
    lines += [
        "",
        f"Peers, same run, one configuration [µs]; ratios to our step ({step_med:.1f} µs) and "
        f"our gamma_and_grad ({gg_med:.1f} µs) at {reference} SVs (SVC rows: ours at the same "
        "size)",
        "",
        "| peer | median | p99 | peer / our step | peer / our Γ+∇Γ |",
        "|---|---:|---:|---:|---:|",
    ]

    def row(name: str, s: dict[str, Any], ours: dict[str, Any] = ref) -> None:
        step, gg = ours["step"]["total"]["median"], ours["gamma_and_grad"]["median"]
        lines.append(
            f"| {name} | {s['median']:.1f} | {s['p99']:.1f} | {s['median'] / step:.1f}× "
            f"| {s['median'] / gg:.1f}× |"
        )

    for key, label in (("coal_mesh", "meshes"), ("coal_convex", "convex hulls")):
        if key in peers:
            p = peers[key]
            row(f"coal distance, {p['pairs']} pairs, {label} (d = {p['min_distance']:.3f} m)", p)
    for key, p in peers.items():
        if key.startswith("svc_"):
            ours = results.get(int(key[4:]), ref)
            row(f"sklearn SVC.decision_function, 1 sample, {p['n_support']} SVs (Γ only)", p, ours)
    pink = peers.get("pink")
    if pink is not None and "error" in pink:
        lines.append(f"| pink SelfCollisionBarrier step | {pink['error']} | | | |")
    elif pink is not None:
        row(
            f"pink SelfCollisionBarrier IK step, {pink['pairs']} convex pairs, "
            f"qpsolvers '{pink['backend']}'", pink,
        )  # fmt: skip
    mink = peers.get("mink")
    if mink is not None and "error" in mink:
        lines.append(f"| mink CollisionAvoidanceLimit step | {mink['error']} | | | |")
    elif mink is not None:
        row(
            f"mink CollisionAvoidanceLimit IK step (MuJoCo), {mink['pairs']} geom pairs, "
            f"qpsolvers '{mink['backend']}'", mink,
        )  # fmt: skip
    return "\n".join(lines)
