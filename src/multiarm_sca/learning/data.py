"""Training and evaluation data from the dataset store: features of one arm pair and labels.

The features are the model input ψ of the pair's arms: the scene's key points φ(q) restricted
to the columns of the pair's arms (``scene.feature_columns(arms)``, exactly the columns the
exported model reads at runtime), optionally followed by the inter-arm key-point distances
(the default), or the proximities ``exp(−d/λ)`` of those distances alone.
If the dataset has no stored features, they are computed with ``scene.features`` in parallel
processes (joblib).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.learning.errors import TrainingDataError
from multiarm_sca.scene import load_scene
from multiarm_sca.scene.distances import DEFAULT_PROXIMITY_LENGTH, no_pairs
from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.inputs import ModelInput
from multiarm_sca.scene.record import scene_from_record
from multiarm_sca.scene.scene import Scene

#: names of the model inputs ψ (``--input``): the proximities of the inter-arm key-point
#: distances, the key points and those distances (:class:`DataRequest`'s default), the key
#: points alone
INPUTS = ("proximities", "points+distances", "points")


def input_name(distances: bool, proximity_length: float = 0.0) -> str:
    """The ``--input`` name of a model input with or without the distances."""
    if proximity_length > 0:
        return INPUTS[0]
    return INPUTS[1] if distances else INPUTS[2]


#: rows per joblib task when features must be computed
FEATURE_TASK_ROWS = 100_000


@dataclass
class PairData:
    """Features and labels of one arm pair.

    Attributes:
        X: (N, n_feat) float32 features of the pair's columns.
        y: (N,) int8 labels, +1 free / −1 collided.
        q: (N, n_active) float32 joint vectors (only if requested).
        scene: the scene.
        arms: names of the two arms.
        feature_columns: columns of ``scene.features()`` in X.
        distance_pairs: (k, 2) point pairs of those columns whose distances follow them in X
            (empty: X is the key points alone).
        proximity_length: λ [m] > 0: X is the proximities ``exp(−d/λ)`` of those pairs alone.
        source: dataset path.
        attrs: dataset attributes.
    """

    X: np.ndarray
    y: np.ndarray
    q: np.ndarray | None
    scene: Scene
    arms: tuple[str, str]
    feature_columns: np.ndarray
    source: str
    attrs: dict[str, Any] = field(default_factory=dict)
    distance_pairs: np.ndarray = field(default_factory=no_pairs)
    proximity_length: float = 0.0


def resolve_pair(
    scene: Scene, pair: Sequence[int | str] | None, dataset_pair: Sequence[int] | None, source=""
) -> tuple[int, int]:
    """The arm pair (a, b), a < b, to learn, checked against the pair the labels are for.

    Args:
        pair: requested arms (indices or names) or None.
        dataset_pair: the dataset's ``arm_pair`` attribute (None: labels cover all pairs).
    """
    if pair is not None:
        a, b = scene.arm_pair(pair)
    elif dataset_pair is not None:
        a, b = sorted(int(i) for i in dataset_pair)
    elif len(scene.arms) == 2:
        a, b = 0, 1
    else:
        raise TrainingDataError(
            f"scene '{scene.name}' has {len(scene.arms)} arms: choose the pair (--pair a,b) and "
            "use a dataset labelled for it (dataset generate --pair a,b)",
            source,
        )
    if dataset_pair is not None and (a, b) != tuple(sorted(int(i) for i in dataset_pair)):
        names = [scene.arms[int(i)].name for i in dataset_pair]
        raise TrainingDataError(
            f"labels are for arm pair {names[0]},{names[1]}, not "
            f"{scene.arms[a].name},{scene.arms[b].name}",
            source,
        )
    if dataset_pair is None and len(scene.arms) > 2:
        raise TrainingDataError(
            "labels cover all arm pairs of the scene; a pair model needs a dataset labelled "
            "for that pair only (dataset generate --pair a,b)",
            source,
        )
    return a, b


def compute_features(scene: Scene, Q: np.ndarray, n_jobs: int = 1) -> np.ndarray:
    """φ(Q) (N, n_features) float32, in ``n_jobs`` processes for large N.

    The scene travels to the workers pickled as its spec and is rebuilt there.
    """
    Q = np.asarray(Q, dtype=np.float64)
    if n_jobs == 1 or Q.shape[0] <= FEATURE_TASK_ROWS:
        return scene.features(Q).astype(np.float32)
    from joblib import Parallel, delayed

    parts = Parallel(n_jobs=n_jobs)(
        delayed(scene.features)(Q[s : s + FEATURE_TASK_ROWS])
        for s in range(0, Q.shape[0], FEATURE_TASK_ROWS)
    )
    return np.concatenate([p.astype(np.float32) for p in parts])


#: ``DataRequest.columns`` of every column of the scene's φ (what the runtime's
#: ``gamma_batch_from_features`` takes), besides the model inputs of :data:`INPUTS`
SCENE_COLUMNS = "scene"


@dataclass(frozen=True)
class DataRequest:
    """What :func:`load_pair_data` reads.

    Attributes:
        pair: the arm pair (indices or names); None: the dataset's pair, or the only pair.
        max_points: read at most this many rows (the first ones); None: all.
        columns: ``"points+distances"`` (ψ: the pair's key points, then the distances between
            every key point of one arm and every key point of the other), ``"proximities"``
            (``exp(−d/λ)`` of those distances alone, λ = ``proximity_length``), ``"points"``
            (the pair's key points), or ``"scene"`` (every column of the scene's φ).
        proximity_length: λ [m] of ``"proximities"``.
        with_q: also return the joint vectors.
        allow_incomplete: read a dataset still being generated (its finished chunks only).
        n_jobs: processes that compute the features when the dataset has none stored.
    """

    pair: Sequence[int | str] | None = None
    max_points: int | None = None
    columns: str = INPUTS[1]
    proximity_length: float = DEFAULT_PROXIMITY_LENGTH
    with_q: bool = False
    allow_incomplete: bool = False
    n_jobs: int = 1

    def __post_init__(self) -> None:
        mp = self.max_points
        if mp is not None and not (isinstance(mp, int | np.integer) and mp > 0):
            raise TrainingDataError(f"max_points must be a positive integer, got {mp}")
        if self.columns not in (*INPUTS, SCENE_COLUMNS):
            raise TrainingDataError(
                f"columns must be one of {', '.join((*INPUTS, SCENE_COLUMNS))}, "
                f"got {self.columns!r}"
            )
        pl = self.proximity_length
        if not (isinstance(pl, int | float | np.floating) and np.isfinite(pl) and pl > 0):
            raise TrainingDataError(f"proximity_length must be a number > 0 [m], got {pl!r}")


def load_pair_data(
    path: str | Path, scene: Scene | str | None = None, request: DataRequest | None = None
) -> PairData:
    """Read (the first ``request.max_points`` rows of) a complete dataset for one arm pair.

    Args:
        path: the dataset directory.
        scene: the scene, its name or TOML path (None: the one the dataset names).
        request: what to read (default :class:`DataRequest`: ψ with distances).

    Raises:
        DatasetError: missing, incomplete or corrupted dataset, or made for another scene.
        TrainingDataError: wrong arm pair.
    """
    from multiarm_sca.sampling import open_dataset

    req = request or DataRequest()
    ds = open_dataset(path, allow_incomplete=req.allow_incomplete)
    src = str(path)
    chunk = int(ds.attrs["chunk_size"])
    done = set(range(-(-ds.n // chunk))) if ds.complete else set(ds.attrs["completed_chunks"])
    n_done = sum(min(chunk, ds.n - k * chunk) for k in done)
    if scene is None:
        try:
            scene = scene_from_record(
                ds.attrs.get("scene"),
                ds.attrs.get("scene_record"),
                ds.scene_fingerprint,
                f"dataset {src}",
            )
        except SceneError as exc:
            raise TrainingDataError(str(exc), src) from None
    elif isinstance(scene, str):
        try:
            scene = load_scene(scene)
        except SceneError as exc:
            raise TrainingDataError(
                f"cannot load its scene '{scene}' ({exc}); pass --scene", src
            ) from None
    ds.check_scene(scene)
    a, b = resolve_pair(scene, req.pair, ds.attrs.get("arm_pair"), src)
    arms = (scene.arms[a].name, scene.arms[b].name)
    all_columns = req.columns == SCENE_COLUMNS
    cols = np.arange(scene.n_features) if all_columns else scene.feature_columns([a, b])
    n = n_done if req.max_points is None else min(n_done, int(req.max_points))
    all_cols = np.array_equal(cols, np.arange(scene.n_features))
    # stored features are φ of the key points the dataset was made with: another choice of
    # key points (same fingerprint) recomputes them from q
    has_features = ds.attrs.get("features") and ds.attrs.get("feature_spec") == scene.feature_spec()
    X = np.empty((n, cols.size), dtype=np.float32) if has_features else None
    y = np.empty(n, dtype=np.int8)
    with_q = req.with_q
    Q = np.empty((n, scene.n_active), dtype=np.float32) if (with_q or not has_features) else None
    start = 0
    for c, (q, lab, feat) in enumerate(ds.iter_chunks(chunk)):
        if c not in done:
            continue
        k = min(len(lab), n - start)
        if k <= 0:
            break
        y[start : start + k] = lab[:k]
        if Q is not None:
            Q[start : start + k] = q[:k]
        if X is not None and feat is not None:
            X[start : start + k] = feat[:k] if all_cols else feat[:k][:, cols]
        start += k
    if X is None:
        assert Q is not None
        F = compute_features(scene, Q, req.n_jobs)
        X = F if all_cols else np.ascontiguousarray(F[:, cols])
    pairs, length = no_pairs(), 0.0
    if req.columns in INPUTS[:2]:
        length = req.proximity_length if req.columns == INPUTS[0] else 0.0
        psi = ModelInput.for_arms(scene, [a, b], distances=True, proximity_length=length)
        X, pairs = psi.from_columns(X), psi.distance_pairs
    return PairData(
        X=X,
        y=y,
        q=Q if with_q else None,
        scene=scene,
        arms=arms,
        feature_columns=cols,
        source=src,
        attrs=dict(ds.attrs),
        distance_pairs=pairs,
        proximity_length=length,
    )


def derive_input(data: PairData, columns: str, proximity_length: float) -> PairData:
    """The same rows with another model input: ``data`` must hold ``"points+distances"``
    (key points, then the inter-arm distances); ``columns`` is one of :data:`INPUTS`. The
    proximities are computed from the stored distances (no new kinematics)."""
    if data.proximity_length > 0 or not len(data.distance_pairs):
        raise TrainingDataError("derive_input needs data of the input 'points+distances'")
    n_in = data.X.shape[1] - len(data.distance_pairs)
    if columns == INPUTS[1]:
        return data
    if columns == INPUTS[2]:
        return replace(data, X=np.ascontiguousarray(data.X[:, :n_in]), distance_pairs=no_pairs())
    if columns != INPUTS[0]:
        raise TrainingDataError(f"columns must be one of {', '.join(INPUTS)}, got {columns!r}")
    X = np.empty((data.X.shape[0], len(data.distance_pairs)), dtype=data.X.dtype)
    for s in range(0, len(X), 1 << 16):  # bounded temporaries
        X[s : s + (1 << 16)] = np.exp(data.X[s : s + (1 << 16), n_in:] / -proximity_length)
    return replace(data, X=X, proximity_length=float(proximity_length))


def split_indices(n: int, fractions: Sequence[float], seed: int = 0) -> list[np.ndarray]:
    """Random disjoint index sets of ``range(n)``; ``fractions`` of n each, the rest first.

    ``split_indices(n, [0.02, 0.02])`` → [train (96 %), calibration (2 %), test (2 %)].
    """
    perm = np.random.default_rng(seed).permutation(n)
    sizes = [round(f * n) for f in fractions]
    rest = n - sum(sizes)
    if rest <= 0:
        raise TrainingDataError(f"split fractions {list(fractions)} leave no training rows")
    out = [np.sort(perm[:rest])]
    start = rest
    for s in sizes:
        out.append(np.sort(perm[start : start + s]))
        start += s
    return out
