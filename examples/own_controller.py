"""Your own controller and your own learner on Meta, through the Controller protocol.

A controller is any object with a ``name``, ``reset(obs)``, ``torque(obs)``
(hip torque in N m, positive swinging the swing leg forward; the Walker
mirrors it onto the motor) and ``observe(reward, obs, outcome)``; ``obs`` is
the stance/swing state, indexed by the names of
``metawalker.robot.logic.STATE_LAYOUT`` (rad, rad/s). A learner learns in
``observe``: ``outcome`` is ``None`` while the episode goes on, else what
ended it (``outcome.terminal``, ``outcome.bootstraps``,
``outcome.discards_last`` say how to treat the last transition).

Run the controller from the command line::

    metawalker simulate --controller examples/own_controller.py:LeadController --duration 20

and the learner from Python::

    python examples/own_controller.py --episodes 20
"""

from __future__ import annotations

import argparse

import numpy as np

from metawalker.robot.logic import STANCE_THIGH, STANCE_THIGH_RATE, SWING_THIGH, SWING_THIGH_RATE
from metawalker.runs import RunConfig, make_episode
from metawalker.task import Outcome, run_episode


class LeadController:
    """Hold the swing thigh ``reference_rad`` ahead of the stance thigh, sampled once per control
    step (25 Hz): a PD on the angle between the thighs, the law of Meta's own controller."""

    name = "lead-pd"
    inner_pd = None  # the torque is held for the control step (no law in the physics loop)

    def __init__(self, kp: float = 20.0, kd: float = 3.0, reference_rad: float = 0.6, limit: float = 8.0):
        self.kp, self.kd, self.reference_rad, self.limit = kp, kd, reference_rad, limit

    def reset(self, obs: np.ndarray) -> None:
        """Nothing to remember between episodes."""

    def torque(self, obs: np.ndarray) -> float:
        """PD torque (N m) on the swing thigh's lead over the stance thigh, clipped to the motor's limit."""
        # Absolute angles are positive with the hip ahead of the foot, so the swing thigh leads
        # the stance thigh by stance - swing (rad).
        lead = obs[STANCE_THIGH] - obs[SWING_THIGH]
        lead_rate = obs[STANCE_THIGH_RATE] - obs[SWING_THIGH_RATE]
        tau = self.kp * (self.reference_rad - lead) - self.kd * lead_rate
        return float(np.clip(tau, -self.limit, self.limit))

    def observe(self, reward: float, obs: np.ndarray, outcome: Outcome | None) -> None:
        """A fixed controller learns nothing."""


class ReferenceSearch(LeadController):
    """A learner: a (1+1) random search over the lead's reference angle, one candidate per episode,
    kept when its episode's return beats the best so far. Seeded: one seed, one result."""

    name = "reference-search"

    def __init__(self, seed: int = 0, step_rad: float = 0.05) -> None:
        super().__init__()
        self.rng = np.random.default_rng(seed)
        self.step_rad = step_rad
        self.best_rad, self.best_return = self.reference_rad, -np.inf
        self.episode_return = 0.0

    def reset(self, obs: np.ndarray) -> None:
        """Try a candidate reference near the best one for this episode."""
        self.episode_return = 0.0
        self.reference_rad = self.best_rad + self.step_rad * float(self.rng.standard_normal())

    def observe(self, reward: float, obs: np.ndarray, outcome: Outcome | None) -> None:
        """Sum the rewards; at the episode's end keep the candidate if it did better."""
        if outcome is not None and outcome.discards_last:
            return  # the simulation failed: nothing to learn from this step
        self.episode_return += reward
        if outcome is not None and self.episode_return > self.best_return:
            self.best_rad, self.best_return = self.reference_rad, self.episode_return


def search(episodes: int = 20, problem: str = "speed", seed: int = 0) -> list[tuple[float, float, str]]:
    """Run :class:`ReferenceSearch` for ``episodes`` episodes of ``problem``; per episode the
    candidate reference (rad), the return and what ended it."""
    episode = make_episode(RunConfig(problem=problem, seed=seed))
    learner = ReferenceSearch(seed)
    out = []
    for _ in range(episodes):
        summary = run_episode(episode, learner)
        out.append((learner.reference_rad, summary.ret, summary.ended_by))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="episodes of the search (default 20)")
    parser.add_argument("--problem", default="speed", help="walk, cot, speed or speed_cot (default speed)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    args = parser.parse_args()
    for k, (ref, ret, ended_by) in enumerate(search(args.episodes, args.problem, args.seed)):
        print(f"episode {k:3d}  reference {ref:+.3f} rad  return {ret:9.2f}  ended by {ended_by}")


if __name__ == "__main__":
    main()
