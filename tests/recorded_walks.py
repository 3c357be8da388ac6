"""Simulated walks recorded as the robot's hardware sees them, and their replay on the on-board runtime.

:func:`record` runs an episode through the simulator's own loop (``run_episode``
with a ``GreedyPolicy`` or a ``LearningController``) and keeps, after every
physics step, the hardware's readings (``Walker.readings``) and the loop's
knee-latch commands, and after every control step the motor torque, the
footsteps and the reward. :func:`replay` drives an :class:`OnboardController`
with those readings and checks it gives the same, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from metawalker.io.policyfile import save_policy
from metawalker.learning.qlambda import QLambdaAgent
from metawalker.robot.logic import Readings
from metawalker.runs import RunConfig, make_coder
from metawalker.runtime import OnboardController
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, Walker
from metawalker.task.episode import Controller, Episode, EpisodeSummary, run_episode
from metawalker.task.spec import Outcome


@dataclass
class Walk:
    """One simulated episode as the hardware saw it.

    :param start: the readings at the episode's start.
    :param stance: the leg standing at the start.
    :param ticks: the readings after every physics step.
    :param latches: the physics loop's (left, right) knee-latch commands after every physics step.
    :param step_ends: for each control step, the index in ``ticks`` after its last physics step.
    :param torques: the motor torque of each control step (N m, as the simulator applied it).
    :param footsteps: the footsteps counted after each control step.
    :param rewards: the trainer's reward of each control step.
    :param work: the motor work since the start after each control step (J).
    :param states: the stance/swing state the controller was given: at the start and after
        every control step (the last one's ended the episode).
    """

    start: Readings
    stance: str
    ticks: list[Readings] = field(default_factory=list)
    latches: list[tuple[bool, bool]] = field(default_factory=list)
    step_ends: list[int] = field(default_factory=list)
    torques: list[float] = field(default_factory=list)
    footsteps: list[int] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    work: list[float] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)
    summary: EpisodeSummary | None = None

    @property
    def outcome(self) -> Outcome:
        """What ended the episode in the simulator."""
        return self.summary.outcome


def record(episode: Episode, controller: Controller, initial: InitialCondition = PAPER_INITIAL) -> Walk:
    """Run ``controller`` through one episode of the simulator's loop and record what the hardware read."""
    walker = episode.walker
    walk = Walk(start=walker.readings(), stance=initial.stance)

    def on_physics_step(w: Walker) -> None:
        walk.ticks.append(w.readings())
        walk.latches.append((w.knee_latched("L"), w.knee_latched("R")))

    def on_step(ep: Episode) -> None:
        walk.states.append(ep.walker.obs.copy())
        if ep.last is None:
            walk.start = ep.walker.readings()
            return
        walk.torques.append(float(walker.data.ctrl[0]))
        walk.step_ends.append(len(walk.ticks))
        walk.footsteps.append(ep.walker.footsteps)
        walk.work.append(ep.walker.motor_work_j)
        walk.rewards.append(
            ep.scheme.reward(ep.last, walker.control_dt_s, ep.last_work_j) if ep.scheme else 0.0
        )

    # The same episode, traced: every physics step is seen.
    traced = Episode(
        walker,
        episode.spec,
        episode.scheme,
        record_steps=episode.record_steps,
        on_physics_step=on_physics_step,
    )
    walk.summary = run_episode(traced, controller, initial=initial, on_step=on_step)
    return walk


def replay(walk: Walk, ctl: OnboardController) -> None:
    """Drive ``ctl`` with ``walk``'s readings; assert the simulator's torques, latches, footsteps, rewards."""
    cmd = ctl.start(walk.start, stance=walk.stance)
    assert cmd.hip_torque_nm == walk.torques[0], "first torque"
    begin = 0
    n = len(walk.step_ends)
    for k, end in enumerate(walk.step_ends):
        last = k == n - 1
        if last and walk.outcome is Outcome.BLEW_UP:
            ctl.on_control_tick(walk.ticks[end - 1], end=Outcome.BLEW_UP)  # the numbers failed, not the robot
            break
        for j in range(begin, end):
            cmd = ctl.on_physics_tick(walk.ticks[j])
            assert (cmd.knee_latch_l, cmd.knee_latch_r) == walk.latches[j], f"latches, step {k}, tick {j}"
        if ctl.outcome is None:
            given = walk.outcome if last and walk.outcome is Outcome.FLOOR_ENDED else None
            cmd = ctl.on_control_tick(walk.ticks[end - 1], end=given)
        assert ctl.footsteps == walk.footsteps[k], f"footsteps after step {k}"
        assert ctl.motor_work_j == walk.work[k], f"motor work after step {k}"
        assert ctl.last_reward == walk.rewards[k], f"reward of step {k}"
        if not last:
            assert ctl.outcome is None, f"the runtime ended the episode at step {k} ({ctl.outcome})"
            assert cmd.hip_torque_nm == walk.torques[k + 1], f"torque of step {k + 1}"
        begin = end
    if ctl.episode_limits:
        assert ctl.outcome is walk.outcome
    else:
        assert ctl.outcome is (Outcome.FELL if walk.outcome is Outcome.FELL else None)


def fresh_policy(path: Path, **config: object) -> Path:
    """A policy file of freshly initialised weights for ``RunConfig(**config)``."""
    run = RunConfig(**config)
    agent = QLambdaAgent(make_coder(run), run.learner, run.seed)
    return save_policy(path, agent, run.to_dict(), learning_time_s=0.0, learning_runs=0)


def policy_with(path: Path, out: Path, **changes: object) -> Path:
    """``path``'s weights and learning time under a config with ``changes`` (e.g. ``learner=...``)."""
    from metawalker.io.policyfile import load_policy

    policy = load_policy(path)
    run = RunConfig.from_dict(policy.config | changes)
    agent = QLambdaAgent(policy.coder, run.learner, run.seed, weights=policy.weights)
    meta = policy.metadata
    return save_policy(
        out,
        agent,
        run.to_dict(),
        learning_time_s=meta["learning_time_s"],
        learning_runs=meta["learning_runs"],
    )
