"""Evaluation of exported Γ models on labelled datasets (``multiarm-sca evaluate``).

Γ is computed by the runtime (``load_model(path, scene).gamma_batch_from_features``), i.e.
exactly what the controller will see; a configuration counts as free when Γ > 1.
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


@dataclass
class EvaluationReport:
    scene: object
    results: list[ModelResult]

    def table(self) -> str:
        blocks = []
        for r in self.results:
            blocks.append(f"model {r.path}: {r.n_basis} basis vectors, offset {r.offset:.4g}")
            blocks.append(format_metrics_table(r.metrics))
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
        """Write the PNGs of the module :mod:`multiarm_sca.learning.plots` into out_dir."""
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
        curves = {}
        for name, (h, y) in best.h_values.items():
            curves[name] = offset_curve(h + best.offset, y)  # h before the offset
        paths.append(
            plots.plot_calibration_curve(out / "calibration_curve.png", curves, best.offset)
        )
        if len(self.results) > 1:
            names = list(best.metrics)
            paths.append(
                plots.plot_accuracy_vs_budget(
                    out / "accuracy_vs_budget.png",
                    [r.n_basis for r in self.results],
                    {n: [r.metrics[n] for r in self.results] for n in names},
                )
            )
        return paths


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
                res.metrics[name] = classification_metrics(d.y, h)
                res.h_values[name] = (h, d.y)
                bar.advance()
            results.append(res)
    return EvaluationReport(scene=scene, results=results)


def write_report(report: EvaluationReport, path: str | Path) -> Path:
    from multiarm_sca.files import write_text

    return write_text(Path(path), json.dumps(report.to_json(), indent=2, sort_keys=True))
