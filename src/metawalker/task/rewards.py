"""The trainer: reward schemes of the paper's optimization problems (section III-E..H).

The trainer is separate from the learner (the paper's Fig. 3): it turns each
control step's measures (footsteps, step length, motor work, hip displacement)
into a reward. A scheme is data: the five
constants below, one table for all problems (the paper, sections III-E to III-H).

=============  ==================  =============  ==========  ===================
problem        footstep            motor work     time        hip moves backward
=============  ==================  =============  ==========  ===================
walk           +WALK per footstep  -              -           -333 per s
cot            +200 per m          -8.3 per J     -           -333 per s
speed          +150 per m          -              -56 per s   -333 per s
speed_cot      +350 per m          -8.3 per J     -56 per s   -333 per s
=============  ==================  =============  ==========  ===================

"per m" is paid at each counted footstep in proportion to its length (the
forward distance between the feet at heel strike); "per J" in proportion to the
work in the control step that the scheme's ``work_measure`` names (see
:data:`WORK_MEASURES`; positive motor work by default); "per s" in proportion to the control step's
length; "hip moves backward" for every control step in which the hip ends up
behind where it started.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Protocol


class StepMeasures(Protocol):
    """What a reward is paid for in one control step (a :class:`metawalker.sim.StepResult`,
    or the on-board runtime's own measures)."""

    @property
    def footsteps(self) -> int:
        """Counted footsteps."""
        ...

    @property
    def step_length_m(self) -> float:
        """Summed length of those footsteps (m)."""
        ...

    @property
    def work_j(self) -> float:
        """Motor work (J)."""
        ...

    @property
    def hip_dx_m(self) -> float:
        """Forward displacement of the hip (m)."""
        ...


WALK_FOOTSTEP_REWARD = 10.0
"""Reward per footstep of the walk problem. *[choice]*: the paper gives none; see
``docs/learner.md`` for the measurement behind this value."""

BACKWARD_PENALTY_PER_S = -333.0
"""Penalty per second while the hip moves backward (all problems)."""

PROBLEMS = ("walk", "cot", "speed", "speed_cot")
"""The optimization problems, by name."""

WORK_MEASURES = ("motor", "positive", "decision")
DEFAULT_WORK_MEASURE = "positive"
"""What the "per J" reward charges, by name:

- ``motor``: the motor work of the control step, the integral of ``|torque *
  hip angular velocity|`` over its physics steps (a motor that does not
  regenerate pays for braking too); the project's cost of transport.
- ``positive``: only the positive part, the integral of ``max(torque * hip
  angular velocity, 0)``: braking is free.
- ``decision``: ``|torque * (swing thigh rate - stance thigh rate)| * dt`` at
  the start of the control step, from the state and the chosen torque alone:
  the paper's "calculated from the angular velocities of both upper legs
  (which are part of the state space) and the hip motor torque (chosen as
  action)", which makes this reward "completely deterministic".
"""

REWARD_PARTS = ("footstep", "work", "time", "backward")
"""The parts of a step's reward, as :meth:`RewardScheme.parts` names them."""


@dataclass(frozen=True)
class RewardScheme:
    """Reward constants of one optimization problem.

    :param name: problem name.
    :param per_footstep: reward per counted footstep.
    :param per_meter: reward per metre of footstep length (paid at the footstep).
    :param per_joule: reward per joule of motor work.
    :param per_second: reward per second of time.
    :param backward_per_second: reward per second in which the hip moves backward.
    :param work_measure: what "per J" charges, one of :data:`WORK_MEASURES`; the
        episode passes that work to :meth:`reward`.
    """

    name: str
    per_footstep: float = 0.0
    per_meter: float = 0.0
    per_joule: float = 0.0
    per_second: float = 0.0
    backward_per_second: float = BACKWARD_PENALTY_PER_S
    work_measure: str = DEFAULT_WORK_MEASURE

    def __post_init__(self) -> None:
        if self.work_measure not in WORK_MEASURES:
            raise ValueError(
                f"unknown work measure {self.work_measure!r}: choose one of {', '.join(WORK_MEASURES)}"
            )

    def parts(self, step: StepMeasures, dt_s: float, work_j: float | None = None) -> dict[str, float]:
        """The reward of one control step split into its parts (for logging).

        ``work_j``: the work charged (J), by the scheme's :attr:`work_measure`; may be
        left out only when that is the step's motor work or the scheme pays nothing per J.
        """
        return {
            "footstep": self.per_footstep * step.footsteps + self.per_meter * step.step_length_m,
            "work": self.per_joule * (self._motor_work(step) if work_j is None else work_j),
            "time": self.per_second * dt_s,
            "backward": self.backward_per_second * dt_s if step.hip_dx_m < 0.0 else 0.0,
        }

    def reward(self, step: StepMeasures, dt_s: float, work_j: float | None = None) -> float:
        """The reward of one control step (the sum of :meth:`parts`).

        ``work_j``: the work charged (J), by the scheme's :attr:`work_measure`; may be
        left out only when that is the step's motor work or the scheme pays nothing per J.
        """
        r = (
            self.per_footstep * step.footsteps
            + self.per_meter * step.step_length_m
            + self.per_joule * (self._motor_work(step) if work_j is None else work_j)
            + self.per_second * dt_s
        )
        if step.hip_dx_m < 0.0:
            r += self.backward_per_second * dt_s
        return r

    def _motor_work(self, step: StepMeasures) -> float:
        if self.per_joule != 0.0 and self.work_measure != "motor":
            raise ValueError(
                f"reward scheme {self.name!r} charges {self.work_measure} work, which a step's "
                "measures do not carry: pass it as work_j (the episode measures it)"
            )
        return step.work_j

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


def reward_scheme(
    problem: str, walk_footstep_reward: float = WALK_FOOTSTEP_REWARD, work_measure: str = DEFAULT_WORK_MEASURE
) -> RewardScheme:
    """The reward scheme of ``problem`` (``walk``, ``cot``, ``speed`` or ``speed_cot``)."""
    w = work_measure
    schemes = {
        "walk": RewardScheme("walk", per_footstep=walk_footstep_reward, work_measure=w),
        "cot": RewardScheme("cot", per_meter=200.0, per_joule=-8.3, work_measure=w),
        "speed": RewardScheme("speed", per_meter=150.0, per_second=-56.0, work_measure=w),
        "speed_cot": RewardScheme(
            "speed_cot", per_meter=350.0, per_joule=-8.3, per_second=-56.0, work_measure=w
        ),
    }
    try:
        return schemes[problem]
    except KeyError:
        raise ValueError(f"unknown problem {problem!r}: choose one of {', '.join(PROBLEMS)}") from None
