"""Many episodes, with and without the collision constraint, in parallel worker processes.

Episodes are identified by ``(scenario, seed)``: each worker rebuilds the scene, the models,
the controller and the episodes itself (cheap, deterministic), so nothing heavy is pickled and
the runs with and without SCA see the very same episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from multiarm_sca.progress import Progress, progress
from multiarm_sca.scene import Scene
from multiarm_sca.sim.close_work import pose_summary, run_pose_episode
from multiarm_sca.sim.episode import EpisodeRecord, EpisodeSettings, run_episode
from multiarm_sca.sim.errors import SimulationError
from multiarm_sca.sim.physics import PhysicsSettings
from multiarm_sca.sim.scenarios import CLOSE_WORK, DURATION, ScenarioBuilder, close_work_episode

#: most episodes in one worker task (the progress bar moves once per task)
CHUNK = 8


@dataclass(frozen=True, kw_only=True)
class RunSettings(EpisodeSettings):
    """What every episode of a run shares: the :class:`EpisodeSettings`, and

    Attributes:
        scene: scene name or TOML path, or the scene itself (it travels to workers as its
            spec).
        models: Γ model files, one per arm pair (may be empty with ``sca=False`` or with
            the near field).
        near_field: with ``sca``, add the exact near field's clearance rows (a
            :class:`~multiarm_sca.runtime.nearfield.NearField` of the scene).
        near_field_options: arguments of the ``NearField`` (e.g. ``activation`` [m]).
        duration: episode time limit [s].
        controller_options: settings of the controller (fields of ``ControllerSettings``,
            e.g. the clearance ``margin`` [m]).
        physics: run the episodes in MuJoCo with these
            :class:`~multiarm_sca.sim.physics.PhysicsSettings` (None: the kinematic loop).
    """

    scene: str | Scene
    models: tuple[str, ...] = ()
    near_field: bool = False
    near_field_options: dict = field(default_factory=dict)
    duration: float = DURATION
    controller_options: dict = field(default_factory=dict)
    physics: PhysicsSettings | None = None


def build_controller(
    scene, models: Sequence, sca: bool, settings: RunSettings, twist: bool = False
):
    """The runtime controller: with the models' constraints and, if ``settings.near_field``,
    the exact near field (``sca``), or the same QP without any collision constraint.
    ``twist``: pose (twist) tasks, as the close-work scenario needs."""
    from multiarm_sca.runtime import SelfCollisionController
    from multiarm_sca.runtime.nearfield import NearField

    opts = dict(settings.controller_options)
    opts["twist"] = twist
    near = NearField(scene, **settings.near_field_options) if sca and settings.near_field else None
    return SelfCollisionController(
        scene, list(models) if sca else [], dt=settings.dt, near_field=near, **opts
    )


def load_models(scene, paths: Sequence[str]) -> list:
    if not paths:
        return []
    from multiarm_sca.runtime import load_model

    return [load_model(p, scene) for p in paths]


def _job_name(job: tuple[str, int, bool]) -> str:
    scenario, seed, sca = job
    return f"{scenario} seed {seed} {'sca' if sca else 'no sca'}"


def _run_chunk(
    settings: RunSettings,
    jobs: Sequence[tuple[str, int, bool]],
    keep: set,
    bar: Progress | None = None,
) -> list[tuple[dict, EpisodeRecord | None]]:
    from multiarm_sca.scene import load_scene

    scene = settings.scene if isinstance(settings.scene, Scene) else load_scene(settings.scene)
    models = load_models(scene, settings.models)
    builder = ScenarioBuilder(scene, duration=settings.duration)
    ctrls: dict[tuple[bool, bool], object] = {}
    steppers: dict[tuple[bool, bool], object] = {}
    physics = None
    if settings.physics is not None:
        from multiarm_sca.sim.physics import PhysicsModel

        physics = PhysicsModel(scene, settings.physics)
    out: list[tuple[dict, EpisodeRecord | None]] = []
    for scenario, seed, sca in jobs:
        if bar is not None:
            bar.step(_job_name((scenario, seed, sca)))
        pose = scenario == CLOSE_WORK
        if (sca, pose) not in ctrls:
            ctrls[sca, pose] = build_controller(scene, models, sca, settings, twist=pose)
            if physics is not None:
                from multiarm_sca.sim.physics import PhysicsStepper

                steppers[sca, pose] = PhysicsStepper(
                    scene, ctrls[sca, pose], settings.dt, physics=physics
                )
        ctrl = ctrls[sca, pose]
        stepper = steppers.get((sca, pose))
        reset = getattr(ctrl, "reset", None)
        if callable(reset):
            reset()
        if pose:
            pose_rec = run_pose_episode(
                scene,
                ctrl,
                close_work_episode(builder, seed),
                dt=settings.dt,
                ground_truth=builder.gt,
                gain=settings.gain,
                max_speed=settings.max_speed,
                clearance_every=settings.clearance_every,
                stepper=stepper,
            )
            out.append((pose_summary(pose_rec, sca), None))
        else:
            rec = run_episode(
                scene,
                ctrl,
                builder.episode(scenario, seed),
                settings,
                sca=sca,
                models=models,
                ground_truth=builder.gt,
                stepper=stepper,
            )
            rec.summary["ground_truth_us"] = 1e6 * rec.ground_truth_time / max(len(rec.t), 1)
            out.append((rec.summary, rec if (scenario, seed, sca) in keep else None))
        if bar is not None:
            bar.advance()
    return out


def _indexed_chunk(
    k: int, settings: RunSettings, jobs: Sequence[tuple[str, int, bool]], keep: set
) -> tuple[int, list[tuple[dict, EpisodeRecord | None]]]:
    return k, _run_chunk(settings, jobs, keep)


def run_episodes(
    settings: RunSettings,
    scenarios: Sequence[str],
    episodes: int,
    seed: int = 0,
    modes: Sequence[bool] = (True,),
    n_jobs: int = 1,
    keep: str | int = 1,
) -> tuple[list[dict], list[EpisodeRecord]]:
    """Run ``episodes`` seeds (``seed, seed + 1, ...``) of each scenario in each mode
    (``True``: with the SCA constraint, ``False``: without).

    Args:
        keep: which full records to return: an int ``k`` keeps the first ``k`` seeds of every
            scenario and mode, ``"all"`` keeps all (memory: ≈ 0.5 MB per 4 s episode),
            ``"collided"`` the first ``k=1`` plus every SCA episode that collided.
        n_jobs: worker processes (joblib); 1 runs in this process.

    A progress bar on stderr counts the finished episodes (see :mod:`multiarm_sca.progress`).

    Returns:
        (summaries, records), both ordered by scenario, mode, seed.
    """
    if not settings.models and not settings.near_field and any(modes):
        raise SimulationError(
            "the SCA constraint needs a model (--model) or the near field (--near-field)"
        )
    jobs = [(sc, seed + i, sca) for sc in scenarios for sca in modes for i in range(episodes)]
    if keep == "all":
        kept = set(jobs)
    else:
        k = 1 if keep == "collided" else int(keep)
        kept = {(sc, s, m) for sc, s, m in jobs if s - seed < k}
    n_jobs = max(1, int(n_jobs))
    with progress(len(jobs), "simulate", unit="episode") as bar:
        if n_jobs == 1 or len(jobs) < 2:
            results = _run_chunk(settings, jobs, kept, bar)
        else:
            from joblib import Parallel, delayed

            # interleave so every worker gets a mix of scenarios and modes (similar load); at
            # least 4 chunks per worker, and chunks of at most CHUNK episodes so that the bar
            # moves (a chunk rebuilds the scene and the models: cheap next to its episodes)
            n_chunks = min(len(jobs), max(n_jobs * 4, -(-len(jobs) // CHUNK)))
            chunks = [jobs[i::n_chunks] for i in range(n_chunks)]
            parts = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
                delayed(_indexed_chunk)(k, settings, c, kept) for k, c in enumerate(chunks)
            )
            by_job = {}
            for k, part in parts:
                for job, res in zip(chunks[k], part, strict=True):
                    by_job[job] = res
                bar.step(_job_name(chunks[k][-1]))
                bar.advance(len(part))
            results = [by_job[j] for j in jobs]
    summaries = [s for s, _ in results]
    records = [r for _, r in results if r is not None]
    if keep == "collided":
        missing = [
            (s["scenario"], s["seed"], True)
            for s in summaries
            if s["sca"] and s["collided"] and (s["scenario"], s["seed"], True) not in kept
        ]
        if missing:
            records += [r for _, r in _run_chunk(settings, missing, set(missing)) if r]
    return summaries, records


def export_records(records: Sequence[EpisodeRecord], out: Path, csv: bool = False) -> list[Path]:
    """Write each record as ``<scenario>-<seed>-<sca|nosca>.npz`` (and ``.csv``: time, q,
    hands, Γ, collided per step) in ``out`` for replay."""
    from multiarm_sca.files import atomic_write
    from multiarm_sca.sim.episode import write_episode_file

    paths = []
    for r in records:
        stem = out / f"{r.scenario}-{r.seed}-{'sca' if r.sca else 'nosca'}"
        paths.append(write_episode_file(stem.with_suffix(".npz"), r))
        if csv:
            n_arms = r.hands.shape[1]
            cols = [r.t[:, None], r.q[1:], r.hands[1:].reshape(len(r.t), 3 * n_arms), r.gamma]
            head = (
                ["t"]
                + [f"q{i}" for i in range(r.q.shape[1])]
                + [f"hand{a}_{c}" for a in range(n_arms) for c in "xyz"]
                + [f"gamma{p}" for p in range(r.gamma.shape[1])]
                + ["collided"]
            )
            data = np.hstack([*cols, r.collided[:, None].astype(float)])
            with atomic_write(stem.with_suffix(".csv"), "w") as fh:
                np.savetxt(fh, data, delimiter=",", header=",".join(head), comments="")
            paths.append(stem.with_suffix(".csv"))
    return paths
