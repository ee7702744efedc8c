"""Checks of the values given to a scene's fixed (inactive) joints.

A fixed value outside the joint's position limits used to be clipped silently, so the scene
that was labelled was not the scene that was written. The limits are known only once the
URDF is built, which is why this check runs where the scene is built, not in the spec.
"""

from __future__ import annotations

import math

import pinocchio as pin

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.urdf import SEP


def check_fixed_value(model: pin.Model, joint: str, value: float, where: str) -> None:
    """Raise :class:`SceneError` unless ``value`` [rad or m] is a finite position of the 1-DoF
    joint ``joint`` of ``model`` inside its URDF limits.

    Args:
        model: the full (unreduced) Pinocchio model.
        joint: the prefixed joint name (it exists in ``model``).
        value: the fixed value from the scene file.
        where: context for the message (scene and robot).
    """
    name = joint.split(SEP, 1)[-1]
    if not math.isfinite(value):
        raise SceneError(f"{where}: fixed value of joint '{name}' is {value}, not a finite number")
    jm = model.joints[model.getJointId(joint)]
    if jm.nq != 1:
        raise SceneError(
            f"{where}: joint '{name}' has nq={jm.nq}; a fixed value needs a 1-DoF joint"
        )
    lo = float(model.lowerPositionLimit[jm.idx_q])
    hi = float(model.upperPositionLimit[jm.idx_q])
    if lo <= hi and not lo <= value <= hi:
        raise SceneError(
            f"{where}: fixed value {value:g} of joint '{name}' is outside its limits "
            f"[{lo:g}, {hi:g}]"
        )
