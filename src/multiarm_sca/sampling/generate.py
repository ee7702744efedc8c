"""Dataset generation: chunks made in parallel (joblib, or Dask through joblib), written in
any order by one writer, resumable.

Chunk k is made by :func:`make_chunk` from (scene, sampler, seed, k) alone, with the random
stream :func:`~multiarm_sca.sampling.sampler.chunk_rng` (seed, k): the dataset is the same
whatever the number of workers, the backend, the order chunks finish in, or how often the run
was interrupted and resumed.
"""

from __future__ import annotations

import logging
import os
import shutil
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from multiarm_sca.sampling.clearance import DEFAULT_CAP, ClearanceLabeller, check_cap
from multiarm_sca.sampling.errors import DatasetError, SamplingError
from multiarm_sca.sampling.labeller import CollisionLabeller
from multiarm_sca.sampling.sampler import Sampler, chunk_rng
from multiarm_sca.sampling.store import (
    DatasetWriter,
    chunk_rows,
    n_chunks,
    package_versions,
)
from multiarm_sca.scene import Scene, SceneSpec
from multiarm_sca.scene.record import scene_record

log = logging.getLogger(__name__)

#: largest default chunk [rows]
DEFAULT_CHUNK_SIZE = 50_000


def default_chunk_size(n: int) -> int:
    """Default rows per chunk for n rows: about n/16 (so small datasets still spread over
    workers), a multiple of 1000, between 1000 and 50 000. Depends on n only, never on the
    number of workers, so the data stay the same whatever the parallelism."""
    per = -(-int(n) // 16)
    return int(min(DEFAULT_CHUNK_SIZE, max(1000, -(-per // 1000) * 1000)))


#: most chunks a dataset may have (its progress attributes list every chunk)
MAX_CHUNKS = 100_000


def check_size(scene: Scene, n: int, chunk_size: int, features: bool, out: Path) -> None:
    """Refuse, before anything is created, a dataset of more than :data:`MAX_CHUNKS` chunks or
    one whose arrays, uncompressed, would not fit in the free space at ``out`` (joint vectors
    compress little)."""
    chunks = n_chunks(n, chunk_size)
    if chunks > MAX_CHUNKS:
        raise SamplingError(
            f"n = {n} rows in chunks of {chunk_size} makes {chunks} chunks (at most "
            f"{MAX_CHUNKS}): choose a smaller n or a larger --chunk-size"
        )
    row_bytes = 4 * scene.n_active + 1 + (4 * scene.n_features if features else 0)
    need = n * row_bytes
    base = out.absolute()
    while not base.exists() and base != base.parent:
        base = base.parent
    try:
        free = shutil.disk_usage(base).free
    except OSError:
        return  # the create step reports an unusable path
    if need > free:
        raise SamplingError(
            f"n = {n} rows need about {need / 1e9:.3g} GB uncompressed, and {base} has "
            f"{free / 1e9:.3g} GB free"
        )


_scenes: dict[str, Scene] = {}
_local = threading.local()


def _worker_scene(spec: SceneSpec, fingerprint: str) -> Scene:
    """The scene in this worker process (built once per process, checked by fingerprint)."""
    scene = _scenes.get(fingerprint)
    if scene is None:
        scene = Scene(spec)
        if scene.fingerprint != fingerprint:
            raise DatasetError(
                spec.source or spec.name,
                "the scene built on this worker has another fingerprint (different URDF or "
                "mesh files?)",
            )
        _scenes[fingerprint] = scene
    return scene


def _per_thread(make, scene: Scene, arm_pair, option):
    """The labeller ``make(scene, option, arm_pair)`` of this thread for these arguments, made
    once and reused across chunks (labellers are not thread-safe)."""
    cache = getattr(_local, "labellers", None)
    if cache is None:
        cache = _local.labellers = {}
    key = (make, scene.fingerprint, None if arm_pair is None else tuple(arm_pair), option)
    if key not in cache:
        cache[key] = make(scene, option, arm_pair)
    return cache[key]


def _collision_labeller(scene: Scene, n_threads: int, arm_pair) -> CollisionLabeller:
    return CollisionLabeller(scene, n_threads=n_threads, arm_pair=arm_pair)


def _clearance_labeller(scene: Scene, cap: float, arm_pair) -> ClearanceLabeller:
    return ClearanceLabeller(scene, cap=cap, arm_pair=arm_pair)


_watching: list[int] = []


def watch_parent(parent_pid: int, period: float = 0.5) -> None:
    """The initializer of every local worker process: end this process (``os._exit``) as soon
    as its parent ``parent_pid`` is gone (the worker is re-parented), checked every ``period``
    [s] by a daemon thread. A ``kill -9`` of the main run then leaves no worker behind, busy or
    idle. Started once per process; does nothing in the process ``parent_pid`` itself."""
    if _watching or os.getpid() == parent_pid:
        return
    _watching.append(parent_pid)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, name="watch-parent", daemon=True).start()


def make_chunk(
    scene: Scene | tuple[SceneSpec, str],
    sampler: Sampler,
    seed: int,
    k: int,
    rows: int,
    *,
    arm_pair: tuple[int, int] | None = None,
    features: bool = False,
    n_threads: int = 1,
    clearance_cap: float | None = None,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray | None, tuple[int, int]]:
    """Make dataset chunk k: ``(k, q, label, features or None, (n_seen, n_seen_collided))``;
    with ``clearance_cap`` a sixth element, the exact clearance (rows,) float32 [m] of the
    stored q (:class:`~multiarm_sca.sampling.clearance.ClearanceLabeller`).

    Args:
        scene: the scene, or ``(spec, fingerprint)`` to build it in a worker process.
        sampler: the sampler.
        seed: dataset seed; the chunk uses :func:`chunk_rng` (seed, k).
        k: chunk index.
        rows: number of rows of the chunk.
        arm_pair: restrict labels to this arm pair.
        features: also compute φ(q).
        n_threads: labeller threads.
        clearance_cap: also compute the clearance, clipped at this cap [m].
    """
    sc = _worker_scene(*scene) if isinstance(scene, tuple) else scene
    labeller = _per_thread(_collision_labeller, sc, arm_pair, n_threads)
    out = sampler.sample_chunk(sc, labeller, chunk_rng(seed, k), rows)
    feats = sc.features(out.q, check=False, dtype=np.float32) if features else None
    result = (k, out.q, out.label, feats, (out.n_seen, out.n_seen_collided))
    if clearance_cap is None:
        return result
    clearance = _per_thread(_clearance_labeller, sc, arm_pair, float(clearance_cap))
    clr = clearance.clearance(out.q, check=False)
    return (*result, clr.astype(np.float32))  # type: ignore[return-value]


def _parallel_results(
    scene: Scene,
    sampler: Sampler,
    seed: int,
    tasks: list[tuple[int, int]],
    *,
    workers: int,
    scheduler: str | None,
    arm_pair,
    features: bool,
    n_threads: int,
    clearance_cap: float | None = None,
) -> Iterable:
    kw = {
        "arm_pair": arm_pair,
        "features": features,
        "n_threads": n_threads,
        "clearance_cap": clearance_cap,
    }
    if scheduler is None and workers == 1:
        return (make_chunk(scene, sampler, seed, k, r, **kw) for k, r in tasks)
    from joblib import Parallel, delayed

    ref = (scene.spec, scene.fingerprint)
    calls = [delayed(make_chunk)(ref, sampler, seed, k, r, **kw) for k, r in tasks]
    if scheduler is None:  # every worker process watches this one from its start
        return Parallel(
            n_jobs=workers,
            return_as="generator_unordered",
            initializer=watch_parent,
            initargs=(os.getpid(),),
        )(calls)
    return _dask_results(calls)


def connect_scheduler(address: str):
    """A ``distributed.Client`` for the Dask scheduler at ``address`` (10 s timeout)."""
    try:
        from distributed import Client
    except ImportError:
        raise SamplingError(
            "--scheduler needs dask.distributed: pip install 'dask[distributed]'"
        ) from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SamplingError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None


def _dask_results(calls: list) -> Iterable:
    """Run the calls on the current Dask client through joblib's dask backend."""
    import joblib

    with joblib.parallel_config(backend="dask"):
        yield from joblib.Parallel(n_jobs=-1, return_as="generator_unordered")(calls)


def dataset_attributes(
    scene: Scene,
    sampler: Sampler,
    n: int,
    *,
    seed: int,
    chunk_size: int,
    features: bool,
    arm_pair: tuple[int, int] | None,
    clearance_cap: float | None = None,
) -> dict[str, Any]:
    """The attributes that define a dataset (the identity checked on resume and more); the
    clearance keys only when the clearance is stored (older datasets have none)."""
    extra: dict[str, Any] = {}
    if clearance_cap is not None:
        extra = {"clearance": True, "clearance_cap": float(clearance_cap)}
    return {
        **extra,
        "scene": scene.name,
        "scene_fingerprint": scene.fingerprint,
        "scene_record": scene_record(scene),
        "sampler": sampler.name,
        "sampler_settings": sampler.settings(),
        "seed": int(seed),
        "n": int(n),
        "chunk_size": int(chunk_size),
        "n_chunks": n_chunks(n, chunk_size),
        "n_active": scene.n_active,
        "joint_names": list(scene.joint_names),
        "features": bool(features),
        "n_features": scene.n_features,
        "feature_spec": scene.feature_spec(),
        "arm_pair": None if arm_pair is None else [int(arm_pair[0]), int(arm_pair[1])],
        "label_convention": {"free": 1, "collided": -1},
        "versions": package_versions(),
    }


def generate_dataset(
    scene: Scene,
    sampler: Sampler,
    n: int,
    out: str | Path,
    *,
    seed: int = 0,
    workers: int | None = None,
    resume: bool = False,
    scheduler: str | None = None,
    chunk_size: int | None = None,
    features: bool = False,
    arm_pair: Sequence[int | str] | None = None,
    n_threads: int = 1,
    progress: bool = True,
    clearance: bool = False,
    clearance_cap: float | None = None,
):
    """Generate (or, with ``resume``, finish) a dataset directory.

    Args:
        scene: the scene.
        sampler: the sampler (its settings are stored).
        n: number of rows (> 0).
        out: dataset directory; must not exist unless ``resume``.
        seed: dataset seed.
        workers: local worker processes (default ``os.cpu_count()``; 1 runs in this process).
        resume: continue an interrupted dataset with the same scene, sampler, settings, seed,
            n, chunk size and features; a complete one is left as it is.
        scheduler: address of a Dask scheduler: run the chunks on that cluster (joblib's dask
            backend) instead of local processes.
        chunk_size: rows per chunk (the unit of work, of writing and of resuming; default
            :func:`default_chunk_size` (n)).
        features: also store φ(q).
        arm_pair: label only this arm pair's geometry pairs.
        n_threads: labeller threads per worker.
        progress: show a progress bar.
        clearance: also store the exact signed clearance (``clearance`` array).
        clearance_cap: its cap D [m] (default
            :data:`~multiarm_sca.sampling.clearance.DEFAULT_CAP`).

    Returns:
        the :class:`~multiarm_sca.sampling.store.Dataset`, opened for reading.
    """
    from multiarm_sca.sampling.store import open_dataset

    if not isinstance(n, int | np.integer) or n <= 0:
        raise SamplingError(f"n must be a positive integer, got {n}")
    if not isinstance(seed, int | np.integer) or not 0 <= seed < 2**63:
        raise SamplingError(f"seed must be an integer in [0, 2**63), got {seed}")
    chunk_size = default_chunk_size(n) if chunk_size is None else int(chunk_size)
    if chunk_size <= 0:
        raise SamplingError(f"chunk_size must be positive, got {chunk_size}")
    check_size(scene, int(n), chunk_size, features, Path(out))
    workers = int(workers or os.cpu_count() or 1)
    if workers < 1 or n_threads < 1:
        raise SamplingError(f"workers and threads must be >= 1, got {workers} and {n_threads}")
    pair = None if arm_pair is None else scene.arm_pair(arm_pair)
    if clearance_cap is not None and not clearance:
        raise SamplingError("a clearance cap needs --clearance")
    cap = check_cap(DEFAULT_CAP if clearance_cap is None else clearance_cap) if clearance else None
    out = Path(out)
    attrs = dataset_attributes(
        scene,
        sampler,
        int(n),
        seed=seed,
        chunk_size=chunk_size,
        features=features,
        arm_pair=pair,
        clearance_cap=cap,
    )
    client = connect_scheduler(scheduler) if scheduler is not None else None
    try:
        if resume and out.exists():
            writer = DatasetWriter.resume(out, attrs)
            if writer.remade:
                log.warning(
                    "dataset %s: remaking %d missing or damaged chunk(s): %s",
                    out,
                    len(writer.remade),
                    ", ".join(map(str, writer.remade)),
                )
        else:
            writer = DatasetWriter.create(out, attrs)
        try:
            if not writer.attrs.get("complete"):
                _fill(
                    writer,
                    scene,
                    sampler,
                    workers=workers,
                    scheduler=scheduler,
                    n_threads=n_threads,
                    progress=progress,
                )
        except BaseException:
            writer.discard()  # a directory created by this run, with no data, is removed
            raise
        writer.close()
    finally:
        if client is not None:
            client.close()
    return open_dataset(out)


def _fill(
    writer: DatasetWriter,
    scene: Scene,
    sampler: Sampler,
    *,
    workers: int,
    scheduler: str | None,
    n_threads: int,
    progress: bool,
) -> None:
    """Make and write the chunks the dataset does not have yet, then mark it complete."""
    a = writer.attrs
    n, chunk_size, seed = a["n"], a["chunk_size"], a["seed"]
    pair = None if a["arm_pair"] is None else tuple(a["arm_pair"])
    done = writer.completed

    def size(k: int) -> int:
        return chunk_rows(n, chunk_size, k).stop - k * chunk_size

    tasks = [(k, size(k)) for k in range(a["n_chunks"]) if k not in done]
    if scheduler is None and workers > max(1, len(tasks)):  # a process per chunk at most
        log.debug(
            "%d worker processes asked for %d chunk(s) to make: using %d",
            workers,
            len(tasks),
            max(1, len(tasks)),
        )
        workers = max(1, len(tasks))
    t0 = time.perf_counter()
    previous = float(a.get("generation_seconds") or 0.0)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=n,
            initial=sum(size(k) for k in done),
            unit="cfg",
            unit_scale=True,
            desc=f"{sampler.name} {writer.path.name}",
            mininterval=1.0,
        )
    try:
        results = _parallel_results(
            scene,
            sampler,
            seed,
            tasks,
            workers=workers,
            scheduler=scheduler,
            arm_pair=pair,
            features=a["features"],
            n_threads=n_threads,
            clearance_cap=a.get("clearance_cap") if a.get("clearance") else None,
        )
        for k, q, label, feats, stats, *clr in results:
            elapsed = {"generation_seconds": previous + time.perf_counter() - t0}
            writer.write_chunk(k, q, label, feats, stats, elapsed, clr[0] if clr else None)
            if bar is not None:
                bar.update(len(q))
    finally:
        if bar is not None:
            bar.close()
    writer.finish({"generation_seconds": previous + time.perf_counter() - t0})
