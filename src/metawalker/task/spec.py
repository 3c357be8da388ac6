"""The settings of an episode, declared once (the outcomes that end one are the rulebook's,
:mod:`metawalker.robot.ends`, re-exported here).

Every run setting that the learner, the Gymnasium environment and the command
line share is a field of :class:`EpisodeSpec` or :class:`TaskSpec`, declared
with :func:`setting`: its default, its unit, a one-line doc and its range
(:class:`Range`, checked when a spec is made). ``RunConfig``
(the learner's session) inherits these fields, so they are its TOML keys too;
``MetaEnv`` takes them as keyword arguments under the same names, and the CLI
builds its options from them (``--control-hz``, ``--max-footsteps``, ..., each
refusing a value outside the declared range). A
new setting is added here, and a test checks that every place derives from it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from metawalker.configtools import FieldError
from metawalker.robot.ends import FLOOR_END_MARGIN_M as FLOOR_END_MARGIN_M  # the rulebook's
from metawalker.robot.ends import Outcome as Outcome
from metawalker.robot.logic import DEFAULT_CONTROL_HZ, GaitLogic, steps_per_control
from metawalker.robot.mjcf import MAX_PHYSICS_DT_S, MIN_PHYSICS_DT_S, SimOptions
from metawalker.robot.params import META, RobotParams
from metawalker.robot.terrain import MAX_SEED as MAX_SEED  # the largest seed, 2^63 - 1
from metawalker.robot.terrain import Terrain, parse_terrain
from metawalker.task.rewards import (
    DEFAULT_WORK_MEASURE,
    PROBLEMS,
    WALK_FOOTSTEP_REWARD,
    WORK_MEASURES,
    RewardScheme,
    reward_scheme,
)

if TYPE_CHECKING:  # the Walker imports MuJoCo, which the on-board runtime's settings must not
    from metawalker.sim.walker import Actuation, Walker


@dataclass(frozen=True)
class Range:
    """The values a setting takes: numbers between ``low`` and ``high`` (each bound included
    unless ``low_open``/``high_open``; ``None``: no bound), or one of ``choices`` (strings).

    :param low: the smallest value (or the open bound with ``low_open``); ``None``: none.
    :param high: the largest value (or the open bound with ``high_open``); ``None``: none.
    :param low_open: ``low`` itself is refused.
    :param high_open: ``high`` itself is refused.
    :param choices: the allowed strings, instead of bounds.
    :param integer: whole numbers only (``int`` values, not ``bool``); otherwise any finite number.
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    integer: bool = False

    def text(self) -> str:
        """The range as written in messages and docs: ``(0, 100]``, ``[1, 1e+09]``, ``walk, cot``."""
        if self.choices is not None:
            return ", ".join(self.choices)
        low = "-inf" if self.low is None else _bound(self.low)
        high = "inf" if self.high is None else _bound(self.high)
        left = "(" if self.low_open or self.low is None else "["
        right = ")" if self.high_open or self.high is None else "]"
        return f"{left}{low}, {high}{right}"

    def contains(self, value: Any) -> bool:
        """Whether ``value`` is in the range (of the right kind: a string, an integer, a finite number)."""
        if self.choices is not None:
            return isinstance(value, str) and value in self.choices
        if isinstance(value, bool) or not isinstance(value, int if self.integer else int | float):
            return False
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def must(self, unit: str = "") -> str:
        """What a value must be, for an error message: ``in (0, 100] N m``, ``an integer in [1, 16]``."""
        if self.choices is not None:
            return f"one of {self.text()}"
        return f"{'an integer ' if self.integer else ''}in {self.text()}{' ' + unit if unit else ''}"

    def check(self, field: str, value: Any, unit: str = "") -> None:
        """Raise :class:`FieldError` naming ``field`` and the range unless ``value`` is in it."""
        if not self.contains(value):
            raise FieldError(field, f"must be {self.must(unit)}, got {value!r}")


def _bound(x: float) -> str:
    """A range's bound as written: ``2^63 - 1`` for the largest seed, else ``%g`` (``1e+09``, ``0.5``)."""
    if isinstance(x, int) and x > 2**32 and (x + 1).bit_count() == 1:
        return f"2^{(x + 1).bit_length() - 1} - 1"
    return f"{x:g}"


def setting(
    default: Any,
    unit: str,
    doc: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with its unit, one-line doc and range (:class:`Range`) in the field's
    metadata. Without ``low``, ``high`` or ``choices`` the setting declares no range (its checks,
    if any, are its class's code); an ``int`` field's range takes whole numbers only."""
    declared = (low, high, choices) != (None, None, None)
    bounds = Range(low, high, low_open, high_open, choices) if declared else None
    return dataclasses.field(default=default, metadata={"unit": unit, "doc": doc, "range": bounds})


def setting_docs(cls: type) -> dict[str, dict[str, Any]]:
    """``{name: {"default", "unit", "doc", "type", "range"}}`` of the settings of a dataclass
    (``range``: its :class:`Range`, or ``None``)."""
    out = {}
    for f in dataclasses.fields(cls):
        if "doc" in f.metadata:
            bounds = f.metadata["range"]
            if bounds is not None and f.type in ("int", int):
                bounds = dataclasses.replace(bounds, integer=True)
            out[f.name] = {
                "default": f.default,
                "unit": f.metadata["unit"],
                "doc": f.metadata["doc"],
                "type": f.type,
                "range": bounds,
            }
    return out


def check_settings(obj: Any) -> None:
    """Raise :class:`FieldError` (naming the field and its range) for the first setting of the
    dataclass ``obj`` outside its declared range."""
    for name, d in setting_docs(type(obj)).items():
        if d["range"] is not None:
            d["range"].check(name, getattr(obj, name), d["unit"])


def require_terrain(field: str, spec: str) -> None:
    """Raise :class:`FieldError` unless ``spec`` is a terrain (``flat``, ``tiles:..``, ``ramp:..``)."""
    try:
        parse_terrain(spec)
    except ValueError as exc:
        raise FieldError(field, str(exc)) from None


MIN_CONTROL_HZ = 1.0
"""The slowest control rate (Hz): one decision a second is already far below a step (~2 Hz)."""
MAX_CONTROL_HZ = 100_000.0
"""The fastest control rate (Hz), ``1 / MIN_PHYSICS_DT_S``: one decision per physics step of the
shortest physics step (under a given physics step, at most ``1 / physics_dt_s``)."""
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
GAIT_SETTINGS = ("knee_release_delay_s", "min_step_length_m")
"""The robot-logic settings that are run settings (each a field of
:class:`~metawalker.robot.logic.GaitLogic`); the rest of it keeps its defaults."""
MAX_LAG_MS = 100.0
"""The longest motor time constant (ms): ten times the paper's series-elastic actuator's."""
SEA_LAG_MS = 8.0
"""The paper's series-elastic actuator as a first-order lag (ms): about 20 Hz of bandwidth,
1 / (2 pi 20 Hz)."""
MAX_MINUTES = 100_000.0
"""The longest learning session (simulated minutes, about 69 days): hours of wall time already."""
MAX_REWARD = 1e6
"""The largest reward per footstep of the walk problem, in magnitude."""


def require_range(
    field: str, value: Any, low: float, high: float, unit: str = "", low_open: bool = False
) -> None:
    """Raise :class:`FieldError` unless ``value`` is a finite number in [low, high] (or (low, high]),
    for a number that is not a declared setting (those check their :class:`Range`)."""
    Range(low, high, low_open=low_open).check(field, value, unit)


@dataclass(frozen=True)
class EpisodeSpec:
    """How an episode runs and when it ends, whatever controls the robot.

    Every setting's declared range is checked when one is made (a subclass's settings too);
    what is not a range (the control step a whole number of physics steps, ...) is code here.
    """

    control_hz: float = setting(
        DEFAULT_CONTROL_HZ,
        "Hz",
        "control rate of the learner; its period must be a whole number of physics steps",
        low=MIN_CONTROL_HZ,
        high=MAX_CONTROL_HZ,
    )
    physics_dt_s: float = setting(
        SimOptions.physics_dt_s,
        "s",
        "physics time step; must divide the control step",
        low=MIN_PHYSICS_DT_S,
        high=MAX_PHYSICS_DT_S,
    )
    max_footsteps: int = setting(
        16,
        "footsteps",
        "an episode ends (terminal) after this many counted footsteps",
        low=1,
        high=MAX_FOOTSTEPS,
    )
    episode_timeout_s: float = setting(
        20.0,
        "s",
        "an episode ends (truncated, bootstraps) after this much simulated time",
        low=0.0,
        low_open=True,
        high=MAX_EPISODE_S,
    )
    torque_limit_nm: float = setting(
        META.hip_torque_limit_nm,
        "N m",
        "hip motor limit; the learner's torques span [-limit, limit]",
        low=0.0,
        low_open=True,
        high=MAX_TORQUE_NM,
    )
    knee_release_delay_s: float = setting(
        GaitLogic.knee_release_delay_s,
        "s",
        "robot logic: delay from heel strike to releasing the new swing leg's knee latch",
        low=0.0,
        high=MAX_KNEE_RELEASE_DELAY_S,
    )
    min_step_length_m: float = setting(
        GaitLogic.min_step_length_m,
        "m",
        "robot logic (footstep rule): a heel strike needs the landing foot this far ahead of the stance foot",
        low=0.0,
        high=MAX_MIN_STEP_LENGTH_M,
    )
    motor_lag_ms: float = setting(
        0.0,
        "ms",
        "the hip actuator: time constant of a first-order lag of the motor torque behind its command "
        "(0: an ideal torque, as the paper simulated it; 8: its series-elastic actuator, about 20 Hz)",
        low=0.0,
        high=MAX_LAG_MS,
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if self.control_hz * self.physics_dt_s > 1.0 + 1e-6:  # the tolerance of steps_per_control
            raise FieldError(
                "control_hz",
                f"must be at most 1 / physics_dt_s = {1.0 / self.physics_dt_s:g} Hz (a control step of "
                f"at least one physics step), got {self.control_hz!r}",
            )
        try:
            steps_per_control(1.0 / self.control_hz, self.physics_dt_s)
        except ValueError as exc:
            raise FieldError("control_hz", str(exc)) from None

    def gait(self) -> GaitLogic:
        """The robot's low-level logic under these settings (the simulator's defaults otherwise)."""
        return GaitLogic(**{name: float(getattr(self, name)) for name in GAIT_SETTINGS})

    def actuation(self) -> Actuation | None:
        """The Walker's motor model for the nominal robot: ``None`` for the ideal torque."""
        from metawalker.sim.walker import Actuation

        return Actuation(lag_s=self.motor_lag_ms / 1e3) if self.motor_lag_ms else None

    def walker(self, terrain: Terrain, params: RobotParams = META) -> Walker:
        """A Walker of ``params`` on ``terrain`` that runs episodes of these settings (control rate,
        physics step, torque limit, robot logic, actuator)."""
        from metawalker.sim.walker import Walker

        walker = Walker(
            params,
            terrain,
            control_hz=self.control_hz,
            physics=SimOptions(physics_dt_s=self.physics_dt_s),
            hip_torque_limit_nm=self.torque_limit_nm,
            gait=self.gait(),
        )
        walker.set_actuation(self.actuation())
        return walker

    @property
    def control_dt_s(self) -> float:
        """The control step (s)."""
        return 1.0 / self.control_hz


@dataclass(frozen=True)
class TaskSpec(EpisodeSpec):
    """An episode plus what it rewards and where it walks."""

    problem: str = setting(
        "walk", "", f"optimization problem (reward scheme): {', '.join(PROBLEMS)}", choices=PROBLEMS
    )
    terrain: str = setting("flat", "", "the floor: flat, tiles:H_CM[:SEED] or ramp:DEG[:START_M]")
    walk_footstep_reward: float = setting(
        WALK_FOOTSTEP_REWARD,
        "per footstep",
        "reward per counted footstep of the walk problem",
        low=-MAX_REWARD,
        high=MAX_REWARD,
    )
    work_measure: str = setting(
        DEFAULT_WORK_MEASURE,
        "",
        "what the per-joule reward charges: motor (integral of |tau w|), positive (of max(tau w, 0)) "
        "or decision (|tau w| dt from the state at the step's start)",
        choices=WORK_MEASURES,
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        require_terrain("terrain", self.terrain)

    def scheme(self) -> RewardScheme:
        """The trainer's reward scheme for this problem."""
        return reward_scheme(self.problem, self.walk_footstep_reward, self.work_measure)

    def task_kwargs(self) -> dict[str, Any]:
        """The task settings as keyword arguments (e.g. for ``MetaEnv``)."""
        return {name: getattr(self, name) for name in setting_docs(TaskSpec)}
