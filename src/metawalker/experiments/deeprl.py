"""Today's deep RL on Meta: Stable-Baselines3's PPO and SAC through the Gymnasium environment.

Each algorithm learns on ``metawalker/Meta-v1`` with the paper's symmetric
observation and swing-leg torque, the same trainer (reward scheme), the same
initial condition and episode ends (16 footsteps, falls, the timeout), and the
same budget of simulated learning time as Q(lambda). The protocol matches the
Q(lambda) runs too: a deterministic (greedy) test run on a separate
environment after every 20 training episodes, recorded in the same
``curve.csv`` and ``summary.json`` format, so one report reads both.

Needs the ``deeprl`` extra (``pip install 'metawalker[deeprl]'``).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from metawalker import __version__
from metawalker.envs.meta import MetaEnv
from metawalker.io.files import write_json_atomic, write_text_atomic
from metawalker.runs import RunConfig, TestResult, curve_csv, make_episode, summarize, test_result
from metawalker.task.episode import run_episode
from metawalker.task.spec import Outcome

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

    env = MetaEnv(**config.task_kwargs(), observation="symmetric")
    return RescaleAction(env, np.float32(-1.0), np.float32(1.0))


class PolicyController:
    """A Stable-Baselines3 policy as a controller of the episode loop (deterministic actions).

    :param model: the SB3 model (its actions in [-1, 1], the env's rescaled torques).
    :param torque_limit_nm: the torque of action +1 (N m).
    """

    name = "deeprl"
    inner_pd = None

    def __init__(self, model: Any, torque_limit_nm: float) -> None:
        self.model = model
        self.limit = torque_limit_nm

    def reset(self, obs: np.ndarray) -> None:
        """Nothing to remember between episodes."""

    def torque(self, obs: np.ndarray) -> float:
        """Swing-leg hip torque (N m) of the policy's deterministic action."""
        action, _ = self.model.predict(obs.copy(), deterministic=True)
        return float(np.clip(np.asarray(action).reshape(-1)[0], -1.0, 1.0)) * self.limit

    def observe(self, reward: float, obs: np.ndarray, outcome: Outcome | None) -> None:
        """Tests do not learn."""


def test_episode(
    model: Any, config: RunConfig, index: int, learning_time_s: float, episodes: int
) -> TestResult:
    """One deterministic episode without learning (the paper's test run), on the task's episode loop."""
    episode = make_episode(config)
    walker = episode.walker
    if hasattr(walker.terrain, "draw_heights"):
        walker.set_tile_heights(walker.terrain.draw_heights(np.random.default_rng(0)))
    s = run_episode(episode, PolicyController(model, config.torque_limit_nm))
    return test_result(config, s, index, episodes, learning_time_s, config.terrain, epsilon=0.0)


def learn_deeprl(config: RunConfig, algo: str, out_dir: Path) -> dict[str, Any]:
    """Train ``algo`` (``ppo`` or ``sac``) for ``config.minutes`` simulated minutes; write the run's files."""
    sb3 = _require_sb3()
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}: use one of {', '.join(ALGORITHMS)}")
    env = make_env(config)
    dt = 1.0 / config.control_hz
    total_steps = round(config.minutes * 60.0 * config.control_hz)
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC}[algo]
    model = cls("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0)
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in the temp folder per run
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
        curve.append(test_episode(model, config, len(curve), learning_time_s, tester.episodes))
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
