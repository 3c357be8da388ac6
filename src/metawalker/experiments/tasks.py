"""Tasks: the unit of work of a sweep, and how one is executed.

An experiment expands into tasks. A task is fully described by its kind, its
:class:`RunConfig` and a few parameters; its ``run_id`` is derived from that
content, so two experiments that need the same run (Fig. 5 and Table II) share
it, and a rerun recognises what is already done.

Kinds:

* ``learn``: a learning session (:func:`metawalker.runs.learn`).
* ``learn_eval``: a learning session on tiles, then the final policy tested
  greedily on ``eval_floors`` fixed random floors (``evaluation.json``).
* ``pd_eval``: Meta's PD controller on those same floors (no learning).
* ``deeprl``: a Stable-Baselines3 learner (``params["algo"]``) on the Gymnasium
  environment, with the same budget and test protocol.

:func:`execute_task` writes a task's files into a folder; the sweep moves the
folder into place atomically.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from metawalker import __version__
from metawalker.control.pd import PDController
from metawalker.io.files import write_json_atomic
from metawalker.io.policyfile import load_policy
from metawalker.robot.terrain import TileTerrain
from metawalker.runs import RunConfig, learn, make_episode
from metawalker.sim.machine import run_platform
from metawalker.task.episode import Controller, run_episode


@dataclass(frozen=True)
class Task:
    """One unit of work.

    :param kind: ``learn``, ``learn_eval`` or ``pd_eval``.
    :param config: the learning session (for ``pd_eval``: the walker settings).
    :param params: kind-specific parameters (evaluation floors), JSON-ready.
    :param label: a readable prefix of the run id.
    """

    kind: str
    config: RunConfig
    params: dict[str, Any] = field(default_factory=dict)
    label: str = ""

    @property
    def run_id(self) -> str:
        """Content-derived identifier: the same work always gets the same id."""
        body = json.dumps(
            {"kind": self.kind, "config": self.config.to_dict(), "params": self.params}, sort_keys=True
        )
        digest = hashlib.sha256(body.encode()).hexdigest()[:10]
        return f"{self.label or self.kind}-{digest}"

    @property
    def cost_minutes(self) -> float:
        """Simulated minutes of work (for progress and scheduling)."""
        if self.kind == "pd_eval":
            return 0.1 * self.params.get("eval_floors", 1) / 20.0
        return self.config.minutes

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (written as ``task.json`` next to the results)."""
        return {
            "run_id": self.run_id,
            "kind": self.kind,
            "label": self.label,
            "params": self.params,
            "config": self.config.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Task:
        """Inverse of :meth:`to_dict`."""
        return cls(
            kind=data["kind"],
            config=RunConfig.from_dict(data["config"], "task.config"),
            params=dict(data.get("params", {})),
            label=data.get("label", ""),
        )


def evaluation_floors(height_m: float, n_floors: int, seed: int, start: int = 0) -> list[np.ndarray]:
    """The fixed random floors a robustness evaluation uses (tile heights, m): floors ``start`` to
    ``n_floors - 1`` of ``seed`` (each drawn from its own index, so any range is a part of the whole)."""
    terrain = TileTerrain(height_m)
    return [terrain.draw_heights(np.random.default_rng([seed, k])) for k in range(start, n_floors)]


FLOOR_MEASURES = ("footsteps", "ended_by", "hip_speed_mps", "cost_of_transport")
"""What an evaluation records of each floor's walk (``EpisodeSummary.to_dict``'s keys)."""


def evaluate_on_floors(
    controller: Controller, config: RunConfig, height_m: float, n_floors: int, seed: int, start: int = 0
) -> dict[str, Any]:
    """Run ``controller`` greedily on evaluation floors ``start`` to ``n_floors - 1``; count
    16-footstep successes (``floors``: how many floors that is)."""
    episode = make_episode(config, TileTerrain(height_m).spec(), scheme=False)
    results = []
    for heights in evaluation_floors(height_m, n_floors, seed, start):
        episode.walker.set_tile_heights(heights)
        s = run_episode(episode, controller)
        results.append(s.to_dict(FLOOR_MEASURES))
    return floors_result(height_m, seed, results, config.max_footsteps, config.motor_lag_ms)


def floors_result(
    height_m: float, seed: int, runs: list[dict[str, Any]], max_footsteps: int, motor_lag_ms: float = 0.0
) -> dict[str, Any]:
    """An evaluation's record from its runs, one per floor in order (``evaluation.json``'s form);
    ``motor_lag_ms``, the actuator's lag the walks had, is recorded when not 0."""
    successes = sum(r["footsteps"] >= max_footsteps for r in runs)
    return {
        "height_cm": height_m * 100.0,
        "floors": len(runs),
        "eval_seed": seed,
        "successes": successes,
        "success_rate": successes / len(runs) if runs else 0.0,
        "runs": runs,
    } | ({"motor_lag_ms": motor_lag_ms} if motor_lag_ms else {})


def evaluated_controller(task: Task, folder: Path) -> Controller:
    """The controller a ``learn_eval`` (its final policy, greedy) or ``pd_eval`` (Meta's PD) task tests."""
    if task.kind == "learn_eval":
        return load_policy(folder / "policy.npz").greedy_controller()
    if task.kind == "pd_eval":
        return PDController()
    raise ValueError(f"a {task.kind!r} task tests no controller on floors")


def execute_task(task: Task, folder: Path) -> None:
    """Do ``task``, writing its files (``task.json`` last) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if task.kind in ("learn", "learn_eval"):
        learn(task.config, out_dir=folder)
    if task.kind in ("learn_eval", "pd_eval"):
        learned = task.kind == "learn_eval"
        ev = evaluate_on_floors(
            evaluated_controller(task, folder),
            task.config,
            task.params["height_cm"] / 100.0,
            task.params["eval_floors"],
            task.params["eval_seed"],
        )
        write_json_atomic(folder / "evaluation.json", ev | {"controller": "learned" if learned else "pd"})
    elif task.kind == "deeprl":
        from metawalker.experiments.deeprl import learn_deeprl

        learn_deeprl(task.config, task.params["algo"], folder)
    elif task.kind != "learn":
        raise ValueError(f"unknown task kind {task.kind!r}")
    wall = time.perf_counter() - t0
    write_json_atomic(
        folder / "task.json",
        task.to_dict() | {"wall_time_s": wall, "metawalker": __version__, "platform": run_platform()},
    )
