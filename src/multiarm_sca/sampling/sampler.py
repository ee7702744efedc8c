"""Base class of the samplers and the pieces they share: per-chunk random streams, float32
rounding inside the joint limits, and drawing labelled configurations of both classes."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np

from multiarm_sca.sampling.errors import SamplingError
from multiarm_sca.scene import Scene

#: the draw budget of a chunk: at most this many uniform draws per row it asks for (a class
#: as rare as 1 in 10 000 draws, mixed-trio's panda–UR5 pair at 0.02 %, still fills a balanced
#: chunk; one that never occurs is given up on after a few batches, see draws_still_needed) ...
DRAWS_PER_ROW = 20_000
#: ... and at least this many
MIN_DRAW_BUDGET = 500_000
#: first batch of uniform draws; each later one is at most four times the draws so far (so that
#: a class that does not occur is given up on after a few batches, not one huge one)
FIRST_BATCH = 1024
MAX_BATCH = 65536


def draw_budget(rows: int) -> int:
    """Most uniform draws a chunk of ``rows`` rows may label looking for its classes."""
    return max(MIN_DRAW_BUDGET, DRAWS_PER_ROW * int(rows))


def draws_still_needed(missing: int, hits: int, seen: int) -> float:
    """Draws still needed to find ``missing`` more rows of a class seen ``hits`` times in
    ``seen`` draws, at an optimistic (95 % upper) estimate of its rate: (hits + 3) / seen.
    Giving up when even this exceeds the budget drops no chunk that could have finished."""
    if missing <= 0:
        return 0.0
    rate = min(1.0, (hits + 3.0) / max(seen, 1))
    return missing / rate


@dataclass
class ChunkSample:
    """The rows of one dataset chunk.

    Attributes:
        q: (rows, n_active) float32 joint vectors in scene order [rad or m].
        label: (rows,) int8 labels, +1 free / −1 collided (labels of ``q`` as stored).
        n_seen: uniform configurations labelled while producing the chunk.
        n_seen_collided: how many of those were collided (base collision rate numerator).
    """

    q: np.ndarray
    label: np.ndarray
    n_seen: int
    n_seen_collided: int


def chunk_rng(seed: int, chunk: int) -> np.random.Generator:
    """The random stream of chunk ``chunk``: child ``chunk`` of ``SeedSequence(seed)``.

    ``SeedSequence(seed, spawn_key=(k,))`` is exactly the k-th child that
    ``SeedSequence(seed).spawn(...)`` returns, so a chunk's content depends only on the seed
    and the chunk index, never on which worker makes it or in which order.
    """
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(chunk),)))


def float32_limits(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The tightest float32 bounds inside ``[scene.lower, scene.upper]`` (as float64)."""
    lo = scene.lower.astype(np.float32)
    hi = scene.upper.astype(np.float32)
    lo = np.where(lo < scene.lower, np.nextafter(lo, np.float32(np.inf)), lo)
    hi = np.where(hi > scene.upper, np.nextafter(hi, np.float32(-np.inf)), hi)
    return lo.astype(float), hi.astype(float)


def round_float32(Q: np.ndarray, limits: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Q rounded to float32 and clipped inside the limits, as float64.

    Datasets store q as float32; labelling the rounded values makes every stored label the
    exact label of the stored configuration.
    """
    return np.clip(Q.astype(np.float32).astype(float), limits[0], limits[1])


def uniform_draw(scene: Scene, rng: np.random.Generator, n: int, limits) -> np.ndarray:
    """n configurations uniform in the joint limits (float32-representable, float64 array)."""
    return round_float32(rng.uniform(scene.lower, scene.upper, size=(n, scene.n_active)), limits)


def draw_both_classes(
    scene: Scene, labeller, rng: np.random.Generator, n_free: int, n_collided: int
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Rejection-sample uniform configurations until ``n_free`` free and ``n_collided``
    collided ones are found (each class is uniform over its region of the joint box).

    Batch sizes adapt to the collision rate seen so far; they depend only on the random
    stream, so the result is reproducible. The draws are bounded by :func:`draw_budget`: as
    soon as the rate seen so far says a class cannot be found within it (no collision at all
    in a scene whose arms cannot touch, nothing free where the bases coincide), the chunk
    stops with a :class:`SamplingError` that says so, after a few seconds at most.

    Returns:
        (free (n_free, n_active), collided (n_collided, n_active), n_seen, n_seen_collided).

    Raises:
        SamplingError: the scene cannot give the rows asked within the budget.
    """
    limits = float32_limits(scene)
    free: list[np.ndarray] = []
    col: list[np.ndarray] = []
    have_f = have_c = 0
    seen = seen_c = 0
    budget = draw_budget(n_free + n_collided)
    while have_f < n_free or have_c < n_collided:
        more = max(
            draws_still_needed(n_collided - have_c, seen_c, seen),
            draws_still_needed(n_free - have_f, seen - seen_c, seen),
        )
        if seen and seen + more > budget:
            raise SamplingError(_budget_message(scene, have_c, have_f, n_collided, n_free, seen))
        rate_c = (seen_c + 1) / (seen + 2)
        need = max((n_collided - have_c) / rate_c, (n_free - have_f) / (1.0 - rate_c))
        batch = int(np.clip(1.1 * need, FIRST_BATCH, min(MAX_BATCH, max(FIRST_BATCH, 4 * seen))))
        Q = uniform_draw(scene, rng, batch, limits)
        hit = labeller.collided(Q, check=False)
        seen += batch
        seen_c += int(hit.sum())
        if have_c < n_collided:
            take = Q[hit][: n_collided - have_c]
            col.append(take)
            have_c += len(take)
        if have_f < n_free:
            take = Q[~hit][: n_free - have_f]
            free.append(take)
            have_f += len(take)
    n = scene.n_active
    return (
        np.concatenate(free) if free else np.empty((0, n)),
        np.concatenate(col) if col else np.empty((0, n)),
        seen,
        seen_c,
    )


def _budget_message(scene: Scene, have_c, have_f, n_collided, n_free, seen) -> str:
    seen_c = f"{have_c} collided" if have_c < n_collided else ""
    seen_f = f"{have_f} free" if have_f < n_free else ""
    if have_c == 0 and n_collided:
        why = "its arms may be unable to touch (bases too far apart?)"
    elif have_f == 0 and n_free:
        why = "its arms may always be in contact (bases too close?)"
    else:
        why = "that class is too rare here"
    return (
        f"scene '{scene.name}': found only {' and '.join(x for x in (seen_c, seen_f) if x)} "
        f"configuration(s) in {seen} uniform draws, and a chunk needs {n_collided} collided and "
        f"{n_free} free: {why}; the sampler would not finish within "
        f"{draw_budget(n_free + n_collided)} draws (--sampler uniform takes the labels as they "
        "come)"
    )


class Sampler(ABC):
    """A way to draw labelled configurations, one dataset chunk at a time.

    Subclasses are dataclasses whose fields are their settings (stored in dataset attributes).
    ``sample_chunk`` must depend only on its arguments, so that chunks can be made in any order,
    on any worker, and remade identically after an interruption.
    """

    name: ClassVar[str]

    def settings(self) -> dict[str, Any]:
        """The settings that define the sampler (JSON-serialisable)."""
        return asdict(self)  # type: ignore[call-overload]

    @abstractmethod
    def sample_chunk(
        self, scene: Scene, labeller, rng: np.random.Generator, rows: int
    ) -> ChunkSample:
        """Draw ``rows`` labelled configurations with ``rng``, labelled by ``labeller``."""
