"""Plots of closed-loop episodes (matplotlib, Agg backend): Γ and clearance over time, and the
hand paths (top and side views), with and without the collision constraint on one episode."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from multiarm_sca.sim.episode import EpisodeRecord

ARM_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")


def plot_episode(records: Sequence[EpisodeRecord], path: Path, title: str = "") -> Path:
    """One figure for one episode: every record given (SCA on: solid, off: dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    (a_gamma, a_clear), (a_top, a_side) = ax
    for r in records:
        ls = "-" if r.sca else "--"
        tag = "SCA on" if r.sca else "SCA off"
        for p in range(r.gamma.shape[1]):
            if np.isfinite(r.gamma[:, p]).any():
                a_gamma.plot(r.t, r.gamma[:, p], ls, label=f"Γ pair {p}, {tag}")
        a_clear.plot(r.clearance_t, 1e3 * r.clearance.min(axis=1), ls, label=tag)
        hit = np.flatnonzero(r.collided)
        if hit.size:
            a_clear.plot(r.t[hit], np.zeros(hit.size), "rx", ms=3, label=f"contact, {tag}")
        for a in range(r.hands.shape[1]):
            c = ARM_COLOURS[a % len(ARM_COLOURS)]
            h = r.hands[:, a]
            a_top.plot(h[:, 0], h[:, 1], ls, color=c, label=f"arm {a}, {tag}")
            a_side.plot(h[:, 0], h[:, 2], ls, color=c)
            tg = r.targets[:, a]
            a_top.plot(tg[:, 0], tg[:, 1], ":", color=c, lw=0.8)
            a_top.plot(*tg[-1, :2], "*", color=c, ms=12)
            a_side.plot(tg[-1, 0], tg[-1, 2], "*", color=c, ms=12)
            a_top.plot(*h[0, :2], "o", color=c)
            a_side.plot(h[0, 0], h[0, 2], "o", color=c)
            if hit.size:
                a_top.plot(h[hit + 1, 0], h[hit + 1, 1], "r.", ms=2)
    theta = np.linspace(0.0, 2.0 * np.pi, 100)
    for o in records[0].obstacles:
        for axis, k in ((a_top, 1), (a_side, 2)):
            axis.fill(
                o.centre[0] + o.radius * np.cos(theta),
                o.centre[k] + o.radius * np.sin(theta),
                color="grey",
                alpha=0.4,
            )
    a_gamma.axhline(1.0, color="k", lw=0.8)
    a_gamma.set(xlabel="t [s]", ylabel="Γ (model)", title="boundary function Γ per arm pair")
    a_clear.axhline(0.0, color="k", lw=0.8)
    a_clear.set(xlabel="t [s]", ylabel="clearance [mm]", title="exact minimum inter-arm distance")
    a_top.set(xlabel="x [m]", ylabel="y [m]", title="hand paths, top view (★ target, ○ start)")
    a_side.set(xlabel="x [m]", ylabel="z [m]", title="hand paths, side view")
    a_top.set_aspect("equal", adjustable="datalim")
    a_side.set_aspect("equal", adjustable="datalim")
    for a in (a_gamma, a_clear, a_top):
        a.legend(fontsize=7, loc="best")
    fig.suptitle(title or f"{records[0].scenario}, seed {records[0].seed}")
    fig.tight_layout()
    from multiarm_sca.files import save_figure

    return save_figure(fig, path, dpi=90)


def plot_records(records: Sequence[EpisodeRecord], out: Path) -> list[Path]:
    """One PNG per (scenario, seed) in ``out``, both modes of that episode on one figure."""
    by_episode: dict[tuple[str, int], list[EpisodeRecord]] = {}
    for r in records:
        by_episode.setdefault((r.scenario, r.seed), []).append(r)
    paths = []
    for (scenario, seed), recs in by_episode.items():
        recs = sorted(recs, key=lambda r: not r.sca)
        paths.append(plot_episode(recs, out / f"{scenario}-{seed}.png"))
    return paths
