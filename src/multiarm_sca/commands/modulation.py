"""``multiarm-sca modulation``: streamline figures of obstacle avoidance by DS modulation."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

DEFAULT_OUT = "modulation-demo"
FIGURES = ("convex", "star", "moving", "limit_cycle", "boundary")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "modulation",
        help="obstacle avoidance by modulation of a dynamical system (figures)",
        description="Obstacle avoidance by modulation of a dynamical system, "
        "x' = M(x) (f(x) - x'_o) + x'_o (Khansari & Billard 2012; Huber, Billard & Slotine 2019).",
    )
    msub = p.add_subparsers(dest="modulation_command", metavar="ACTION", required=True)
    demo = msub.add_parser(
        "demo",
        help="write streamline PNGs: convex, star-shaped, moving, limit cycle, boundary",
        description="Write streamline figures of the modulated flow, as in the original "
        "papers: convex.png (sphere, ellipse and smooth box), star.png (orthonormal basis "
        "with its spurious attractors next to the reference-direction basis), moving.png (a "
        "sphere sweeping across the flow, three instants), limit_cycle.png (the limit cycle "
        "x1' = x2, x2' = -x1 + 0.9 x2 (1 - x1^2) around two obstacles) and boundary.png (a "
        "room that encloses the robot).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    demo.add_argument("--out", default=DEFAULT_OUT, help="output directory (created)")
    demo.add_argument(
        "--resolution", type=int, default=160, help="grid points per axis of the streamlines"
    )
    demo.add_argument(
        "--density", type=float, default=1.4, help="streamline density (matplotlib streamplot)"
    )
    demo.add_argument(
        "--only", choices=FIGURES, nargs="+", default=list(FIGURES), help="figures to write"
    )
    demo.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    from multiarm_sca.errors import UsageError

    if args.resolution < 10:
        raise UsageError(f"--resolution={args.resolution} must be >= 10")
    if not 0 < args.density <= 10:
        raise UsageError(f"--density={args.density} must be in (0, 10]")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in args.only:
        path = out / f"{name}.png"
        _FIGURE_FUNCTIONS[name](path, args.resolution, args.density)
        print(path)
    return 0


# ---------------------------------------------------------------------- figures
def _pyplot():
    """pyplot with the Agg backend, imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _modulation():
    from multiarm_sca.runtime import modulation

    return modulation


OBSTACLE_FACE = "#b9c3cf"
OBSTACLE_EDGE = "#2f3e4e"


def _outline(o, n: int = 400) -> np.ndarray:
    th = np.linspace(0, 2 * np.pi, n)
    return o.surface_point(o.center + np.stack([np.cos(th), np.sin(th)], axis=1))


def _draw_obstacles(ax, obstacles, lim) -> None:
    for o in obstacles:
        P = _outline(o)
        if o.boundary:  # shade everything outside the room
            big = np.array([[lim[0], lim[2]], [lim[1], lim[2]], [lim[1], lim[3]], [lim[0], lim[3]]])
            ring = np.concatenate([big, big[:1], P[::-1]])
            ax.fill(ring[:, 0], ring[:, 1], color=OBSTACLE_FACE, zorder=2, lw=0)
        else:
            ax.fill(P[:, 0], P[:, 1], color=OBSTACLE_FACE, zorder=2)
        ax.plot(P[:, 0], P[:, 1], color=OBSTACLE_EDGE, lw=1.5, zorder=3)
        ax.plot(*o.center, "+", color=OBSTACLE_EDGE, ms=7, zorder=4)


def _streamlines(ax, ds, lim, res: int, density: float, t: float | None = None) -> None:
    xs, ys = np.linspace(lim[0], lim[1], res), np.linspace(lim[2], lim[3], res)
    XX, YY = np.meshgrid(xs, ys)
    P = np.stack([XX.ravel(), YY.ravel()], axis=1)
    V = ds.evaluate(P, t)
    inside = ds.gammas(P).min(axis=1) < 1.0 if ds.obstacles else np.zeros(len(P), bool)
    V[inside] = np.nan
    U, W = V[:, 0].reshape(XX.shape), V[:, 1].reshape(XX.shape)
    speed = np.hypot(U, W)
    ax.streamplot(
        xs,
        ys,
        U,
        W,
        density=density,
        color=np.log1p(speed),
        cmap="viridis_r",
        linewidth=0.8,
        arrowsize=0.8,
        zorder=1,
    )


def _frame(ax, lim, title: str) -> None:
    ax.set_xlim(lim[0], lim[1])
    ax.set_ylim(lim[2], lim[3])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=10)
    ax.tick_params(labelsize=8)


def _trajectories(ax, ds, X0, dt, n, color="#d1495b"):
    m = _modulation()
    _, X = m.integrate(ds, X0, dt, n)
    for k in range(X.shape[1]):
        ax.plot(X[:, k, 0], X[:, k, 1], color=color, lw=1.6, zorder=5)
    ax.plot(X0[:, 0], X0[:, 1], "o", color=color, ms=4, zorder=6)
    return X


def _attractor(ax, x) -> None:
    ax.plot(*x, "*", color="k", ms=14, zorder=7)


def _save(fig, path: Path) -> None:
    from multiarm_sca.files import save_figure

    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def figure_convex(path: Path, res: int, density: float) -> None:
    plt = _pyplot()
    m = _modulation()
    att = np.array([0.0, 0.0])
    obs = [
        m.Sphere([2.5, 0.3], 0.6),
        m.Ellipsoid([-1.2, 2.2], [1.0, 0.45], orientation=0.5),
        m.Cuboid([0.6, -2.3], [0.9, 0.5], orientation=-0.3),
    ]
    ds = m.ModulatedDS(m.LinearDS(att), obs)
    lim = (-4.0, 5.0, -4.0, 4.0)
    fig, ax = plt.subplots(figsize=(7, 6.2))
    _streamlines(ax, ds, lim, res, density)
    _draw_obstacles(ax, obs, lim)
    X0 = np.array([[4.8, 0.9], [4.8, -0.6], [-2.5, 3.9], [1.5, -3.9], [-3.9, 1.0]])
    _trajectories(ax, m.ModulatedDS(m.LinearDS(att, max_speed=1.0), obs), X0, 0.04, 450)
    _attractor(ax, att)
    _frame(
        ax,
        lim,
        "Convex obstacles: sphere, rotated ellipse, smooth box "
        "(product of modulations, reference basis)",
    )
    _save(fig, path)


def _star():
    return _modulation().StarShaped.polar(
        [0.0, 0.0], lambda th: 1.0 + 0.35 * np.cos(5 * th), lambda th: -1.75 * np.sin(5 * th)
    )


def figure_star(path: Path, res: int, density: float) -> None:
    plt = _pyplot()
    m = _modulation()
    att = np.array([-4.0, 0.0])
    lim = (-4.5, 4.0, -3.0, 3.0)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    X0 = np.stack([np.full(8, 3.8), np.linspace(-2.4, 2.4, 8)], axis=1)  # off the saddle line
    for ax, basis, title in zip(
        axes,
        ("normal", "reference"),
        (
            "orthonormal basis E = [n, e]: spurious attractors in the valleys",
            "reference basis E = [r, e] (Huber et al. 2019): all reach the attractor",
        ),
        strict=True,
    ):
        star = _star()
        ds = m.ModulatedDS(m.LinearDS(att), [star], basis=basis)
        _streamlines(ax, ds, lim, res, density)
        _draw_obstacles(ax, [star], lim)
        X = _trajectories(ax, ds, X0, 0.02, 1500)
        stuck = np.linalg.norm(X[-1] - att, axis=1) > 1e-2
        if np.any(stuck):
            ax.plot(
                X[-1, stuck, 0],
                X[-1, stuck, 1],
                "X",
                color="#ff8c00",
                ms=11,
                zorder=8,
                label="trajectory stopped on the surface",
            )
            ax.legend(loc="lower left", fontsize=8)
        _attractor(ax, att)
        _frame(ax, lim, title)
    _save(fig, path)


def figure_moving(path: Path, res: int, density: float) -> None:
    plt = _pyplot()
    m = _modulation()
    att = np.array([0.0, 0.0])
    motion = m.ConstantTwist([3.0, 0.3], velocity=[-1.0, 0.0])
    sphere = m.Sphere([3.0, 0.3], 0.8, motion=motion)
    ds = m.ModulatedDS(m.LinearDS(att, max_speed=0.5), [sphere])
    X0 = np.array([[0.0, 0.0], [-0.8, 0.9], [0.9, -0.6], [-1.5, -0.8], [1.2, 1.1]])
    dt, times = 0.02, (1.5, 3.0, 4.5)
    T, X = m.integrate(ds, X0, dt, int(times[-1] / dt))
    lim = (-3.5, 3.5, -2.5, 2.5)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, t in zip(axes, times, strict=True):
        k = round(t / dt)
        _streamlines(ax, ds, lim, res, density, t)
        _draw_obstacles(ax, [sphere], lim)
        ax.arrow(*sphere.center, *(0.6 * sphere.linear_velocity), width=0.03, color="k", zorder=6)
        for j in range(X.shape[1]):
            ax.plot(X[: k + 1, j, 0], X[: k + 1, j, 1], color="#d1495b", lw=1.6, zorder=5)
            ax.plot(*X[k, j], "o", color="#d1495b", ms=5, zorder=6)
        _attractor(ax, att)
        _frame(ax, lim, f"moving sphere, v = (-1, 0) m/s, t = {T[k]:.1f} s")
    _save(fig, path)


def figure_limit_cycle(path: Path, res: int, density: float) -> None:
    plt = _pyplot()
    m = _modulation()
    obs = [m.Sphere([2.0, 0.0], 0.4), m.Ellipsoid([-0.8, -2.55], [0.5, 0.3], orientation=0.4)]
    ds = m.ModulatedDS(m.LimitCycleDS(), obs)
    lim = (-3.2, 3.2, -3.4, 3.4)
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    _streamlines(ax, ds, lim, res, density)
    _, Xn = m.integrate(lambda Y, t: m.LimitCycleDS()(Y), np.array([[0.1, 0.0]]), 0.02, 1500)
    ax.plot(
        Xn[750:, 0, 0],
        Xn[750:, 0, 1],
        "--",
        color="k",
        lw=1.2,
        zorder=4,
        label="nominal limit cycle",
    )
    _draw_obstacles(ax, obs, lim)
    _, X = m.integrate(ds, np.array([[0.1, 0.0]]), 0.02, 1500)
    ax.plot(
        X[750:, 0, 0],
        X[750:, 0, 1],
        color="#d1495b",
        lw=2.0,
        zorder=5,
        label="modulated limit cycle",
    )
    ax.legend(loc="upper left", fontsize=8)
    _frame(ax, lim, "limit cycle x1' = x2, x2' = -x1 + 0.9 x2 (1 - x1²), two obstacles")
    _save(fig, path)


def figure_boundary(path: Path, res: int, density: float) -> None:
    plt = _pyplot()
    m = _modulation()
    room = m.Ellipsoid([0.0, 0.0], [3.0, 2.0], boundary=True)
    pillar = m.Sphere([0.6, 0.6], 0.5)
    att = np.array([-2.0, -0.8])
    ds = m.ModulatedDS(m.LinearDS(att), [room, pillar])
    lim = (-3.6, 3.6, -2.6, 2.6)
    fig, ax = plt.subplots(figsize=(7, 5.2))
    _streamlines(ax, ds, lim, res, density)
    _draw_obstacles(ax, [room, pillar], lim)
    X0 = np.array([[2.8, 0.3], [1.5, 1.6], [2.0, -1.2]])
    _trajectories(ax, m.ModulatedDS(m.LinearDS(att, max_speed=1.0), [room, pillar]), X0, 0.04, 400)
    _attractor(ax, att)
    _frame(ax, lim, "boundary obstacle (an elliptic room) with a pillar")
    _save(fig, path)


_FIGURE_FUNCTIONS = {
    "convex": figure_convex,
    "star": figure_star,
    "moving": figure_moving,
    "limit_cycle": figure_limit_cycle,
    "boundary": figure_boundary,
}
