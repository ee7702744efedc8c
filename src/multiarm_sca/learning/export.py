"""Export of a fitted kernel classifier (BudgetedSVC or SubsampleSVC) to the runtime's model
file (format owned by :mod:`multiarm_sca.runtime.model_file`).

The classifiers map label ``+1`` (free) to ``decision_function > 0``; the file stores
``h(x) = Σ coef_i exp(−γ‖x − sv_i‖²) + bias`` with the same sign, so ``Γ = 1 + h − offset``.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.learning.errors import LearningError
from multiarm_sca.runtime.model_file import ModelFile, save_model
from multiarm_sca.scene.distances import no_pairs
from multiarm_sca.scene.record import scene_record
from multiarm_sca.scene.scene import Scene


def to_model_file(
    estimator,
    scene: Scene,
    arms: tuple[str, str],
    offset: float = 0.0,
    metadata: dict[str, Any] | None = None,
    distance_pairs: np.ndarray | None = None,
    proximity_length: float = 0.0,
) -> ModelFile:
    """The :class:`ModelFile` of a fitted estimator for the arm pair ``arms`` of ``scene``,
    trained on the pair's key points followed by the distances of ``distance_pairs`` (as
    ``PairData.distance_pairs``; None or empty: the key points alone), or with
    ``proximity_length`` λ > 0 [m] on the proximities ``exp(−d/λ)`` of those pairs alone.

    Raises:
        LearningError: the estimator's classes are not {−1, +1}, or its feature count does
            not match the pair's feature columns.
    """
    classes = list(np.asarray(estimator.classes_).tolist())
    try:
        ok = [int(c) for c in classes] == [-1, 1]
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise LearningError(f"the classifier's classes are {classes}; the model file needs [-1, 1]")
    cols = scene.feature_columns(list(arms))
    pairs = no_pairs() if distance_pairs is None else np.asarray(distance_pairs)
    if proximity_length > 0:
        if len(pairs) != estimator.n_features_in_:
            raise LearningError(
                f"the classifier reads {estimator.n_features_in_} features, arms "
                f"{arms[0]}-{arms[1]} of scene '{scene.name}' have {len(pairs)} proximities"
            )
    elif cols.size + len(pairs) != estimator.n_features_in_:
        raise LearningError(
            f"the classifier reads {estimator.n_features_in_} features, arms {arms[0]}-{arms[1]}"
            f" of scene '{scene.name}' have {cols.size} key-point columns"
            + (f" and {len(pairs)} distances" if len(pairs) else "")
        )
    from multiarm_sca import __version__

    meta = {
        "scene": scene.name,
        "scene_record": scene_record(scene),
        "feature_spec": scene.feature_spec(),
        "estimator": type(estimator).__name__,
        "training": {k: _plain(v) for k, v in estimator.get_params().items()},
        "package_version": __version__,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }
    meta.update(metadata or {})
    return ModelFile(
        support_vectors=np.asarray(estimator.basis_vectors_, dtype=np.float64),
        coef=np.asarray(estimator.coef_, dtype=np.float64),
        rbf_gamma=float(estimator.gamma_),
        bias=float(estimator.intercept_),
        offset=float(offset),
        feature_mean=np.asarray(estimator.mean_, dtype=np.float64),
        feature_scale=np.asarray(estimator.scale_, dtype=np.float64),
        feature_columns=cols.astype(np.int64),
        distance_pairs=pairs.astype(np.int64).reshape(-1, 2),
        proximity_length=float(proximity_length),
        arms=(arms[0], arms[1]),
        scene_fingerprint=scene.fingerprint,
        metadata=meta,
    )


def export_model(
    path: str | Path,
    estimator,
    scene: Scene,
    arms: tuple[str, str],
    offset: float = 0.0,
    metadata: dict[str, Any] | None = None,
    distance_pairs: np.ndarray | None = None,
    proximity_length: float = 0.0,
) -> Path:
    """Write the model file of a fitted estimator (see :func:`to_model_file`); returns the path."""
    return save_model(
        path,
        to_model_file(estimator, scene, arms, offset, metadata, distance_pairs, proximity_length),
    )


def _plain(v: Any) -> Any:
    if v is None or isinstance(v, bool | int | float | str):
        return v
    if isinstance(v, np.generic):
        return v.item()
    return repr(v)
