"""PNG figures of a Γ model (matplotlib, Agg backend).

- :func:`plot_gamma_slice`: Γ over joint 1 of each arm (the other joints fixed), the model's
  boundary Γ = 1 and the ground-truth collided region (exact labels on the same grid);
- :func:`plot_calibration_curve`: missed-collision and false-alarm rate over the offset;
- :func:`plot_accuracy_vs_budget`: accuracy (and missed-collision rate) against the number of
  basis vectors, one line per test set.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def slice_grid(
    scene, joints: tuple[int, int], base: np.ndarray, n: int = 121
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint vectors (n·n, n_active) varying ``joints`` over their limits, others at ``base``."""
    i, j = joints
    a = np.linspace(scene.lower[i], scene.upper[i], n)
    b = np.linspace(scene.lower[j], scene.upper[j], n)
    A, Bm = np.meshgrid(a, b, indexing="xy")
    Q = np.tile(base, (n * n, 1))
    Q[:, i] = A.ravel()
    Q[:, j] = Bm.ravel()
    return a, b, Q


def choose_slice_base(scene, labeller, joints: tuple[int, int], seed: int = 0, tries: int = 40):
    """A base configuration whose slice has a sizeable collided region (closest to 30 %),
    among ``tries`` random ones (coarse 15×15 grids labelled exactly)."""
    rng = np.random.default_rng(seed)
    best, best_score = scene.home, np.inf
    for _ in range(tries):
        base = rng.uniform(scene.lower, scene.upper)
        _, _, Q = slice_grid(scene, joints, base, 15)
        frac = float(np.mean(labeller.label(Q) < 0))
        if abs(frac - 0.3) < best_score:
            best, best_score = base, abs(frac - 0.3)
    return best


def plot_gamma_slice(
    path: str | Path,
    scene,
    gamma_batch: Callable[[np.ndarray], np.ndarray],
    labeller,
    joints: tuple[int, int] | None = None,
    base: np.ndarray | None = None,
    n: int = 121,
    title: str = "",
) -> Path:
    """Γ over two joints (default: joint 1 of the first two arms), truth overlaid."""
    plt = _pyplot()
    if joints is None:
        joints = (scene.arms[0].index.start, scene.arms[1].index.start)
    if base is None:
        base = choose_slice_base(scene, labeller, joints)
    a, b, Q = slice_grid(scene, joints, base, n)
    G = gamma_batch(Q).reshape(n, n)
    collided = (labeller.label(Q) < 0).reshape(n, n)
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=110)
    lim = float(np.percentile(np.abs(G - 1), 98)) or 1.0
    im = ax.pcolormesh(a, b, G, cmap="RdBu", vmin=1 - lim, vmax=1 + lim, shading="auto")
    fig.colorbar(im, ax=ax, label="Γ(q)")
    ax.contourf(a, b, collided.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
    ax.contour(a, b, collided.astype(float), levels=[0.5], colors="k", linewidths=1.2)
    ax.contour(a, b, G, levels=[1.0], colors="gold", linewidths=2.0, linestyles="--")
    names = scene.joint_names
    ax.set_xlabel(f"{names[joints[0]]} [rad]")
    ax.set_ylabel(f"{names[joints[1]]} [rad]")
    wrong = float(np.mean((G > 1) & collided))
    ax.set_title(
        (title + "\n" if title else "")
        + f"black/hatched: true collided, gold dashed: Γ = 1 (missed cells {wrong:.2%})",
        fontsize=9,
    )
    return _save(fig, path)


def plot_calibration_curve(
    path: str | Path, curves: dict[str, dict[str, np.ndarray]], offset: float | None = None
) -> Path:
    """Missed-collision vs false-alarm rate over the offset, one pair of lines per set."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    for k, (name, c) in enumerate(curves.items()):
        color = f"C{k}"
        ax.plot(c["offset"], c["missed"], color=color, label=f"{name}: missed collision")
        ax.plot(c["offset"], c["false_alarm"], color=color, ls="--", label=f"{name}: false alarm")
    if offset is not None:
        ax.axvline(offset, color="k", lw=0.8, label=f"model offset {offset:.3g}")
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_ylim(0.0, 1.05)
    ax.set_xlabel("calibration offset (Γ = 1 + h − offset)")
    ax.set_ylabel("rate")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_accuracy_vs_budget(
    path: str | Path, budgets: Sequence[int], metrics: dict[str, Sequence[dict]]
) -> Path:
    """Accuracy and missed-collision rate against the number of basis vectors.

    Args:
        budgets: number of basis vectors of each model.
        metrics: per set name, one metrics dict per model (same order as ``budgets``).
    """
    plt = _pyplot()
    order = np.argsort(budgets)
    x = np.asarray(budgets)[order]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.6, 4.0), dpi=110)
    for name, ms in metrics.items():
        ms = [ms[i] for i in order]
        a1.plot(x, [m["accuracy"] for m in ms], "o-", label=name)
        a2.plot(x, [m["missed_collision_rate"] for m in ms], "o-", label=name)
    a1.set_xlabel("basis vectors")
    a1.set_ylabel("accuracy")
    a2.set_xlabel("basis vectors")
    a2.set_ylabel("missed_collision_rate")
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def _save(fig, path: str | Path, **kwargs) -> Path:
    from multiarm_sca.files import save_figure

    fig.tight_layout()
    return save_figure(fig, path, **kwargs)


def plot_clearance_scatter(
    path: str | Path, sets: dict[str, tuple[np.ndarray, np.ndarray]], margin: float
) -> Path:
    """Predicted against true clearance [mm], one panel per set (``name: (true, predicted)``
    in metres), with the diagonal, the margin and the contact line."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(sets), figsize=(5 * len(sets), 4.6), squeeze=False)
    for ax, (name, (true, pred)) in zip(axes[0], sets.items(), strict=True):
        t, p = 1e3 * np.asarray(true), 1e3 * np.asarray(pred)
        ax.scatter(t, p, s=2, alpha=0.3)
        lo, hi = float(min(t.min(), p.min())), float(max(t.max(), p.max()))
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="predicted = true")
        ax.axhline(1e3 * margin, color="tab:orange", lw=0.8, label="margin")
        ax.axvline(0.0, color="tab:red", lw=0.8, label="contact")
        ax.set_xlabel("true clearance [mm]")
        ax.set_ylabel("predicted clearance [mm]")
        ax.set_title(name)
        ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path, dpi=110)
