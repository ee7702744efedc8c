"""The exact near field: distances between the arms' convex hulls near contact, with gradients.

Geometry. Every collision geometry of the scene is replaced by the convex hull of its mesh
(coal ``Convex``, built once; the hulls contain the meshes, so hull distances never exceed
mesh distances); by default the geometries attached to one link frame are merged into one
hull (on the Panda: the four finger-pad boxes of each finger), which cuts the pairs from 289
to 121. The distance of two convex bodies is exact (GJK; EPA gives the signed
penetration depth when they overlap) and costs a few microseconds.

Broad phase. Each hull has a bounding sphere (centre ``c`` in its geometry frame, radius
``r``). After one forward-kinematics pass the world centres of all spheres are computed at
once from one strided view of Pinocchio's geometry placements, and every checked pair's lower
bound ``β_ij = ‖c_i − c_j‖ − r_i − r_j ≤ d_ij`` in one numpy expression. Only the pairs with
``β_ij < activation`` are candidates. A cached bound then skips the candidates that cannot
have come within the activation distance since their last exact distance d₀: each hull's
travel τ (summed over evaluations, the largest motion of any of its points) bounds how much
the distance can have shrunk, so ``d₀ − Δτ_A − Δτ_B ≥ activation`` rules a pair out. Only the
rest get an exact distance; when no pair is near the near field costs only the broad phase,
and in close work most near pairs stay ruled out for many steps.

Paths. With the compiled extension (``multiarm_sca_native`` built with coal's C++ library)
the broad phase, the exact distances (the same coal calls on the same hulls, one GJK request
per pair as Pinocchio's) and the gradient rows run in C++, as do the QP rows
(:meth:`NearField.fill_rows`); the numpy/Pinocchio path gives the same rows (tested). With
the compiled control step too, the step evaluates the near field itself from its own forward
kinematics (:meth:`NearField.attach_step`): no Pinocchio pass.

Gradient. For a pair (A, B) with witness points ``p_A``, ``p_B`` (world) and the unit normal
``n`` from A to B (``p_B − p_A = d·n``), the distance is differentiable where the witness
points are unique, with

    ∂d/∂q = nᵀ (J_{p_B} − J_{p_A}),

``J_p = J_v − [p]× J_ω`` the Jacobian of the point p moving with its body (from Pinocchio's
world-frame joint Jacobians, restricted to the joints supporting that body). Row by row this
is ``(nᵀJ_v + (p × n)ᵀ J_ω)`` over the supporting joints: one (6,) wrench times ``data.J``.

A function of q, without steps. Every GJK starts from the same guess and support vertex, so
the rows at a configuration do not depend on the evaluations before it. Rows fade in below the
activation distance (:func:`fade_weight`, :func:`fade_rows`: the bound is relaxed to the
velocity box at the activation distance). Optionally (``witness_smoothing`` δ > 0, off by
default) a free row keeps the soft support gap of its hulls (:func:`soft_gap`): a smooth
lower bound d̃ ≤ d (log-sum-exp supports of the vertices, temperature δ) at its best
direction, whose gradient ``uᵀ(J_{p̃_B} − J_{p̃_A})`` (soft witnesses p̃) has no step where the
closest features switch.

Units: metres and radians; gradients in m/rad, scene joint order.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from multiarm_sca.runtime import native as _native
from multiarm_sca.runtime.barrier import BarrierSettings
from multiarm_sca.runtime.qp import ControlQP, fill_clearance_rows
from multiarm_sca.runtime.settings import check_near_field_options
from multiarm_sca.scene import Scene

#: default activation distance [m]: pairs whose broad-phase bound is below get exact distances.
#: 10 cm leaves the rows room to brake within the joints' acceleration limits: on panda-pair's
#: adversarial scenarios the median episode's peak acceleration is the Panda's 20 rad/s² (with
#: 3 cm: 476–494 rad/s² in cross and moving, where rows appeared too late), for 12 % more step
#: time (docs/design.md, "Invariant")
ACTIVATION = 0.1
#: slack [m] of the cached bound (covers the GJK tolerance of the distance it starts from)
BOUND_SLACK = 1e-5
#: default number of constraint rows the near field may fill per step (the closest pairs)
MAX_ROWS = 8
#: default fade width [m]: a row's bound is relaxed smoothly over the last ``FADE`` below the
#: activation distance (no row at the activation distance, the full row below it − FADE)
FADE = 0.01
#: rows are full (not faded) at least up to this distance above their margin [m]
FULL_ABOVE_MARGIN = 0.005
#: default witness smoothing δ [m]: the temperature of the soft supports (:func:`soft_gap`);
#: off by default: it keeps the exact clearance δ·log(k)-ish above the margin (docs/clearance.md)
WITNESS_SMOOTHING = 0.0
#: GJK's start, the same for every call (no warm start: the result is a function of q alone)
GJK_GUESS = np.array([1.0, 0.0, 0.0])


@dataclass
class NearFieldState:
    """The near field at one configuration (buffers reused by the next evaluation).

    Attributes:
        count: number of rows (rows ``[:count]`` are valid): the exactly computed pairs whose
            distance is below the activation distance.
        overflow: pairs below the activation distance beyond the row capacity (their rows
            were dropped, farthest first; 0 in normal operation).
        distance: (max_rows,) exact signed distances [m] (negative: penetration depth).
        value: (max_rows,) the distance each row keeps [m] (``grad`` is its gradient): with
            witness smoothing, on free rows, the soft support gap d̃ ≤ d of :func:`soft_gap`;
            else the distance.
        grad: (max_rows, n_active) ∂d/∂q [m/rad], scene order.
        pair: (max_rows,) indices into ``hull_pairs`` of the near field.
        arm_pair: (max_rows,) index into ``scene.arm_pairs`` of each row.
    """

    count: int
    overflow: int
    distance: np.ndarray
    value: np.ndarray
    grad: np.ndarray
    pair: np.ndarray
    arm_pair: np.ndarray

    @property
    def min_distance(self) -> float:
        """Smallest exact distance [m] of the computed pairs (inf if none)."""
        return float(self.distance[: self.count].min()) if self.count else math.inf


class NearField:
    """Exact hull distances and their gradients for the geometry pairs of a scene that are
    within ``activation`` by the bounding-sphere bound.

    Args:
        scene: the scene (its geometry is not modified: the hulls live in a copy).
        activation: broad-phase bound [m] under which a pair's exact distance is computed.
        arm_pairs: restrict to these arm pairs (indices into ``scene.arm_pairs`` or
            ``(a, b)`` arm-index tuples); default every arm pair.
        max_rows: most rows returned per evaluation (the closest pairs by exact distance).
        merge_links: one hull per link (the geometries attached to one frame, e.g. the
            Panda's four finger-pad boxes, merged into their common hull: fewer pairs, slightly
            conservative where the union is not convex); False: one hull per scene geometry.
        native: evaluate with the compiled near field of ``multiarm_sca_native`` (broad
            phase, coal distances and gradient rows in C++; same rows as the Python path):
            True requires it, False refuses it, None uses it when built and not switched off
            by ``MULTIARM_SCA_NATIVE=0``.
        fade: width [m] below the activation distance over which a row fades in
            (:func:`fade_weight`, :func:`fade_rows`; at most ``activation − margin − 5 mm``);
            0: rows switch on at the activation distance.
        witness_smoothing: δ [m] of the soft support gap of free rows (:func:`soft_gap`);
            0 (the default): the distance and coal's witness points.

    Not thread-safe (owns Pinocchio data): one per thread.
    """

    def __init__(
        self,
        scene: Scene,
        activation: float = ACTIVATION,
        arm_pairs=None,
        max_rows: int = MAX_ROWS,
        merge_links: bool = True,
        native: bool | None = None,
        fade: float = FADE,
        witness_smoothing: float = WITNESS_SMOOTHING,
    ):
        activation, max_rows = check_near_field_options(
            activation, arm_pairs, max_rows, len(scene.collision_pairs)
        )  # ControllerError (a ValueError) naming the option
        if not (math.isfinite(fade) and fade >= 0):
            raise ValueError(f"fade must be ≥ 0 [m], got {fade}")
        if not (math.isfinite(witness_smoothing) and witness_smoothing >= 0):
            raise ValueError(f"witness_smoothing must be ≥ 0 [m], got {witness_smoothing}")
        #: fade width [m] and witness smoothing δ [m] (see the class docstring)
        self.fade = float(fade)
        self.witness_smoothing = float(witness_smoothing)
        self.scene = scene
        self.activation = activation
        self.max_rows = max_rows
        model = scene.model
        self.model = model
        self.data = model.createData()
        self.merge_links = bool(merge_links)
        # which arm pairs
        all_pairs = list(scene.arm_pairs)
        if arm_pairs is None:
            chosen = list(range(len(all_pairs)))
        else:
            chosen = []
            for p in arm_pairs:
                if isinstance(p, (int, np.integer)):
                    if not 0 <= int(p) < len(all_pairs):
                        raise ValueError(f"arm pair index {p} not in 0..{len(all_pairs) - 1}")
                    chosen.append(int(p))
                else:
                    key = tuple(sorted(int(a) for a in p))
                    if key not in all_pairs:
                        raise ValueError(f"arm pair {p} is not an arm pair of '{scene.name}'")
                    chosen.append(all_pairs.index(key))
        self.arm_pair_indices = tuple(chosen)
        # the hulls: one per scene geometry, or one per link (geometries of one frame merged)
        src = scene.geom_model.geometryObjects
        group_of: dict[int, int] = {}
        groups: list[list[int]] = []
        keys: dict[tuple[int, int], int] = {}
        for k, g in enumerate(src):
            key = (g.parentJoint, g.parentFrame) if merge_links else (k, -1)
            if key not in keys:
                keys[key] = len(groups)
                groups.append([])
            groups[keys[key]].append(k)
            group_of[k] = keys[key]
        self.geom_model = gm = pin.GeometryModel()
        centres, radii = [], []
        hull_points: list[np.ndarray] = []
        for members in groups:
            first = src[members[0]]
            M0 = first.placement
            pts = np.vstack([_local_vertices(src[k], M0.actInv(src[k].placement)) for k in members])
            geo = _hull(pts)  # the same qhull call as the compiled path: the same hull
            hull_points.append(pts)
            name = first.name if len(members) == 1 else first.name.rsplit("_", 1)[0]
            gm.addGeometryObject(
                pin.GeometryObject(name, first.parentJoint, first.parentFrame, M0, geo)
            )
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            centres.append(c)
            radii.append(float(np.linalg.norm(pts - c, axis=1).max()))
        #: for each hull, the scene geometries it covers
        self.hull_members = [tuple(m) for m in groups]
        pair_arm: dict[tuple[int, int], int] = {}
        for ap in chosen:
            for idx in scene.pair_collision_indices[all_pairs[ap]]:
                gi, gj = scene.collision_pairs[int(idx)]
                a, b = sorted((group_of[gi], group_of[gj]))
                pair_arm.setdefault((a, b), ap)
        hull_pairs = sorted(pair_arm)
        for a, b in hull_pairs:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        self.geom_data = gm.createData()
        for req in self.geom_data.distanceRequests:
            req.enable_signed_distance = True
        #: each hull's vertices (k, 3) in its geometry frame [m] (of the hull qhull built)
        self.hull_vertices = [
            np.asarray(g.geometry.points(), dtype=float) for g in gm.geometryObjects
        ]
        self._centres = np.asarray(centres)  # (n_hulls, 3), geometry frames
        self._radii = np.asarray(radii)
        #: the checked hull pairs ``(i, j)`` (indices into ``geom_model``), row ids of the state
        self.hull_pairs = hull_pairs
        self._pairs = np.arange(len(hull_pairs), dtype=np.intp)
        self.pairs = self._pairs
        self._pair_arm = np.asarray([pair_arm[k] for k in hull_pairs], dtype=np.intp)
        hp = np.asarray(hull_pairs, dtype=np.intp).reshape(-1, 2)
        self._gi, self._gj = hp[:, 0], hp[:, 1]
        self._reach = self._radii[self._gi] + self._radii[self._gj] + self.activation
        self._reach2 = self._reach**2
        self._pair_diff = np.zeros((len(hull_pairs), len(groups)))
        self._pair_diff[self._pairs, self._gi] = 1.0
        self._pair_diff[self._pairs, self._gj] = -1.0
        self._pin_pair = self._pairs
        # supporting joints of each geometry's body, pinocchio velocity order
        nv = model.nv
        support = np.zeros((len(gm.geometryObjects), nv))
        for k, g in enumerate(gm.geometryObjects):
            for s in model.supports[g.parentJoint]:
                if s > 0:
                    j = model.joints[s]
                    support[k, j.idx_v : j.idx_v + j.nv] = 1.0
        self._support = support
        self._placements = _placement_view(model, self.data, gm, self.geom_data)
        n = scene.n_active
        self.state = NearFieldState(
            count=0,
            overflow=0,
            distance=np.zeros(self.max_rows),
            value=np.zeros(self.max_rows),
            grad=np.zeros((self.max_rows, n)),
            pair=np.zeros(self.max_rows, dtype=np.intp),
            arm_pair=np.zeros(self.max_rows, dtype=np.intp),
        )
        self._w = np.zeros((2 * self.max_rows, 6))
        self._p2 = np.zeros((2 * self.max_rows, 3))
        self._n2 = np.zeros((2 * self.max_rows, 3))
        # hull indices (A then B) of every pair, for the support masks
        self._sides = np.stack([self._gi, self._gj])  # (2, n_pairs)
        self._exact_calls = 0  # exact pair distances computed by the Python path
        # the cached bound: each pair's last exact distance plus its hulls' travels then
        n_pairs = len(hull_pairs)
        self._ref_ok = np.zeros(n_pairs, dtype=bool)
        self._ref_d = np.zeros(n_pairs)
        self._travel = np.zeros(len(groups))  # [m] per hull, summed over evaluations
        self._seen = False
        self._pose = np.zeros((len(groups), 12))
        self._prev_pose = np.zeros((len(groups), 12))
        # every GJK starts from the same guess and support vertex (Pinocchio's requests would
        # start each pair from its previous result, and coal's solver keeps its last support
        # vertex: witness points and gradients would depend on the evaluations before); the
        # compiled path does the same
        self._requests = list(self.geom_data.distanceRequests)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            for req in self._requests:
                req.enable_cached_gjk_guess = False
                req.gjk_initial_guess = coal.GJKInitialGuess.CachedGuess
        self._no_hint = np.zeros(2, dtype=np.int32)
        #: the vertices (k, 3) each hull is built from, in its geometry frame [m]
        self.hull_points = hull_points
        self._ev = self._compiled(native, hull_points)
        #: whether evaluations run in C++ (``multiarm_sca_native``)
        self.native = self._ev is not None
        # the hull placements a compiled control step writes (attach_step), and whether the
        # last evaluation was that step's (then bounds() reads them, not the Pinocchio data)
        self._step_placements: np.ndarray | None = None
        self._by_step = False

    def _compiled(self, native: bool | None, hull_points: list[np.ndarray]):
        """The C++ evaluator over the same hulls, pairs and buffers, or None (Python path)."""
        if not _native.wanted(native):
            return None
        cls = getattr(_native.module(), "NearFieldEvaluator", None) if _native.available() else None
        if cls is None:
            if native:
                raise ImportError(
                    "multiarm_sca_native was built without the near field (coal's C++ library "
                    "was not found)"
                )
            return None
        ev = cls(**self.evaluator_arrays(hull_points))
        st = self.state
        ev.bind(st.distance, st.grad, st.pair, st.arm_pair, st.value)
        if len(self.hull_pairs):
            req = self.geom_data.distanceRequests[0]
            ev.set_gjk(float(req.gjk_tolerance), int(req.gjk_max_iterations), False)
        ev.set_smoothing(self.fade, self.witness_smoothing)
        return ev

    def evaluator_arrays(self, hull_points: list[np.ndarray] | None = None) -> dict[str, Any]:
        """The keyword arguments of the compiled ``NearFieldEvaluator`` of this near field
        (``cpp/include/multiarm_sca/nearfield.hpp``): the hulls' vertices and bounding spheres
        [m], the checked pairs and their arm pairs, the support masks (n_hulls, nv), the
        scene-order permutation, the activation distance [m] and the row capacity."""
        order = self.scene.order
        perm = np.arange(self.model.nv) if order.identity else np.asarray(order.perm)
        points = self.hull_points if hull_points is None else hull_points
        return {
            "hulls": [np.ascontiguousarray(p, dtype=np.float64) for p in points],
            "centres": np.ascontiguousarray(self._centres, dtype=np.float64),
            "radii": np.ascontiguousarray(self._radii, dtype=np.float64),
            "pairs": np.ascontiguousarray(np.stack([self._gi, self._gj], axis=1), dtype=np.int64),
            "pair_arm": np.ascontiguousarray(self._pair_arm, dtype=np.int64),
            "support": np.ascontiguousarray(self._support, dtype=np.float64),
            "perm": np.ascontiguousarray(perm, dtype=np.int64),
            "activation": self.activation,
            "max_rows": self.max_rows,
        }

    @property
    def step_ready(self) -> bool:
        """Whether a compiled control step can evaluate this near field itself (the compiled
        near field, built together with the compiled step)."""
        return self._ev is not None and hasattr(self._ev, "attach_step")

    def attach_step(self, step, row: int, margins: np.ndarray, barrier: BarrierSettings) -> None:
        """Let the compiled control step ``step`` (``multiarm_sca_native.Step``) evaluate
        this near field in every evaluation from its own forward kinematics (hull placements
        oMi·iMg, world joint Jacobians: no Pinocchio pass) and write its clearance rows into
        its QP from inequality row ``row`` on (``max_rows`` rows; ``margins`` [m] per arm
        pair, ``scene.arm_pairs`` order). The cached bound is shared with :meth:`evaluate`;
        after each step, :meth:`sync_step` brings ``state`` up to date.

        Raises:
            ValueError: the near field is not compiled with the step, or the rows do not fit.
        """
        if not self.step_ready:
            raise ValueError("the near field is not compiled with the control step")
        joints, placement = self.hull_frames()
        buf = np.zeros((len(joints), 12))
        self._ev.attach_step(
            step, joints, np.ascontiguousarray(placement, dtype=np.float64), buf,
            np.ascontiguousarray(margins, dtype=np.float64), float(barrier.k),
            float(barrier.push_fraction), int(row),
        )  # fmt: skip
        self._step_placements = buf

    def hull_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """(n_hulls,) the Pinocchio joint of each hull and (n_hulls, 12) each hull's placement
        in that joint's frame (rotation row-major, then translation [m]): what a compiled step
        needs to place the hulls from its own kinematics."""
        gm = self.geom_model.geometryObjects
        joints = np.array([g.parentJoint for g in gm], dtype=np.int64)
        placement = np.array(
            [np.concatenate([np.asarray(g.placement.rotation).ravel(), g.placement.translation])
             for g in gm]
        ).reshape(len(gm), 12)  # fmt: skip
        return joints, np.ascontiguousarray(placement, dtype=np.float64)

    def sync_step(self) -> NearFieldState:
        """The ``state`` after an evaluation by an attached compiled step (its row counts;
        the rows themselves are written in place). Returns the reused state."""
        st = self.state
        st.count, st.overflow, _ = self._ev.last_counts
        self._by_step = True
        return st

    @property
    def exact_calls(self) -> int:
        """Exact pair distances computed so far (both paths)."""
        return self._exact_calls + (int(self._ev.exact_calls) if self._ev is not None else 0)

    def set_gjk(self, tolerance: float, max_iterations: int) -> None:
        """GJK convergence tolerance and iteration limit of every exact distance (both
        paths; coal's defaults otherwise). A tighter tolerance resolves finite differences."""
        if not (tolerance > 0 and int(max_iterations) > 0):
            raise ValueError(
                f"GJK tolerance and iterations must be > 0, got {tolerance}, {max_iterations}"
            )
        for req in self.geom_data.distanceRequests:
            req.gjk_tolerance = float(tolerance)
            req.gjk_max_iterations = int(max_iterations)
        if self._ev is not None:
            self._ev.set_gjk(float(tolerance), int(max_iterations), False)

    # ------------------------------------------------------------------ evaluation
    def bounds(self) -> np.ndarray:
        """Broad-phase lower bounds β [m] of every checked pair (order of ``pairs``) at the
        configuration of the last evaluation."""
        C = self._world_centres(self._step_placements if self._by_step else None)
        dist = np.linalg.norm(C[self._gi] - C[self._gj], axis=1)
        return dist - (self._reach - self.activation)

    def _not_moved_near(self, active: np.ndarray, P: np.ndarray, C: np.ndarray) -> np.ndarray:
        """The pairs of ``active`` that the cached bound cannot rule out. Every evaluation adds
        to each hull's travel ``τ`` the largest motion of any of its points since the previous
        evaluation, ``‖c − c₋‖ + ‖R − R₋‖_F·r`` (‖R − R₋‖₂ ≤ ‖R − R₋‖_F); a pair whose exact
        distance d₀ was computed when the travels were τ₀ is still farther than the activation
        distance if ``d₀ − (τ_A − τ_A₀) − (τ_B − τ_B₀) ≥ activation`` (+ a 10 µm slack for the
        GJK tolerance): no point has moved farther than its hull's travel."""
        tau = self._travel
        X, prev = self._pose, self._prev_pose  # (n_hulls, 12): centre, rotation
        X[:, :3] = C
        X[:, 3:] = P[:, :9]
        if self._seen:
            d = X - prev
            d *= d
            s = np.sqrt(np.add.reduceat(d, _BLOCKS, axis=1))  # ‖Δc‖, ‖ΔR‖_F
            s[:, 1] *= self._radii
            tau += s.sum(axis=1)
        self._seen = True
        self._pose, self._prev_pose = prev, X
        if not active.size:
            return active
        ok = self._ref_ok[active]
        if not ok.any():
            return active
        bound = self._ref_d[active] - (tau[self._gi[active]] + tau[self._gj[active]])
        far = ok & (bound >= self.activation + BOUND_SLACK)
        return active[~far]

    def _remember(self, active: np.ndarray, dist: list[float]) -> None:
        """The exact distances of ``active`` for the cached bound (d₀ + τ_A₀ + τ_B₀)."""
        self._ref_ok[active] = True
        tau = self._travel
        self._ref_d[active] = np.add(dist, tau[self._gi[active]] + tau[self._gj[active]])

    def _placements_now(self) -> np.ndarray:
        """The hull placements (n_hulls, 12) of the last placement update: the strided view of
        ``oMg``, or a new array where no such view exists."""
        if self._placements is not None:
            return self._placements
        oMg = self.geom_data.oMg
        return np.array(
            [
                np.concatenate([oMg[k].rotation.T.ravel(), oMg[k].translation])
                for k in range(len(oMg))
            ]
        )

    def _world_centres(self, P: np.ndarray | None = None) -> np.ndarray:
        """World positions (n_hulls, 3) of the bounding-sphere centres (one batched product
        with the placements P, (n_hulls, 12), by default the strided view of ``oMg``)."""
        if P is None:
            P = self._placements_now()
        M = P[:, :9].reshape(-1, 3, 3)  # M_k = R_kᵀ (column-major storage)
        return np.matmul(self._centres[:, None], M)[:, 0] + P[:, 9:]

    def evaluate_from_data(self, data) -> NearFieldState:
        """The near field after a ``computeJointJacobians`` pass on ``data`` (a Data of the
        scene's model: the joint placements ``oMi`` and world joint Jacobians ``J`` are read
        from it). Returns the reused :class:`NearFieldState`."""
        pin.updateGeometryPlacements(self.model, data, self.geom_model, self.geom_data)
        self._by_step = False
        st = self.state
        P = self._placements_now()
        if self._ev is not None:
            st.count, st.overflow, _ = self._ev.evaluate(P, data.J)
            return st
        C = self._world_centres(P)
        diff = self._pair_diff @ C  # c_i − c_j of every pair (exact: ±1 and zeros)
        slack = np.einsum("ij,ij->i", diff, diff) - self._reach2  # < 0: sphere bound < act.
        active = np.flatnonzero(slack < 0.0)
        st.overflow = 0
        st.count = 0
        active = self._not_moved_near(active, P, C)  # (every evaluation: the travels)
        if not active.size:
            return st
        gm, gd = self.geom_model, self.geom_data
        compute = pin.computeDistance
        act = self.activation
        pairs = self._pin_pair[active].tolist()
        reqs, hint = self._requests, self._no_hint
        for k in pairs:  # the same start every time: a function of q alone
            reqs[k].cached_gjk_guess = GJK_GUESS
            reqs[k].cached_support_func_guess = hint
        dist = [compute(gm, gd, k).min_distance for k in pairs]
        self._exact_calls += len(pairs)
        self._remember(active, dist)
        # rows only for the pairs whose exact distance is below activation, closest first
        keep = [i for i, x in enumerate(dist) if x < act]
        if len(keep) > self.max_rows:
            st.overflow = len(keep) - self.max_rows
            keep = sorted(sorted(keep, key=dist.__getitem__)[: self.max_rows])
        rows = st.count = len(keep)
        if not rows:
            return st
        results = gd.distanceResults
        pts_a = [results[pairs[i]].getNearestPoint1() for i in keep]
        pts_b = [results[pairs[i]].getNearestPoint2() for i in keep]
        dist = [dist[i] for i in keep]
        active = active[keep]
        D = st.distance
        D[:rows] = dist
        st.pair[:rows] = self._pairs[active]
        st.arm_pair[:rows] = self._pair_arm[active]
        P = self._p2[: 2 * rows]  # witness points of A (rows 0..r−1), then of B
        P[:rows] = pts_a
        P[rows:] = pts_b
        d = D[:rows]
        # unit normal from A to B: p_B − p_A = d·n (both signs); coal's normal where d ≈ 0
        n = self._n2[: 2 * rows]
        if np.all(np.abs(d) > 1e-9):
            np.divide(P[rows:] - P[:rows], d[:, None], out=n[:rows])
        else:
            for r in range(rows):
                if abs(d[r]) > 1e-9:
                    n[r] = (P[rows + r] - P[r]) / d[r]
                else:
                    n[r] = gd.distanceResults[int(self._pin_pair[active[r]])].normal
        n[rows:] = n[:rows]
        st.value[:rows] = d
        if self.witness_smoothing > 0.0:  # free rows: the soft support gap, best direction
            Pl = self._placements_now()
            for r in range(rows):
                if d[r] <= 0.0:
                    continue
                p = int(active[r])
                ha, hb = int(self._gi[p]), int(self._gj[p])
                VA = self.hull_vertices[ha] @ Pl[ha, :9].reshape(3, 3) + Pl[ha, 9:]
                VB = self.hull_vertices[hb] @ Pl[hb, :9].reshape(3, 3) + Pl[hb, 9:]
                u, gap, pa, pb = soft_gap(VA, VB, n[r], self.witness_smoothing)
                st.value[r] = min(gap, float(d[r]))
                n[r] = n[rows + r] = u
                P[r], P[rows + r] = pa, pb
        # ∂d/∂q = nᵀ(J_pB − J_pA), nᵀJ_p = nᵀJ_v + (p × n)ᵀJ_ω on the body's supporting joints
        W = self._w[: 2 * rows]
        W[:, :3] = n
        W[:, 3:] = P[:, _I1] * n[:, _I2] - P[:, _I2] * n[:, _I1]  # p × n
        G = np.matmul(W, data.J) * self._support[self._sides[:, active]].reshape(2 * rows, -1)
        gb = G[rows:] - G[:rows]
        order = self.scene.order
        st.grad[:rows] = gb if order.identity else gb[:, order.perm]
        return st

    def fill_rows(
        self,
        out: ControlQP,
        rows: slice,
        lo: np.ndarray,
        hi: np.ndarray,
        margins: np.ndarray,
        barrier: BarrierSettings,
        accel: np.ndarray | None = None,
        outer: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """The clearance rows of the last evaluation into the rows ``rows`` (``max_rows`` of
        them) of ``out``, as :func:`~multiarm_sca.runtime.qp.fill_clearance_rows` writes them
        (in C++ on the compiled path); ``margins`` [m] per arm pair (``scene.arm_pairs``
        order), ``lo``/``hi`` the velocity box [rad/s], ``accel`` the joint acceleration
        limits [rad/s²] of the braking bound (or None), ``outer`` the velocity box B."""
        st = self.state
        k = st.count
        if self._ev is None:
            m = margins[st.arm_pair[:k]]
            fill_clearance_rows(
                st.value[:k], st.grad[:k], m, lo, hi, barrier, out, rows, accel, outer
            )
            if k and self.fade > 0.0:
                start = rows.start or 0
                w = fade_weight(st.distance[:k], m, self.activation, self.fade)
                fade_rows(out.C[start : start + k, : len(lo)], out.u[start : start + k], w, lo, hi)
            return
        start = rows.start or 0
        stop = start + self.max_rows
        finite = self._ev.fill_rows(
            k, out.C[start:stop, : len(lo)], out.u[start:stop], lo, hi, margins, barrier.k,
            barrier.push_fraction, accel, barrier.brake, *(outer or (None, None)),
        )  # fmt: skip
        out.finite = out.finite and finite

    def evaluate(self, q: np.ndarray) -> NearFieldState:
        """The near field at q (scene order): one FK pass with joint Jacobians on the near
        field's own data, then :meth:`evaluate_from_data`.

        Raises:
            JointVectorError: q has the wrong shape or type, is not finite, or lies outside the
                position limits (``scene.check_q``)."""
        q = self.scene.check_q(q)
        pin.computeJointJacobians(self.model, self.data, self.scene.to_pinocchio(q))
        return self.evaluate_from_data(self.data)

    def clearance_and_grad(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """The smallest row distance [m] over the active pairs (:attr:`NearFieldState.value`:
        the exact hull distance, or its smooth lower bound with witness smoothing) and its
        gradient (scene order, m/rad); ``(inf, zeros)`` when no pair is within the activation
        distance."""
        st = self.evaluate(q)
        if not st.count:
            return math.inf, np.zeros(self.scene.n_active)
        i = int(np.argmin(st.value[: st.count]))
        return float(st.value[i]), st.grad[i].copy()


def fade_weight(
    distance: np.ndarray, margin: np.ndarray, activation: float, fade: float
) -> np.ndarray:
    """The weight w ∈ [0, 1] of each near-field row: 1 up to ``activation − f``, 0 from the
    activation distance on, and between them ``w = s²(3 − 2s)``, ``s = (activation − d)/f``
    (C¹: w and dw/dd are continuous, so a row fades in and out without a step), with the
    width ``f = min(fade, activation − margin − 5 mm)`` (≥ 0): rows are full within
    ``FULL_ABOVE_MARGIN`` of their margin. Distances and margins [m], per row."""
    d = np.asarray(distance, dtype=float)
    f = np.minimum(fade, np.maximum(activation - np.asarray(margin) - FULL_ABOVE_MARGIN, 0.0))
    s = np.where(
        f > 0.0, (activation - d) / np.where(f > 0.0, f, 1.0), np.where(d < activation, 1.0, 0.0)
    )
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def fade_rows(C: np.ndarray, u: np.ndarray, w: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Relax the rows ``C q̇ ≤ u`` (in place) by their weights w: ``u += (1 − w)·max(R − u, 0)``
    with ``R = max_{lo ≤ q̇ ≤ hi} C q̇ = Σⱼ max(Cⱼ hiⱼ, Cⱼ loⱼ)`` the largest value the row
    takes in the velocity box [rad/s]. At w = 1 the row is unchanged, at w = 0 every q̇ of
    the box satisfies it (as if it were absent), and u is continuous in w, C and the bound."""
    R = np.maximum(C * hi, C * lo).sum(axis=1)
    u += (1.0 - w) * np.maximum(R - u, 0.0)


#: Newton steps of the soft support gap's direction (:func:`soft_gap`)
SOFT_GAP_STEPS = 4
#: a step may lower the soft gap by this much [m] (round-off: near convergence both paths
#: then take the same steps)
SOFT_GAP_SLACK = 1e-12


def soft_support(V: np.ndarray, u: np.ndarray, side: int, delta: float):
    """The soft support of the vertices V (k, 3) [m] along the unit u: for ``side`` 0 the soft
    maximum ``S = max V·u + δ·log Σ exp((vᵢ·u − max)/δ)`` (≥ the support), for 1 the soft
    minimum ``S = min V·u − δ·log Σ exp(−(vᵢ·u − min)/δ)``; with the weights' mean point p̃
    (= ∂S/∂u) and covariance Σ (∂²S/∂u² = ±Σ/δ). Returns (S, p̃, Σ)."""
    s = V @ u
    m = s.max() if side == 0 else s.min()
    w = np.exp((s - m) / delta if side == 0 else (m - s) / delta)
    total = float(w.sum())
    p = (w @ V) / total
    X = V - p
    cov = (X * (w / total)[:, None]).T @ X
    S = m + delta * math.log(total) if side == 0 else m - delta * math.log(total)
    return S, p, cov


def soft_gap(VA: np.ndarray, VB: np.ndarray, n: np.ndarray, delta: float):
    """The soft support gap ``F(u) = S_B(u) − S_A(u)`` of hulls A and B (world vertices [m])
    maximised over the unit direction u by ``SOFT_GAP_STEPS`` Newton steps on the sphere from
    the normal n: ``F ≤`` the hard gap along u ``≤ d`` for every u (a separating slab), smooth
    in the placements, and at its best direction (∂F/∂u tangent to the sphere = 0) its
    gradient in q is ``uᵀ(J_{p̃_B} − J_{p̃_A})`` with the soft witnesses p̃ (envelope
    theorem). A step is taken only where the tangent Hessian
    ``Eᵀ(−(Σ_A + Σ_B)/δ)E − (u·∇F)·I`` is negative definite (E: a tangent basis) and kept only
    if it raises F (to ``SOFT_GAP_SLACK``), so F is at least its value at n.
    Returns (u, F(u) [m], p̃_A, p̃_B)."""
    u = np.asarray(n, dtype=float).copy()
    SA, pa, ca = soft_support(VA, u, 0, delta)
    SB, pb, cb = soft_support(VB, u, 1, delta)
    for _ in range(SOFT_GAP_STEPS):
        g = pb - pa
        e1 = np.cross(u, _EX)
        if e1 @ e1 < 0.01:
            e1 = np.cross(u, _EY)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        H = -(ca + cb) / delta
        ug = float(u @ g)
        h11 = e1 @ H @ e1 - ug
        h22 = e2 @ H @ e2 - ug
        h12 = e1 @ H @ e2
        det = h11 * h22 - h12 * h12
        if not (h11 < 0.0 and det > 0.0):
            break
        g1, g2 = float(e1 @ g), float(e2 @ g)
        s1 = -(h22 * g1 - h12 * g2) / det
        s2 = -(h11 * g2 - h12 * g1) / det
        v = u + s1 * e1 + s2 * e2
        v /= np.linalg.norm(v)
        tA, qa, da = soft_support(VA, v, 0, delta)
        tB, qb, db = soft_support(VB, v, 1, delta)
        if not tB - tA > SB - SA - SOFT_GAP_SLACK:  # ascent (to round-off) only
            break
        u, SA, pa, ca, SB, pb, cb = v, tA, qa, da, tB, qb, db
    return u, SB - SA, pa, pb


_EX = np.array([1.0, 0.0, 0.0])
_EY = np.array([0.0, 1.0, 0.0])
_BLOCKS = np.array([0, 3])  # the centre and the rotation columns of a pose row
_I1 = np.array([1, 2, 0])
_I2 = np.array([2, 0, 1])


def _convex(geometry):
    """The convex hull (coal ``Convex``) of a mesh geometry, or the primitive itself."""
    if hasattr(geometry, "buildConvexHull"):
        geo = geometry.clone()
        geo.buildConvexHull(True, "Qt")
        return geo.convex
    return geometry


def _hull(points: np.ndarray):
    """A coal convex hull of ``points`` (k, 3)."""
    v = coal.StdVec_Vec3s()
    for p in points:
        v.append(np.asarray(p, dtype=float))
    return coal.Convex.convexHull(v, False, "Qt")


def _local_vertices(g, M) -> np.ndarray:
    """Vertices (k, 3) of geometry object g's hull (or primitive box corners), expressed by the
    placement M (an SE3 from g's frame to the frame wanted)."""
    geo = _convex(g.geometry)
    pts = _vertices(geo)
    if pts is None:  # a primitive: the corners of its local AABB
        geo.computeLocalAABB()
        lo = np.asarray(geo.aabb_local.min_, dtype=float)
        hi = np.asarray(geo.aabb_local.max_, dtype=float)
        pts = np.array([[(lo, hi)[(k >> i) & 1][i] for i in range(3)] for k in range(8)])
    return pts @ M.rotation.T + M.translation


def _vertices(geometry) -> np.ndarray | None:
    """(k, 3) vertices of a coal Convex (or BVH) geometry, or None for a primitive."""
    pts = getattr(geometry, "points", None)
    if pts is None:
        return None
    pts = pts() if callable(pts) else pts
    arr = np.asarray(pts, dtype=float)
    return arr if arr.ndim == 2 and arr.shape[1] == 3 and len(arr) else None


def _placement_view(model, data, gm, gd) -> np.ndarray | None:
    """A read-only (n_geom, 12) view of the geometry placements ``gd.oMg`` (rotation
    column-major, then translation), or None if Pinocchio does not store them as one evenly
    strided block of 12 doubles (checked here, values included, after one placement pass)."""
    oMg = gd.oMg
    ng = len(gm.geometryObjects)
    if ng == 0:
        return None
    rot = [oMg[k].rotation for k in range(ng)]
    addr = np.array([r.__array_interface__["data"][0] for r in rot], dtype=np.int64)
    first = rot[0]
    if first.strides != (8, 24) or first.dtype != np.float64:
        return None
    t_addr = oMg[0].translation.__array_interface__["data"][0]
    if t_addr != addr[0] + 72:
        return None
    stride = int(addr[1] - addr[0]) if ng > 1 else 96
    if stride < 96 or stride % 8 or np.any(addr != addr[0] + stride * np.arange(ng)):
        return None
    base = np.lib.stride_tricks.as_strided(
        first.T.reshape(-1)[:1], shape=(ng, 12), strides=(stride, 8), writeable=False
    )
    q = 0.5 * (model.lowerPositionLimit + model.upperPositionLimit)
    pin.updateGeometryPlacements(model, data, gm, gd, np.where(np.isfinite(q), q, 0.0))
    ref = np.array(
        [np.concatenate([oMg[k].rotation.T.ravel(), oMg[k].translation]) for k in range(ng)]
    )
    if not np.array_equal(base, ref):
        return None
    return base
