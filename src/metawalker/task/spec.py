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
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from metawalker.configtools import FieldError, check_settings, setting
from metawalker.configtools import Range as Range  # the schema's, re-exported for its users here
from metawalker.configtools import require_range as require_range
from metawalker.configtools import setting_docs as setting_docs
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
GAIT_SETTINGS = tuple(f.name for f in dataclasses.fields(GaitLogic))
"""The robot-logic settings, each a run setting declared once as a field of
:class:`~metawalker.robot.logic.GaitLogic` (its unit, doc and range)."""


def gait_setting(name: str) -> Any:
    """The run setting of the robot-logic field ``name``: GaitLogic's own default, unit, doc and range."""
    (declared,) = (f for f in dataclasses.fields(GaitLogic) if f.name == name)
    return dataclasses.field(default=declared.default, metadata=declared.metadata)


MAX_LAG_MS = 100.0
"""The longest motor time constant (ms): ten times the paper's series-elastic actuator's."""
SEA_LAG_MS = 8.0
"""The paper's series-elastic actuator as a first-order lag (ms): about 20 Hz of bandwidth,
1 / (2 pi 20 Hz)."""
MAX_MINUTES = 100_000.0
"""The longest learning session (simulated minutes, about 69 days): hours of wall time already."""
MAX_REWARD = 1e6
"""The largest reward per footstep of the walk problem, in magnitude."""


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
    knee_release_delay_s: float = gait_setting("knee_release_delay_s")
    min_step_length_m: float = gait_setting("min_step_length_m")
    touch_threshold_n: float = gait_setting("touch_threshold_n")
    knee_straight_rad: float = gait_setting("knee_straight_rad")
    knee_flexed_rad: float = gait_setting("knee_flexed_rad")
    max_hip_angle_rad: float = gait_setting("max_hip_angle_rad")
    min_step_interval_s: float = gait_setting("min_step_interval_s")
    max_speed: float = gait_setting("max_speed")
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
