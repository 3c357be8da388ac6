"""The rulebook of episode ends: the one place that says when and how an episode of Meta ends.

dm_control's ``get_termination``, for every user: the simulator's compiled
physics loop and the Walker (:mod:`metawalker.sim`) ask it whether the physics
blew up, the robot link (:class:`metawalker.sim.link.SimLink`) asks it the same
of its own stepping, the episode loop (:class:`metawalker.task.Episode`) and
the on-board runtime (:class:`metawalker.runtime.OnboardController`) ask
:class:`EndRules` which :class:`Outcome` ends a control step. It lives in the
lowest room that all of them import, in plain Python (the physics loop compiles
:func:`ran_away` with Numba), and imports only the standard library: the
runtime uses it on the robot.

An episode ends after a control step, the first of these that holds winning
(:data:`OUTCOME_ORDER`):

1. ``FELL``: a fall detector (head, hip, knees) touched the floor;
2. ``BLEW_UP``: the numbers failed: a velocity non-finite or above the
   logic's ``max_speed`` (:func:`ran_away`, every physics step), the body
   :data:`MAX_ROOT_HEIGHT_M` off the floor, the clock jumping (MuJoCo resets
   its data on a bad acceleration, :func:`clock_jumped`) or a foot more than
   :data:`MAX_PENETRATION_M` deep in the floor at the end of a control step
   (:func:`too_deep`);
3. ``FOOTSTEPS``: the footstep limit was reached;
4. ``TIMED_OUT``: the time limit was reached, counted in whole control steps
   (:func:`timeout_steps`);
5. ``FLOOR_ENDED``: the hip came within :data:`FLOOR_END_MARGIN_M` of the end
   of a finite floor.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass


class Outcome(enum.Enum):
    """What ended an episode; the value is the name written in results files."""

    FOOTSTEPS = "footsteps"
    """The footstep limit was reached (the paper's 16): the task is done."""
    FELL = "fall"
    """The head, the hip or a knee touched the floor."""
    BLEW_UP = "blowup"
    """The simulation's numbers failed (non-finite or runaway state)."""
    TIMED_OUT = "timeout"
    """The time limit was reached (the robot may be standing still)."""
    FLOOR_ENDED = "floor_ended"
    """The robot reached the end of a finite floor."""

    @property
    def terminal(self) -> bool:
        """The last state is absorbing: its value is 0 (``terminated`` in Gymnasium)."""
        return self in (Outcome.FOOTSTEPS, Outcome.FELL)

    @property
    def bootstraps(self) -> bool:
        """The episode was cut short: the last transition's target bootstraps from the next state."""
        return self in (Outcome.TIMED_OUT, Outcome.FLOOR_ENDED)

    @property
    def discards_last(self) -> bool:
        """The last transition is not learned from (its state is not physics)."""
        return self is Outcome.BLEW_UP


OUTCOME_ORDER = (Outcome.FELL, Outcome.BLEW_UP, Outcome.FOOTSTEPS, Outcome.TIMED_OUT, Outcome.FLOOR_ENDED)
"""When several ends apply to one control step, the first of these wins."""
END_CODES = {outcome: code for code, outcome in enumerate(OUTCOME_ORDER, start=1)}
"""Each end's number where a number stands for it (the C controller's ``MW_END_*``, its link's
replies): its place in :data:`OUTCOME_ORDER`, from 1 (0: the episode goes on), so that of two
ends the smaller number wins."""

MAX_PENETRATION_M = 0.03
"""A foot deeper than this in the floor at the end of a control step is a numerical blow-up (m)."""
MAX_ROOT_HEIGHT_M = 10.0
"""The body this far (m) above or below the floor is a numerical blow-up."""
FLOOR_END_MARGIN_M = 0.5
"""An episode ends with ``FLOOR_ENDED`` once the hip is this close to the floor's end (m):
about the reach of the swing foot ahead of the hip."""
TIME_SLACK_S = 1e-9
"""The time limit is reached this much (s) early, so that a limit of a whole number of
control steps is not missed by rounding."""


def ran_away(qvel, z_m, max_speed):
    """Whether the state blew up: a velocity non-finite or not below ``max_speed`` (m/s or
    rad/s), or the body's height ``z_m`` (m) not within :data:`MAX_ROOT_HEIGHT_M`.

    Checked after every physics step; compiled into the simulator's loop.
    """
    for j in range(qvel.shape[0]):
        if not abs(qvel[j]) < max_speed:
            return True
    return not abs(z_m) < MAX_ROOT_HEIGHT_M


def clock_jumped(time_s: float, expected_s: float, tolerance_s: float) -> bool:
    """Whether the physics clock ``time_s`` left ``expected_s`` by more than ``tolerance_s`` (s):
    MuJoCo resets its data (clock included) after a bad acceleration."""
    return abs(time_s - expected_s) > tolerance_s


def too_deep(deepest_contact_m: float) -> bool:
    """Whether the deepest contact (m, negative: penetration) is deeper than
    :data:`MAX_PENETRATION_M`; ``False`` for NaN or without contacts (``inf``)."""
    return deepest_contact_m < -MAX_PENETRATION_M


def timeout_steps(timeout_s: float, control_dt_s: float) -> int:
    """The control step count at which an episode of ``timeout_s`` (s) times out: the first
    ``k`` with ``k * control_dt_s >= timeout_s - TIME_SLACK_S``, in floating point."""
    time_s = timeout_s - TIME_SLACK_S
    k = max(0, math.floor(time_s / control_dt_s))
    while k * control_dt_s < time_s:
        k += 1
    while k > 0 and (k - 1) * control_dt_s >= time_s:
        k -= 1
    return k


def first_end(ends: Iterable[Outcome]) -> Outcome | None:
    """The end that wins among ``ends`` (:data:`OUTCOME_ORDER`), ``None`` if there is none."""
    return min(ends, key=OUTCOME_ORDER.index, default=None)


@dataclass(frozen=True)
class EndRules:
    """The limits of one kind of episode, and :meth:`end`, the outcome of a control step.

    :param max_footsteps: the footstep limit; ``None``: none.
    :param timeout_steps: the time limit in control steps (:func:`timeout_steps`); ``None``: none.
    :param floor_end_x_m: the end of a finite floor (m, forward); ``inf``: endless.
    """

    max_footsteps: int | None = None
    timeout_steps: int | None = None
    floor_end_x_m: float = math.inf

    @classmethod
    def of(
        cls,
        max_footsteps: int,
        episode_timeout_s: float,
        control_dt_s: float,
        floor_end_x_m: float = math.inf,
    ) -> EndRules:
        """The rules of an episode with these limits (footsteps; s; the control step in s; m)."""
        return cls(max_footsteps, timeout_steps(episode_timeout_s, control_dt_s), floor_end_x_m)

    def on_floor(self, floor_end_x_m: float) -> EndRules:
        """The same limits on a floor that ends at ``floor_end_x_m`` (m; ``inf``: endless)."""
        return EndRules(self.max_footsteps, self.timeout_steps, floor_end_x_m)

    @property
    def floor_ends(self) -> bool:
        """Whether the floor ends (so that ``FLOOR_ENDED`` can happen)."""
        return math.isfinite(self.floor_end_x_m)

    def end(
        self,
        fell: bool,
        blew_up: bool,
        footsteps: int,
        control_steps: int,
        hip_x_m: float = -math.inf,
    ) -> Outcome | None:
        """The outcome that ends the episode after a control step, ``None`` while it goes on.

        :param fell: a fall detector touched the floor.
        :param blew_up: the physics blew up (:func:`ran_away`, :func:`clock_jumped`, :func:`too_deep`).
        :param footsteps: footsteps counted since the episode began.
        :param control_steps: control steps since the episode began.
        :param hip_x_m: the hip's forward position (m).
        """
        if fell:
            return Outcome.FELL
        if blew_up:
            return Outcome.BLEW_UP
        if self.max_footsteps is not None and footsteps >= self.max_footsteps:
            return Outcome.FOOTSTEPS
        if self.timeout_steps is not None and control_steps >= self.timeout_steps:
            return Outcome.TIMED_OUT
        if hip_x_m >= self.floor_end_x_m - FLOOR_END_MARGIN_M:
            return Outcome.FLOOR_ENDED
        return None


__all__ = [
    "END_CODES",
    "FLOOR_END_MARGIN_M",
    "MAX_PENETRATION_M",
    "MAX_ROOT_HEIGHT_M",
    "OUTCOME_ORDER",
    "TIME_SLACK_S",
    "EndRules",
    "Outcome",
    "clock_jumped",
    "first_end",
    "ran_away",
    "timeout_steps",
    "too_deep",
]
