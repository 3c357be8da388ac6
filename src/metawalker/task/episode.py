"""The one episode loop: a controller (or learner) on a Walker under a task.

:class:`Episode` is the stepping object: it resets the Walker, applies one
control step of hip torque, pays the reward of the task's scheme and says
whether (and how) the episode has ended, as an :class:`Outcome`.
:func:`run_episode` runs a :class:`Controller` through a whole episode with
it. Meta's PD evaluation, the learner's learning and test runs, the Gymnasium
environment and the deep RL test episodes all go through here, so they agree
on every end and every reward.

What ends an episode is the rulebook's (:mod:`metawalker.robot.ends`,
:class:`EndRules`), checked after every control step in this order: the robot
fell (``FELL``), the numbers failed (``BLEW_UP``), the footstep limit was
reached (``FOOTSTEPS``), the time limit was reached (``TIMED_OUT``), the hip is
within ``FLOOR_END_MARGIN_M`` of the end of a finite floor (``FLOOR_ENDED``).
The on-board runtime asks the same rulebook.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from metawalker.robot.ends import EndRules
from metawalker.robot.logic import STANCE_THIGH_RATE, SWING_THIGH_RATE
from metawalker.sim.kernel import SimStatus
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, PDLaw, StepResult, Walker
from metawalker.task.rewards import RewardScheme
from metawalker.task.spec import EpisodeSpec, Outcome


class Controller(Protocol):
    """A hip controller (or a learner) in stance/swing terms, as the episode loop drives it.

    ``torque`` receives the Walker's stance/swing state (see
    :attr:`metawalker.sim.Walker.obs`) once per control step and returns the hip
    torque in N m, positive swinging the swing leg forward; the Walker mirrors it
    onto the motor. ``observe`` then gets the step's reward, the new state and
    the outcome (``None`` while the episode goes on): a learner learns there.
    ``inner_pd``, when not ``None``, is a PD law (with ``rate_hz``) that the
    Walker runs at its own rate inside the physics loop instead of the torque;
    with a third item ``True`` the torque is a residual offset added to the PD's.
    ``state_extras``, when present, names the extra state dimensions
    (:data:`metawalker.robot.logic.EXTRA_STATE_NAMES`) the Walker appends to the state.
    """

    name: str

    def reset(self, obs: np.ndarray) -> None:
        """Start an episode in state ``obs``."""

    def torque(self, obs: np.ndarray) -> float:
        """Hip torque (N m) for the stance/swing state ``obs``."""
        ...

    def observe(self, reward: float, obs: np.ndarray, outcome: Outcome | None) -> None:
        """The step's reward, the new state and how the episode ended (``None``: it goes on)."""


@dataclass(frozen=True)
class EpisodeSummary:
    """The measures of one episode.

    :param footsteps: counted footsteps.
    :param distance_m: forward distance of the hip (m).
    :param time_s: simulated duration (s).
    :param hip_speed_mps: average forward hip speed (m/s).
    :param motor_work_j: motor work, integral of ``|torque * hip angular velocity|`` (J).
    :param positive_work_j: positive motor work (J).
    :param cost_of_transport: motor-work cost of transport, work / (m g d); ``None``
        when the hip did not move forward.
    :param positive_work_cost_of_transport: the same with positive work only.
    :param outcome: what ended the episode.
    :param ret: the sum of the rewards (0 without a reward scheme).
    :param step_lengths_m: the length of every counted footstep (m).
    """

    footsteps: int
    distance_m: float
    time_s: float
    hip_speed_mps: float
    motor_work_j: float
    positive_work_j: float
    cost_of_transport: float | None
    positive_work_cost_of_transport: float | None
    outcome: Outcome
    ret: float
    step_lengths_m: tuple[float, ...] = ()

    @property
    def ended_by(self) -> str:
        """The outcome's name as written in results files."""
        return self.outcome.value

    @property
    def mean_step_length_m(self) -> float | None:
        """Mean measured footstep length at heel strike (m), ``None`` without footsteps."""
        return sum(self.step_lengths_m) / len(self.step_lengths_m) if self.step_lengths_m else None

    def to_dict(self, keys: tuple[str, ...] | None = None) -> dict[str, Any]:
        """A JSON-ready dict: every measure under its field's name, but the outcome as ``ended_by``
        (its name), the rewards' sum as ``return`` and the step lengths as their mean
        ``step_length_m``; only ``keys`` (in that order) when given: every writer of episode
        measures (``simulate``, the floors, the long walks) takes them from here."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name == "outcome":
                out["ended_by"] = self.ended_by
            elif f.name == "ret":
                out["return"] = self.ret
            elif f.name == "step_lengths_m":
                out["step_length_m"] = self.mean_step_length_m
            else:
                out[f.name] = getattr(self, f.name)
        return out if keys is None else {k: out[k] for k in keys}


def _finite_or_none(x: float) -> float | None:
    return None if math.isinf(x) else x


class Episode:
    """Episodes of a task on a Walker: the spec's limits and the reward scheme.

    :param walker: the robot on its floor; its control rate and torque limit
        must be the spec's.
    :param spec: footstep and time limits (and the rates the walker must have).
    :param scheme: the reward scheme; ``None`` pays nothing (plain evaluation).
    :param record_steps: keep the length of every footstep (for the summary).
    :param on_physics_step: called with the Walker after every physics step (through
        :meth:`Walker.step_traced`: the same trajectory, slower); for analyses.
    """

    def __init__(
        self,
        walker: Walker,
        spec: EpisodeSpec,
        scheme: RewardScheme | None = None,
        *,
        record_steps: bool = False,
        on_physics_step: Callable[[Walker], None] | None = None,
    ) -> None:
        if abs(walker.control_hz - spec.control_hz) > 1e-9 * spec.control_hz:
            raise ValueError(f"walker runs at {walker.control_hz:g} Hz, the task at {spec.control_hz:g} Hz")
        self.walker = walker
        self.spec = spec
        self._scheme = scheme
        self._reward = None if scheme is None else scheme.reward
        self.record_steps = record_steps
        self.on_physics_step = on_physics_step
        self.step_lengths: list[float] = []
        self.last: StepResult | None = None
        self.last_work_j = 0.0
        """The work the scheme charged in the last control step (J); the step's motor work
        when the scheme pays nothing per joule."""
        self.outcome: Outcome | None = None
        # A scheme that pays nothing per joule needs no other measure than the step's motor work.
        measure = "motor" if scheme is None or scheme.per_joule == 0.0 else scheme.work_measure
        self._positive_work = measure == "positive"
        self._decision_work = measure == "decision"
        self.rules = EndRules.of(
            spec.max_footsteps, spec.episode_timeout_s, walker.control_dt_s, walker.floor_end_x_m
        )
        """What ends this task's episodes (the rulebook's :class:`EndRules`, on the walker's floor)."""
        self._dt = walker.control_dt_s

    @property
    def scheme(self) -> RewardScheme | None:
        """The reward scheme (fixed for the episode object's life)."""
        return self._scheme

    def reset(self, initial: InitialCondition = PAPER_INITIAL) -> np.ndarray:
        """Start an episode; returns the stance/swing state (updated in place by every step)."""
        self.step_lengths = []
        self.last = None
        self.outcome = None
        self.rules = self.rules.on_floor(self.walker.floor_end_x_m)  # a new floor may end elsewhere
        return self.walker.reset(initial)

    def step(self, torque_nm: float, symmetric: bool = True) -> tuple[float, Outcome | None]:
        """One control step: returns (reward, outcome); the outcome is ``None`` while it goes on.

        ``symmetric``: the torque is the swing leg's (mirrored onto the motor);
        else it is the motor's own (positive swings the right leg forward).
        """
        if self.outcome is not None:
            raise RuntimeError(f"the episode has ended ({self.outcome.value}); call reset() first")
        w = self.walker
        if self._decision_work:
            obs = w.obs
            tau = min(abs(torque_nm), w.torque_limit_nm)
            work = tau * abs(obs[SWING_THIGH_RATE] - obs[STANCE_THIGH_RATE]) * self._dt
        elif self._positive_work:
            work = -w.positive_work_j
        if self.on_physics_step is None:
            result = w.step_symmetric(torque_nm) if symmetric else w.step(torque_nm)
        else:
            motor = w.motor_torque(torque_nm) if symmetric else torque_nm
            result = w.step_traced(motor, self.on_physics_step)
        self.last = result
        if self._positive_work:
            work += w.positive_work_j
        elif not self._decision_work:
            work = result.work_j
        self.last_work_j = work
        if self.record_steps and result.footsteps:
            self.step_lengths.append(result.step_length_m / result.footsteps)
        reward = 0.0 if self._reward is None else self._reward(result, self._dt, work)
        status = result.status
        self.outcome = outcome = self.rules.end(
            status == SimStatus.FELL, status == SimStatus.BLEW_UP, w.footsteps, w.control_steps, w.hip_x_m
        )
        return reward, outcome

    def summary(self, ret: float = 0.0) -> EpisodeSummary:
        """The measures of the episode so far (normally called once it has ended)."""
        w = self.walker
        return EpisodeSummary(
            footsteps=w.footsteps,
            distance_m=w.distance_m,
            time_s=w.time_s,
            hip_speed_mps=w.average_speed_mps,
            motor_work_j=w.motor_work_j,
            positive_work_j=w.positive_work_j,
            cost_of_transport=_finite_or_none(w.cost_of_transport),
            positive_work_cost_of_transport=_finite_or_none(w.positive_work_cost_of_transport),
            outcome=self.outcome if self.outcome is not None else Outcome.TIMED_OUT,
            ret=ret,
            step_lengths_m=tuple(self.step_lengths),
        )


def pd_residual(inner_pd: tuple | None) -> bool:
    """Whether a controller's ``inner_pd`` makes its torque an offset on the PD's
    (``(gains, rate_hz, True)``) rather than ignored (``(gains, rate_hz)``)."""
    return inner_pd is not None and len(inner_pd) > 2 and bool(inner_pd[2])


def use_controller(walker: Walker, controller: Controller) -> None:
    """Set the walker up for ``controller``: its in-loop PD (or none) and the extra state
    dimensions it sees (or none). Before the walker's reset."""
    inner: tuple[PDLaw, float | None] | tuple[PDLaw, float | None, bool] | None = getattr(
        controller, "inner_pd", None
    )
    walker.set_pd(*(inner if inner is not None else (None,)))
    walker.set_state_extras(getattr(controller, "state_extras", ()))


def run_episode(
    episode: Episode,
    controller: Controller,
    *,
    initial: InitialCondition = PAPER_INITIAL,
    on_step: Callable[[Episode], None] | None = None,
) -> EpisodeSummary:
    """Reset ``episode`` and run ``controller`` until an :class:`Outcome` ends it.

    ``on_step`` is called after the reset and after every control step (for
    recording frames or logs). This loop is also the learner's hot loop: keep
    it lean.
    """
    use_controller(episode.walker, controller)
    obs = episode.reset(initial)
    controller.reset(obs)
    if on_step is not None:
        on_step(episode)
    step, torque, observe = episode.step, controller.torque, controller.observe
    ret = 0.0
    while True:
        reward, outcome = step(torque(obs))
        ret += reward
        observe(reward, obs, outcome)
        if on_step is not None:
            on_step(episode)
        if outcome is not None:
            return episode.summary(ret)
