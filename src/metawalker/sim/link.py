"""The simulated robot behind a hardware link: :class:`SimLink`.

:class:`SimLink` puts the MuJoCo model where the robot would be, behind the
same calls a hardware link answers (``metawalker.runtime.RobotLink``: ``read``,
``write``, ``tick_s``, ``restart``, ``fault``, ``close``). One
:meth:`SimLink.write` is one hardware tick: it applies the hip torque and the
two knee-latch commands and advances the physics by one step;
:meth:`SimLink.read` then gives what the hardware reads (``Walker.readings``).

The knee latches: in the simulator's own loop the robot's logic runs inside
the compiled physics kernel, which writes the latch flags (``eq_active``)
itself. Here the on-board runtime runs that logic, so the link never calls the
kernel: it steps MuJoCo directly (``mujoco.mj_step``, the same C function the
kernel calls) and the commanded latches are the only writer of the flags. The
Walker's own logic state stays idle at its reset (its ``footsteps``,
``motor_work_j`` and ``status`` do not move); the runtime counts those.

Options a real robot has and the simulator does not: a control delay of whole
physics steps (the command written at tick ``k`` reaches the actuators at tick
``k + delay_steps``; until then the previous command is held, after a restart
zero torque with both knees latched), the robot's own sensing
(:class:`~metawalker.robot.sensing.Sensing`: encoder counts, rates from
differenced counts through a filter, the body's angle from the stance ankle
instead of an inclinometer) and Gaussian sensor noise (seeded) on the angles
(rad) and rates (rad/s) it reads, added after the sensing. Foot switches, fall
detectors and the hip's position are given exactly. With neither, the runtime driven through this
link walks exactly as the simulator's greedy run (``tests/test_simlink.py``).

Blow-ups are the rulebook's (:mod:`metawalker.robot.ends`), checked as the
Walker checks them: runaway or non-finite velocities, the body far off and
the clock jumping after every tick, a foot too deep in the floor at the end of
every control step of the walker's rate. So the link reports a blow-up
(:attr:`SimLink.fault`) in the control step where the Walker's own run does.
"""

from __future__ import annotations

import math
from collections import deque

import mujoco
import numpy as np

from metawalker.robot.ends import FLOOR_END_MARGIN_M, clock_jumped, ran_away
from metawalker.robot.logic import Command, Readings
from metawalker.robot.sensing import JointTruth, Sensing, Sensor
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, Walker, lag_factor

_NOISY = (
    "body_rad",
    "hip_l_rad",
    "hip_r_rad",
    "knee_l_rad",
    "knee_r_rad",
    "body_rate_rps",
    "hip_rate_l_rps",
    "hip_rate_r_rps",
    "knee_rate_l_rps",
    "knee_rate_r_rps",
)

_HOLD = (0.0, True, True)


class SimLink:
    """The MuJoCo Meta as a stand-in robot behind a hardware link.

    :param walker: the simulated robot on its floor; its physics step is the
        link's tick. Its torque limit clips the applied torque (as the motor's
        driver would).
    :param initial: the condition :meth:`restart` puts the robot in (an operator
        standing it up).
    :param delay_steps: control delay in whole physics steps (>= 0).
    :param noise_sigma: standard deviation of the Gaussian noise added to every
        angle (rad) and every rate (rad/s) that :meth:`read` returns (>= 0).
    :param seed: seed of the noise stream.
    :param sensing: how the robot senses its joints (default: exactly, with an inclinometer).

    The walker's motor model (:meth:`Walker.set_actuation`) may hold a lag (the actuator's
    first-order lag, integrated as the Walker's kernel integrates it, so that a walk on the link
    is the simulator's); the delay is the link's own (``delay_steps``).
    """

    def __init__(
        self,
        walker: Walker,
        initial: InitialCondition = PAPER_INITIAL,
        *,
        delay_steps: int = 0,
        noise_sigma: float = 0.0,
        seed: int = 0,
        sensing: Sensing | None = None,
    ) -> None:
        if not (isinstance(delay_steps, int) and delay_steps >= 0):
            raise ValueError(f"the delay must be a whole number of physics steps >= 0, got {delay_steps!r}")
        if not (math.isfinite(noise_sigma) and noise_sigma >= 0):
            raise ValueError(f"the sensor noise must be >= 0, got {noise_sigma!r}")
        actuation = walker.actuation
        if actuation is not None and (actuation.delay_steps or actuation.pd_angle_quantum_rad):
            raise ValueError(
                "the link models the motor's lag only: give the delay as delay_steps and sensing as "
                f"sensing, not in the walker's actuation ({actuation})"
            )
        lag_s = actuation.lag_s if actuation is not None else 0.0
        self._alpha = lag_factor(float(walker.physics.physics_dt_s), lag_s)
        self._lagged = 0.0
        self.walker = walker
        self.initial = initial
        self.delay_steps = delay_steps
        self.noise_sigma = float(noise_sigma)
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self.sensing = sensing if sensing is not None else Sensing()
        self._sensor = (
            None if self.sensing.exact else Sensor(self.sensing, float(walker.physics.physics_dt_s))
        )
        self._ankle_q = tuple(walker.qpos_address(f"ankle_{s}") for s in "LR")
        self._ankle_v = tuple(walker.dof_address(f"ankle_{s}") for s in "LR")
        self._pending: deque[tuple[float, bool, bool]] = deque()
        self._applied: tuple[float, bool, bool] = _HOLD
        self._latch = (walker.model.equality("latch_L").id, walker.model.equality("latch_R").id)
        self._max_speed = walker.gait.max_speed
        d = walker.data  # views into mjData, made once (an attribute access makes a new view)
        self._ctrl, self._eq, self._qvel, self._qpos = d.ctrl, d.eq_active, d.qvel, d.qpos
        self._q_z = walker.qpos_address("root_z")
        self._q_x = walker.qpos_address("root_x")
        self._floor_end = float(walker.floor_end_x_m)
        self._limit = float(walker.torque_limit_nm)
        self._step_args = (walker.model, d)
        self._ticks_per_control = walker.n_substeps  # a foot too deep is checked at their end
        self._dt = float(walker.physics.physics_dt_s)
        self.ticks = 0
        """Hardware ticks (physics steps) since the last :meth:`restart`."""
        self.fault: str | None = None
        """``"blew up"`` once the physics failed (non-finite or runaway state); ``None`` while healthy."""
        self.floor_ended = False
        """True once the hip came within ``FLOOR_END_MARGIN_M`` of a finite floor's end, checked at the
        end of every control step of the walker's rate, as the rulebook checks it for the Walker: an
        end the robot cannot see itself, which the loop hands its controller."""
        self._closed = False
        self.restart()

    @property
    def tick_s(self) -> float:
        """The hardware period: the walker's physics step (s)."""
        return float(self.walker.physics.physics_dt_s)

    @property
    def stance(self) -> str:
        """The leg the robot stands on after a restart (``"L"`` or ``"R"``, from :attr:`initial`)."""
        return self.initial.stance

    @property
    def applied(self) -> tuple[float, bool, bool]:
        """The command on the actuators during the last tick: (torque N m, latch L, latch R)."""
        return self._applied

    def restart(self) -> Readings:
        """Stand the robot in :attr:`initial` (knees latched, no torque, nothing pending); its readings."""
        self._check_open()
        self.walker.reset(self.initial)
        self.walker.data.ctrl[0] = 0.0
        self._pending.clear()
        self._applied = _HOLD
        self._lagged = 0.0
        self.ticks = 0
        self.fault = None
        self.floor_ended = False
        if self._sensor is not None:
            r = self.walker.readings()
            return self._noisy(self._sensor.reset(r, self._ankles(), 0 if self.initial.stance == "L" else 1))
        return self.read()

    def write(self, command: Command) -> None:
        """Send ``command`` to the actuators and advance the physics by one tick.

        With a delay the command joins a queue and the one written
        ``delay_steps`` ticks ago is applied (the last applied one is held while
        the queue fills). The torque is clipped to the walker's limit. After a
        fault the physics stays where it failed.
        """
        self._check_open()
        tau, left, right = float(command[0]), bool(command[1]), bool(command[2])
        if not math.isfinite(tau):
            raise ValueError(f"hip torque must be finite, got {command[0]!r}")
        self._pending.append((tau, left, right))
        if len(self._pending) > self.delay_steps:
            self._applied = self._pending.popleft()
        if self.fault is not None:
            return
        tau, left, right = self._applied
        limit, eq = self._limit, self._eq
        tau = limit if tau > limit else (-limit if tau < -limit else tau)
        if self._alpha < 1.0:
            self._lagged += self._alpha * (tau - self._lagged)
            tau = self._lagged
        self._ctrl[0] = tau
        eq[self._latch[0]] = 1 if left else 0
        eq[self._latch[1]] = 1 if right else 0
        mujoco.mj_step(*self._step_args)
        self.ticks += 1
        dt = self._dt
        control_end = self.ticks % self._ticks_per_control == 0
        if (
            ran_away(self._qvel, self._qpos[self._q_z], self._max_speed)
            or clock_jumped(self._step_args[1].time, self.ticks * dt, 0.5 * dt)
            or (control_end and self.walker.too_deep())
        ):
            self.fault = "blew up"
        elif control_end and self._qpos[self._q_x] >= self._floor_end - FLOOR_END_MARGIN_M:
            self.floor_ended = True

    def read(self) -> Readings:
        """What the hardware reads now (:meth:`Walker.readings`), sensed as :attr:`sensing` says, with
        the sensor noise if any. With counts every call is one tick of the rate filters: call it once per
        tick, as the loop does."""
        self._check_open()
        r = self.walker.readings()
        if self._sensor is not None:
            r = self._sensor.read(r, self._ankles())
        return self._noisy(r)

    def _ankles(self) -> JointTruth:
        q, v = self._qpos, self._qvel
        (ql, qr), (vl, vr) = self._ankle_q, self._ankle_v
        return JointTruth(float(q[ql]), float(q[qr]), float(v[vl]), float(v[vr]))

    def _noisy(self, r: Readings) -> Readings:
        if self.noise_sigma == 0.0:
            return r
        noise = self._rng.normal(0.0, self.noise_sigma, len(_NOISY))
        return r._replace(
            **{name: getattr(r, name) + float(e) for name, e in zip(_NOISY, noise, strict=True)}
        )

    @property
    def hip_x_m(self) -> float:
        """The hip's true forward position (m)."""
        return self.walker.hip_x_m

    @property
    def time_s(self) -> float:
        """Simulated time since the last :meth:`restart` (s)."""
        return self.ticks * self.tick_s

    def close(self) -> None:
        """Release the link: zero torque; later calls raise ``RuntimeError``."""
        if not self._closed:
            self.walker.data.ctrl[0] = 0.0
            self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the link is closed")


__all__ = ["SimLink"]
