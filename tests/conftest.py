"""Shared fixtures: one physics-rate log of a 60 s PD walk, reused by several tests."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from metawalker.control.pd import PDController
from metawalker.robot.mjcf import SimOptions
from metawalker.sim.kernel import SimStatus
from metawalker.sim.walker import Walker
from metawalker.task.episode import Episode
from metawalker.task.spec import EpisodeSpec

PHYSICS_HZ = round(1 / SimOptions().physics_dt_s)


def episode_of(walker: Walker, seconds: float, max_footsteps: int = 10**9) -> Episode:
    """A reward-free episode on ``walker`` ending after ``seconds`` (or ``max_footsteps``)."""
    spec = EpisodeSpec(
        control_hz=walker.control_hz,
        physics_dt_s=walker.physics.physics_dt_s,
        max_footsteps=max_footsteps,
        episode_timeout_s=seconds,
        torque_limit_nm=walker.torque_limit_nm,
    )
    return Episode(walker, spec)


TINY_EXPERIMENT = """
[experiment]
name = "tiny"
kind = "learning"
problems = ["walk"]
seeds = {seeds}
minutes = {minutes}
"""


def tiny_experiment(tmp_path: Path, seeds: int = 3, minutes: float = 0.2, name: str = "tiny.toml") -> Path:
    """A small learning experiment file (walk, ``seeds`` seeds of ``minutes``) for sweep tests."""
    path = tmp_path / name
    path.write_text(TINY_EXPERIMENT.format(seeds=seeds, minutes=minutes))
    return path


@dataclass
class PhysicsLog:
    """Arrays sampled after every physics step of a PD walk."""

    walker: Walker
    qpos: np.ndarray
    qvel: np.ndarray
    torque: np.ndarray
    min_contact_dist: np.ndarray
    footsteps: int
    status: SimStatus


def log_pd_walk(seconds: float) -> PhysicsLog:
    """Run Meta's PD controller at its own rate, recording the state at every physics step.

    The Walker's control step is set to one physics step, so every step is
    logged; ``torque`` is MuJoCo's own actuator force in that step (N m).
    """
    walker = Walker(control_hz=PHYSICS_HZ)
    pd = PDController()
    walker.set_pd(*pd.inner_pd)
    walker.reset()
    d = walker.data
    qpos, qvel, torque, pen = [], [], [], []
    for _ in range(round(seconds * PHYSICS_HZ)):
        status = walker.step(0.0).status
        qpos.append(d.qpos.copy())
        qvel.append(d.qvel.copy())
        torque.append(float(d.actuator_force[0]))
        pen.append(d.contact.dist.min() if d.ncon else 0.0)
        if status != SimStatus.RUNNING:
            break
    return PhysicsLog(
        walker, np.array(qpos), np.array(qvel), np.array(torque), np.array(pen), walker.footsteps, status
    )


@pytest.fixture(scope="session")
def pd_log_60s() -> PhysicsLog:
    """A 60 s PD walk on the flat floor, logged at physics rate."""
    return log_pd_walk(60.0)


FAST_WALKING_SEED = 31
"""A walk-problem seed whose greedy policy walks 16 footsteps after 1 simulated minute of learning."""


@pytest.fixture(scope="session")
def learned_policy_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A policy file that walks: the walk problem, seed 31, one simulated minute of learning."""
    from metawalker.runs import RunConfig, learn

    out = tmp_path_factory.mktemp("learned")
    learn(RunConfig(problem="walk", seed=FAST_WALKING_SEED, minutes=1.0), out_dir=out)
    return out / "policy.npz"
