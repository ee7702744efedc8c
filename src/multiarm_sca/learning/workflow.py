"""The training workflow behind ``multiarm-sca train``: split, (search), fit, calibrate,
measure on the held-out split, export."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.learning.budgeted_svc import BudgetedSVC
from multiarm_sca.learning.calibration import Calibration, calibrate_offset
from multiarm_sca.learning.data import PairData, derive_input, input_name, split_indices
from multiarm_sca.learning.errors import TrainingDataError
from multiarm_sca.learning.export import export_model
from multiarm_sca.learning.metrics import classification_metrics
from multiarm_sca.learning.search import SearchResult, search_hyperparameters
from multiarm_sca.outputs import check_output_file

#: defaults of the γ and C of the budgeted SVM (panda-pair, 300k balanced points, see README):
#: γ = DEFAULT_GAMMA_X_INPUTS / n_inputs (0.06 for the 36 key-point coordinates, 0.03 with the
#: 36 distances), i.e. a fixed γ·E‖x − x'‖² for standardised inputs
DEFAULT_GAMMA_X_INPUTS = 2.16
DEFAULT_C = 10.0


def default_gamma(n_inputs: int) -> float:
    """The default RBF γ for ``n_inputs`` standardised inputs."""
    return DEFAULT_GAMMA_X_INPUTS / n_inputs


@dataclass
class TrainOutcome:
    """What :func:`train_pair_model` produced.

    Attributes:
        estimator: the fitted BudgetedSVC.
        calibration: offset and calibration-split metrics (None if not calibrated).
        held_out: metrics on the held-out test split, ``uncalibrated`` and ``calibrated``.
        fit_seconds: wall time of ``fit``; seconds: of the whole workflow.
        search: the hyper-parameter search, if one ran.
        n_train, n_calibration, n_test: split sizes.
        path: the exported model file (if written).
        held_rows: the rows of the data not trained on (the calibration split, then the test
            split); held_decision: the estimator's decision values on them.
    """

    estimator: Any
    calibration: Calibration | None
    held_out: dict[str, dict]
    fit_seconds: float
    seconds: float
    search: SearchResult | None
    n_train: int
    n_calibration: int
    n_test: int
    path: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    held_rows: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.intp))
    held_decision: np.ndarray = field(default_factory=lambda: np.empty(0))

    @property
    def offset(self) -> float:
        return self.calibration.offset if self.calibration else 0.0


def _check_settings(
    budget: int,
    gamma: float | None,
    C: float | None,
    calibrate_target: float | None,
    calibration_fraction: float,
    test_fraction: float,
) -> None:
    """Raise :class:`TrainingDataError` naming the first setting out of its range."""
    if not (isinstance(budget, int | np.integer) and budget >= 1):
        raise TrainingDataError(f"budget must be an integer >= 1, got {budget}")
    for name, value in (("gamma", gamma), ("C", C)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise TrainingDataError(f"{name} must be a finite number > 0, got {value}")
    for name, value in (
        ("calibrate_target", calibrate_target),
        ("calibration_fraction", calibration_fraction),
        ("test_fraction", test_fraction),
    ):
        if value is not None and not (0.0 <= value < 1.0):
            raise TrainingDataError(f"{name} must be in [0, 1), got {value}")


def train_pair_model(
    data: PairData,
    budget: int = 3000,
    gamma: float | None = None,
    C: float | None = None,
    search: bool = False,
    calibrate_target: float | None = 0.001,
    calibration_fraction: float = 0.05,
    test_fraction: float = 0.02,
    n_jobs: int = 2,
    seed: int = 0,
    verbose: int = 0,
    out: str | Path | None = None,
    estimator_kwargs: dict | None = None,
    estimator=None,
    metadata: dict[str, Any] | None = None,
    desc: str = "fit",
) -> TrainOutcome:
    """Fit, calibrate, measure and (with ``out``) export a Γ model for one arm pair.

    ``verbose``: 0 silent, 1 one progress bar for the fit (named ``desc``) and one for a
    search, 2 also the solver's lines per round (see :class:`BudgetedSVC`).

    ``estimator``: an unfitted classifier to use instead of the BudgetedSVC built from the
    arguments (e.g. the :class:`~multiarm_sca.learning.baseline.SubsampleSVC` baseline).
    ``metadata``: extra entries for the model file's metadata (e.g. the command that made it).
    """
    _check_settings(budget, gamma, C, calibrate_target, calibration_fraction, test_fraction)
    if out is not None:
        check_output_file(out, "model file")  # before the fit, not after it
    t0 = time.perf_counter()
    n = data.X.shape[0]
    fractions = [calibration_fraction if calibrate_target is not None else 0.0, test_fraction]
    tr, cal, te = split_indices(n, fractions, seed)
    if np.unique(data.y[tr]).size < 2:
        raise TrainingDataError("the training split has only one class", data.source)
    found = None
    if search:
        found = search_hyperparameters(
            data.X[tr], data.y[tr], budget, n_jobs=n_jobs, seed=seed, verbose=verbose
        )
        gamma = found.best["gamma"] if gamma is None else gamma
        C = found.best["C"] if C is None else C
    est = estimator or BudgetedSVC(
        budget=budget,
        gamma=default_gamma(data.X.shape[1]) if gamma is None else gamma,
        C=DEFAULT_C if C is None else C,
        n_jobs=n_jobs,
        random_state=seed,
        verbose=verbose,
        **(estimator_kwargs or {}),
    )
    Xtr = data.X if tr.size == n else data.X[tr]
    t1 = time.perf_counter()
    yfit = data.y[tr] if tr.size != n else data.y
    if isinstance(est, BudgetedSVC):
        est.fit(Xtr, yfit, desc=desc)
    else:
        est.fit(Xtr, yfit)
    fit_s = time.perf_counter() - t1
    del Xtr
    calib = None
    h_cal = h = np.empty(0)
    if calibrate_target is not None:
        h_cal = est.decision_function(data.X[cal])
        calib = calibrate_offset(h_cal, data.y[cal], calibrate_target)
    held: dict[str, dict] = {}
    if te.size:
        h = est.decision_function(data.X[te])
        held["uncalibrated"] = classification_metrics(data.y[te], h)
        if calib is not None:
            held["calibrated"] = classification_metrics(data.y[te], h, calib.offset)
    outcome = TrainOutcome(
        estimator=est,
        calibration=calib,
        held_out=held,
        fit_seconds=fit_s,
        seconds=time.perf_counter() - t0,
        search=found,
        n_train=int(tr.size),
        n_calibration=int(cal.size),
        n_test=int(te.size),
        held_rows=np.concatenate([cal, te]),
        held_decision=np.concatenate([h_cal, h]),
    )
    if out is not None:
        export_outcome(outcome, data, out, metadata)
    return outcome


#: the model inputs ``--input auto`` chooses between
AUTO_INPUTS = ("proximities", "points+distances")
#: ``--input auto`` compares the inputs on at most this many rows of the training set
SELECT_ROWS = 200_000


@dataclass
class InputChoice:
    """What :func:`choose_input` found.

    Attributes:
        name: the chosen input (one of :data:`AUTO_INPUTS`).
        scores: each candidate's calibrated balanced accuracy on its held-out rows (the
            calibration and test splits together).
        data: the training data in the chosen input (all rows).
        outcome: the chosen candidate's fit when the comparison ran on all rows (it is then
            the final model), else None.
    """

    name: str
    scores: dict[str, float]
    data: PairData
    outcome: TrainOutcome | None


def choose_input(
    data: PairData,
    proximity_length: float,
    select_rows: int = SELECT_ROWS,
    log: Any = None,
    **train_kwargs: Any,
) -> InputChoice:
    """Train one model per input of :data:`AUTO_INPUTS` on the same rows (at most
    ``select_rows`` of ``data``, which holds ``"points+distances"``) with the same settings
    (``train_kwargs`` of :func:`train_pair_model`, without ``out``), and choose the input
    whose calibrated model has the best balanced accuracy on the rows it did not train on.

    Which input fits a boundary best depends on the arms: the proximities of the key-point
    distances resolve link-against-link contact anywhere along long links (Baxter), the
    coordinates help where the key points are few and the links bulky (the Panda's joint
    origins). Ties go to the first candidate (the cheaper one to evaluate).
    """
    n = data.X.shape[0]
    rows = n if n <= select_rows else select_rows
    sub = data if rows == n else replace(data, X=data.X[:rows], y=data.y[:rows])
    scores: dict[str, float] = {}
    outcomes: dict[str, TrainOutcome] = {}
    cands: dict[str, PairData] = {}
    for name in AUTO_INPUTS:
        cand = cands[name] = derive_input(sub, name, proximity_length)
        o = train_pair_model(cand, **{"desc": f"fit {name}", **train_kwargs})
        held = o.held_rows  # the same rows for every candidate (same row count and seed)
        m = classification_metrics(cand.y[held], o.held_decision, o.offset)
        missed, alarms = m["missed_collision_rate"], m["false_alarm_rate"]
        scores[name] = 1.0 - 0.5 * (
            (missed if math.isfinite(missed) else 0.0) + (alarms if math.isfinite(alarms) else 0.0)
        )
        outcomes[name] = o
        if log is not None:
            log(f"  input {name:<17} held-out balanced accuracy {scores[name]:.4f} "
                f"({held.size} rows, fit {o.fit_seconds:.1f} s on {o.n_train})")  # fmt: skip
    best = max(AUTO_INPUTS, key=lambda k: (scores[k], -AUTO_INPUTS.index(k)))
    return InputChoice(
        name=best,
        scores=scores,
        data=cands[best] if rows == n else derive_input(data, best, proximity_length),
        outcome=outcomes[best] if rows == n else None,
    )


def export_outcome(
    outcome: TrainOutcome, data: PairData, out: str | Path, metadata: dict[str, Any] | None = None
) -> Path:
    """Write the model file of a :func:`train_pair_model` result that was fitted without
    ``out`` (metadata as :func:`train_pair_model` writes it); sets ``outcome.path``."""
    outcome.path = export_model(
        out,
        outcome.estimator,
        data.scene,
        data.arms,
        offset=outcome.offset,
        metadata={**_metadata(outcome, data), **(metadata or {})},
        distance_pairs=data.distance_pairs,
        proximity_length=data.proximity_length,
    )
    return outcome.path


def _metadata(o: TrainOutcome, data: PairData) -> dict:
    meta: dict[str, Any] = {
        "dataset": data.source,
        "dataset_sampler": data.attrs.get("sampler"),
        "dataset_seed": data.attrs.get("seed"),
        "n_train": o.n_train,
        "n_calibration": o.n_calibration,
        "n_test": o.n_test,
        "fit_seconds": round(o.fit_seconds, 3),
        "n_basis": o.estimator.n_basis_,
        "input": input_name(len(data.distance_pairs) > 0, data.proximity_length),
        "train_accuracy": getattr(o.estimator, "train_accuracy_", None),
        "metrics": o.held_out,
    }
    if o.calibration is not None:
        meta["calibration"] = {
            "offset": o.calibration.offset,
            "target": o.calibration.target,
            "before": o.calibration.before,
            "after": o.calibration.after,
            "n_collided": o.calibration.n_collided,
            "rows_needed": o.calibration.rows_needed,
            "supported": o.calibration.supported,
        }
    if o.search is not None:
        meta["search"] = o.search.results
    return meta
