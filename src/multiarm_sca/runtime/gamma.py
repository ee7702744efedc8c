"""The boundary function Γ of one arm pair and its exact joint-space gradient.

For a model covering arms (a, b) of a scene, with ``φ(q)`` the scene's key-point features and
ψ the model's input map (the pair's key points, then the distances of its ``distance_pairs``,
see :mod:`multiarm_sca.scene.distances`; the key points alone if there are none)::

    φ_c   = φ(q)[cols],   x(q) = (ψ(φ_c) − μ) / s                          (n_feat,)
    h(x)  = Σᵢ cᵢ exp(−γ ‖x − xᵢ‖²) + bias
    Γ(q)  = 1 + h(x(q)) − offset                (Γ < 1 collided, Γ = 1 boundary, Γ > 1 free)
    ∇Γ(q) = (∂φ_c/∂q)ᵀ (∂ψ/∂φ_c)ᵀ ((∂h/∂x) / s),   ∂h/∂x = −2γ Σᵢ cᵢ kᵢ (x − xᵢ)

Evaluation uses ``‖x − xᵢ‖² = ‖x‖² − 2 xᵢ·x + ‖xᵢ‖²`` with the constants folded in at
construction: with ``A = 2γ X / s`` (rows scaled, columns divided by s) and
``aᵢ = log|cᵢ| − γ‖xᵢ‖² − (A μ)ᵢ``, the weighted kernel values are
``wᵢ = |cᵢ| kᵢ = exp(A φ_c + a − γ‖x‖²)``; then ``h = σ·w + bias`` (σ = sign c) and
``∂h/∂φ_c = Bᵀw − 2γ (σ·w) x / s`` with ``B = σ ⊙ A``. One mat-vec for the distances, one for
the gradient, no Python loop over support vectors; buffers are preallocated.

Precision. Γ is computed in float64 everywhere (``gamma``, ``gamma_and_grad`` and
``gamma_batch`` agree to rounding). The gradient mat-vec ``Bᵀw`` runs in float32 (B stored
transposed, ``(n_feat, n_sv)``): it shrinks the memory one step streams through the cache by a
third and changes ∇Γ by ~1e-6 of its largest component (tested against finite differences),
far below what the constraint direction needs. Where γ‖x‖² of the query or of a support vector
exceeds ``F32_GX2_MAX`` (far outside standardised data) the gradient is computed in float64.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from multiarm_sca.runtime.checks import JointChecker
from multiarm_sca.runtime.errors import ModelFormatError
from multiarm_sca.runtime.model_file import ModelFile, read_model_file, to_arrays
from multiarm_sca.scene import Scene
from multiarm_sca.scene.distances import DistanceMap, no_pairs, with_distances

#: rows of the batch evaluated at once in :meth:`GammaModel.gamma_batch`
BATCH_CHUNK = 2048
#: above this value of γ‖x‖² the factor exp(−γ‖x‖²) is applied before the exponential
_SHIFT_MAX = 300.0
#: the float32 gradient is used while γ‖x‖² of the query and of every support vector stay below
#: this (standardised data: γ‖x‖² ≈ γ·n_feat ≈ 2); beyond it float64 avoids the cancellation
#: of the two ~γ‖x‖-sized terms of ∂h/∂x
F32_GX2_MAX = 100.0


class GammaModel:
    """Γ of one arm pair, evaluated on full scene joint vectors.

    Build it with :func:`load_model` (from a file) or :meth:`from_model_file` (from arrays).
    Not thread-safe (owns buffers and a kinematics evaluator); the controller shares one
    forward-kinematics pass between models through :meth:`gamma_and_grad_from_features`.

    Attributes:
        scene: the scene the model belongs to.
        model_file: the model content.
        arms: names of the two arms; ``pair``: their indices (a < b).
        columns: feature columns of ``scene.features()`` the model reads.
        distance_pairs: (k, 2) point pairs of those columns whose distances ψ appends.
        joint_index: scene joint indices of the two arms (∇Γ is zero elsewhere).
        n_support, n_features: sizes.
        path: the file it was loaded from (``None`` for arrays).
    """

    def __init__(self, scene: Scene, model_file: ModelFile, path: str | Path | None = None):
        mf = model_file
        self.scene = scene
        self.model_file = mf
        self.path = None if path is None else Path(path)
        self.arms = (str(mf.arms[0]), str(mf.arms[1]))
        _check_scene(scene, mf, self.path, require_spec=path is not None)
        idx = sorted(scene.arm_index(a) for a in self.arms)
        self.pair = (idx[0], idx[1])
        self.columns = np.asarray(mf.feature_columns, dtype=np.intp)
        self._all_columns = bool(
            len(self.columns) == scene.n_features
            and np.array_equal(self.columns, np.arange(scene.n_features))
        )
        self.distance_pairs = np.asarray(mf.distance_pairs, dtype=np.intp).reshape(-1, 2)
        self._n_in = len(self.columns)
        self._dist = (
            DistanceMap(self.distance_pairs, self._n_in) if len(self.distance_pairs) else None
        )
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
        a = np.log(np.abs(coef)) - sv_gx2 - A @ mu
        # [A | a]ᵀ acting on [φ_c; 1] from the left: the exponent offsets come with the mat-vec
        self._Ta = np.ascontiguousarray(np.vstack([A.T, a[None, :]]))  # (n_feat + 1, n_sv)
        BT = np.ascontiguousarray((self._sign[:, None] * A).T)  # (n_feat, n_sv)
        self._BT = BT
        self._BT32 = BT.astype(np.float32)
        self._f32_ok = bool(len(sv_gx2) == 0 or sv_gx2.max() <= F32_GX2_MAX)
        self._const = 1.0 + float(mf.bias) - float(mf.offset)
        # buffers
        self._phi1 = np.ones(self.n_features + 1)
        self._psi = np.empty(self.n_features)
        self._w = np.empty(self.n_support)
        self._w32 = np.empty(self.n_support, dtype=np.float32)
        self._g32 = np.empty(self.n_features, dtype=np.float32)
        self._d = np.empty(self.n_features)
        self._v = np.empty(self.n_features)
        self._gphi = np.empty(self.n_features)
        self._grad = np.zeros(scene.n_active)
        self._kin = scene.kinematics()
        self._check_q = JointChecker(scene)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_model_file(cls, scene: Scene, model_file: ModelFile) -> GammaModel:
        """Build from a :class:`ModelFile` in memory (validated like a file, then checked
        against the scene)."""
        to_arrays(model_file)  # validates every field (the checksum it adds is its own)
        return cls(scene, model_file)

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
    ) -> GammaModel:
        """Build from plain arrays: ``arms`` defaults to the first two arms of the scene, the
        feature columns to ``scene.feature_columns(arms)``, mean to 0 and scale to 1; with
        ``distances`` ψ appends the inter-arm key-point distances (``scene.distance_pairs``)."""
        arms = arms or (scene.arms[0].name, scene.arms[1].name)
        cols = scene.feature_columns(list(arms))
        pairs = scene.distance_pairs(list(arms)) if distances else no_pairs()
        n = len(cols) + len(pairs)
        mf = ModelFile(
            support_vectors=np.asarray(support_vectors, dtype=float),
            coef=np.asarray(coef, dtype=float),
            rbf_gamma=float(rbf_gamma),
            bias=float(bias),
            offset=float(offset),
            feature_mean=np.zeros(n) if feature_mean is None else feature_mean,
            feature_scale=np.ones(n) if feature_scale is None else feature_scale,
            feature_columns=cols,
            distance_pairs=pairs,
            arms=(str(arms[0]), str(arms[1])),
            scene_fingerprint=scene.fingerprint,
            metadata={"scene": scene.name, "feature_spec": scene.feature_spec()},
        )
        return cls.from_model_file(scene, mf)

    # ------------------------------------------------------------------ evaluation
    def _weights(self, phi_c: np.ndarray) -> tuple[float, float, float]:
        """Fill ``_w`` with ``exp(A φ_c + a)`` and ``_v`` with ``(φ_c − μ)/s²`` (= x/s).

        Returns ``(f, S, γ‖x‖²)`` with ``f = exp(−γ‖x‖²)`` and ``S = σ·w``, so that
        ``h − bias = f·S`` (the factor f is applied to scalars only, not to the n_sv vector).
        """
        d = self._d
        np.subtract(phi_c, self._mean, out=d)
        v = self._v
        np.multiply(d, self._inv_scale2, out=v)
        gx2 = self._rbf_gamma * float(d @ v)
        w = self._w
        self._phi1[:-1] = phi_c
        np.dot(self._phi1, self._Ta, out=w)
        if gx2 < _SHIFT_MAX:
            f = math.exp(-gx2)
        else:  # far from the data: apply the factor before exp to avoid overflow
            w -= gx2
            f = 1.0
        np.exp(w, out=w)
        return f, float(self._sign @ w), gx2

    def _input(self, phi: np.ndarray) -> np.ndarray:
        """ψ(φ_c) (n_feat,) from the scene's φ (a buffer when distances are appended)."""
        phi_c = phi if self._all_columns else phi[self.columns]
        if self._dist is None:
            return phi_c
        psi = self._psi
        psi[: self._n_in] = phi_c
        self._dist.values(phi_c, psi[self._n_in :])
        return psi

    def gamma_from_features(self, phi: np.ndarray) -> float:
        """Γ from the full scene feature vector φ (n_features of the scene,)."""
        f, S, _ = self._weights(self._input(phi))
        return self._const + f * S

    def gamma_and_grad_from_features(
        self, phi: np.ndarray, jac: np.ndarray, out: np.ndarray | None = None
    ) -> tuple[float, np.ndarray]:
        """Γ and ∇Γ from the scene's φ (n_features,) and ∂φ/∂q (n_features, n_active), as
        returned by ``scene.kinematics().features_and_jacobian(q)``.

        Args:
            phi, jac: features and feature Jacobian of the whole scene at q.
            out: (n_active,) array to write ∇Γ into (default: an internal buffer that the
                next call overwrites).

        Returns:
            (Γ, ∇Γ) with ∇Γ = ∂Γ/∂q in scene order [1/rad or 1/m], zero on the joints of arms
            the model does not cover.
        """
        f, S, gx2 = self._weights(self._input(phi))
        g = self._gphi
        if self._f32_ok and gx2 <= F32_GX2_MAX:
            w32 = self._w32
            np.multiply(self._w, f, out=w32, casting="same_kind")  # |cᵢ| kᵢ ≤ |cᵢ|: no overflow
            np.dot(self._BT32, w32, out=self._g32)  # Σ σᵢ |cᵢ| kᵢ Aᵢ
            g[:] = self._g32
        else:
            np.dot(self._BT, self._w, out=g)
            g *= f
        g -= (2.0 * self._rbf_gamma * f * S) * self._v
        if self._dist is not None:  # chain rule through the distances: ∂h/∂φ_c
            g = self._dist.pullback(g[self._n_in :], g[: self._n_in])
        grad = self._grad if out is None else out
        np.dot(g, jac if self._all_columns else jac[self.columns], out=grad)
        return self._const + f * S, grad

    def gamma(self, q: np.ndarray) -> float:
        """Γ(q) for a full scene joint vector q (n_active,) [rad or m] (checked)."""
        q = self._check_q(q)
        return self.gamma_from_features(self._kin.positions(q))

    def gamma_and_grad(self, q: np.ndarray) -> tuple[float, np.ndarray]:
        """(Γ(q), ∇Γ(q)): the exact joint-space gradient (n_active,), not normalised (a copy)."""
        q = self._check_q(q)
        phi, jac = self._kin.features_and_jacobian(q)
        value, grad = self.gamma_and_grad_from_features(phi, jac)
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
            Fc = F[start : start + BATCH_CHUNK]
            Fc = Fc if self._all_columns else Fc[:, self.columns]
            if self._dist is not None:
                Fc = with_distances(Fc, self.distance_pairs)
            D = Fc - self._mean
            E = Fc @ self._Ta[:-1]
            E += self._Ta[-1]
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

    if mf.scene_fingerprint != scene.fingerprint:
        fail(
            f"scene fingerprint {mf.scene_fingerprint[:8]}… does not match scene "
            f"'{scene.name}' ({scene.fingerprint[:8]}…)"
        )
    names = [a.name for a in scene.arms]
    for arm in mf.arms:
        if arm not in names:
            fail(f"arm '{arm}' is not in scene '{scene.name}' (arms: {', '.join(names)})")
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


def load_model(path: str | Path, scene: Scene) -> GammaModel:
    """Read a model file and check it against ``scene``: format (version, keys, dtypes,
    shapes, finiteness, checksum), scene fingerprint, arm names, feature columns and the
    feature-spec frames recorded in the metadata.

    Raises:
        ModelFormatError: naming the file and the problem.
    """
    return GammaModel(scene, read_model_file(path), path)
