"""Today's deep RL on Meta: Stable-Baselines3's PPO and SAC through the Gymnasium environment.

Each algorithm learns on ``metawalker/Meta-v0`` with the paper's symmetric
observation and swing-leg torque, the same trainer (reward scheme), the same
initial condition and episode ends (16 footsteps, falls, the timeout), and the
same budget of simulated learning time as Q(lambda). The protocol matches the
Q(lambda) runs too: a deterministic (greedy) test run on a separate
environment after every 20 training episodes, recorded in the same
``curve.csv`` and ``summary.json`` format, so one report reads both.

Needs the ``deeprl`` extra (``pip install 'metawalker[deeprl]'``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from metawalker import __version__
from metawalker.envs.meta import MetaEnv
from metawalker.learning.runs import (
    RunConfig,
    TestResult,
    curve_csv,
    summarize,
    write_json_atomic,
    write_text_atomic,
)

ALGORITHMS = ("ppo", "sac")


def _require_sb3() -> Any:
    try:
        import stable_baselines3
        import torch
    except ImportError:
        raise RuntimeError(
            "deep RL baselines need Stable-Baselines3 and PyTorch: pip install 'metawalker[deeprl]'"
        ) from None
    torch.set_num_threads(1)
    return stable_baselines3


def make_env(config: RunConfig) -> Any:
    """The Gymnasium environment of a run, actions rescaled to [-1, 1] for the deep RL policies."""
    from gymnasium.wrappers import RescaleAction

    env = MetaEnv(
        problem=config.problem,
        terrain=config.terrain,
        control_hz=config.control_hz,
        physics_dt_s=config.physics_dt_s,
        observation="symmetric",
        max_footsteps=config.max_footsteps,
        time_limit_s=config.episode_timeout_s,
        walk_footstep_reward=config.walk_footstep_reward,
        torque_limit_nm=config.learner.torque_limit_nm,
    )
    return RescaleAction(env, np.float32(-1.0), np.float32(1.0))


def test_episode(
    model: Any, env: Any, config: RunConfig, index: int, learning_time_s: float, episodes: int
) -> TestResult:
    """One deterministic episode without learning (the paper's test run)."""
    obs, _ = env.reset(seed=0)
    ret, info, ended_by = 0.0, {}, "footsteps"
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, terminated, truncated, info = env.step(action)
        ret += float(r)
        if terminated or truncated:
            ended_by = info["event"] or "footsteps"
            break
    cot = info["cost_of_transport"]
    return TestResult(
        test=index,
        learning_runs=episodes,
        learning_time_min=learning_time_s / 60.0,
        footsteps=info["footsteps"],
        hip_speed_mps=info["average_speed_mps"],
        cost_of_transport=None if math.isinf(cot) else cot,
        ret=ret,
        test_time_s=info["time_s"],
        ended_by=ended_by,
        epsilon=0.0,
        terrain=config.terrain,
    )


def learn_deeprl(config: RunConfig, algo: str, out_dir: Path) -> dict[str, Any]:
    """Train ``algo`` (``ppo`` or ``sac``) for ``config.minutes`` simulated minutes; write the run's files."""
    sb3 = _require_sb3()
    from stable_baselines3.common.callbacks import BaseCallback

    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}: use one of {', '.join(ALGORITHMS)}")
    env, eval_env = make_env(config), make_env(config)
    dt = 1.0 / config.control_hz
    total_steps = round(config.minutes * 60.0 * config.control_hz)
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC}[algo]
    model = cls("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0)
    curve: list[TestResult] = []

    class Tester(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.episodes = 0

        def _on_step(self) -> bool:
            for done in self.locals["dones"]:
                if done:
                    self.episodes += 1
                    if self.episodes % config.test_every == 0:
                        curve.append(
                            test_episode(
                                self.model,
                                eval_env,
                                config,
                                len(curve),
                                self.num_timesteps * dt,
                                self.episodes,
                            )
                        )
            return True

    tester = Tester()
    t0 = time.perf_counter()
    model.learn(total_timesteps=total_steps, callback=tester)
    wall = time.perf_counter() - t0
    learning_time_s = model.num_timesteps * dt
    if not curve or curve[-1].learning_runs != tester.episodes:
        curve.append(test_episode(model, eval_env, config, len(curve), learning_time_s, tester.episodes))
    summary = summarize(config, curve, learning_time_s, tester.episodes, wall) | {
        "algorithm": algo,
        "stable_baselines3": sb3.__version__,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        out_dir / "config.json", {"run": config.to_dict(), "algorithm": algo, "metawalker": __version__}
    )
    write_text_atomic(out_dir / "curve.csv", curve_csv(curve))
    write_json_atomic(out_dir / "summary.json", summary)
    return summary
