"""Learning runs and test runs: the paper's protocol, and one complete learning session.

A *learning run* (an episode) starts from the paper's initial condition and
ends at 16 footsteps or a fall (both terminal), at a timeout *[choice]*
(truncated: the last transition bootstraps) or on a numerical blow-up (the
last transition is discarded). After every 20 learning runs a *test run* uses
the greedy policy without learning, from the same initial condition, and
records the learning time so far (simulated minutes of learning runs only),
footsteps, average hip speed, cost of transport and return. On a tiled floor
the tile heights are drawn anew before every run, learning or test.

With ``randomize`` (off by default) every learning run is on a robot drawn
anew from a set of :mod:`metawalker.task.perturbations` (domain
randomisation): the learner acts through the drawn delay and motor and learns
from what its noisy sensors read. Test runs stay on the nominal robot, so the
learning curve means what it means without it.

:func:`learn` runs a whole session and, given an output folder, writes
``config.json``, ``curve.csv``, ``policy.npz`` and ``summary.json`` there.
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metawalker import __version__
from metawalker.configtools import settings_rows, settings_table, to_dict
from metawalker.io.files import write_json_atomic, write_text_atomic
from metawalker.io.policyfile import Policy, save_policy
from metawalker.io.runconfig import OMITTED_AT_DEFAULT as OMITTED_AT_DEFAULT
from metawalker.io.runconfig import PRESETS as PRESETS
from metawalker.io.runconfig import RANDOMIZE as RANDOMIZE
from metawalker.io.runconfig import Preset as Preset
from metawalker.io.runconfig import RunConfig as RunConfig
from metawalker.io.runconfig import TerrainChange as TerrainChange
from metawalker.io.runconfig import expand_preset as expand_preset
from metawalker.learning.qlambda import LearnerParams, LearningController, QLambdaAgent, WeightInit
from metawalker.learning.tilecoding import TileCoder, TileCodingConfig
from metawalker.robot.terrain import TileTerrain, parse_terrain
from metawalker.sim.machine import run_platform
from metawalker.sim.walker import Walker
from metawalker.task.episode import Episode, EpisodeSummary, run_episode
from metawalker.task.perturbations import PerturbedEpisodes, condition
from metawalker.task.spec import (
    TaskSpec,
)


@dataclass(frozen=True)
class CurveColumn:
    """A column of ``curve.csv``: its name, type, the digits it is written with, and what a missing
    value (empty in the file, or the whole column in an older file) reads as.

    :param name: the header.
    :param kind: ``int``, ``float`` or ``str``.
    :param digits: decimals written (floats); ``None``: as is.
    :param optional: may be empty (written for ``None``) or absent (older files): read as ``missing``.
    :param missing: what an empty or absent optional value reads as.
    """

    name: str
    kind: type
    digits: int | None = None
    optional: bool = False
    missing: Any = None

    def write(self, value: Any) -> Any:
        """The value as written in the file."""
        if value is None:
            return ""
        return round(value, self.digits) if self.digits is not None else value

    def read(self, row: dict[str, str]) -> Any:
        """The typed value of a row read with ``csv.DictReader``."""
        text = row.get(self.name) if self.optional else row[self.name]
        if text is None or (self.optional and text == ""):
            return self.missing
        return self.kind(text)


CURVE = (
    CurveColumn("test", int),
    CurveColumn("learning_runs", int),
    CurveColumn("learning_time_min", float, 6),
    CurveColumn("footsteps", int),
    CurveColumn("hip_speed_mps", float, 6),
    CurveColumn("cost_of_transport", float, 6, optional=True),
    CurveColumn("return", float, 6),
    CurveColumn("test_time_s", float, 6, optional=True),
    CurveColumn("ended_by", str),
    CurveColumn("epsilon", float, 8, optional=True),
    CurveColumn("terrain", str, optional=True, missing=""),
    CurveColumn("positive_work_cot", float, 6, optional=True),
)
"""The columns of ``curve.csv``, one row per test run (``cost_of_transport`` from motor work
``|tau omega|``, ``positive_work_cot`` from positive work only): what writes the file and what
reads it (``metawalker.report.analysis.read_curve``)."""
CURVE_FIELDS = tuple(c.name for c in CURVE)
"""The header of ``curve.csv``."""


def read_curve_row(row: dict[str, str]) -> dict[str, Any]:
    """A ``curve.csv`` row (``csv.DictReader``'s) as typed values by column name."""
    return {c.name: c.read(row) for c in CURVE}


@dataclass
class TestResult:
    """One greedy test run (a row of the learning curve)."""

    test: int
    learning_runs: int
    learning_time_min: float
    footsteps: int
    hip_speed_mps: float
    cost_of_transport: float | None
    ret: float
    test_time_s: float
    ended_by: str
    epsilon: float
    terrain: str
    positive_work_cot: float | None = None

    def row(self) -> dict[str, Any]:
        """As a ``curve.csv`` row (:data:`CURVE`)."""
        values = {k: v for k, v in vars(self).items() if k != "ret"} | {"return": self.ret}
        return {c.name: c.write(values[c.name]) for c in CURVE}


@dataclass
class LearnResult:
    """What a learning session produced."""

    config: RunConfig
    agent: QLambdaAgent
    curve: list[TestResult]
    summary: dict[str, Any]
    learning_time_s: float
    learning_runs: int


def make_walker(config: TaskSpec, terrain: str | None = None) -> Walker:
    """The Walker of a task (on ``terrain`` instead of the task's own, if given)."""
    return config.walker(parse_terrain(terrain or config.terrain))


def make_episode(config: TaskSpec, terrain: str | None = None, *, scheme: bool = True) -> Episode:
    """An :class:`Episode` of the task on a new Walker; ``scheme=False`` pays no rewards."""
    return Episode(make_walker(config, terrain), config, config.scheme() if scheme else None)


def make_coder(config: RunConfig) -> TileCoder:
    """The tile coder of a learning session (seeded from the session's seed)."""
    return TileCoder(config.tiles, config.actions(), seed=config.seed)


def check_coder_fits(coder: TileCoder, config: RunConfig) -> None:
    """Raise ``ValueError`` unless ``coder`` (a loaded policy's) codes the tiles and torques
    that ``config`` asks for: the weights index tiles of that coder, so a session that
    continues them must keep its ranges, tile counts and actions."""
    if coder.config != config.tiles:
        raise ValueError(
            "the policy's tile coding differs from the session's (tiles: the policy has "
            f"{to_dict(coder.config)}, the session {to_dict(config.tiles)})"
        )
    actions = config.actions()
    if coder.actions.shape != actions.shape or not np.array_equal(coder.actions, actions):
        raise ValueError(
            f"the policy's {coder.actions.size} torques span [{coder.actions.min():g}, "
            f"{coder.actions.max():g}] N m, the session's {actions.size} span [{actions.min():g}, "
            f"{actions.max():g}] N m: its weights belong to its own torques (keep the policy's "
            f"--torque-limit-nm {coder.actions.max():g})"
        )


class Session:
    """A running learning session: its episode, the learner, clocks and floors.

    :param config: the session.
    :param agent: the learner.
    :param learning_time_s: learning time already behind the agent (s).
    :param learning_runs: learning runs already behind it.
    """

    def __init__(
        self, config: RunConfig, agent: QLambdaAgent, learning_time_s: float = 0.0, learning_runs: int = 0
    ) -> None:
        self.config = config
        self.agent = agent
        inner_pd = config.inner_pd()
        extras = config.state_extras
        self.learner = LearningController(agent, 1.0 / config.control_hz, learning_time_s, inner_pd, extras)
        self.greedy = agent.greedy_controller(inner_pd=inner_pd, state_extras=extras)
        self.learning_runs = learning_runs
        self.terrain_spec = config.terrain
        self.episode = make_episode(config)
        seeds = np.random.SeedSequence([config.seed, 0x7E44A1]).spawn(2)
        self._floor_rng = np.random.default_rng(seeds[0])
        self._test_floor_rng = np.random.default_rng(seeds[1])
        self._changes = sorted(config.terrain_changes, key=lambda c: c.at_minutes)
        self._robots: PerturbedEpisodes | None = None
        if config.randomize != "none":
            self._robots = PerturbedEpisodes(config, condition(config.randomize), config.scheme())
            self._robot_rng = np.random.default_rng(np.random.SeedSequence([config.seed, 0xD0A1]))

    @property
    def learning_time_s(self) -> float:
        """Simulated learning time so far (s), test runs not counted."""
        return self.learner.learning_time_s

    @property
    def blowups(self) -> int:
        """Learning runs ended by a numerical blow-up."""
        return self.learner.blowups

    def _apply_terrain_changes(self) -> None:
        while self._changes and self.learning_time_s >= 60.0 * self._changes[0].at_minutes:
            change = self._changes.pop(0)
            self.terrain_spec = change.terrain
            self.episode = make_episode(self.config, change.terrain)

    def _new_floor(self, rng: np.random.Generator) -> None:
        walker = self.episode.walker
        if isinstance(walker.terrain, TileTerrain):
            walker.set_tile_heights(walker.terrain.draw_heights(rng))

    def learning_run(self) -> EpisodeSummary:
        """One learning run (an episode with learning from every step)."""
        self._apply_terrain_changes()
        robots = self._robots
        if robots is None:
            self._new_floor(self._floor_rng)
            summary = run_episode(self.episode, self.learner)
        else:
            summary = robots.run(self.learner, robots.draw(self._robot_rng), self._robot_rng)
        self.learning_runs += 1
        return summary

    def test_run(self, index: int) -> TestResult:
        """One greedy test run without learning."""
        self._new_floor(self._test_floor_rng)
        s = run_episode(self.episode, self.greedy)
        return test_result(self.config, s, index, self.learning_runs, self.learning_time_s, self.terrain_spec)


def test_result(
    config: RunConfig,
    s: EpisodeSummary,
    index: int,
    learning_runs: int,
    learning_time_s: float,
    terrain: str,
    epsilon: float | None = None,
) -> TestResult:
    """A learning-curve row from a test episode's summary."""
    return TestResult(
        test=index,
        learning_runs=learning_runs,
        learning_time_min=learning_time_s / 60.0,
        footsteps=s.footsteps,
        hip_speed_mps=s.hip_speed_mps,
        cost_of_transport=s.cost_of_transport,
        ret=s.ret,
        test_time_s=s.time_s,
        ended_by=s.ended_by,
        epsilon=config.learner.epsilon_at(learning_time_s) if epsilon is None else epsilon,
        terrain=terrain,
        positive_work_cot=s.positive_work_cost_of_transport,
    )


@dataclass(frozen=True)
class Continuation:
    """A session that continues a policy's learning (``metawalker learn --from``): the policy's
    config with the caller's settings over it, and what :func:`learn` takes to go on from its weights.

    :param config: the session (the policy's settings, then the overrides).
    :param policy: the policy it continues.
    :param source: where the policy came from (a path), for the record.
    """

    config: RunConfig
    policy: Policy
    source: str

    @classmethod
    def from_policy(cls, policy: Policy, overrides: dict[str, Any], source: str = "") -> Continuation:
        """Continue ``policy`` with ``overrides`` (``RunConfig`` settings, e.g. ``{"minutes": 30}``).

        ``ConfigError`` for a bad setting; ``ValueError`` when the settings change the tile coder
        (its ranges, tiles or actions: the weights index that coder's tiles).
        """
        config = RunConfig.from_dict(
            RunConfig.from_dict(policy.config, "policy.config").to_dict() | overrides, "learn"
        )
        check_coder_fits(policy.coder, config)
        return cls(config, policy, source)

    @property
    def learning_time_s(self) -> float:
        """Learning time behind the policy's weights (s)."""
        return float(self.policy.metadata.get("learning_time_s", 0.0))

    @property
    def name(self) -> str:
        """A folder name: the problem, the seed and the learning time the session ends at."""
        total = self.learning_time_s / 60.0 + self.config.minutes
        return f"{self.config.problem}-seed{self.config.seed}-" + (
            f"{round(total)}min" if total >= 1.0 else f"{total:.2g}min"
        )

    def learn_options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`learn` that continue the weights, their tiles and their history."""
        meta = self.policy.metadata
        return {
            "initial_weights": self.policy.weights,
            "weights_init": self.policy.init,
            "initial_learning_time_s": self.learning_time_s,
            "initial_learning_runs": int(meta.get("learning_runs", 0)),
            "origin": {
                "policy": self.source,
                "checksum": meta["checksum"],
                "learning_time_s": self.learning_time_s,
            },
            "coder": self.policy.coder,
        }

    def learn(self, **options: Any) -> LearnResult:
        """:func:`learn` this session from the policy's weights; ``options``: ``out_dir``, ``progress``."""
        return learn(self.config, **self.learn_options(), **options)


def learn(
    config: RunConfig,
    *,
    initial_weights: np.ndarray | None = None,
    weights_init: WeightInit | None = None,
    initial_learning_time_s: float = 0.0,
    initial_learning_runs: int = 0,
    out_dir: str | Path | None = None,
    progress: Callable[[float, TestResult | None], None] | None = None,
    origin: dict[str, Any] | None = None,
    coder: TileCoder | None = None,
) -> LearnResult:
    """Run one learning session: ``config.minutes`` simulated minutes of learning runs.

    :param config: the session.
    :param initial_weights: continue from these weights (a loaded policy).
    :param weights_init: the recipe of the table ``initial_weights`` grew from
        (the policy's ``init``), so the new policy file stores only what differs.
    :param initial_learning_time_s: learning time already behind those weights (s);
        exploration continues to decay from there.
    :param initial_learning_runs: learning runs already behind them.
    :param out_dir: write config, curve, policy and summary here (atomically).
    :param progress: called after every learning run with the learning time in
        minutes and the latest test result (or ``None``).
    :param origin: where the initial weights came from (recorded in the summary).
    :param coder: the tile coder ``initial_weights`` were learned with (a loaded policy's
        ``coder``): continued weights keep their tiles whatever ``config.seed`` is. Default:
        the session's own (:func:`make_coder`).

    Ctrl-C stops the session cleanly: what was learned is kept and written.
    """
    if coder is None:
        coder = make_coder(config)
    else:
        check_coder_fits(coder, config)
    agent = QLambdaAgent(coder, config.learner, config.seed, weights=initial_weights, init=weights_init)
    session = Session(config, agent, initial_learning_time_s, initial_learning_runs)
    end_s = initial_learning_time_s + 60.0 * config.minutes
    curve: list[TestResult] = []
    interrupted = False
    wall0 = time.perf_counter()
    runs_this_session = 0
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(
            out / "config.json", {"run": config.to_dict(), "metawalker": __version__, "from": origin}
        )
    try:
        while session.learning_time_s < end_s:
            session.learning_run()
            runs_this_session += 1
            latest = None
            if runs_this_session % config.test_every == 0:
                latest = session.test_run(len(curve))
                curve.append(latest)
            if progress is not None:
                progress(session.learning_time_s / 60.0, latest)
    except KeyboardInterrupt:
        interrupted = True
    if not curve or curve[-1].learning_runs != session.learning_runs:
        # A closing test run, so the summary describes the final policy.
        curve.append(session.test_run(len(curve)))
    wall = time.perf_counter() - wall0
    summary = summarize(
        config,
        curve,
        session.learning_time_s,
        session.learning_runs,
        wall,
        interrupted=interrupted,
        origin=origin,
        blowups=session.blowups,
    )
    result = LearnResult(config, agent, curve, summary, session.learning_time_s, session.learning_runs)
    if out_dir is not None:
        out = Path(out_dir)
        write_text_atomic(out / "curve.csv", curve_csv(curve))
        save_policy(
            out / "policy.npz",
            agent,
            config.to_dict(),
            learning_time_s=session.learning_time_s,
            learning_runs=session.learning_runs,
            summary=summary,
        )
        write_json_atomic(out / "summary.json", summary)
    return result


def first_walk_minutes(curve: list[TestResult], footsteps: int) -> float | None:
    """Learning time (min) at the first test run with ``footsteps`` footsteps, or ``None``."""
    for row in curve:
        if row.footsteps >= footsteps:
            return row.learning_time_min
    return None


def summarize(
    config: RunConfig,
    curve: list[TestResult],
    learning_time_s: float,
    learning_runs: int,
    wall_s: float,
    *,
    interrupted: bool = False,
    origin: dict[str, Any] | None = None,
    blowups: int = 0,
) -> dict[str, Any]:
    """The summary of a learning session (``summary.json``), whatever the learner."""
    final = curve[-1]
    walking = [r for r in curve if r.footsteps >= config.max_footsteps]
    speeds = [r.hip_speed_mps for r in walking]
    cots = [r.cost_of_transport for r in walking if r.cost_of_transport is not None]
    changed = {k: v for k, v in config.to_dict().items() if k in OMITTED_AT_DEFAULT}
    return changed | {
        "problem": config.problem,
        "seed": config.seed,
        "terrain": config.terrain,
        "control_hz": config.control_hz,
        "minutes": config.minutes,
        "learning_time_min": learning_time_s / 60.0,
        "learning_runs": learning_runs,
        "test_runs": len(curve),
        "first_walk_minutes": first_walk_minutes(curve, config.max_footsteps),
        "final": {
            "footsteps": final.footsteps,
            "hip_speed_mps": final.hip_speed_mps,
            "cost_of_transport": final.cost_of_transport,
            "return": final.ret,
            "ended_by": final.ended_by,
        },
        "walking_tests": len(walking),
        "best_hip_speed_mps": max(speeds) if speeds else None,
        "best_cost_of_transport": min(cots) if cots else None,
        "blowups": blowups,
        "wall_time_s": wall_s,
        "real_time_factor": learning_time_s / wall_s if wall_s > 0 else None,
        "interrupted": interrupted,
        "from": origin,
        "metawalker": __version__,
        "platform": run_platform(),
    }


def curve_csv(curve: list[TestResult]) -> str:
    """The learning curve as CSV text."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(CURVE_FIELDS), lineterminator="\n")
    writer.writeheader()
    for row in curve:
        writer.writerow(row.row())
    return buf.getvalue()


def settings_reference() -> list[dict[str, Any]]:
    """Every run setting, declared once in the run configuration's dataclasses: ``{"key", "default",
    "unit", "range", "doc"}`` each (``range``: the declared range as text, ``""`` where a setting
    declares none), a nested table's keys dotted (``learner.alpha``), in declaration order.

    The key is what a TOML ``[run]`` table, ``metawalker learn --set KEY=VALUE`` and the policy
    file's config take; ``docs/settings.md`` is this list (``tests/test_settings.py`` checks it).
    """
    rows = settings_rows(RunConfig, instance=RunConfig())
    nested = {"learner": LearnerParams, "tiles": TileCodingConfig}
    at = next(i for i, r in enumerate(rows) if r["key"] == "randomize")  # where the tables sit
    tables = [row for name, cls in nested.items() for row in settings_rows(cls, f"{name}.")]
    return [*rows[:at], *tables, *rows[at:]]


def settings_markdown() -> str:
    """:func:`settings_reference` as the Markdown table of ``docs/settings.md``."""
    return settings_table(settings_reference())


__all__ = [
    "CURVE",
    "PRESETS",
    "Continuation",
    "CurveColumn",
    "LearnResult",
    "Preset",
    "RunConfig",
    "Session",
    "TerrainChange",
    "TestResult",
    "learn",
    "make_episode",
    "make_walker",
    "read_curve_row",
    "settings_markdown",
    "settings_reference",
]
