"""Errors of the simulation layer (subclasses of :class:`MultiarmScaError`)."""

from __future__ import annotations

from multiarm_sca.scene.errors import MultiarmScaError


class SimulationError(MultiarmScaError):
    """A closed-loop run cannot be set up or carried out (bad option, missing model, ...)."""


class ScenarioError(SimulationError, ValueError):
    """An unknown scenario, or no valid episode could be drawn for a scenario and seed."""
