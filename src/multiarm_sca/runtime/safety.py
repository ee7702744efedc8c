"""The named safety configurations: which rows keep the arms apart, defined once.

A preset names the collision rows of the controller; everything else (margin, period, limits)
stays a :class:`~multiarm_sca.runtime.settings.ControllerSettings` field. The CLI's
``simulate --safety NAME`` and :func:`safety_controller` build from the same table.

* ``near-field`` (the default): the exact near field alone (convex-hull distances of the pairs
  within its activation distance, kept ≥ the margin). No training; keeps the true clearance at
  the margin and reaches close-work goals (docs/concepts.md).
* ``classifier``: the Γ rows of the scene's models alone (Γ ≥ 2, centimetres from contact):
  the learned boundary of the method, a model per arm pair needed.
* ``mix``: both, the classifier as the far field and the near field close to contact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from multiarm_sca.runtime.controller import SelfCollisionController
from multiarm_sca.runtime.errors import ControllerError
from multiarm_sca.runtime.nearfield import NearField
from multiarm_sca.scene import Scene

#: the names of the presets, in the order of the table (the CLI's help lists them)
SAFETY_NAMES = ("near-field", "classifier", "mix")


@dataclass(frozen=True)
class SafetyPreset:
    """One named configuration of the collision rows.

    Attributes:
        name: the name (``simulate --safety NAME``).
        rows: what keeps the arms apart, in one line.
        gamma: the Γ rows of the models (a model per arm pair is needed).
        near_field: the exact near field's rows.
    """

    name: str
    rows: str
    gamma: bool
    near_field: bool


_TABLE = (
    SafetyPreset("near-field", "exact hull distances near contact, kept ≥ the margin", False, True),
    SafetyPreset("classifier", "the models' Γ rows, Γ ≥ 2", True, False),
    SafetyPreset("mix", "the models' Γ rows and the near field's", True, True),
)
PRESETS: dict[str, SafetyPreset] = {p.name: p for p in _TABLE}
#: the default: exact, needs no model, measured to reach close-work goals with 0 contacts
DEFAULT_SAFETY = "near-field"


def safety_preset(name: str) -> SafetyPreset:
    """The preset called ``name``.

    Raises:
        ControllerError: no such preset (the message lists the known ones).
    """
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ControllerError(
            f"unknown safety preset {name!r} (known: {', '.join(PRESETS)})", name
        ) from None


def safety_controller(
    scene: Scene,
    safety: str = DEFAULT_SAFETY,
    models: Sequence = (),
    near_field_options: dict | None = None,
    **options,
) -> SelfCollisionController:
    """A :class:`SelfCollisionController` of ``scene`` with the rows of preset ``safety``.

    Args:
        scene: the scene.
        safety: a name of ``PRESETS`` (``SAFETY_NAMES``).
        models: the Γ models (presets with ``gamma``; refused by the others).
        near_field_options: arguments of the :class:`NearField` (e.g. ``activation``).
        **options: settings of the controller (``margin=0.01``, ``dt=0.002``, ...).

    Raises:
        ControllerError: an unknown preset, models missing for a preset that needs them or
            given to one that does not use them, or invalid settings.
    """
    preset = safety_preset(safety)
    if preset.gamma and not models:
        raise ControllerError(
            f"safety '{preset.name}' needs the Γ models of the scene (one per arm pair)", models
        )
    if models and not preset.gamma:
        raise ControllerError(
            f"safety '{preset.name}' has no Γ rows: drop the models, or use 'mix' to add them",
            models,
        )
    near = NearField(scene, **(near_field_options or {})) if preset.near_field else None
    return SelfCollisionController(scene, list(models), near_field=near, **options)
