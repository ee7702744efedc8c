"""Closed-loop scenarios: seeded, reproducible episodes that drive the hands into each other.

Positions are built in a frame attached to the shoulders (first joint origins) of the first two
arms, so the same scenario works for any two facing arms:

    p(a, b, h) = m + a·u + b·v + h·e_z,

with ``m`` the midpoint of the shoulders, ``u`` the unit vector from shoulder 0 to shoulder 1,
``v = e_z × u`` and ``D`` the shoulder distance (1 m on panda-pair; ``a = ±D/2`` are the
shoulders). Any further arm keeps its hand where it starts.

Scenarios (``duration`` is the episode's time limit [s]):

* ``swap``: each hand starts on its own side (``a ≈ ∓0.2 D``) and heads for a point on the
  other arm's side (``a ≈ ±0.2 D``, small lateral/height offsets): head-on.
* ``same-point``: both hands head for one point between the shoulders (cannot both be reached
  without contact; the per-arm reach rate is the interesting number).
* ``cross``: straight paths that cross at the middle: hand 0 from ``(−a, −b)`` to ``(+a, +b)``,
  hand 1 from ``(+a, −b)`` to ``(−a, +b)``.
* ``random``: start and targets from the task positions of random collision-free
  configurations (not adversarial: most pairs never meet).
* ``moving``: the targets travel on one horizontal circle around the middle in opposite
  directions, starting at its two ends and meeting on the way, for ``move_time`` [s] (2 s, at
  most half the episode), then stay where they are (half a turn: each ends on the other's
  side, 10–18 cm above / below the other).
* ``joint-collide``: no hand targets: joint commands drive the arms through each other. The
  start is collision-free (clearance ≥ ``START_CLEARANCE``); every joint is commanded towards
  a target configuration where the arms are in contact, drawn so that
  the straight joint path between them passes through contact:
  ``q̇_des(q) = s·(q_target − q)/τ`` with s ≤ 1 the largest factor keeping every
  ``|q̇_des,ⱼ| ≤ speed·vⱼ`` (τ = ``JOINT_TIME_CONSTANT``, v the velocity limits, ``speed``
  drawn in [0.5, 1]: the command saturates at up to the velocity limits far from the target).
  The target brings the first two hands together (by IK) near the middle of where they
  start. The controller runs as a joint-command filter (``SelfCollisionController.filter``);
  the hand targets recorded are the hands at ``q_target``, never reached without contact.
* ``obstacle``: ``cross`` with a sphere obstacle (radius 6 cm) on the middle of hand 0's
  straight path; the hands' DS are modulated around it (Khansari & Billard, margin η = 1.25),
  so the hand points must never enter it.

Every episode's start configuration is collision-free with ground-truth clearance ≥
``START_CLEARANCE``, every target is reachable by each arm alone (position IK within 1 mm) and,
except in ``same-point``, one configuration reaches all final targets at once with clearance ≥
``GOAL_CLEARANCE`` (swap: goals 10–18 cm to either side of the middle; cross, moving: final
targets 10–18 cm above / below the start height), so the task is feasible without contact and
the goal-reached rate measures what the constraint costs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from multiarm_sca.runtime.ds import LinearDS, TargetTrajectory, TaskSpaceDS
from multiarm_sca.scene import Scene
from multiarm_sca.scene.keypoints import existing_frame_id
from multiarm_sca.sim.errors import ScenarioError, SimulationError
from multiarm_sca.sim.ground_truth import GroundTruth
from multiarm_sca.sim.ik import solve_ik

SCENARIOS = ("swap", "same-point", "cross", "random", "moving", "obstacle", "joint-collide")
#: the scenarios of the done criterion
ADVERSARIAL = ("swap", "same-point", "cross", "moving")
#: minimum ground-truth clearance of a start configuration [m]
START_CLEARANCE = 0.05
#: minimum ground-truth clearance of a configuration reaching all final targets [m]
GOAL_CLEARANCE = 0.05
#: IK seeds tried for that configuration (q0, then perturbed ready postures)
GOAL_SEEDS = 6
#: the same when an arm has no ready posture (its seed is the middle of its joint ranges)
GOAL_SEEDS_NO_READY = 30
#: a Panda "ready" posture, used (perturbed) as the IK seed of 7-joint arms
READY_7 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
#: default time limit of an episode [s]
DURATION = 4.0
#: safety margin η of the modulated DS around the scene's spheres (the hand is checked against
#: the true radius)
OBSTACLE_MARGIN = 1.25
#: travel time of the moving targets [s]
MOVE_TIME = 2.0
#: the scenario of joint commands into contact
JOINT_COLLIDE = "joint-collide"
#: time constant τ of the joint command towards the target [s]
JOINT_TIME_CONSTANT = 0.2
#: configurations on the straight joint path checked for contact
PATH_CHECKS = 20


@dataclass(frozen=True)
class SphereSpec:
    """A spherical external obstacle: centre [m, world] and radius [m]."""

    centre: np.ndarray
    radius: float


@dataclass(frozen=True)
class Episode:
    """One reproducible episode.

    Attributes:
        scenario: scenario name.
        seed: the seed it was drawn with.
        q0: start configuration (n_active,) [rad].
        targets: one target trajectory per arm (world frame, task frame position) [m].
        duration: time limit [s].
        obstacles: external obstacles (spheres) the DS is modulated around.
        joint_target: (n_active,) [rad] a joint-command episode's target configuration (the
            controller filters joint commands towards it: :meth:`joint_command`), or None
            (the hands follow their targets).
        joint_speed: the joint command's cap, a fraction of the velocity limits.
    """

    scenario: str
    seed: int
    q0: np.ndarray
    targets: tuple[TargetTrajectory, ...]
    duration: float = DURATION
    obstacles: tuple[SphereSpec, ...] = field(default_factory=tuple)
    joint_target: np.ndarray | None = None
    joint_speed: float = 1.0

    def joint_command(self, q: np.ndarray, velocity_limit: np.ndarray) -> np.ndarray:
        """The joint command at q [rad/s] of a joint-command episode (see the module
        docstring: towards ``joint_target``, capped at ``joint_speed`` × the limits)."""
        if self.joint_target is None:
            raise ScenarioError(f"episode '{self.scenario}' has no joint target")
        cmd = (self.joint_target - q) / JOINT_TIME_CONSTANT
        ratio = float(np.max(np.abs(cmd) / velocity_limit))
        return cmd * (self.joint_speed / ratio) if ratio > self.joint_speed else cmd

    def final_targets(self) -> np.ndarray:
        """Target positions at the end of the episode (n_arms, 3) [m]."""
        return np.stack([tr.position(self.duration) for tr in self.targets])

    def make_ds(self, gain: float = 3.0, max_speed: float = 0.3) -> TaskSpaceDS:
        """The nominal (modulated, with obstacles) task-space DS of this episode."""
        systems = [LinearDS(tr, gain=gain, max_speed=max_speed) for tr in self.targets]
        obstacles = None
        if self.obstacles:
            from multiarm_sca.runtime.modulation import Sphere

            obstacles = [Sphere(o.centre, o.radius, margin=OBSTACLE_MARGIN) for o in self.obstacles]
        return TaskSpaceDS(systems, obstacles=obstacles)


class _Frame:
    """The shoulder frame (m, u, v, e_z, D) of the first two arms."""

    def __init__(self, scene: Scene):
        if len(scene.arms) < 2:
            raise ScenarioError(f"scene '{scene.name}' has one arm; scenarios need two")
        data = scene.model.createData()
        pin.forwardKinematics(scene.model, data, scene.to_pinocchio(scene.home))
        shoulders = []
        for arm in scene.arms[:2]:
            jname = f"{arm.robot}/{arm.joints[0]}"
            jid = scene.model.getJointId(jname)
            if jid >= scene.model.njoints:
                raise ScenarioError(f"scene '{scene.name}': no joint '{jname}'")
            shoulders.append(data.oMi[jid].translation.copy())
        s0, s1 = shoulders
        d = s1 - s0
        d[2] = 0.0
        self.D = float(np.linalg.norm(d))
        if self.D < 1e-3:
            raise ScenarioError(f"scene '{scene.name}': the first two shoulders coincide")
        self.u = d / self.D
        self.ez = np.array([0.0, 0.0, 1.0])
        self.v = np.cross(self.ez, self.u)
        self.m = 0.5 * (s0 + s1)

    def p(self, a: float, b: float, h: float) -> np.ndarray:
        return self.m + a * self.D * self.u + b * self.D * self.v + h * self.D * self.ez


def _ik_seed(scene: Scene, rng: np.random.Generator, spread: float = 0.25) -> np.ndarray:
    q = scene.home.copy()
    for arm in scene.arms:
        n = arm.index.stop - arm.index.start
        base = READY_7 if n == 7 else scene.home[arm.index]
        q[arm.index] = base + rng.normal(0.0, spread, n)
    return np.clip(q, scene.lower, scene.upper)


class ScenarioBuilder:
    """Draws episodes of a scenario on a scene (reusable; owns IK and ground-truth helpers)."""

    def __init__(self, scene: Scene, duration: float = DURATION, move_time: float = MOVE_TIME):
        self.scene = scene
        self.frame = _Frame(scene)
        self.gt = GroundTruth(scene)
        self.duration = float(duration)
        # the targets travel during at most the first half of the episode, then hold
        self.move_time = min(float(move_time), 0.5 * self.duration)

    # -------------------------------------------------------------- geometry of each scenario
    def _points(self, scenario: str, rng: np.random.Generator):
        """(start hand positions (2, 3), targets: list of 2 TargetTrajectory, obstacles)."""
        f = self.frame
        h = rng.uniform(-0.02, 0.18)
        dz = rng.uniform(0.10, 0.18)  # cross, moving: final targets dz above / below h
        if scenario == "swap":
            a = rng.uniform(0.15, 0.25)
            b0, b1 = rng.uniform(-0.05, 0.05, 2)
            bt = rng.uniform(0.10, 0.18) * rng.choice([-1.0, 1.0])  # lateral offset of the goals
            starts = [f.p(-a, b0, h), f.p(a, b1, h + rng.uniform(-0.03, 0.03))]
            ends = [
                f.p(a + rng.uniform(-0.03, 0.03), bt, h + rng.uniform(-0.03, 0.03)),
                f.p(-a + rng.uniform(-0.03, 0.03), -bt, h + rng.uniform(-0.03, 0.03)),
            ]
            return starts, [TargetTrajectory.constant(e) for e in ends], ()
        if scenario == "same-point":
            a0, a1 = rng.uniform(0.15, 0.25, 2)
            starts = [f.p(-a0, rng.uniform(-0.2, 0.2), h), f.p(a1, rng.uniform(-0.2, 0.2), h)]
            goal = f.p(rng.uniform(-0.03, 0.03), rng.uniform(-0.1, 0.1), h)
            return starts, [TargetTrajectory.constant(goal)] * 2, ()
        if scenario in ("cross", "obstacle"):
            a = rng.uniform(0.15, 0.22)
            b = rng.uniform(0.12, 0.22)
            dh = rng.uniform(-0.03, 0.03)
            starts = [f.p(-a, -b, h + dh), f.p(a, -b, h - dh)]
            ends = [f.p(a, b, h + dz), f.p(-a, b, h - dz)]
            obstacles: tuple[SphereSpec, ...] = ()
            if scenario == "obstacle":
                # on the middle of hand 0's straight path (hand 1 passes below it)
                obstacles = (SphereSpec(f.p(0.0, 0.0, h + 0.5 * (dh + dz)), 0.06 * f.D),)
            return starts, [TargetTrajectory.constant(e) for e in ends], obstacles
        if scenario == "moving":
            r = rng.uniform(0.17, 0.23)
            b0 = rng.uniform(-0.08, 0.08)
            side = rng.choice([-1.0, 1.0])  # meet on the +v or the −v side of the circle
            T = self.move_time

            def on_circle(theta: float, z: float) -> np.ndarray:
                return f.p(r * np.cos(theta), b0 + r * np.sin(theta), z)

            def sweep(t0: float, sign: float):
                def target(t: float) -> np.ndarray:
                    s = min(max(t / T, 0.0), 1.0)
                    s = s * s * (3.0 - 2.0 * s)  # smoothstep: starts and stops at rest
                    return on_circle(t0 + sign * side * np.pi * s, h - sign * dz * s)

                return target

            starts = [on_circle(np.pi, h), on_circle(0.0, h)]
            targets = [
                TargetTrajectory.from_function(sweep(np.pi, -1.0)),
                TargetTrajectory.from_function(sweep(0.0, 1.0)),
            ]
            return starts, targets, ()
        raise ScenarioError(f"unknown scenario '{scenario}' (known: {', '.join(SCENARIOS)})")

    # -------------------------------------------------------------- drawing
    def _start(self, hands: Sequence[np.ndarray], rng: np.random.Generator) -> np.ndarray | None:
        sc = self.scene
        kin = sc.kinematics()
        q_seed = _ik_seed(sc, rng)
        kin.update(q_seed)
        X = kin.task_positions()
        goal = X.copy()
        goal[: len(hands)] = np.asarray(hands)
        res = solve_ik(sc, q_seed, goal)
        if not res.converged:
            return None
        if self.gt.collided(res.q) or self.gt.min_clearance(res.q) < START_CLEARANCE:
            return None
        return res.q

    def _reachable(self, q0: np.ndarray, targets: Sequence[TargetTrajectory]) -> bool:
        kin = self.scene.kinematics()
        kin.update(q0)
        X0 = kin.task_positions()
        check_times = np.linspace(0.0, self.duration, 5)
        for k, tr in enumerate(targets):
            for t in check_times if tr.is_moving else [self.duration]:
                goal = X0.copy()
                goal[k] = tr.position(float(t))
                if not np.isfinite(solve_ik(self.scene, q0, goal).error[k]):
                    return False
        return True

    def _goal_free(self, q0: np.ndarray, targets: Sequence[TargetTrajectory]) -> bool:
        """True when one configuration reaches every final target at once and is free with
        clearance ≥ GOAL_CLEARANCE (joint IK from q0, then from perturbed ready postures), so
        that the task is feasible. Arms other than 7-joint ones have no ready posture, only the
        middle of their ranges: more perturbed seeds are tried (small arms such as the Z1 find
        a free crossed goal from few of them)."""
        goal = np.stack([tr.position(self.duration) for tr in targets])
        rng = np.random.default_rng(0)
        ready = all(arm.index.stop - arm.index.start == len(READY_7) for arm in self.scene.arms)
        n_seeds = GOAL_SEEDS if ready else GOAL_SEEDS_NO_READY
        for seed in [q0] + [_ik_seed(self.scene, rng, spread=0.5) for _ in range(n_seeds - 1)]:
            res = solve_ik(self.scene, seed, goal)
            if res.converged and not self.gt.collided(res.q):
                if self.gt.min_clearance(res.q) >= GOAL_CLEARANCE:
                    return True
        return False

    def _random_free(self, rng: np.random.Generator) -> np.ndarray:
        try:
            return self.gt.free_configuration(rng, START_CLEARANCE)
        except SimulationError as exc:
            raise ScenarioError(str(exc)) from None

    def episode(self, scenario: str, seed: int) -> Episode:
        """The episode of ``scenario`` drawn with ``seed`` (same seed, same episode)."""
        if scenario not in SCENARIOS:
            raise ScenarioError(f"unknown scenario '{scenario}' (known: {', '.join(SCENARIOS)})")
        if scenario == JOINT_COLLIDE:
            return self._joint_collide(seed)
        rng = np.random.default_rng([int(seed), SCENARIOS.index(scenario)])
        kin = self.scene.kinematics()
        for _ in range(200):
            if scenario == "random":
                q_rand = self._random_free(rng)
                kin.update(self._random_free(rng))
                X = kin.task_positions()
                goals = tuple(TargetTrajectory.constant(x) for x in X.copy())
                return Episode(scenario, int(seed), q_rand, goals, self.duration)
            starts, targets2, obstacles = self._points(scenario, rng)
            q0 = self._start(starts, rng)
            if q0 is None:
                continue
            kin.update(q0)
            X = kin.task_positions()
            rest = [TargetTrajectory.constant(x) for x in X[2:].copy()]
            targets = (*targets2, *rest)
            if not self._reachable(q0, targets):
                continue
            if scenario != "same-point" and not self._goal_free(q0, targets):
                continue
            return Episode(scenario, int(seed), q0, targets, self.duration, obstacles)
        raise ScenarioError(f"scenario '{scenario}', seed {seed}: no valid episode in 200 draws")

    def _joint_collide(self, seed: int) -> Episode:
        """The ``joint-collide`` episode drawn with ``seed`` (see the module docstring)."""
        rng = np.random.default_rng([int(seed), SCENARIOS.index(JOINT_COLLIDE)])
        scene, gt = self.scene, self.gt
        kin = scene.kinematics()
        n_arms = len(scene.arms)
        for _ in range(200):
            q0 = self._random_free(rng)
            # the target: the first two hands brought (by IK from q0) to points 0–4 cm apart
            # around the middle of where they start, the others where they are
            kin.update(q0)
            X = kin.task_positions().copy()
            mid = 0.5 * (X[0] + X[1]) + rng.normal(0.0, 0.05, 3)
            offset = rng.normal(size=3)
            offset *= rng.uniform(0.0, 0.02) / np.linalg.norm(offset)
            X[0], X[1] = mid - offset, mid + offset
            target = solve_ik(scene, q0, X[:n_arms], tol=5e-3).q
            if not gt.collided(target):
                continue
            # contact on the way, not only at the end: the command must meet the other arm
            path = np.linspace(0.0, 1.0, PATH_CHECKS)[1:-1]
            if not any(gt.collided(q0 + f * (target - q0)) for f in path):
                continue
            kin.update(target)
            goals = tuple(TargetTrajectory.constant(x) for x in kin.task_positions().copy())
            return Episode(
                JOINT_COLLIDE, int(seed), q0, goals, self.duration,
                joint_target=target, joint_speed=float(rng.uniform(0.5, 1.0)),
            )  # fmt: skip
        raise ScenarioError(
            f"scenario '{JOINT_COLLIDE}', seed {seed}: no valid episode in 200 draws"
        )

    def episodes(self, scenario: str, n: int, seed: int = 0) -> list[Episode]:
        """``n`` episodes with seeds ``seed, seed + 1, ...``."""
        return [self.episode(scenario, seed + i) for i in range(n)]


def scenario_names(spec: str) -> list[str]:
    """``all`` (the adversarial four), ``every`` (all scenarios and close work) or a
    comma-separated list of names (``all`` may appear in it)."""
    known = (*SCENARIOS, CLOSE_WORK)
    names: list[str] = []
    for s in (x.strip() for x in spec.split(",")):
        if not s:
            continue
        if s == "all":
            names += [x for x in ADVERSARIAL if x not in names]
        elif s == "every":
            names += [x for x in known if x not in names]
        elif s not in known:
            raise ScenarioError(f"unknown scenario '{s}' (known: {', '.join(known)}, all, every)")
        elif s not in names:
            names.append(s)
    if not names:
        raise ScenarioError(f"no scenario in '{spec}'")
    return names


def explicit_names(spec: str) -> set[str]:
    """The scenarios of ``spec`` that are named, not implied by ``all`` or ``every``."""
    return {x.strip() for x in spec.split(",")} - {"all", "every", ""}


def undrawable_scenarios(
    scene: Scene, names: Sequence[str], seed: int, duration: float = DURATION
) -> dict[str, str]:
    """The scenarios of ``names`` whose first episode (``seed``) cannot be drawn on ``scene``,
    each with the reason. Some scenarios cannot be set up for some arms: ``moving`` ends with
    the two hands crossed on the line between the shoulders, which two 6-joint arms in one
    vertical plane cannot reach with the clearance the scenario asks for (z1-pair). Close work
    is drawn by its own builder and not checked here."""
    builder = ScenarioBuilder(scene, duration=duration)
    left: dict[str, str] = {}
    for name in names:
        if name not in SCENARIOS:
            continue
        try:
            builder.episode(name, seed)
        except ScenarioError as exc:
            left[name] = str(exc)
    return left


# ------------------------------------------------------------------------------ close work
#: name of the pose scenario (not in SCENARIOS: its targets are poses, run by
#: :func:`multiarm_sca.sim.close_work.run_pose_episode`)
CLOSE_WORK = "close-work"
#: exact clearance [m] of a close-work goal configuration
CLOSE_CLEARANCE = (0.008, 0.030)
#: how far [m] each hand starts from its goal, away from the other hand
CLOSE_START_OFFSET = (0.12, 0.20)


@dataclass(frozen=True)
class PoseEpisode:
    """One close-work episode: every hand must reach the pose it has in ``q_goal``.

    Attributes:
        scenario: ``close-work``.
        seed: the seed it was drawn with.
        q0: start configuration (n_active,) [rad] (clearance ≥ START_CLEARANCE).
        q_goal: a collision-free configuration whose exact clearance is ``goal_clearance``.
        positions: (n_arms, 3) target positions of the task frames [m, world].
        rotations: (n_arms, 3, 3) target orientations of the task frames (world).
        goal_clearance: exact minimum inter-arm distance at ``q_goal`` [m].
        duration: time limit [s].
    """

    scenario: str
    seed: int
    q0: np.ndarray
    q_goal: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    goal_clearance: float
    duration: float = DURATION


def _task_poses(scene: Scene, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n_arms, 3) and rotations (n_arms, 3, 3) of the task frames at q (world)."""
    model = scene.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, scene.to_pinocchio(q))
    poses = [data.oMf[existing_frame_id(model, a.task_frame)] for a in scene.arms]
    return (
        np.array([p.translation for p in poses]),
        np.array([p.rotation for p in poses]),
    )


def _place_hands(
    sc: Scene, f: _Frame, centre: np.ndarray, lateral: np.ndarray, sep: float, seed_q: np.ndarray
) -> np.ndarray | None:
    """Position IK of the first two hands ``sep`` [m] apart along u around ``centre`` (hand 1
    shifted by ``lateral``), further arms held; None if it does not converge."""
    goal = _task_poses(sc, seed_q)[0]
    goal[0] = centre - 0.5 * sep * f.u
    goal[1] = centre + 0.5 * sep * f.u + lateral
    res = solve_ik(sc, seed_q, goal)
    return res.q if res.converged else None


def close_work_episode(builder: ScenarioBuilder, seed: int) -> PoseEpisode:
    """The close-work episode drawn with ``seed`` (same seed, same episode).

    The two hands are placed facing each other around a random point between the shoulders
    by position IK (from a perturbed ready posture); their separation is bisected until the
    goal configuration's exact clearance is a value drawn uniformly in ``CLOSE_CLEARANCE``
    (accepted when it lands in that interval and the configuration is free). The start moves
    each hand 12–20 cm back from its goal, away from the other, by IK seeded at the goal.
    """
    sc, f, gt = builder.scene, builder.frame, builder.gt
    rng = np.random.default_rng([int(seed), 1000 + len(SCENARIOS)])
    for _ in range(200):
        centre = f.p(rng.uniform(-0.05, 0.05), rng.uniform(-0.12, 0.12), rng.uniform(0.0, 0.2))
        lateral = rng.normal(0.0, 0.03, 3) * [0.0, 1.0, 1.0]
        want = rng.uniform(*CLOSE_CLEARANCE)
        q_seed = _ik_seed(sc, rng)

        def place(sep: float, seed_q: np.ndarray, c=centre, lat=lateral) -> np.ndarray | None:
            return _place_hands(sc, f, c, lat, sep, seed_q)

        lo, hi = 0.0, 0.4
        q_hi = place(hi, q_seed)
        if q_hi is None or gt.collided(q_hi) or gt.min_clearance(q_hi) < want:
            continue
        best: tuple[np.ndarray, float] | None = None
        q_ref = q_hi
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            q = place(mid, q_ref)
            if q is None:
                break
            c = -1.0 if gt.collided(q) else gt.min_clearance(q)
            if c < want:
                lo = mid
            else:
                hi, q_ref = mid, q
            if CLOSE_CLEARANCE[0] <= c <= CLOSE_CLEARANCE[1]:
                best = (q, c)
                if abs(c - want) < 1e-3:
                    break
        if best is None:
            continue
        q_goal, clearance = best
        positions, rotations = _task_poses(sc, q_goal)
        back = rng.uniform(*CLOSE_START_OFFSET, 2)
        starts = positions.copy()
        starts[0] -= back[0] * f.u
        starts[1] += back[1] * f.u
        res = solve_ik(sc, q_goal, starts)
        if not res.converged or gt.collided(res.q) or gt.min_clearance(res.q) < START_CLEARANCE:
            continue
        return PoseEpisode(
            CLOSE_WORK, int(seed), res.q, q_goal, positions, rotations, float(clearance),
            builder.duration,
        )  # fmt: skip
    raise ScenarioError(f"scenario '{CLOSE_WORK}', seed {seed}: no valid episode in 200 draws")
