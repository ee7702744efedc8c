"""Closed loop: ground truth, scenarios, episodes with a small model trained here, metrics, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from _sim_helpers import train_small_model
from multiarm_sca.cli import main
from multiarm_sca.runtime import SelfCollisionController, load_model
from multiarm_sca.sampling import CollisionLabeller
from multiarm_sca.sim import ADVERSARIAL, SCENARIOS, GroundTruth, ScenarioBuilder, run_episode
from multiarm_sca.sim.episode import EpisodeRecord, EpisodeSettings, summarize
from multiarm_sca.sim.errors import ScenarioError
from multiarm_sca.sim.ik import solve_ik
from multiarm_sca.sim.metrics import aggregate, format_table, metrics_table
from multiarm_sca.sim.scenarios import START_CLEARANCE

DURATION = 3.0  # [s] short episodes: the unconstrained runs collide within ~1.5 s


@pytest.fixture(scope="module")
def builder(panda_pair):
    return ScenarioBuilder(panda_pair, duration=DURATION)


@pytest.fixture(scope="module")
def small_model(panda_pair, tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "small.npz"
    return train_small_model(panda_pair, path, n=4000, budget=300, seed=0)


def test_clearance_equals_full_distance_computation(panda_pair, builder, rng):
    """The pruned clearance is the exact minimum over all 289 mesh pairs (computeDistances)."""
    gt = GroundTruth(panda_pair)
    lab = CollisionLabeller(panda_pair, n_threads=1)
    Q = [builder.episode("swap", s).q0 for s in range(3)]
    Q += list(rng.uniform(panda_pair.lower, panda_pair.upper, (5, panda_pair.n_active)))
    Q = np.asarray(Q)
    full = lab.distance(Q)
    pruned = np.array([gt.min_clearance(q) for q in Q])
    free = full > 0
    assert free.sum() >= 3
    assert np.allclose(pruned[free], full[free], atol=1e-9)
    assert np.all(pruned[~free] <= 0)
    assert [gt.collided(q) for q in Q] == list(lab.collided(Q))


def test_ik_reaches_a_reachable_point(panda_pair):
    kin = panda_pair.kinematics()
    q_goal = panda_pair.home + 0.3
    kin.update(q_goal)
    X = kin.task_positions()
    res = solve_ik(panda_pair, panda_pair.home, X.copy())
    assert res.converged and res.error.max() < 1e-3
    assert np.all(res.q >= panda_pair.lower) and np.all(res.q <= panda_pair.upper)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_scenarios_are_reproducible_and_start_free(panda_pair, builder, scenario):
    a, b = builder.episode(scenario, 7), builder.episode(scenario, 7)
    c = builder.episode(scenario, 8)
    assert np.array_equal(a.q0, b.q0)
    times = np.linspace(0.0, DURATION, 7)
    pos = lambda ep: np.array([[tr.position(t) for tr in ep.targets] for t in times])  # noqa: E731
    assert np.array_equal(pos(a), pos(b))
    assert not np.allclose(a.q0, c.q0)
    gt = builder.gt
    assert not gt.collided(a.q0)
    assert gt.min_clearance(a.q0) >= START_CLEARANCE
    assert np.all(a.q0 >= panda_pair.lower) and np.all(a.q0 <= panda_pair.upper)
    if scenario == "same-point":
        assert np.allclose(a.targets[0].position(0.0), a.targets[1].position(0.0))
    if scenario == "moving":
        assert a.targets[0].is_moving
        assert not np.allclose(a.targets[0].position(0.0), a.targets[0].position(DURATION))


def test_unknown_scenario_is_an_error(builder):
    with pytest.raises(ScenarioError):
        builder.episode("dance", 0)


def _record(final_gap: float, speed: float, dt: float = 0.002, k: int = 500) -> EpisodeRecord:
    hands = np.zeros((k + 1, 2, 3))
    targets = np.zeros((k + 1, 2, 3))
    targets[:, 1, 0] = final_gap
    qdot = np.full((k, 14), speed / np.sqrt(14))
    return EpisodeRecord(
        "swap", 0, True, dt, np.arange(1, k + 1) * dt, np.zeros((k + 1, 14)), qdot, hands,
        targets, np.full((k, 1), 2.0), np.array(["solved"] * k), np.full(k, 1e-4),
        np.zeros(k, dtype=bool), np.array([0.1]), np.array([[0.05]]),
    )  # fmt: skip


def test_stall_and_goal_definitions():
    stuck = summarize(_record(0.10, 0.0))
    assert stuck["stalled"] and not stuck["reached"]
    assert stuck["reached_arms"] == [True, False]
    assert not summarize(_record(0.10, 0.5))["stalled"]  # still moving: not a stall
    near = summarize(_record(0.01, 0.0))
    assert near["reached"] and not near["stalled"]
    assert not summarize(_record(0.03, 0.0))["stalled"]  # between 2 and 5 cm: neither
    agg = aggregate([stuck, near])
    assert agg["stalls"] == 1 and agg["goal_reached_rate"] == 0.5
    assert agg["arm_reached_rate"] == 0.75


def test_closed_loop_small_model_never_collides(panda_pair, builder, small_model):
    """Adversarial episodes with a 300-vector model trained on 4000 points: no ground-truth
    contact with the constraint; the same episodes without it collide (at least half)."""
    model = load_model(small_model, panda_pair)
    gt = builder.gt
    with_sca = SelfCollisionController(panda_pair, [model])
    without = SelfCollisionController(panda_pair, [])
    out = {True: [], False: []}
    for scenario in ADVERSARIAL:
        ep = builder.episode(scenario, 0)
        for sca, ctrl in ((True, with_sca), (False, without)):
            rec = run_episode(
                panda_pair, ctrl, ep, EpisodeSettings(clearance_every=50), sca=sca,
                models=[model], ground_truth=gt,
            )  # fmt: skip
            out[sca].append(rec)
    for rec in out[True]:
        assert not rec.collided.any(), f"{rec.scenario}: contact at t={rec.summary}"
        assert rec.summary["min_clearance"] > 0
        assert np.all(rec.q >= panda_pair.lower) and np.all(rec.q <= panda_pair.upper)
        # Γ of the model never dropped far below its start value or 2 (controller invariant)
        assert np.nanmin(rec.gamma) > min(rec.gamma[0, 0], 2.0) - 0.05
    assert sum(r.collided.any() for r in out[False]) >= len(out[False]) / 2
    # the recorded hands are the forward kinematics of the recorded q
    kin = panda_pair.kinematics()
    r = out[True][0]
    kin.update(r.q[-1])
    X = kin.task_positions()
    assert np.allclose(X, r.hands[-1])
    rows = metrics_table([r.summary for r in out[True] + out[False]])
    text = format_table(rows)
    assert "swap" in text and "all" in text


def test_obstacle_scenario_hands_stay_out_of_the_sphere(panda_pair, builder, small_model):
    """Modulated DS around a sphere between the arms, with the SCA controller: the hand points
    never enter the sphere (true radius; the DS uses a 1.25 margin) and the arms never touch."""
    model = load_model(small_model, panda_pair)
    ctrl = SelfCollisionController(panda_pair, [model])
    for seed in range(2):
        ep = builder.episode("obstacle", seed)
        assert len(ep.obstacles) == 1
        rec = run_episode(panda_pair, ctrl, ep, models=[model], ground_truth=builder.gt)
        assert rec.obstacle_distance is not None and rec.obstacle_distance.min() > 0
        assert not rec.collided.any()
    # the nominal (unmodulated) straight path of hand 0 goes through the sphere
    o = ep.obstacles[0]
    start, goal = rec.hands[0, 0], ep.targets[0].position(0.0)
    s = np.linspace(0, 1, 101)[:, None]
    assert (np.linalg.norm(start + s * (goal - start) - o.centre, axis=1) < o.radius).any()


def test_simulate_cli_writes_table_plots_and_exports(small_model, tmp_path, capsys):
    rc = main(
        ["simulate", "--model", str(small_model), "--scenario", "cross", "--episodes", "1",
         "--compare", "--duration", "1.0", "--jobs", "1", "--plot", str(tmp_path / "p"),
         "--export", str(tmp_path / "e"), "--csv", "--json", str(tmp_path / "m.json")]
    )  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "cross" in out and "on" in out and "off" in out
    assert (tmp_path / "p" / "cross-0.png").stat().st_size > 10_000
    data = np.load(tmp_path / "e" / "cross-0-sca.npz")
    assert data["q"].shape == (501, 14) and data["collided"].shape == (500,)
    assert (tmp_path / "e" / "cross-0-nosca.csv").exists()
    assert (tmp_path / "m.json").exists()
    assert main(["simulate", "--model", str(tmp_path / "missing.npz")]) == 1
    assert main(["simulate", "--scenario", "swap", "--near-field"]) == 2  # near field + no model
    assert main(["simulate", "--scenario", "close-work,dance", "--no-sca"]) == 2  # usage


def test_simulate_default_is_the_near_field_with_close_work(tmp_path, capsys):
    """Without --model the controller is the exact near field (margin 10 mm); close work is a
    scenario of simulate, and its success is counted among the episodes reached without SCA."""
    out = tmp_path / "m.json"
    argv = ["simulate", "--scenario", "close-work,swap", "--episodes", "1", "--compare",
            "--jobs", "1", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "close-work success: 1 of the 1 episodes" in text
    rows = {(r["scenario"], r["sca"]): r for r in json.loads(out.read_text())}
    near, free = rows[("close-work", True)], rows[("close-work", False)]
    assert near["collisions"] == 0 and near["goal_reached"] == 1
    # the close-work goal lies 8–30 mm from contact; the near field keeps ≥ margin − 0.5 mm
    assert 0.0095 <= near["min_clearance"] <= 0.03
    assert (
        rows[("swap", True)]["collisions"] == 0 and rows[("swap", True)]["min_clearance"] >= 0.0095
    )
    assert free["goal_reached"] == 1 and "final clear. [mm]" in text


def test_all_leaves_out_the_scenarios_a_scene_cannot_set_up(monkeypatch, tmp_path, capsys):
    """``--scenario all`` runs the adversarial scenarios whose first episode can be drawn and
    names the others with the reason; a scenario named explicitly still fails with that
    reason; nothing drawable at all is an error."""
    from multiarm_sca.sim.errors import ScenarioError
    from multiarm_sca.sim.scenarios import ScenarioBuilder

    real = ScenarioBuilder.episode

    def episode(self, scenario, seed):
        if scenario in ("moving", "cross", "same-point"):
            raise ScenarioError(
                f"scenario '{scenario}', seed {seed}: no valid episode in 200 draws"
            )
        return real(self, scenario, seed)

    monkeypatch.setattr(ScenarioBuilder, "episode", episode)
    out = tmp_path / "m.json"
    argv = ["simulate", "--episodes", "1", "--duration", "0.5", "--jobs", "1"]
    assert main([*argv, "--scenario", "all", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert (
        "note: scenario 'moving', seed 0: no valid episode in 200 draws: 'moving' left out" in text
    )
    assert {r["scenario"] for r in json.loads(out.read_text())} == {"swap"}
    assert main([*argv, "--scenario", "moving"]) == 1
    assert "no valid episode" in capsys.readouterr().err
    monkeypatch.setattr(
        ScenarioBuilder, "episode", lambda self, s, seed: episode(self, "moving", seed)
    )
    assert main([*argv, "--scenario", "all"]) == 1
    assert "no scenario of 'all' can be drawn" in capsys.readouterr().err
