"""The compiled Γ evaluator (optional): the C++ evaluator of ``cpp/`` through its Python
extension ``multiarm_sca_native``.

:class:`~multiarm_sca.runtime.gamma.GammaModel` evaluates single configurations with it when the
extension imports and it is not switched off, and with numpy otherwise; both give the same
values (float64: to rounding; float32: within the bounds of the float32 path, see
:mod:`multiarm_sca.runtime.gamma`). Switch: the environment variable ``MULTIARM_SCA_NATIVE``
(``0`` turns the compiled path off) or the ``native`` argument of ``GammaModel`` (``True``
requires it, ``False`` refuses it, ``None`` follows the variable). Build it with
``pip install ./cpp`` (``make install`` does). When coal's C++ library is found at build time
the extension also holds the compiled near field (``NearFieldEvaluator``), which
:class:`~multiarm_sca.runtime.nearfield.NearField` uses under the same switch.
"""

from __future__ import annotations

import logging
import os
from types import ModuleType
from typing import Any

import numpy as np

from multiarm_sca.runtime.model_file import ModelFile

#: environment variable switching the compiled path off ("0", "false", "no", "off")
ENV = "MULTIARM_SCA_NATIVE"

_module: ModuleType | None = None
_import_error: str | None = None
try:  # pragma: no branch
    import multiarm_sca_native as _module  # type: ignore[import-not-found,no-redef]
except ImportError as exc:  # not built: the numpy path
    _import_error = str(exc)


_log = logging.getLogger("multiarm_sca.runtime")
_said_numpy = False


def available() -> bool:
    """Whether the extension imports."""
    return _module is not None


def say_if_missing() -> None:
    """Log once per process (warning, logger ``multiarm_sca.runtime``) that the extension is
    not built and the numpy path runs: an install without a compiler works, slower, and says
    so."""
    global _said_numpy
    if _module is None and not _said_numpy:
        _said_numpy = True
        _log.warning(
            "the compiled extension multiarm_sca_native is not available (%s): the numpy path "
            "runs (install a C++17 compiler and reinstall multiarm-sca for the compiled step)",
            _import_error,
        )


def backend() -> str:
    """One line on the compiled code of this process: the Γ kernel's copy and why, or why
    there is none."""
    if _module is None:
        return f"numpy (multiarm_sca_native not available: {_import_error})"
    name, reason = kernel()
    return f"compiled, Γ kernel {name} ({reason})"


def wanted(native: bool | None) -> bool:
    """Whether the compiled path should be used: ``native`` if given, else the variable
    :data:`ENV` (default on). ``native=True`` without the extension raises ``ImportError``."""
    if native is None:
        return os.environ.get(ENV, "1").strip().lower() not in ("0", "false", "no", "off")
    if native and _module is None:
        raise ImportError(
            f"the compiled evaluator multiarm_sca_native is not built: {_import_error}"
        )
    return bool(native)


#: environment variable naming the copy of the compiled Γ kernel (avx512, avx2, baseline);
#: unset, the widest the processor runs
KERNEL_ENV = "MULTIARM_SCA_KERNEL"


def kernel() -> tuple[str, str]:
    """(name, reason) of the compiled Γ kernel's copy in use in this process: ``avx512``,
    ``avx2`` (with FMA), ``baseline`` (SSE2) on x86-64, the build's (``neon``) elsewhere; the
    reason says whether :data:`KERNEL_ENV` chose it. ``ImportError`` if not built."""
    name, reason = module().kernel()
    return str(name), str(reason)


def module() -> ModuleType:
    """The extension module (``ImportError`` if it is not built)."""
    if _module is None:
        raise ImportError(
            f"the compiled evaluator multiarm_sca_native is not built: {_import_error}"
        )
    return _module


class NativeGamma:
    """Γ of one model in C++ (buffers inside; not thread-safe), same inputs and outputs as the
    single-configuration methods of ``GammaModel``."""

    def __init__(self, mf: ModelFile):
        self._ev: Any = module().Evaluator(
            np.ascontiguousarray(mf.support_vectors, dtype=np.float64),
            np.ascontiguousarray(mf.coef, dtype=np.float64),
            float(mf.rbf_gamma),
            float(mf.bias),
            float(mf.offset),
            np.ascontiguousarray(mf.feature_mean, dtype=np.float64),
            np.ascontiguousarray(mf.feature_scale, dtype=np.float64),
            np.ascontiguousarray(mf.feature_columns, dtype=np.int64),
            np.ascontiguousarray(np.asarray(mf.distance_pairs).reshape(-1, 2), dtype=np.int64),
            float(mf.proximity_length),
        )
        self.n_support = int(self._ev.n_support)
        self._module = module()

    @property
    def last_used_float32(self) -> bool:
        """Whether the last evaluation ran in float32 (see ``GammaModel``'s precision rule)."""
        return bool(self._ev.last_used_float32)

    def gamma(self, phi: np.ndarray, float32: bool) -> float:
        """Γ from the scene features φ (n_features of the scene,)."""
        try:
            return float(self._ev.gamma(phi, float32))
        except TypeError:  # not a C-contiguous float64 vector
            return float(self._ev.gamma(np.ascontiguousarray(phi, dtype=np.float64), float32))

    def gamma_and_grad(
        self, phi: np.ndarray, jac: np.ndarray, out: np.ndarray, float32: bool
    ) -> float:
        """Γ from φ and ∂φ/∂q (n_features, n_active); ∇Γ (n_active,) written into ``out``."""
        try:
            return float(self._ev.gamma_and_grad(phi, jac, out, float32))
        except TypeError:  # an array that is not C-contiguous float64: convert, copy back
            buf = np.empty(np.shape(out))
            value = self._ev.gamma_and_grad(
                np.ascontiguousarray(phi, dtype=np.float64),
                np.ascontiguousarray(jac, dtype=np.float64),
                buf,
                float32,
            )
            out[...] = buf
            return float(value)

    def gamma_q(self, kin: Any, q: np.ndarray, float32: bool) -> float:
        """Γ(q): the compiled kinematics ``kin`` (``multiarm_sca_native.Kinematics``) and Γ
        in one call; q (n_active,) scene order. ``ValueError`` for a q outside the limits
        that ``kin`` was given, ``TypeError`` for q that is not a C-contiguous float64
        vector (the caller checks such a q in Python)."""
        return float(self._module.gamma_q(self._ev, kin, q, float32))

    def gamma_and_grad_q(self, kin: Any, q: np.ndarray, out: np.ndarray, float32: bool) -> float:
        """Γ(q), and ∇Γ(q) (n_active,) written into ``out`` (C-contiguous float64): the
        compiled kinematics and Γ in one call (errors as :meth:`gamma_q`)."""
        return float(self._module.gamma_and_grad_q(self._ev, kin, q, out, float32))

    def gamma_psi(self, psi: np.ndarray, float32: bool = False) -> tuple[float, np.ndarray]:
        """Γ and ∂Γ/∂ψ (n_feat,) at the model input ψ."""
        grad = np.empty(len(psi))
        value = self._ev.gamma_psi(np.ascontiguousarray(psi, dtype=np.float64), grad, float32)
        return float(value), grad


def native_gamma(mf: ModelFile, native: bool | None) -> NativeGamma | None:
    """The compiled evaluator of ``mf`` if :func:`wanted` and built, else ``None`` (numpy)."""
    if not wanted(native) or _module is None:
        return None
    return NativeGamma(mf)
