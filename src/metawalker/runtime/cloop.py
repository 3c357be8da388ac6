"""The compiled C controller in a process of its own, driving a robot link over a byte bus.

:class:`CControllerProcess` starts ``metawalker_robot`` (the exported controller
with its bus host, ``metawalker/runtime/c/metawalker_robot.c``) and talks to it
over two pipes: per hardware tick one 120-byte request (the readings) and one
64-byte reply (the command, the outcome, the footsteps, the motor work, the
controller's own compute). :func:`run_c_loop` is the hardware's side: once per
tick it writes the command on the link, reads the sensors and sends them; a
reply that has not arrived by the next tick's start is *late*, and the link
holds the last command (a motor amplifier keeps its set point), applying the
reply at the first tick after it arrives.

Every late command is attributed: to the controller's compute (its own time for
that request above a tick), to the hardware's side (the simulator sent the
readings after the deadline), or else to preemption and transport (the
scheduler or the pipe). :func:`build_robot_program` exports and compiles a
policy for it. NumPy only, like the rest of :mod:`metawalker.runtime`; POSIX
(pipes, ``select``).
"""

from __future__ import annotations

import contextlib
import math
import os
import select
import shutil
import struct
import subprocess
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.io.policyfile import Policy
from metawalker.robot.ends import END_CODES
from metawalker.robot.logic import Command, Readings
from metawalker.robot.params import META
from metawalker.runtime.link import RobotLink, WalkReport, floor_ended
from metawalker.task.spec import Outcome

REQUEST = struct.Struct("=II14d")
"""A request: op, sequence number, the 14 numbers of the readings (see ``metawalker_robot.c``)."""
REPLY = struct.Struct("=I5i6d")
"""A reply: sequence number, latches L and R, outcome, control step ended, footsteps; torque,
reward, motor work, compute (ns, wall), the time it was written (s, ``CLOCK_MONOTONIC``),
compute (ns, the process's CPU time)."""

OP_START_L, OP_START_R, OP_TICK, OP_FAULT, OP_SAVE, OP_QUIT, OP_TICK_FLOOR_ENDED = range(7)

OUTCOMES = {code: outcome for outcome, code in END_CODES.items()}
"""The C controller's ``MW_END_*`` codes."""


class ControllerProcessError(RuntimeError):
    """The controller's process failed (it exited, or its answer was garbage)."""


def build_robot_program(policy: Policy, out_dir: Path, *, learning: bool, seed: int | None = None) -> Path:
    """Export ``policy`` into ``out_dir`` (float64 weights) and compile ``metawalker_robot``; returns it.

    ``RuntimeError`` names the problem when there is no C compiler or the build fails.
    """
    from metawalker.runtime.cexport import BUILD_ROBOT, export_c

    compiler = next((c for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
    if compiler is None:
        raise RuntimeError("no C compiler (cc, gcc or clang) on this machine: install one to run --runtime c")
    export_c(policy, out_dir, weights="float64", learning=learning, seed=seed)  # the policy itself
    command = [*BUILD_ROBOT.replace("cc ", f"{compiler} ", 1).split(), "-o", "metawalker_robot"]
    done = subprocess.run(command, cwd=out_dir, capture_output=True, text=True, timeout=1800)
    if done.returncode != 0:
        raise RuntimeError(f"building the C controller failed: {done.stderr.strip().splitlines()[-1:]}")
    return out_dir / "metawalker_robot"


@dataclass(frozen=True)
class Reply:
    """One answer of the controller's process.

    :param seq: the request's sequence number.
    :param command: torque (N m) and knee latches.
    :param outcome: what ended the episode, or ``None``.
    :param control: a control step ended at this request.
    :param footsteps: footsteps since the episode's start.
    :param reward: the last control step's reward (learning exports; else 0).
    :param motor_work_j: motor work since the episode's start (J).
    :param compute_s: the controller's own compute for this request (s).
    :param replied_at: when the process wrote the reply (s, on ``time.monotonic``'s clock).
    :param cpu_s: the CPU time of that compute (s): ``compute_s`` less any preemption.
    """

    seq: int
    command: Command
    outcome: Outcome | None
    control: bool
    footsteps: int
    reward: float
    motor_work_j: float
    compute_s: float
    replied_at: float
    cpu_s: float


class CControllerProcess:
    """The controller's process: ``program [state_out]`` with pipes on its standard input and output.

    :param program: a compiled ``metawalker_robot``.
    :param state_out: where the process writes what it learned on :meth:`save`.
    :param cpu: pin the process to this core (``None``: leave it).
    :param realtime_priority: ask for ``SCHED_FIFO`` (granted only where the machine permits).
    """

    def __init__(
        self,
        program: Path,
        state_out: Path | None = None,
        *,
        cpu: int | None = None,
        realtime_priority: bool = False,
    ) -> None:
        args = [str(program)] + ([str(state_out)] if state_out is not None else [])
        self._proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
        self._out = self._proc.stdout.fileno()
        self._in = self._proc.stdin.fileno()
        self._seq = 0
        self._buf = b""
        self.scheduling = "default"
        """How the process is scheduled: ``default``, or ``SCHED_FIFO`` when it was granted."""
        self.cpu = cpu if hasattr(os, "sched_setaffinity") else None
        """The core the process is pinned to (``None``: not pinned)."""
        if self.cpu is not None:
            os.sched_setaffinity(self._proc.pid, {self.cpu})
        if realtime_priority and hasattr(os, "sched_setscheduler"):
            try:
                os.sched_setscheduler(self._proc.pid, os.SCHED_FIFO, os.sched_param(50))
                self.scheduling = "SCHED_FIFO"
            except PermissionError:
                self.scheduling = "default (SCHED_FIFO not permitted)"
        if cpu is not None:
            self.scheduling += f", core {cpu}"

    def huge_pages_kib(self) -> int | None:
        """The process's memory in transparent huge pages (KiB, ``AnonHugePages`` of
        ``/proc/PID/smaps_rollup``); ``None`` where the system does not say."""
        try:
            text = Path(f"/proc/{self._proc.pid}/smaps_rollup").read_text()
        except OSError:
            return None
        for line in text.splitlines():
            if line.startswith("AnonHugePages:"):
                return int(line.split()[1])
        return None

    def send(self, op: int, readings: Readings | None = None) -> int:
        """Send a request; returns its sequence number."""
        self._seq += 1
        values = [0.0] * 14 if readings is None else [math.nan if v is None else float(v) for v in readings]
        os.write(self._in, REQUEST.pack(op, self._seq, *values))
        return self._seq

    def receive(self, timeout_s: float | None) -> Reply | None:
        """The next reply, waiting at most ``timeout_s`` (``None``: until it comes); ``None`` if none came."""
        while len(self._buf) < REPLY.size:
            if timeout_s is not None:
                ready, _, _ = select.select([self._out], [], [], max(0.0, timeout_s))
                if not ready:
                    return None
            chunk = os.read(self._out, 64 * REPLY.size)
            if not chunk:
                raise ControllerProcessError(f"the controller's process exited (status {self._proc.wait()})")
            self._buf += chunk
            timeout_s = None if timeout_s is None else 0.0
        seq, latch_l, latch_r, outcome, control, footsteps, torque, reward, work, compute_ns, at, cpu_ns = (
            REPLY.unpack(self._buf[: REPLY.size])
        )
        self._buf = self._buf[REPLY.size :]
        if outcome not in (0, *OUTCOMES):
            raise ControllerProcessError(f"the controller answered outcome {outcome}, which it does not have")
        return Reply(
            seq,
            Command(torque, bool(latch_l), bool(latch_r)),
            OUTCOMES.get(outcome),
            bool(control),
            footsteps,
            reward,
            work,
            compute_ns * 1e-9,
            at,
            cpu_ns * 1e-9,
        )

    @property
    def last_seq(self) -> int:
        """The sequence number of the last request sent."""
        return self._seq

    def call(self, op: int, readings: Readings | None = None) -> Reply:
        """Send a request and wait for its reply (every earlier reply is read and dropped)."""
        seq = self.send(op, readings)
        while True:
            reply = self.receive(None)
            if reply.seq == seq:
                return reply

    def save(self) -> None:
        """Have the process write what it learned to its ``state_out``."""
        self.call(OP_SAVE)

    def close(self) -> None:
        """Quit the process and wait for it."""
        if self._proc.poll() is None:
            with contextlib.suppress(OSError):
                self.send(OP_QUIT)
            self._proc.stdin.close()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._proc.stdout.close()


@dataclass
class CLoopReport(WalkReport):
    """What :func:`run_c_loop` measured: :class:`~metawalker.runtime.link.WalkReport`, and
    the bus's timing (us unless named otherwise).

    :param scheduling: the controller process's scheduling; ``simulator_scheduling`` the
        simulator's (the hardware's side).
    :param latency_us: percentiles (50, 90, 99, 99.9) and maximum of the time from sending
        the readings to the controller's writing its command (paced only).
    :param compute_us: the controller's own compute per tick, wall time: mean, 99.9th percentile,
        maximum; ``compute_cpu_us`` the same in CPU time (preemption left out);
        ``compute_control_max_us`` the longest control tick's (CPU time), ``compute_control_cpu_us``
        the control ticks' percentiles (50, 90, 99), maximum and count, ``compute_hardware_cpu_us``
        the same of the other ticks (those without a control step), ``compute_start_cpu_us``
        the episode starts' (``mw_start``) maximum and count; ``compute_over_budget`` ticks whose
        CPU time exceeded 10 % of a tick, ``over_budget_ticks`` which (tick numbers from 0, the
        first 1,000).
    :param late_commands: ticks whose command was not there by the next tick's start (held);
        ``late_compute`` of those where the controller's compute (CPU time) alone exceeded the
        time left (``late_compute_ticks``: which, the first 1,000), ``late_hardware`` where the
        readings were sent after the deadline (the simulator's own lateness), ``late_preempted``
        the rest (scheduling, transport). Under a virtual machine a process's CPU time includes
        the time the host took its core, so what is booked to compute may be the host's.
    """

    scheduling: str = "default"
    simulator_scheduling: str = "default"
    latency_us: dict[str, float] = field(default_factory=dict)
    compute_us: dict[str, float] = field(default_factory=dict)
    compute_cpu_us: dict[str, float] = field(default_factory=dict)
    compute_control_max_us: float = 0.0
    compute_control_cpu_us: dict[str, float] = field(default_factory=dict)
    compute_hardware_cpu_us: dict[str, float] = field(default_factory=dict)
    compute_start_cpu_us: dict[str, float] = field(default_factory=dict)
    compute_over_budget: int = 0
    over_budget_ticks: list[int] = field(default_factory=list)
    late_commands: int = 0
    late_compute: int = 0
    late_compute_ticks: list[int] = field(default_factory=list)
    late_hardware: int = 0
    late_preempted: int = 0


SPIN_S = 2e-4
"""The last stretch before a tick's start is spun, not slept (s): a sleep may wake late."""


def _wait_until(deadline: float) -> None:
    """Sleep, then spin for the last :data:`SPIN_S`, until ``time.monotonic()`` reaches ``deadline``."""
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        if left > SPIN_S:
            time.sleep(left - SPIN_S)


def controller_core() -> int | None:
    """A core of its own for the controller's process: the last this process may run on, or
    ``None`` on a machine of one core (or one that does not say)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0))
    return cores[-1] if len(cores) > 1 else None


def realtime_scheduling(priority: int = 40) -> str:
    """Put this process under ``SCHED_FIFO`` at ``priority`` where the machine permits it.

    Returns what was granted: ``SCHED_FIFO`` or why not. :func:`default_scheduling` undoes it.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "default (no SCHED_FIFO on this system)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return "default (SCHED_FIFO not permitted)"
    return "SCHED_FIFO"


def default_scheduling() -> None:
    """Back to the default time-sharing scheduler."""
    if hasattr(os, "sched_setscheduler"):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def run_c_loop(
    link: RobotLink,
    process: CControllerProcess,
    seconds: float,
    *,
    realtime: bool = True,
    restart_after_end: bool = False,
    on_second: Any = None,
    mass_kg: float | None = None,
    sched_fifo: bool = False,
) -> CLoopReport:
    """Drive ``link`` with the controller in ``process`` for ``seconds`` of the robot's time.

    Each tick ``k``: ``link.write(command)``, ``readings = link.read()``, the readings sent to the
    process (a fault as ``OP_FAULT``). Paced (``realtime``), tick ``k + 1`` starts at ``(k + 1) x
    tick_s`` after the loop's start and its command is the newest reply received by then (the
    last one held when the reply is late); unpaced, the loop waits for every reply. An episode
    ends when the controller says so; with ``restart_after_end`` (learning) the link restarts
    the robot and a new episode begins, else the loop stops. The distance is
    ``Readings.hip_x_m`` (the link must give it). ``sched_fifo``: the loop runs under
    ``SCHED_FIFO`` where permitted (start the process with ``realtime_priority`` too), and off
    the core the process is pinned to, so that the simulator neither preempts the controller nor
    evicts its caches.
    """
    granted = realtime_scheduling() if sched_fifo else "default"
    affinity = os.sched_getaffinity(0) if sched_fifo and process.cpu is not None else None
    others = affinity - {process.cpu} if affinity is not None else None
    if others:
        os.sched_setaffinity(0, others)
    try:
        report = _run(link, process, seconds, realtime, restart_after_end, on_second, mass_kg)
    finally:
        if granted == "SCHED_FIFO":
            default_scheduling()
        if affinity is not None:
            os.sched_setaffinity(0, affinity)
    report.simulator_scheduling = granted
    return report


TICKS_LISTED = 1000
"""How many over-budget and late-for-compute ticks a report lists by number."""


def _percentiles(times: np.ndarray) -> dict[str, float]:
    """Percentiles 50, 90, 99, maximum and count of CPU times (us)."""
    return {f"p{q:g}": float(np.percentile(times, q)) for q in (50, 90, 99)} | {
        "max": float(times.max()),
        "count": int(times.size),
    }


def _run(
    link: RobotLink,
    process: CControllerProcess,
    seconds: float,
    realtime: bool,
    restart_after_end: bool,
    on_second: Any,
    mass_kg: float | None,
) -> CLoopReport:
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    mass = META.total_mass_kg if mass_kg is None else mass_kg
    dt = link.tick_s
    n_ticks = round(seconds / dt)
    per_second = max(1, round(1.0 / dt))
    report = CLoopReport(realtime=realtime, scheduling=process.scheduling)
    latency = np.zeros(n_ticks)
    compute = np.zeros(n_ticks)
    cpu = np.zeros(n_ticks)
    control_cpu: list[float] = []
    control = np.zeros(n_ticks, dtype=bool)
    start_cpu: list[float] = []
    control_max = 0.0
    done_fs, done_dist, done_work = 0, 0.0, 0.0

    def begin() -> tuple[Command, float]:
        readings = link.read()
        if readings.hip_x_m is None:
            raise ValueError("run_c_loop needs a link that measures the hip's position (hip_x_m)")
        reply = process.call(OP_START_L if link.stance == "L" else OP_START_R, readings)
        start_cpu.append(reply.cpu_s * 1e6)
        return reply.command, readings.hip_x_m

    command, x0 = begin()
    report.episodes = 1
    footsteps, work, x = 0, 0.0, x0
    pending: dict[int, tuple[int, float]] = {}  # seq: (tick, sent at)
    due: deque[tuple[int, Reply]] = deque()  # replies and the first tick they reach the actuators
    clock = time.monotonic  # the controller's replies are stamped on this clock
    t_start = clock()

    def take(reply: Reply) -> None:
        """Book a reply: its latency, its compute, whether it came late and why; when it acts."""
        nonlocal control_max
        j, sent_at = pending.pop(reply.seq)
        deadline = t_start + (j + 1) * dt
        latency[j] = (reply.replied_at - sent_at) * 1e6
        compute[j] = reply.compute_s * 1e6
        cpu[j] = reply.cpu_s * 1e6
        if reply.control:
            control_max = max(control_max, cpu[j])
            control_cpu.append(cpu[j])
            control[j] = True
        acts = j + 1
        if realtime and reply.replied_at > deadline:
            report.late_commands += 1
            if sent_at > deadline:
                report.late_hardware += 1
            elif reply.cpu_s > deadline - sent_at:
                report.late_compute += 1
                if len(report.late_compute_ticks) < TICKS_LISTED:
                    report.late_compute_ticks.append(j)
            else:
                report.late_preempted += 1
            acts = math.ceil((reply.replied_at - t_start) / dt)
        due.append((acts, reply))

    def drain() -> None:
        while pending:
            take(process.receive(None))

    k = 0
    while k < n_ticks:
        newest = None
        while due and due[0][0] <= k:
            newest = due.popleft()[1]
            if newest.outcome is not None:
                break
        if newest is not None:
            command = newest.command
            footsteps, work = newest.footsteps, newest.motor_work_j
            report.last_torque_nm = command.hip_torque_nm
            if newest.outcome is not None:
                drain()
                due.clear()
                done_fs, done_dist, done_work = done_fs + footsteps, done_dist + x - x0, done_work + work
                footsteps, work = 0, 0.0
                report.outcomes.append(newest.outcome.value)
                if not restart_after_end:
                    report.outcome = newest.outcome.value
                    x0 = x
                    break
                link.restart()
                command, x0 = begin()
                x = x0
                report.episodes += 1
        if realtime:
            _wait_until(t_start + k * dt)
        link.write(command)
        readings = link.read()
        x = readings.hip_x_m
        sent_at = clock()  # before the send: the process may answer before it returns
        op = OP_FAULT if link.fault is not None else (OP_TICK_FLOOR_ENDED if floor_ended(link) else OP_TICK)
        seq = process.send(op, readings)
        pending[seq] = (k, sent_at)
        deadline = t_start + (k + 1) * dt
        while seq in pending:
            reply = process.receive(deadline - clock() if realtime else None)
            if reply is None:
                break
            take(reply)
        k += 1
        report.ticks = k
        if on_second is not None and k % per_second == 0:
            report.footsteps = done_fs + footsteps
            report.distance_m = done_dist + x - x0
            report.time_s = k * dt
            report.speed_mps = report.distance_m / report.time_s
            on_second(report)
    drain()
    for _, reply in due:  # the last ticks' answers: their footsteps and work count
        footsteps, work = reply.footsteps, reply.motor_work_j
        if reply.outcome is not None:
            report.outcomes.append(reply.outcome.value)
            report.outcome = reply.outcome.value
            break
    done_fs, done_dist, done_work = done_fs + footsteps, done_dist + x - x0, done_work + work
    report.wall_s = clock() - t_start
    n = report.ticks
    if n:
        if realtime:
            lat = latency[:n]
            report.latency_us = {f"p{q:g}": float(np.percentile(lat, q)) for q in (50, 90, 99, 99.9)} | {
                "max": float(lat.max())
            }
        for name, times in (("compute_us", compute[:n]), ("compute_cpu_us", cpu[:n])):
            stats = {"mean": times.mean(), "p99.9": np.percentile(times, 99.9), "max": times.max()}
            setattr(report, name, {k: float(v) for k, v in stats.items()})
        over = np.flatnonzero(cpu[:n] > 0.1 * dt * 1e6)
        report.compute_over_budget = int(over.size)
        report.over_budget_ticks = [int(j) for j in over[:TICKS_LISTED]]
        if control_cpu:
            report.compute_control_cpu_us = _percentiles(np.array(control_cpu))
        hardware = cpu[:n][~control[:n]]
        if hardware.size:
            report.compute_hardware_cpu_us = _percentiles(hardware)
    if start_cpu:
        report.compute_start_cpu_us = {"max": float(max(start_cpu)), "count": len(start_cpu)}
    report.compute_control_max_us = control_max
    report.finish(dt, done_fs, done_dist, done_work, mass)
    return report


__all__ = [
    "CControllerProcess",
    "CLoopReport",
    "ControllerProcessError",
    "Reply",
    "build_robot_program",
    "run_c_loop",
]
