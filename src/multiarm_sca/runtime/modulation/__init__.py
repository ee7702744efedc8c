"""Obstacle avoidance by modulation of a dynamical system (numpy only).

``ẋ = M(x) (f(x) − ẋ_o) + ẋ_o``, ``M = E D E⁻¹`` (Khansari & Billard 2012; Huber, Billard &
Slotine 2019), for sphere, ellipsoid, smooth cuboid and star-shaped obstacles in any dimension
≥ 2, static, moving or rotating, and boundary obstacles that enclose the robot::

    from multiarm_sca.runtime.modulation import LinearDS, ModulatedDS, Sphere, Cuboid

    ds = ModulatedDS(LinearDS(attractor=[0.5, 0.0, 0.4]), [Sphere([0.5, 0.2, 0.4], 0.1)])
    V = ds.evaluate(X)          # (N, 3) -> (N, 3)
    v = ds.velocity(x)          # (3,) -> (3,)
"""

from __future__ import annotations

from multiarm_sca.runtime.modulation.basis import (
    apply_modulation,
    build_basis,
    build_modulation_matrix,
    tangent_basis,
)
from multiarm_sca.runtime.modulation.directional import directional_weighted_sum
from multiarm_sca.runtime.modulation.errors import (
    DimensionError,
    ModulationError,
    ObstacleSpecError,
)
from multiarm_sca.runtime.modulation.integrate import integrate
from multiarm_sca.runtime.modulation.modulated import ModulatedDS
from multiarm_sca.runtime.modulation.motion import ConstantTwist, ObstacleState
from multiarm_sca.runtime.modulation.nominal import LimitCycleDS, LinearDS
from multiarm_sca.runtime.modulation.obstacle import Obstacle
from multiarm_sca.runtime.modulation.spec import build_obstacle
from multiarm_sca.runtime.modulation.star import StarShaped
from multiarm_sca.runtime.modulation.superellipsoid import (
    Cuboid,
    Ellipsoid,
    Sphere,
    SuperEllipsoid,
)
from multiarm_sca.runtime.modulation.weights import inverse_distance_weights, product_weights

__all__ = [
    "ConstantTwist",
    "Cuboid",
    "DimensionError",
    "Ellipsoid",
    "LimitCycleDS",
    "LinearDS",
    "ModulatedDS",
    "ModulationError",
    "Obstacle",
    "ObstacleSpecError",
    "ObstacleState",
    "Sphere",
    "StarShaped",
    "SuperEllipsoid",
    "apply_modulation",
    "build_basis",
    "build_modulation_matrix",
    "build_obstacle",
    "directional_weighted_sum",
    "integrate",
    "inverse_distance_weights",
    "product_weights",
    "tangent_basis",
]
