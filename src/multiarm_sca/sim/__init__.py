"""Closed-loop simulation: nominal DS → self-collision controller → integration, with exact
mesh ground truth at every step, adversarial scenarios and their metrics.

May import every layer (it needs ground truth and the controller); only the CLI and the
benchmarks import it.
"""

from __future__ import annotations

from multiarm_sca.sim.episode import EpisodeRecord, run_episode
from multiarm_sca.sim.errors import ScenarioError, SimulationError
from multiarm_sca.sim.ground_truth import GroundTruth
from multiarm_sca.sim.scenarios import ADVERSARIAL, SCENARIOS, Episode, ScenarioBuilder

__all__ = [
    "ADVERSARIAL",
    "SCENARIOS",
    "Episode",
    "EpisodeRecord",
    "GroundTruth",
    "ScenarioBuilder",
    "ScenarioError",
    "SimulationError",
    "run_episode",
]
