"""Fast validation of joint vectors on the control path.

The common case (a finite q of the right shape inside the limits) is decided with three
vectorised comparisons; anything else is handed to ``scene.check_q``, which raises the
:class:`~multiarm_sca.scene.errors.JointVectorError` naming the offending joint.
"""

from __future__ import annotations

import numpy as np

from multiarm_sca.scene import Scene
from multiarm_sca.scene.scene import LIMIT_TOL


class JointChecker:
    """``check(q)``: q as a float array (n_active,), or ``JointVectorError`` (same rule and
    tolerance as ``scene.check_q``: finite and within the limits ± ``LIMIT_TOL``)."""

    def __init__(self, scene: Scene):
        self.scene = scene
        self._shape = (scene.n_active,)
        self._mid = 0.5 * (scene.lower + scene.upper)
        self._half = 0.5 * (scene.upper - scene.lower) + LIMIT_TOL
        self._tmp = np.empty(scene.n_active)

    def __call__(self, q) -> np.ndarray:
        arr = np.asarray(q, dtype=float)
        if arr.shape == self._shape:
            t = self._tmp
            np.subtract(arr, self._mid, out=t)
            np.abs(t, out=t)
            if bool(np.all(t <= self._half)):  # NaN compares False
                return arr
        return self.scene.check_q(arr)
