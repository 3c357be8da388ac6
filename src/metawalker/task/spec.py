"""The settings of an episode, declared once (the outcomes that end one are the rulebook's,
:mod:`metawalker.robot.ends`, re-exported here).

Every run setting that the learner, the Gymnasium environment and the command
line share is a field of :class:`EpisodeSpec` or :class:`TaskSpec`, declared
with :func:`setting`: its default, its unit and a one-line doc. ``RunConfig``
(the learner's session) inherits these fields, so they are its TOML keys too;
``MetaEnv`` takes them as keyword arguments under the same names, and the CLI
builds its options from them (``--control-hz``, ``--max-footsteps``, ...). A
new setting is added here, and a test checks that every place derives from it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from metawalker.configtools import FieldError
from metawalker.robot.ends import FLOOR_END_MARGIN_M as FLOOR_END_MARGIN_M  # the rulebook's
from metawalker.robot.ends import Outcome as Outcome
from metawalker.robot.logic import DEFAULT_CONTROL_HZ, GaitLogic, steps_per_control
from metawalker.robot.mjcf import SimOptions
from metawalker.robot.params import META
from metawalker.robot.terrain import parse_terrain
from metawalker.task.rewards import (
    DEFAULT_WORK_MEASURE,
    PROBLEMS,
    WALK_FOOTSTEP_REWARD,
    WORK_MEASURES,
    RewardScheme,
    reward_scheme,
)


def setting(default: Any, unit: str, doc: str) -> Any:
    """A dataclass field with its unit and one-line doc in the field's metadata."""
    return dataclasses.field(default=default, metadata={"unit": unit, "doc": doc})


def setting_docs(cls: type) -> dict[str, dict[str, Any]]:
    """``{name: {"default", "unit", "doc", "type"}}`` of the settings of a spec class."""
    out = {}
    for f in dataclasses.fields(cls):
        if "doc" in f.metadata:
            out[f.name] = {
                "default": f.default,
                "unit": f.metadata["unit"],
                "doc": f.metadata["doc"],
                "type": f.type,
            }
    return out


def require_terrain(field: str, spec: str) -> None:
    """Raise :class:`FieldError` unless ``spec`` is a terrain (``flat``, ``tiles:..``, ``ramp:..``)."""
    try:
        parse_terrain(spec)
    except ValueError as exc:
        raise FieldError(field, str(exc)) from None


MIN_CONTROL_HZ = 1.0
"""The slowest control rate (Hz): one decision a second is already far below a step (~2 Hz)."""
MAX_EPISODE_S = 86_400.0
"""The longest episode (s), one simulated day: beyond it a walk takes hours of wall time."""
MAX_FOOTSTEPS = 10**9
"""The largest footstep limit (more than any floor or episode can give)."""
MAX_TORQUE_NM = 100.0
"""The largest hip torque limit (N m): over ten times Meta's motor (8 N m); more throws the robot."""
MAX_KNEE_RELEASE_DELAY_S = 0.5
"""The longest knee-release delay (s): about a whole step; later, the swing leg never unlatches in time."""
MAX_MIN_STEP_LENGTH_M = 0.5
"""The longest minimum step for a heel strike (m): past Meta's walking steps (its PD's are 0.38 m),
short of what its 0.6 m legs reach within the 1.2 rad hip-angle rule (0.68 m)."""
GAIT_SETTINGS = {
    "knee_release_delay_s": (MAX_KNEE_RELEASE_DELAY_S, "s"),
    "min_step_length_m": (MAX_MIN_STEP_LENGTH_M, "m"),
}
"""The robot-logic settings that are run settings: ``{name: (largest value, unit)}``, each in
[0, largest]; the rest of :class:`~metawalker.robot.logic.GaitLogic` keeps its defaults."""
MAX_MINUTES = 100_000.0
"""The longest learning session (simulated minutes, about 69 days): hours of wall time already."""
MAX_REWARD = 1e6
"""The largest reward per footstep of the walk problem, in magnitude."""


def require_range(
    field: str, value: Any, low: float, high: float, unit: str = "", low_open: bool = False
) -> None:
    """Raise :class:`FieldError` unless ``value`` is a finite number in [low, high] (or (low, high])."""
    ok = (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and (value > low if low_open else value >= low)
        and value <= high
    )
    if not ok:
        u = f" {unit}" if unit else ""
        raise FieldError(field, f"must be in {'(' if low_open else '['}{low:g}, {high:g}]{u}, got {value!r}")


@dataclass(frozen=True)
class EpisodeSpec:
    """How an episode runs and when it ends, whatever controls the robot."""

    control_hz: float = setting(
        DEFAULT_CONTROL_HZ,
        "Hz",
        "control rate of the learner; its period must be a whole number of physics steps",
    )
    physics_dt_s: float = setting(
        SimOptions.physics_dt_s, "s", "physics time step; must divide the control step"
    )
    max_footsteps: int = setting(
        16, "footsteps", "an episode ends (terminal) after this many counted footsteps"
    )
    episode_timeout_s: float = setting(
        20.0, "s", "an episode ends (truncated, bootstraps) after this much simulated time"
    )
    torque_limit_nm: float = setting(
        META.hip_torque_limit_nm, "N m", "hip motor limit; the learner's torques span [-limit, limit]"
    )
    knee_release_delay_s: float = setting(
        GaitLogic.knee_release_delay_s,
        "s",
        "robot logic: delay from heel strike to releasing the new swing leg's knee latch",
    )
    min_step_length_m: float = setting(
        GaitLogic.min_step_length_m,
        "m",
        "robot logic (footstep rule): a heel strike needs the landing foot this far ahead of the stance foot",
    )

    def __post_init__(self) -> None:
        require_range("physics_dt_s", self.physics_dt_s, 1e-5, 0.01, "s")
        try:
            SimOptions(physics_dt_s=self.physics_dt_s)
        except ValueError as exc:
            raise FieldError("physics_dt_s", str(exc)) from None
        require_range("control_hz", self.control_hz, MIN_CONTROL_HZ, 1.0 / self.physics_dt_s, "Hz")
        try:
            steps_per_control(1.0 / self.control_hz, self.physics_dt_s)
        except ValueError as exc:
            raise FieldError("control_hz", str(exc)) from None
        if (
            isinstance(self.max_footsteps, bool)
            or not isinstance(self.max_footsteps, int)
            or not 1 <= self.max_footsteps <= MAX_FOOTSTEPS
        ):
            raise FieldError(
                "max_footsteps", f"must be an integer in [1, {MAX_FOOTSTEPS:g}], got {self.max_footsteps!r}"
            )
        require_range("episode_timeout_s", self.episode_timeout_s, 0.0, MAX_EPISODE_S, "s", low_open=True)
        require_range("torque_limit_nm", self.torque_limit_nm, 0.0, MAX_TORQUE_NM, "N m", low_open=True)
        for name, (high, unit) in GAIT_SETTINGS.items():
            require_range(name, getattr(self, name), 0.0, high, unit)

    def gait(self) -> GaitLogic:
        """The robot's low-level logic under these settings (the simulator's defaults otherwise)."""
        return GaitLogic(**{name: float(getattr(self, name)) for name in GAIT_SETTINGS})

    @property
    def control_dt_s(self) -> float:
        """The control step (s)."""
        return 1.0 / self.control_hz


@dataclass(frozen=True)
class TaskSpec(EpisodeSpec):
    """An episode plus what it rewards and where it walks."""

    problem: str = setting("walk", "", f"optimization problem (reward scheme): {', '.join(PROBLEMS)}")
    terrain: str = setting("flat", "", "the floor: flat, tiles:H_CM[:SEED] or ramp:DEG[:START_M]")
    walk_footstep_reward: float = setting(
        WALK_FOOTSTEP_REWARD, "per footstep", "reward per counted footstep of the walk problem"
    )
    work_measure: str = setting(
        DEFAULT_WORK_MEASURE,
        "",
        "what the per-joule reward charges: motor (integral of |tau w|), positive (of max(tau w, 0)) "
        "or decision (|tau w| dt from the state at the step's start)",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.problem not in PROBLEMS:
            raise FieldError("problem", f"must be one of {', '.join(PROBLEMS)}, got {self.problem!r}")
        require_terrain("terrain", self.terrain)
        require_range("walk_footstep_reward", self.walk_footstep_reward, -MAX_REWARD, MAX_REWARD)
        if self.work_measure not in WORK_MEASURES:
            raise FieldError(
                "work_measure", f"must be one of {', '.join(WORK_MEASURES)}, got {self.work_measure!r}"
            )

    def scheme(self) -> RewardScheme:
        """The trainer's reward scheme for this problem."""
        return reward_scheme(self.problem, self.walk_footstep_reward, self.work_measure)

    def task_kwargs(self) -> dict[str, Any]:
        """The task settings as keyword arguments (e.g. for ``MetaEnv``)."""
        return {name: getattr(self, name) for name in setting_docs(TaskSpec)}
