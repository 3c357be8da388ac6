"""The task: what an episode of Meta is, between the robot and every controller or learner.

One room owns it (dm_control's Physics / Task split): the episode's settings
(:class:`EpisodeSpec`, :class:`TaskSpec`), the reward schemes of the paper's
optimization problems (:mod:`metawalker.task.rewards`), what ends an episode
(:class:`Outcome`, each saying whether its last transition bootstraps) and the
one episode loop (:class:`Episode`, :func:`run_episode`) that the PD
evaluation, the learner's learning and test runs, the Gymnasium environment and
the deep RL test episodes all use.

The names below are imported on first use, so that the settings, outcomes and
reward schemes (which need no simulator) import without MuJoCo: the on-board
runtime uses them on the robot.
"""

from __future__ import annotations

from metawalker.configtools import lazy_exports

_HOME = {
    "Controller": "episode",
    "Episode": "episode",
    "EpisodeSummary": "episode",
    "run_episode": "episode",
    "use_controller": "episode",
    "PROBLEMS": "rewards",
    "RewardScheme": "rewards",
    "reward_scheme": "rewards",
    "EpisodeSpec": "spec",
    "Outcome": "spec",
    "TaskSpec": "spec",
    "require_terrain": "spec",
    "setting_docs": "spec",
}


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())


__all__ = [  # imported on first use (__getattr__)
    "PROBLEMS",
    "Controller",
    "Episode",
    "EpisodeSpec",
    "EpisodeSummary",
    "Outcome",
    "RewardScheme",
    "TaskSpec",
    "require_terrain",
    "reward_scheme",
    "run_episode",
    "setting_docs",
    "use_controller",
]
