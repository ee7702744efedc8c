"""The boundary function Γ of one arm pair and its exact joint-space gradient.

For a model covering arms (a, b) of a scene, with ``φ(q)`` the scene's key-point features and
ψ the model's input map (the pair's key points, then the distances of its ``distance_pairs``,
see :mod:`multiarm_sca.scene.distances`; the key points alone if there are none)::

    φ_c   = φ(q)[cols],   x(q) = (ψ(φ_c) − μ) / s                          (n_feat,)
    h(x)  = Σᵢ cᵢ exp(−γ ‖x − xᵢ‖²) + bias
    Γ(q)  = 1 + h(x(q)) − offset                (Γ < 1 collided, Γ = 1 boundary, Γ > 1 free)
    ∇Γ(q) = (∂φ_c/∂q)ᵀ (∂ψ/∂φ_c)ᵀ ((∂h/∂x) / s),   ∂h/∂x = −2γ Σᵢ cᵢ kᵢ (x − xᵢ)

Evaluation uses ``‖x − xᵢ‖² = ‖x‖² − 2 xᵢ·x + ‖xᵢ‖²`` with the constants folded in at
construction: with ``A = 2γ X / s`` (rows scaled, columns divided by s), ``aᵢ = log|cᵢ| −
γ‖xᵢ‖²`` and the centred input ``d = ψ − μ``, the weighted kernel values are
``wᵢ = |cᵢ| kᵢ = exp(A d + a − γ‖x‖²)``; then ``h = σ·w + bias`` (σ = sign c) and
``∂h/∂ψ = Aᵀ(σ·w) − 2γ (σ·w) d / s²``. Both products read the one ``(n_feat + 1) × n_sv``
block ``[A | a]ᵀ``: one mat-vec for the exponents, one for the gradient, no Python loop over
support vectors; buffers are preallocated. (The factor ``exp(−γ‖x‖²)`` is applied to scalars.)

Precision. Single evaluations take a ``precision``: ``"float64"`` (the model's default: Γ equal
to the estimator's decision function to rounding, the exact gradient of it) or ``"float32"``
(the controller's default, for the control loop), which evaluates one configuration with that
block in float32: every term of the exponents is of order one (the
input is centred), the block is half the bytes of float64 and stays in the core's cache
between control steps, and the exponential runs in float32; the sum of the kernel terms is
accumulated in float64. ``benchmarks/precision.py`` compares the two precisions on model files
(results in ``docs/results.md``); the tests bound the difference. Batches
(:meth:`GammaModel.gamma_batch`) are always float64.
Where float32 could overflow or lose the gradient to cancellation (γ‖x‖² of the query above
``_f32_gx2_max``, or a support vector with γ‖xᵢ‖² above ``F32_GX2_MAX``: far outside
standardised data) the float64 path is used for that call.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.file_checks import check_scene_identity
from multiarm_sca.runtime.model_file import ModelFile, read_any_model_file, to_arrays
from multiarm_sca.runtime.model_names import resolve_model_path
from multiarm_sca.runtime.native import native_gamma
from multiarm_sca.runtime.native_step import Unsupported, checked_kinematics
from multiarm_sca.scene import Scene
from multiarm_sca.scene.inputs import ModelInput

#: rows of the batch evaluated at once in :meth:`GammaModel.gamma_batch`
BATCH_CHUNK = 2048
#: above this value of γ‖x‖² the factor exp(−γ‖x‖²) is applied before the exponential
_SHIFT_MAX = 300.0
#: the float32 path is used while γ‖x‖² of the query and of every support vector stay below
#: this (standardised data: γ‖x‖² ≈ γ·n_feat ≈ 2); beyond it float64 avoids the cancellation
#: of the two ~γ‖x‖-sized terms of ∂h/∂x
F32_GX2_MAX = 100.0
#: largest float32 exponent allowed (exp overflows float32 above 88.7)
_F32_EXP_MAX = 80.0
#: the precisions of single-configuration evaluations
PRECISIONS = ("float64", "float32")


def check_precision(precision: str) -> str:
    """``precision`` if it is one of :data:`PRECISIONS`, else ``ValueError`` naming them."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    return precision


class GammaModel:
    """Γ of one arm pair, evaluated on full scene joint vectors.

    Build it with :func:`load_model` (from a file) or :meth:`from_model_file` (from arrays).
    Not thread-safe (owns buffers and a kinematics evaluator): use one :meth:`copy` per thread
    (each controller makes its own). The controller shares one forward-kinematics pass between
    models through :meth:`gamma_and_grad_from_features`.

    Attributes:
        scene: the scene the model belongs to.
        model_file: the model content.
        arms: names of the two arms; ``pair``: their indices (a < b).
        columns: feature columns of ``scene.features()`` the model reads.
        distance_pairs: (k, 2) point pairs of those columns whose distances ψ appends.
        joint_index: scene joint indices of the two arms (∇Γ is zero elsewhere).
        n_support, n_features: sizes.
        path: the file it was loaded from (``None`` for arrays).
        precision: default precision of single-configuration evaluations, ``"float64"`` or
            ``"float32"`` (each call may choose; see the module docstring; batches are
            float64).
        native: evaluate single configurations with the compiled evaluator (``None``: when
            it is built and not switched off with ``MULTIARM_SCA_NATIVE=0``; ``True``
            requires it; see :mod:`multiarm_sca.runtime.native`).
    """

    kind = "gamma"

    def __init__(
        self,
        scene: Scene,
        model_file: ModelFile,
        path: str | Path | None = None,
        precision: str = "float64",
        native: bool | None = None,
    ):
        self.precision = check_precision(precision)
        mf = model_file
        self.scene = scene
        self.model_file = mf
        self.path = None if path is None else Path(path)
        self.arms = (str(mf.arms[0]), str(mf.arms[1]))
        _check_scene(scene, mf, self.path, require_spec=path is not None)
        self.pair = scene.arm_pair(self.arms)
        self.input = ModelInput(
            mf.feature_columns, mf.distance_pairs, scene.n_features, mf.proximity_length
        )
        self.columns = self.input.columns
        self.distance_pairs = self.input.distance_pairs
        self.joint_index = np.concatenate(
            [np.arange(scene.n_active)[scene.arms[a].index] for a in self.pair]
        )
        coef = np.asarray(mf.coef, dtype=float)
        keep = coef != 0.0
        X = np.asarray(mf.support_vectors, dtype=float)[keep]
        coef = coef[keep]
        gamma = float(mf.rbf_gamma)
        s = np.asarray(mf.feature_scale, dtype=float)
        mu = np.asarray(mf.feature_mean, dtype=float)
        self.n_support = int(X.shape[0])
        self.n_features = len(s)
        self._rbf_gamma = gamma
        self._inv_scale = 1.0 / s
        self._inv_scale2 = self._inv_scale**2
        self._mean = mu
        self._sign = np.sign(coef)
        A = (2.0 * gamma) * X * self._inv_scale  # (n_sv, n_feat)
        sv_gx2 = gamma * np.einsum("ij,ij->i", X, X)  # γ‖xᵢ‖²
        log_c = np.log(np.abs(coef))
        # [A | a]ᵀ acting on [ψ − μ; 1] from the left: the exponent offsets come with the
        # mat-vec; every term is of order one (centred inputs), so float32 keeps ~1e-7 of each
        self._T64 = np.ascontiguousarray(np.vstack([A.T, (log_c - sv_gx2)[None, :]]))
        self._AT = self._T64[:-1]  # Aᵀ (n_feat, n_sv): ∂h/∂ψ = f·(Aᵀ(σ·w) − 2γ S (ψ − μ)/s²)
        self._T32 = self._T64.astype(np.float32)  # C-contiguous like its source
        # e_i ≤ log|cᵢ| + γ‖x‖² (2xᵢ·x ≤ ‖xᵢ‖² + ‖x‖²): float32 exp cannot overflow below this
        log_c_max = float(log_c.max()) if len(log_c) else 0.0
        self._f32_gx2_max = min(F32_GX2_MAX, _F32_EXP_MAX - log_c_max)
        # float32 is possible for this model (each call also checks its query)
        self._f32_ok = bool(len(sv_gx2) == 0 or sv_gx2.max() <= F32_GX2_MAX)
        self._sign32 = self._sign.astype(np.float32)
        self._const = 1.0 + float(mf.bias) - float(mf.offset)
        self._check_q = scene.limits.check
        # the compiled evaluator for single configurations (None: numpy; see runtime.native)
        self._native = native_gamma(mf, native)
        self._make_buffers()

    def _make_buffers(self) -> None:
        """The evaluation buffers (and the kinematics evaluator) this object writes into."""
        scene = self.scene
        self._d1 = np.ones(self.n_features + 1)  # [ψ − μ; 1]
        self._x1 = np.ones(self.n_features + 1, dtype=np.float32)  # the same in float32
        self._w = np.empty(self.n_support)
        self._w32 = np.empty(self.n_support, dtype=np.float32)
        self._g32 = np.empty(self.n_features + 1, dtype=np.float32)
        self._d = self._d1[:-1]  # ψ − μ
        self._v = np.empty(self.n_features)
        self._gphi = self.input.grad  # ∂h/∂ψ
        self._grad = np.zeros(scene.n_active)
        self._kin = scene.kinematics()
        # Γ(q) in one compiled call (kinematics too) when the scene's joints are supported
        self._nkin = None
        if self._native is not None:
            try:
                self._nkin = checked_kinematics(scene)
            except (Unsupported, ImportError):  # not built with the kinematics, or the joints
                pass

    def copy(self) -> GammaModel:
        """A model that shares this one's read-only arrays (support vectors, coefficients,
        scaling) but owns its buffers, its ψ map, its kinematics and its compiled evaluator:
        the two can be evaluated at the same time in two threads. Cheap (buffers of the
        model's size)."""
        new = copy.copy(self)
        new.input = ModelInput(
            self.columns, self.distance_pairs, self.scene.n_features, self.input.proximity_length
        )
        new._make_buffers()
        if self._native is not None:
            new._native = native_gamma(self.model_file, True)
        return new

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_model_file(
        cls, scene: Scene, model_file: ModelFile, precision: str = "float64"
    ) -> GammaModel:
        """Build from a :class:`ModelFile` in memory (validated like a file, then checked
        against the scene)."""
        to_arrays(model_file)  # validates every field (the checksum it adds is its own)
        return cls(scene, model_file, precision=precision)

    @classmethod
    def from_arrays(
        cls,
        scene: Scene,
        support_vectors: np.ndarray,
        coef: np.ndarray,
        rbf_gamma: float,
        bias: float = 0.0,
        offset: float = 0.0,
        feature_mean: np.ndarray | None = None,
        feature_scale: np.ndarray | None = None,
        arms: tuple[str, str] | None = None,
        distances: bool = False,
        precision: str = "float64",
        proximity_length: float = 0.0,
    ) -> GammaModel:
        """Build from plain arrays: ``arms`` defaults to the first two arms of the scene, the
        feature columns to ``scene.feature_columns(arms)``, mean to 0 and scale to 1; with
        ``distances`` ψ appends the inter-arm key-point distances (``scene.distance_pairs``);
        with ``proximity_length`` λ > 0 [m] ψ is their proximities ``exp(−d/λ)`` alone."""
        arms = arms or (scene.arms[0].name, scene.arms[1].name)
        psi = ModelInput.for_arms(scene, arms, distances, proximity_length)
        n = psi.n_features
        mf = ModelFile(
            support_vectors=np.asarray(support_vectors, dtype=float),
            coef=np.asarray(coef, dtype=float),
            rbf_gamma=float(rbf_gamma),
            bias=float(bias),
            offset=float(offset),
            feature_mean=np.zeros(n) if feature_mean is None else feature_mean,
            feature_scale=np.ones(n) if feature_scale is None else feature_scale,
            feature_columns=psi.columns,
            distance_pairs=psi.distance_pairs,
            proximity_length=psi.proximity_length,
            arms=(str(arms[0]), str(arms[1])),
            scene_fingerprint=scene.fingerprint,
            metadata={"scene": scene.name, "feature_spec": scene.feature_spec()},
        )
        return cls.from_model_file(scene, mf, precision=precision)

    # ------------------------------------------------------------------ evaluation
    def _centre(self, psi: np.ndarray) -> float:
        """Fill ``_d`` with ``ψ − μ`` (the head of ``_d1``) and ``_v`` with ``(ψ − μ)/s²``;
        returns γ‖x‖²."""
        d, v = self._d, self._v
        np.subtract(psi, self._mean, out=d)
        np.multiply(d, self._inv_scale2, out=v)
        return self._rbf_gamma * float(d @ v)

    def _weights(self, gx2: float) -> tuple[float, float]:
        """float64, after :meth:`_centre`: fill ``_w`` with ``exp(A (ψ − μ) + a)``.

        Returns ``(f, S)`` with ``f = exp(−γ‖x‖²)`` and ``S = σ·w``, so that
        ``h − bias = f·S`` (the factor f is applied to scalars only, not to the n_sv vector).
        """
        w = self._w
        np.dot(self._d1, self._T64, out=w)
        if gx2 < _SHIFT_MAX:
            f = math.exp(-gx2)
        else:  # far from the data: apply the factor before exp to avoid overflow
            w -= gx2
            f = 1.0
        np.exp(w, out=w)
        return f, float(self._sign @ w)

    def _weights32(self, gx2: float) -> tuple[float, float]:
        """float32, after :meth:`_centre` (γ‖x‖² within ``_f32_gx2_max``): fill ``_w32`` with
        ``σ·exp(A (ψ − μ) + a)``; returns ``(f, S)`` as :meth:`_weights` (S summed in
        float64)."""
        d1 = self._x1
        d1[:-1] = self._d
        w = self._w32
        np.dot(d1, self._T32, out=w)
        np.exp(w, out=w)
        w64 = self._w
        w64[...] = w  # S = σ·w summed in float64
        S = float(np.dot(self._sign, w64))
        w *= self._sign32
        return math.exp(-gx2), S

    def _kernel(self, psi: np.ndarray, precision: str | None) -> tuple[float, float, bool]:
        """``(f, S, float32 used)`` at ψ: float32 where asked for and safe, else float64."""
        gx2 = self._centre(psi)
        if self._use_f32(precision) and gx2 <= self._f32_gx2_max:  # (NaN: float64)
            return *self._weights32(gx2), True
        return *self._weights(gx2), False

    def _use_f32(self, precision: str | None) -> bool:
        p = self.precision if precision is None else precision
        if p == "float32":
            return self._f32_ok
        if p != "float64":
            check_precision(p)
        return False

    def gamma_from_features(self, phi: np.ndarray, precision: str | None = None) -> float:
        """Γ from the full scene feature vector φ (n_features of the scene,), in ``precision``
        (default: the model's)."""
        if self._native is not None:
            return self._native.gamma(phi, self._use_f32(precision))
        f, S, _ = self._kernel(self.input.value(phi), precision)
        return self._const + f * S

    def gamma_and_grad_from_features(
        self,
        phi: np.ndarray,
        jac: np.ndarray,
        out: np.ndarray | None = None,
        precision: str | None = None,
    ) -> tuple[float, np.ndarray]:
        """Γ and ∇Γ from the scene's φ (n_features,) and ∂φ/∂q (n_features, n_active), as
        after ``scene.kinematics().update(q, jacobians=True)``.

        Args:
            phi, jac: features and feature Jacobian of the whole scene at q.
            out: (n_active,) array to write ∇Γ into (default: an internal buffer that the
                next call overwrites).
            precision: ``"float64"`` or ``"float32"`` (default: the model's).

        Returns:
            (Γ, ∇Γ) with ∇Γ = ∂Γ/∂q in scene order [1/rad or 1/m], zero on the joints of arms
            the model does not cover.
        """
        if self._native is not None:
            grad = self._grad if out is None else out
            return self._native.gamma_and_grad(phi, jac, grad, self._use_f32(precision)), grad
        f, S, f32 = self._kernel(self.input.value(phi), precision)
        g = self._gphi
        # ∂h/∂ψ = f·(Aᵀ(σ·w) − 2γ S v), v = (ψ − μ)/s²; f is applied to ∇Γ at the end
        if f32:
            g32 = self._g32
            np.dot(self._T32, self._w32, out=g32)  # (its last entry, a·(σ·w), is not used)
            np.multiply(self._v, -2.0 * self._rbf_gamma * S, out=g)
            g += g32[:-1]
        else:
            w = self._w
            w *= self._sign
            np.dot(self._AT, w, out=g)
            g -= (2.0 * self._rbf_gamma * S) * self._v
        g = self.input.pullback()  # chain rule through the distances: ∂h/∂φ_c
        grad = self._grad if out is None else out
        np.dot(g, self.input.restrict(jac), out=grad)
        grad *= f
        return self._const + f * S, grad

    def gamma(self, q: np.ndarray, precision: str | None = None) -> float:
        """Γ(q) for a full scene joint vector q (n_active,) [rad or m] (checked), in
        ``precision`` (default: the model's)."""
        nat = self._native
        if self._nkin is not None and nat is not None:
            f32 = self._use_f32(precision)
            try:  # the common case: q checked against the limits in the same call
                return nat.gamma_q(self._nkin, q, f32)
            except (TypeError, ValueError):  # another array type, or a bad q: checked here
                return nat.gamma_q(self._nkin, np.ascontiguousarray(self._check_q(q)), f32)
        kin = self._kin
        kin.update(self._check_q(q))
        return self.gamma_from_features(kin.features(), precision)

    def gamma_and_grad(
        self, q: np.ndarray, precision: str | None = None
    ) -> tuple[float, np.ndarray]:
        """(Γ(q), ∇Γ(q)): the exact joint-space gradient (n_active,), not normalised (a copy),
        in ``precision`` (default: the model's)."""
        nat = self._native
        if self._nkin is not None and nat is not None:
            grad = np.empty(self.scene.n_active)
            f32 = self._use_f32(precision)
            try:
                return nat.gamma_and_grad_q(self._nkin, q, grad, f32), grad
            except (TypeError, ValueError):
                q = np.ascontiguousarray(self._check_q(q))
                return nat.gamma_and_grad_q(self._nkin, q, grad, f32), grad
        kin = self._kin
        kin.update(self._check_q(q), jacobians=True)
        value, grad = self.gamma_and_grad_from_features(
            kin.features(), kin.feature_jacobian(), precision=precision
        )
        return value, grad.copy()

    def gamma_batch(self, Q: np.ndarray) -> np.ndarray:
        """Γ of a batch (N, n_active) -> (N,) (checked)."""
        Q = self.scene.check_batch(Q)
        F = self.scene.features(Q, check=False)
        return self.gamma_batch_from_features(F)

    def gamma_batch_from_features(self, F: np.ndarray) -> np.ndarray:
        """Γ from a batch of scene features (N, scene n_features) -> (N,)."""
        F = np.asarray(F, dtype=float)
        out = np.empty(F.shape[0])
        for start in range(0, F.shape[0], BATCH_CHUNK):
            Fc = self.input.batch(F[start : start + BATCH_CHUNK])
            D = Fc - self._mean
            E = D @ self._AT
            E += self._T64[-1]
            E -= (self._rbf_gamma * np.einsum("ij,ij,j->i", D, D, self._inv_scale2))[:, None]
            np.exp(E, out=E)
            out[start : start + len(Fc)] = E @ self._sign
        out += self._const
        return out

    def __repr__(self) -> str:
        return (
            f"GammaModel(arms={self.arms}, n_support={self.n_support}, "
            f"n_features={self.n_features}, scene={self.scene.name!r})"
        )


def _check_scene(scene: Scene, mf: ModelFile, path: Path | None, require_spec: bool) -> None:
    def fail(problem: str) -> None:
        raise ModelFormatError(path, problem)

    check_scene_identity(scene, mf.scene_fingerprint, mf.arms, path)
    expected = scene.feature_columns(list(mf.arms))
    cols = np.asarray(mf.feature_columns)
    if cols.shape != expected.shape or not np.array_equal(cols, expected):
        fail(
            f"feature columns do not match scene '{scene.name}' for arms "
            f"{mf.arms[0]}-{mf.arms[1]} (expected {len(expected)} columns "
            f"{expected[:3].tolist()}…, got {len(cols)})"
        )
    spec = mf.metadata.get("feature_spec") if isinstance(mf.metadata, dict) else None
    if spec is None and require_spec:
        fail("metadata has no 'feature_spec' (scene.feature_spec() at training time)")
    if spec is not None:
        frames = scene.feature_spec()["frames"]
        if not isinstance(spec, dict) or spec.get("frames") != frames:
            fail(f"feature_spec frames in the metadata differ from scene '{scene.name}'")


def load_model(path: str | Path, scene: Scene, precision: str = "float64") -> GammaModel:
    """Read a model file and check it against ``scene``: format (version, keys, dtypes,
    shapes, finiteness, checksum), scene fingerprint, arm names, feature columns and the
    feature-spec frames recorded in the metadata. ``precision`` is the default of
    single-configuration evaluations (``"float64"``, exact; the controller asks for
    ``"float32"``; see the module).

    ``path`` may also be the name of a shipped model (``"panda-pair"``, ``"baxter"``,
    ``"panda-trio-a-b"``; see :mod:`multiarm_sca.runtime.shipped`) when no file of that name
    exists (:func:`~multiarm_sca.runtime.model_names.resolve_model_path`).

    A file of kind ``"clearance"`` is returned as a
    :class:`~multiarm_sca.runtime.clearance.ClearanceModel` (same checks; ``precision`` does
    not apply): test ``model.kind`` (``"gamma"`` or ``"clearance"``). The annotation stays
    :class:`GammaModel` for the Γ callers; :func:`load_clearance_model` is the typed way to
    the clearance kind.

    Raises:
        ModelFormatError: naming the file and the problem.
    """
    path = resolve_model_path(path)
    mf = read_any_model_file(path)
    if isinstance(mf, ModelFile):
        return GammaModel(scene, mf, path, precision=precision)
    from multiarm_sca.runtime.clearance import ClearanceModel

    return ClearanceModel(scene, mf, path)  # type: ignore[return-value]
