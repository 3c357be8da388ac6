"""The robot in the loop: what a hardware link must do, and the loop that drives it.

:class:`RobotLink` is the contract between :class:`~metawalker.runtime.OnboardController`
and a robot: once per hardware tick (``tick_s``, the policy's physics step,
0.5 ms = 2 kHz by default) the loop writes the controller's command and reads
the sensors. :func:`run_loop` runs that loop for a number of ticks, optionally
paced to the wall clock, and learning on board across episodes when the
controller keeps learning. ``metawalker.sim.link.SimLink`` is the simulated
robot behind the same calls (``metawalker onboard --link sim``).

NumPy only, like the rest of :mod:`metawalker.runtime`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, runtime_checkable

from metawalker.robot.logic import Command, Readings
from metawalker.robot.params import GRAVITY_MPS2, META
from metawalker.runtime.onboard import OnboardController, Side
from metawalker.task.spec import Outcome


@runtime_checkable
class RobotLink(Protocol):
    """A hardware link to Meta, one call of :meth:`write` and one of :meth:`read` per hardware tick.

    Timing: the loop calls ``write(command)`` at the start of tick ``k`` (at
    ``k * tick_s`` on the link's clock) and ``read()`` at its end; the readings
    describe the robot after the command of tick ``k`` has acted for one tick,
    and the controller's answer to them is written at tick ``k + 1``. On
    hardware ``write`` sets the actuators and returns at once, and ``read``
    returns the sensors' latest samples; a link that cannot keep the tick says
    so through :attr:`fault` (or the loop's missed deadlines, when it paces).

    Units: :class:`~metawalker.robot.logic.Readings` (angles rad, rates rad/s,
    switches bool, the hip's position m or ``None``) and
    :class:`~metawalker.robot.logic.Command` (hip motor torque N m on ``left
    thigh - right thigh``, already mirrored and clipped; knee latches True =
    engaged); see ``docs/runtime.md``.
    """

    @property
    def tick_s(self) -> float:
        """The hardware period (s): the policy's physics step (``OnboardController.physics_dt_s``)."""
        ...

    @property
    def stance(self) -> Side:
        """The leg the robot stands on after :meth:`restart` (``"L"`` or ``"R"``)."""
        ...

    @property
    def fault(self) -> str | None:
        """A fault the link detected (a sensor error; in the simulator a physics blow-up), or ``None``."""
        ...

    def read(self) -> Readings:
        """The sensors now: what the hardware reads at the end of the tick."""
        ...

    def write(self, command: Command) -> None:
        """Apply the hip torque and the two knee-latch commands for the coming tick."""
        ...

    def restart(self) -> Readings:
        """Stand the robot in its initial condition, both knees latched, no torque; the readings there.

        On hardware this is the operator's job: the call returns when the robot
        is held ready to walk (after a fall, between learning episodes).
        """
        ...

    def close(self) -> None:
        """Release the actuators (no torque) and the connection."""
        ...


@dataclass
class WalkReport:
    """What a loop on a robot link measured of the walk.

    :param ticks: hardware ticks run.
    :param time_s: the robot's time (``ticks * tick_s``, s).
    :param footsteps: counted footsteps, all episodes.
    :param distance_m: the hip's forward travel (m), all episodes: ``Readings.hip_x_m``
        when the link gives it, else the controller's leg odometry.
    :param speed_mps: ``distance_m / time_s`` of the walking time.
    :param motor_work_j: motor work (J), all episodes.
    :param cost_of_transport: ``motor_work_j / (m g distance_m)``; ``None`` without forward travel.
    :param episodes: episodes begun (one greedy, more when learning restarts after an end).
    :param outcomes: each ended episode's outcome (its name).
    :param outcome: what ended the loop: the last episode's outcome, ``"time"`` when the
        time ran out during an episode.
    :param last_torque_nm: the last torque command (N m).
    :param realtime: paced to the wall clock.
    :param wall_s: wall-clock duration of the loop (s).
    """

    ticks: int = 0
    time_s: float = 0.0
    footsteps: int = 0
    distance_m: float = 0.0
    speed_mps: float = 0.0
    motor_work_j: float = 0.0
    cost_of_transport: float | None = None
    episodes: int = 0
    outcomes: list[str] = field(default_factory=list)
    outcome: str = "time"
    last_torque_nm: float = 0.0
    realtime: bool = False
    wall_s: float = 0.0

    def finish(self, tick_s: float, footsteps: int, distance_m: float, work_j: float, mass_kg: float) -> None:
        """Set the totals, the speed and the cost of transport of the loop's ``ticks``."""
        self.time_s = self.ticks * tick_s
        self.footsteps, self.distance_m, self.motor_work_j = int(footsteps), distance_m, work_j
        self.speed_mps = distance_m / self.time_s if self.time_s > 0 else 0.0
        self.cost_of_transport = work_j / (mass_kg * GRAVITY_MPS2 * distance_m) if distance_m > 0 else None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


@dataclass
class LoopReport(WalkReport):
    """What :func:`run_loop` measured: :class:`WalkReport`, and when paced its timing.

    :param missed_deadlines: ticks that finished after the start of the next one (paced only).
    :param worst_late_ms: the largest lateness of a tick's end past its deadline (ms, paced only).
    :param overruns: ticks whose own work (write, read, controller) took longer than a tick
        (paced only): each one delays the ticks after it until the loop catches up.
    :param mean_tick_us: mean wall time of a tick's work (us, paced only).
    :param max_tick_ms: the longest tick's work (ms, paced only; a control tick).
    """

    missed_deadlines: int = 0
    worst_late_ms: float = 0.0
    overruns: int = 0
    mean_tick_us: float = 0.0
    max_tick_ms: float = 0.0


def floor_ended(link: RobotLink) -> bool:
    """Whether ``link`` says the floor ended (its optional ``floor_ended``; a robot's link without
    one never does): the episode then ends at that control step, bootstrapped, as in the simulator."""
    return bool(getattr(link, "floor_ended", False))


def run_loop(
    link: RobotLink,
    controller: OnboardController,
    seconds: float,
    *,
    realtime: bool = False,
    restart_after_end: bool | None = None,
    on_second: Callable[[LoopReport], None] | None = None,
    mass_kg: float | None = None,
) -> LoopReport:
    """Run ``controller`` on ``link`` for ``seconds`` of the robot's time.

    Each tick: ``link.write(command)``, ``readings = link.read()``,
    ``command = controller.tick(readings)`` (its control tick every
    ``ticks_per_control`` ticks). An episode ends on a fall, a link fault
    (``Outcome.BLEW_UP``: the last transition is discarded), the link's
    ``floor_ended`` (``Outcome.FLOOR_ENDED``, at a control step) or, with the
    controller's episode limits, the footstep and time limits. Then, with
    ``restart_after_end`` (default: when the controller learns), the link
    restarts the robot in its initial condition and a new episode begins, as an
    operator would; otherwise the loop stops.

    :param realtime: pace the ticks to the wall clock (``time.perf_counter``):
        tick ``k`` starts no earlier than ``k * tick_s`` after the loop's start
        (sleeping, then spinning for the last millisecond); a tick that ends
        after the next one's start is a missed deadline. The loop never skips
        ticks: a late loop runs late.
    :param on_second: called with the report so far once per second of the robot's time.
    :param mass_kg: the robot's mass for the cost of transport (default: Meta's, Table I).
    """
    if abs(link.tick_s - controller.physics_dt_s) > 1e-12:
        raise ValueError(
            f"the link ticks every {link.tick_s * 1e3:g} ms, the policy's physics step is "
            f"{controller.physics_dt_s * 1e3:g} ms"
        )
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    restart = controller.keep_learning if restart_after_end is None else restart_after_end
    mass = META.total_mass_kg if mass_kg is None else mass_kg
    dt = link.tick_s
    n_ticks = round(seconds / dt)
    per_second = max(1, round(1.0 / dt))
    report = LoopReport(realtime=realtime)
    done_fs, done_dist, done_work = 0, 0.0, 0.0
    readings = link.read()
    command = controller.start(readings, link.stance)
    x0 = controller.hip_x_m(readings)  # after start: odometry begins there
    report.episodes = 1
    report.last_torque_nm = command.hip_torque_nm
    clock = time.perf_counter
    t_start = clock()
    late_worst = busy = busy_max = 0.0
    began = t_start

    def totals(readings: Readings) -> tuple[int, float, float]:
        return (
            int(done_fs) + controller.footsteps,
            done_dist + controller.hip_x_m(readings) - x0,
            done_work + controller.motor_work_j,
        )

    for k in range(n_ticks):
        if realtime:
            deadline = t_start + k * dt
            while True:
                left = deadline - clock()
                if left <= 0:
                    break
                if left > 1e-3:
                    time.sleep(left - 1e-3)
            began = clock()
        link.write(command)
        readings = link.read()
        if link.fault is not None:
            command = controller.on_control_tick(readings, end=Outcome.BLEW_UP)
        else:
            command = controller.tick(readings, Outcome.FLOOR_ENDED if floor_ended(link) else None)
        report.ticks = k + 1
        report.last_torque_nm = command.hip_torque_nm
        if realtime:
            now = clock()
            work = now - began
            busy += work
            busy_max = max(busy_max, work)
            if work > dt:
                report.overruns += 1
            late = now - (t_start + (k + 1) * dt)
            if late > 0:
                report.missed_deadlines += 1
                late_worst = max(late_worst, late)
        outcome = controller.outcome
        if outcome is not None:
            done_fs, done_dist, done_work = totals(readings)
            report.outcomes.append(outcome.value)
            if not restart or k + 1 == n_ticks:
                report.outcome = outcome.value
                break
            readings = link.restart()
            command = controller.start(readings, link.stance)
            x0 = controller.hip_x_m(readings)
            report.episodes += 1
            continue
        if on_second is not None and (k + 1) % per_second == 0:
            report.footsteps, report.distance_m, report.motor_work_j = totals(readings)
            report.time_s = report.ticks * dt
            report.speed_mps = report.distance_m / report.time_s
            on_second(report)
    else:
        done_fs, done_dist, done_work = totals(readings)
    report.wall_s = clock() - t_start
    report.worst_late_ms = late_worst * 1e3
    if realtime and report.ticks:
        report.mean_tick_us = busy / report.ticks * 1e6
        report.max_tick_ms = busy_max * 1e3
    report.finish(dt, done_fs, done_dist, done_work, mass)
    return report


__all__ = ["LoopReport", "RobotLink", "WalkReport", "floor_ended", "run_loop"]
