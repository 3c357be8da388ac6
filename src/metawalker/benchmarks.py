"""Throughput benchmarks: how close the walking and learning loops come to raw MuJoCo.

Each benchmark runs in one process pinned to one core. "Raw physics" is MuJoCo's
own ``mj_step`` in C on the same model, replaying states taken from a PD walk,
so that it sees the same contacts and constraints as the loop it is compared
with. Figures are simulated seconds per wall-clock second (real-time factor)
and physics steps per second.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np

from metawalker.control.pd import PDController
from metawalker.sim.kernel import SimStatus
from metawalker.sim.machine import machine_info
from metawalker.sim.walker import DEFAULT_CONTROL_HZ, Walker
from metawalker.task.episode import Episode, run_episode
from metawalker.task.spec import EpisodeSpec


@contextlib.contextmanager
def one_core() -> Iterator[int | None]:
    """Pin this process to one CPU while the block runs (Linux); yields the CPU or ``None``."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    before = os.sched_getaffinity(0)
    cpu = max(before)
    os.sched_setaffinity(0, {cpu})
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, before)


def _walk_states(walker: Walker, seconds: float) -> tuple[list[np.ndarray], list[float]]:
    """States (full integration state) and motor torques along a PD walk."""
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    size = mujoco.mj_stateSize(walker.model, spec)
    pd = PDController(in_loop=False)
    walker.set_pd(None)
    obs = walker.reset()
    states, torques = [], []
    n = round(seconds * walker.control_hz)
    for _ in range(n):
        tau = pd.torque(obs)
        motor = -tau if walker.mirrored else tau
        state = np.empty(size)
        mujoco.mj_getState(walker.model, walker.data, state, spec)
        states.append(state)
        torques.append(motor)
        if walker.step(motor).status != SimStatus.RUNNING:
            obs = walker.reset()
    return states, torques


def replay_rate(walker: Walker, states: list[np.ndarray], torques: list[float], repeats: int = 3) -> float:
    """Physics steps per second of bare ``mj_step`` in C from each recorded state.

    Every state is restored, then advanced one control step with its torque;
    only the ``mj_step`` calls are timed.
    """
    m, d = walker.model, walker.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    n = walker.n_substeps
    best = 0.0
    for _ in range(repeats):
        elapsed = 0.0
        for state, tau in zip(states, torques, strict=True):
            mujoco.mj_setState(m, d, state, spec)
            d.ctrl[0] = tau
            t0 = time.perf_counter()
            mujoco.mj_step(m, d, n)
            elapsed += time.perf_counter() - t0
        best = max(best, len(states) * n / elapsed)
    walker.reset()
    return best


def raw_physics_rate(walker: Walker, seconds: float = 20.0, repeats: int = 3) -> float:
    """Physics steps per second of bare ``mj_step`` in C over the states of a PD walk."""
    states, torques = _walk_states(walker, seconds)
    return replay_rate(walker, states, torques, repeats)


def record_steps(walker: Walker, every: int = 1) -> tuple[list[np.ndarray], list[float]]:
    """Make ``walker`` record (state, motor torque) before every ``every``-th control step.

    Returns the two lists that fill up as the walker is stepped; for benchmarks only.
    """
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    size = mujoco.mj_stateSize(walker.model, spec)
    states: list[np.ndarray] = []
    torques: list[float] = []
    step = Walker.step
    count = [0]

    def recording_step(tau: float):
        if count[0] % every == 0:
            state = np.empty(size)
            mujoco.mj_getState(walker.model, walker.data, state, spec)
            states.append(state)
            limit = walker.torque_limit_nm
            torques.append(min(max(float(tau), -limit), limit))
        count[0] += 1
        return step(walker, tau)

    walker.step = recording_step  # type: ignore[method-assign]
    return states, torques


def pd_walk_rate(walker: Walker, seconds: float = 20.0, repeats: int = 3) -> float:
    """Simulated seconds per wall second of a PD walk through the episode loop.

    Meta's PD runs at its own rate inside the physics loop (the default
    :class:`PDController`); the episode loop runs at the walker's control rate.
    """
    spec = EpisodeSpec(
        control_hz=walker.control_hz,
        physics_dt_s=walker.physics.physics_dt_s,
        max_footsteps=10**9,
        episode_timeout_s=seconds,
    )
    episode = Episode(walker, spec)
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        s = run_episode(episode, PDController())
        best = max(best, s.time_s / (time.perf_counter() - t0))
    return best


def _pair_summary(ratios: list[float], target: float, cpu: int | None) -> dict[str, Any]:
    """The median and spread of interleaved pairs' ratios, the target, and where they were measured."""
    return {
        "ratio": float(np.median(ratios)),
        "ratio_min": float(min(ratios)),
        "ratio_max": float(max(ratios)),
        "target_ratio": target,
        "pinned_cpu": cpu,
        "machine": machine_info(),
    }


def bench_sim(
    control_hz: float = DEFAULT_CONTROL_HZ, seconds: float = 20.0, pairs: int = 21
) -> dict[str, Any]:
    """A PD walk's real-time factor against raw ``mj_step`` on its own states, one core.

    The walk (Meta's PD at its own rate in the physics loop, the episode loop at
    ``control_hz``) is first run once recording the physics state before every
    control step. Then the same walk (deterministic: the very same states) runs
    again, split into ``pairs`` blocks of control steps, and bare ``mj_step``
    replays each block's recorded states beside it, before or after it in
    turn: the two are interleaved in short alternating blocks, so a shared,
    noisy machine slows both alike. The ratio of each pair is reported, with
    the median and the spread.
    """
    if pairs < 1:
        raise ValueError(f"pairs must be >= 1, got {pairs}")
    with one_core() as cpu:
        recorder = Walker(control_hz=control_hz)
        pd_walk_rate(recorder, 1.0, 1)  # compile and warm caches
        dt = recorder.physics.physics_dt_s
        spec = EpisodeSpec(
            control_hz=control_hz, physics_dt_s=dt, max_footsteps=10**9, episode_timeout_s=seconds
        )
        states, torques = record_steps(recorder)
        run_episode(Episode(recorder, spec), PDController())
        n = len(states)
        if n < pairs:
            raise ValueError(f"{seconds:g} s of walk are {n} control steps, fewer than {pairs} pairs")
        bounds = [round(k * n / pairs) for k in range(pairs + 1)]
        replayer = Walker(control_hz=control_hz)
        walker = Walker(control_hz=control_hz)
        walk_rtfs: list[float] = []
        raw_rtfs: list[float] = [0.0] * pairs

        def raw_block(k: int) -> None:
            block = slice(bounds[k], bounds[k + 1])
            raw_rtfs[k] = replay_rate(replayer, states[block], torques[block], repeats=1) * dt

        clock = {"steps": -1, "block": 0, "t0": 0.0}

        def on_step(episode: Episode) -> None:
            clock["steps"] += 1
            k = clock["block"]
            if clock["steps"] == 0:  # after the reset: block 0 begins
                clock["t0"] = time.perf_counter()
                return
            if k < pairs and clock["steps"] == bounds[k + 1]:
                wall = time.perf_counter() - clock["t0"]
                walk_rtfs.append((bounds[k + 1] - bounds[k]) / control_hz / wall)
                if k % 2 == 0:
                    raw_block(k)  # after its walk block
                if k + 1 < pairs and (k + 1) % 2 == 1:
                    raw_block(k + 1)  # before its walk block
                clock["block"] = k + 1
                clock["t0"] = time.perf_counter()

        run_episode(Episode(walker, spec), PDController(), on_step=on_step)
    ratios = [w / r for w, r in zip(walk_rtfs, raw_rtfs, strict=True)]
    raw_rtf = float(np.median(raw_rtfs))
    return {
        "benchmark": "sim",
        "control_hz": control_hz,
        "pd_rate_hz": PDController().rate_hz,
        "physics_dt_s": dt,
        "simulated_seconds": seconds,
        "pairs": len(ratios),
        "ratios": ratios,
        "raw_mj_step_per_s": raw_rtf / dt,
        "raw_real_time_factor": raw_rtf,
        "raw_real_time_factors": raw_rtfs,
        "pd_walk_real_time_factor": float(np.median(walk_rtfs)),
        "pd_walk_real_time_factors": walk_rtfs,
        **_pair_summary(ratios, 0.9, cpu),
    }


def describe_sim(r: dict[str, Any]) -> str:
    """Human summary of :func:`bench_sim`."""
    return "\n".join(
        [
            f"raw mj_step          {r['raw_mj_step_per_s']:,.0f} steps/s "
            f"({r['raw_real_time_factor']:.1f}x real time at {r['physics_dt_s'] * 1e3:g} ms)",
            f"PD walk              {r['pd_walk_real_time_factor']:.1f}x real time (PD at "
            f"{r['pd_rate_hz']:g} Hz in the physics loop, episode loop at {r['control_hz']:g} Hz)",
            f"ratio                {r['ratio']:.1%} of raw physics, median of {r['pairs']} interleaved pairs "
            f"(spread {r['ratio_min']:.1%}-{r['ratio_max']:.1%}; target >= {r['target_ratio']:.0%})",
            f"machine              {r['machine']['cpu']}, one core",
        ]
    )


def bench_learn(
    control_hz: float = DEFAULT_CONTROL_HZ, seconds: float = 600.0, seed: int = 0, pairs: int = 21
) -> dict[str, Any]:
    """The learning loop's real-time factor against raw ``mj_step`` on the same work, one core.

    A learning session (walk problem, from scratch) is first run once recording
    the physics state before every control step. Then the same session
    (deterministic: the very same states) runs again in ``pairs`` blocks of
    ``seconds / pairs`` simulated seconds, and after each block bare ``mj_step``
    replays that block's recorded states: the two are interleaved in short
    alternating blocks, so a shared, noisy machine slows both alike. The
    ratio of each pair is reported, with the median and the spread. The
    agent alone (tile coding + Q(lambda) update) is timed on PD-walk states.
    """
    from metawalker.learning.qlambda import QLambdaAgent
    from metawalker.runs import RunConfig, Session, make_coder

    if pairs < 1:
        raise ValueError(f"pairs must be >= 1, got {pairs}")
    with one_core() as cpu:
        config = RunConfig(problem="walk", seed=seed, minutes=seconds / 60.0, control_hz=control_hz)

        def session() -> Session:
            return Session(config, QLambdaAgent(make_coder(config), config.learner, seed))

        session().learning_run()  # compile and warm caches
        recorded = session()
        states, torques = record_steps(recorded.episode.walker)
        block_s = seconds / pairs
        bounds = [0]  # control steps at the end of each block, known from the recorded session
        while recorded.learning_time_s < seconds:
            recorded.learning_run()
            if recorded.learning_time_s >= len(bounds) * block_s or recorded.learning_time_s >= seconds:
                bounds.append(len(states))
        timed = session()
        walker = timed.episode.walker
        ratios, loop_rtfs, raw_rtfs = [], [], []
        wall = 0.0

        def raw_block(k: int) -> float:
            block = slice(bounds[k], bounds[k + 1])
            return replay_rate(walker, states[block], torques[block], repeats=1) * walker.physics.physics_dt_s

        for k in range(len(bounds) - 1):
            raw_rtf = raw_block(k) if k % 2 else 0.0  # alternate which of the pair runs first
            t0 = time.perf_counter()
            while round(timed.learning_time_s * control_hz) < bounds[k + 1]:
                timed.learning_run()
            block_wall = time.perf_counter() - t0
            wall += block_wall
            if k % 2 == 0:
                raw_rtf = raw_block(k)
            loop_rtf = (bounds[k + 1] - bounds[k]) / control_hz / block_wall
            loop_rtfs.append(loop_rtf)
            raw_rtfs.append(raw_rtf)
            ratios.append(loop_rtf / raw_rtf)
        # The agent alone, on states from a PD walk (the range a learner visits).
        agent = QLambdaAgent(make_coder(config), config.learner, seed + 1)
        pd = PDController(in_loop=False)
        walker.set_pd(None)
        obs = walker.reset()
        obs_states = []
        for _ in range(2000):
            obs_states.append(obs.copy())
            if walker.step_symmetric(pd.torque(obs)).status != SimStatus.RUNNING:
                obs = walker.reset()
        agent.begin(obs_states[0], 0.05)
        t0 = time.perf_counter()
        for s in obs_states[1:]:
            agent.step(0.1, s, 0.05)
        agent_rate = (len(obs_states) - 1) / (time.perf_counter() - t0)
        walker.reset()
    steps = round(timed.learning_time_s * control_hz)
    raw_median = float(np.median(raw_rtfs)) / walker.physics.physics_dt_s
    return {
        "benchmark": "learn",
        "control_hz": control_hz,
        "physics_dt_s": walker.physics.physics_dt_s,
        "simulated_learning_s": timed.learning_time_s,
        "learning_runs": timed.learning_runs,
        "wall_s": wall,
        "pairs": len(ratios),
        "ratios": ratios,
        "learning_real_time_factor": float(np.median(loop_rtfs)),
        "learning_real_time_factors": loop_rtfs,
        "agent_updates_per_s_in_loop": steps / wall,
        "agent_updates_per_s_alone": agent_rate,
        "agent_us_per_update": 1e6 / agent_rate,
        "physics_us_per_control_step": 1e6 * walker.n_substeps / raw_median,
        "raw_mj_step_per_s": raw_median,
        "raw_real_time_factor": float(np.median(raw_rtfs)),
        "raw_real_time_factors": raw_rtfs,
        **_pair_summary(ratios, 0.95, cpu),
    }


def describe_learn(r: dict[str, Any]) -> str:
    """Human summary of :func:`bench_learn`."""
    return "\n".join(
        [
            f"learning loop at {r['control_hz']:g} Hz  {r['learning_real_time_factor']:.1f}x real time "
            f"({r['simulated_learning_s'] / 60:.1f} sim min, {r['learning_runs']} runs, "
            f"{r['wall_s']:.1f} s wall)",
            f"agent updates          {r['agent_updates_per_s_in_loop']:,.0f}/s in the loop; alone "
            f"{r['agent_us_per_update']:.1f} us each (physics {r['physics_us_per_control_step']:.0f} us per "
            "control step)",
            f"raw mj_step            {r['raw_mj_step_per_s']:,.0f} steps/s ({r['raw_real_time_factor']:.1f}x "
            "real time)",
            f"ratio                  {r['ratio']:.1%} of raw physics, median of {r['pairs']} interleaved "
            f"pairs (spread {r['ratio_min']:.1%}-{r['ratio_max']:.1%}; target >= "
            f"{r['target_ratio']:.0%})",
            f"machine                {r['machine']['cpu']}, one core",
        ]
    )
