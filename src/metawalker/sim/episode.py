"""Run a controller on a Walker until something ends the run, and summarise it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from metawalker.control.base import Controller
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, Walker


@dataclass(frozen=True)
class EpisodeSummary:
    """The measures of one run.

    :param footsteps: counted footsteps.
    :param distance_m: forward distance of the hip (m).
    :param time_s: simulated duration (s).
    :param hip_speed_mps: average forward hip speed (m/s).
    :param motor_work_j: motor work (J).
    :param cost_of_transport: specific cost of transport (work / (m g d)); ``None``
        when the hip did not move forward.
    :param ended_by: ``fall``, ``blowup``, ``timeout`` or ``footsteps`` (the footstep
        limit was reached).
    """

    footsteps: int
    distance_m: float
    time_s: float
    hip_speed_mps: float
    motor_work_j: float
    cost_of_transport: float | None
    ended_by: str

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


def summarize(walker: Walker, ended_by: str) -> EpisodeSummary:
    """Summarise the walker's run since its last reset."""
    cot = walker.cost_of_transport
    return EpisodeSummary(
        footsteps=walker.footsteps,
        distance_m=walker.distance_m,
        time_s=walker.time_s,
        hip_speed_mps=walker.average_speed_mps,
        motor_work_j=walker.motor_work_j,
        cost_of_transport=cot if cot != float("inf") else None,
        ended_by=ended_by,
    )


def run_controller(
    walker: Walker,
    controller: Controller,
    *,
    max_footsteps: int | None = None,
    initial: InitialCondition = PAPER_INITIAL,
    on_step: Callable[[Walker], None] | None = None,
) -> EpisodeSummary:
    """Reset ``walker`` and run ``controller`` until a fall, blow-up, the walker's
    timeout or ``max_footsteps`` counted footsteps.

    ``on_step`` is called after the reset and after every control step (for
    recording frames or logs). The walker needs a timeout or ``max_footsteps``,
    else a controller that stands still would run forever.
    """
    if walker.timeout_s is None and max_footsteps is None:
        raise ValueError("give the walker a timeout or a footstep limit")
    obs = walker.reset(initial)
    controller.reset()
    if on_step is not None:
        on_step(walker)
    while True:
        result = walker.step_symmetric(controller.torque(obs))
        if on_step is not None:
            on_step(walker)
        if result.event is not None:
            return summarize(walker, result.event)
        if max_footsteps is not None and walker.footsteps >= max_footsteps:
            return summarize(walker, "footsteps")
