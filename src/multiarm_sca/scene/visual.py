"""The visual geometry of a scene (the URDFs' ``<visual>`` meshes), for display only.

Collision checks never use it: the scene's collision geometry and its fingerprint come from the
``<collision>`` elements alone. The visual model is built from the same merged URDF as the
collision one and reduced with the same locked joints and reference values, so its placements
follow ``scene.model`` exactly (same joints, same order).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from multiarm_sca.scene.errors import SceneError
from multiarm_sca.scene.scene import Scene
from multiarm_sca.scene.urdf import merge_urdfs


def visual_geometry_model(scene: Scene) -> pin.GeometryModel:
    """The scene's visual GeometryModel, attached to the joints of ``scene.model``.

    Raises:
        SceneError: Pinocchio cannot load the visual meshes, or the reduced model it gives
            differs from the scene's.
    """
    xml = merge_urdfs(scene.spec).xml
    try:
        full = pin.buildModelFromXML(xml)
        geom = pin.buildGeomFromUrdfString(full, xml, pin.GeometryType.VISUAL)
    except (RuntimeError, ValueError) as exc:
        raise SceneError(f"scene '{scene.name}': cannot load the visual meshes: {exc}") from None
    active = set(scene.model.names[1:])
    lock = [jid for jid in range(1, full.njoints) if full.names[jid] not in active]
    q_ref = pin.neutral(full)
    for name, value in scene.fixed_values.items():
        q_ref[full.joints[full.getJointId(name)].idx_q] = value
    reduced, geoms = pin.buildReducedModel(full, [geom], lock, q_ref)
    if list(reduced.names) != list(scene.model.names) or not np.array_equal(
        reduced.lowerPositionLimit, scene.model.lowerPositionLimit
    ):
        raise SceneError(f"scene '{scene.name}': the visual model's joints differ")
    return geoms[0]
