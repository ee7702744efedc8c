"""Evaluation of exported Γ models on labelled datasets (``multiarm-sca evaluate``).

Γ is computed by the runtime (``load_model(path, scene).gamma_batch_from_features``), i.e.
exactly what the controller will see; a configuration counts as free when Γ > 1.

A boundary test set (``dataset generate --sampler boundary``) holds pairs of a free and a
collided configuration at most ``tol`` apart on either side of the contact surface: half its
rows are collided by construction, and Γ, smooth at that scale, gives both rows of a pair
nearly the same value, so its ``false_alarm_rate`` ≈ 1 − ``missed_collision_rate``. The
report counts its pairs by Γ's verdicts (:func:`boundary_pairs`) and says what the rate
means: on which side of the contact surface Γ = 1 lies, not the false alarms met in use.

Plots with nothing to draw are not written; :attr:`EvaluationReport.skipped` says why.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from multiarm_sca.learning.calibration import offset_curve
from multiarm_sca.learning.data import SCENE_COLUMNS, DataRequest, load_pair_data
from multiarm_sca.learning.metrics import classification_metrics, format_metrics_table
from multiarm_sca.progress import progress


@dataclass
class ModelResult:
    """Metrics of one model: per dataset name, the metrics dict (and the data for plots)."""

    path: str
    n_basis: int
    offset: float
    metrics: dict[str, dict]
    model: object = None
    h_values: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


def boundary_pairs(y: np.ndarray, h: np.ndarray) -> dict | None:
    """Γ's verdicts on the (free, collided) row pairs of a boundary set (rows 2k and 2k + 1;
    h = Γ − 1): ``pairs``, ``both_collided`` (Γ ≤ 1 at both ends: the model's boundary lies
    on the free side of the contact surface there), ``both_free`` (Γ > 1 at both: a miss),
    ``split`` (the verdicts differ as the labels do) and ``reversed``. None when the rows are
    not in such pairs."""
    y = np.asarray(y)
    n = (y.size // 2) * 2
    if n == 0 or not (np.all(y[0:n:2] > 0) and np.all(y[1:n:2] < 0)):
        return None
    free = np.asarray(h, dtype=np.float64)[:n] > 0.0
    a, b = free[0::2], free[1::2]  # the free end, the collided end
    return {
        "pairs": n // 2,
        "both_collided": int(np.count_nonzero(~a & ~b)),
        "both_free": int(np.count_nonzero(a & b)),
        "split": int(np.count_nonzero(a & ~b)),
        "reversed": int(np.count_nonzero(~a & b)),
    }


def boundary_note(name: str, m: dict) -> str:
    """What a boundary set's false_alarm_rate means (see the module doc), with its pairs."""
    tol = m.get("boundary_tol")
    apart = f"at most {tol:g} rad apart" if tol is not None else "close together"
    fa, mc = m["false_alarm_rate"], m["missed_collision_rate"]
    text = (
        f"{name}: a boundary set: free and collided configurations in pairs {apart} on "
        f"either side of the contact surface, so half its rows are collided by construction "
        f"and Γ gives both rows of a pair nearly the same value: false_alarm ≈ 1 − "
        f"missed_collision (here {fa:.3f} and {mc:.3f})."
    )
    p = m.get("boundary_pairs")
    if p:
        text += (
            f" Of its {p['pairs']} pairs, Γ ≤ 1 at both ends in {p['both_collided']} (Γ = 1 "
            f"lies on the free side of the contact surface: the safe error), Γ > 1 at both "
            f"in {p['both_free']} (missed), Γ's verdicts split as the labels do in "
            f"{p['split']}, the other way round in {p['reversed']}."
        )
    text += (
        f" So false_alarm {fa:.3f} is the share of these points, all within the tolerance of "
        "contact, at which Γ = 1 keeps to the free side; the false alarms met in use are "
        "those of a uniform or balanced set."
    )
    import textwrap

    return textwrap.fill(text, 92, subsequent_indent="  ")


@dataclass
class EvaluationReport:
    scene: object
    results: list[ModelResult]
    #: plots that :meth:`plot` did not write (file name: why)
    skipped: dict[str, str] = field(default_factory=dict)

    def table(self) -> str:
        blocks = []
        for r in self.results:
            blocks.append(f"model {r.path}: {r.n_basis} basis vectors, offset {r.offset:.4g}")
            blocks.append(format_metrics_table(r.metrics))
            for name, m in r.metrics.items():
                if m.get("sampler") == "boundary":
                    blocks.append(boundary_note(name, m))
        return "\n".join(blocks)

    def to_json(self) -> dict:
        return {
            "scene": self.scene.name,  # type: ignore[attr-defined]
            "models": [
                {"model": r.path, "n_basis": r.n_basis, "offset": r.offset, "metrics": r.metrics}
                for r in self.results
            ],
        }

    def plot(self, out_dir: str | Path) -> list[Path]:
        """Write the PNGs of the module :mod:`multiarm_sca.learning.plots` into out_dir; those
        with nothing to draw are not written, and :attr:`skipped` says why."""
        from multiarm_sca.learning import plots
        from multiarm_sca.sampling import CollisionLabeller

        out = Path(out_dir)
        scene = self.scene
        best = max(self.results, key=lambda r: r.n_basis)
        model = best.model
        arms = model.arms  # type: ignore[attr-defined]
        pair = [scene.arm_index(a) for a in arms]  # type: ignore[attr-defined]
        labeller = CollisionLabeller(scene, arm_pair=pair)  # type: ignore[arg-type]
        joints = tuple(scene.arms[i].index.start for i in pair)  # type: ignore[attr-defined]
        paths = [
            plots.plot_gamma_slice(
                out / "gamma_slice.png",
                scene,
                model.gamma_batch,  # type: ignore[attr-defined]
                labeller,
                joints=joints,  # type: ignore[arg-type]
                title=f"{Path(best.path).name}: {best.n_basis} basis vectors",
            )
        ]
        self.skipped = {}
        curves, why = calibration_curves(best)
        if why:
            self.skipped["calibration_curve.png"] = why
        else:
            paths.append(
                plots.plot_calibration_curve(out / "calibration_curve.png", curves, best.offset)
            )
        budgets = sorted({r.n_basis for r in self.results})
        if len(self.results) > 1 and len(budgets) < 2:
            self.skipped["accuracy_vs_budget.png"] = (
                f"every model has {budgets[0]} basis vectors: one point per set, no line"
            )
        elif len(self.results) > 1:
            names = list(best.metrics)
            paths.append(
                plots.plot_accuracy_vs_budget(
                    out / "accuracy_vs_budget.png",
                    [r.n_basis for r in self.results],
                    {n: [r.metrics[n] for r in self.results] for n in names},
                )
            )
        return paths


def calibration_curves(r: ModelResult) -> tuple[dict, str]:
    """The missed-collision and false-alarm curves of each test set over one common range of
    offsets, from 0 to the largest collided h before the offset (or the model's offset if
    larger), or an empty dict and why there is nothing to draw: no set with both classes, or
    no collided row with h > 0 (missed_collision is 0 from offset 0 on, the range is empty)."""
    sets = {k: (h + r.offset, y) for k, (h, y) in r.h_values.items()}  # h before the offset
    sets = {k: v for k, v in sets.items() if np.any(v[1] < 0) and np.any(v[1] > 0)}
    if not sets:
        return {}, "no test set holds both free and collided configurations"
    top = max(float(np.max(h[y < 0])) for h, y in sets.values())
    top = max(top, r.offset)
    if not top > 0.0:
        n_col = sum(int(np.count_nonzero(y < 0)) for _, y in sets.values())
        return {}, (
            f"all {n_col} collided configurations of the test sets have Γ ≤ 1 at offset 0 "
            "(h ≤ 0): missed_collision is 0 at every offset ≥ 0, so the curve has no range; "
            "false_alarm at offset 0 is in the table"
        )
    offsets = np.linspace(0.0, top, 200)
    return {k: offset_curve(h, y, offsets) for k, (h, y) in sets.items()}, ""


def dataset_name(attrs: dict, path: str) -> str:
    """Display name of a test set: its sampler and file name (``balanced test-balanced``)."""
    return f"{attrs.get('sampler', '?')} {Path(path).name.removesuffix('.zarr')}"


def evaluate_models(
    models: Sequence[str | Path],
    datasets: Sequence[str | Path],
    scene=None,
    max_points: int | None = None,
) -> EvaluationReport:
    """Metrics of each model on each dataset (see the module docstring); a progress bar on
    stderr names the dataset being loaded or evaluated."""
    from multiarm_sca.runtime import load_model
    from multiarm_sca.runtime.model_file import read_model_file, scene_of_model
    from multiarm_sca.scene import load_scene

    if scene is None:
        scene = scene_of_model(read_model_file(models[0]), str(models[0]))
    elif isinstance(scene, str):
        scene = load_scene(scene)
    loaded = [(str(p), load_model(p, scene)) for p in models]
    pair = [scene.arm_index(a) for a in loaded[0][1].arms]
    request = DataRequest(pair=pair, max_points=max_points, columns=SCENE_COLUMNS)
    results = []
    total = len(datasets) * (1 + len(loaded))
    with progress(total, "evaluate", unit="step") as bar:
        data = []
        for source in datasets:
            bar.step(f"load {Path(source).name}")
            data.append(load_pair_data(source, scene, request))
            bar.advance()
        for path, model in loaded:
            res = ModelResult(
                path=path,
                n_basis=int(model.n_support),
                offset=float(model.model_file.offset),
                metrics={},
                model=model,
            )
            for d in data:
                name = dataset_name(d.attrs, d.source)
                bar.step(f"Γ of {Path(path).name} on {Path(d.source).name}")
                h = model.gamma_batch_from_features(d.X) - 1.0  # = h − offset
                m = res.metrics[name] = classification_metrics(d.y, h)
                if d.attrs.get("sampler") == "boundary":
                    m["sampler"] = "boundary"
                    tol = (d.attrs.get("sampler_settings") or {}).get("tol")
                    m["boundary_tol"] = None if tol is None else float(tol)
                    m["boundary_pairs"] = boundary_pairs(d.y, h)
                res.h_values[name] = (h, d.y)
                bar.advance()
            results.append(res)
    return EvaluationReport(scene=scene, results=results)


def write_report(report: EvaluationReport, path: str | Path) -> Path:
    from multiarm_sca.files import write_text

    return write_text(Path(path), json.dumps(report.to_json(), indent=2, sort_keys=True))
