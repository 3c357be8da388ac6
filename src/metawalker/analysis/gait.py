"""Limit cycles of Meta's step-to-step map: fixed points, Floquet multipliers, gait sensitivity norm.

The **Poincare section** is the heel strike. A state on it is written in
stance/swing terms, "stance" being the leg that has just landed, so that a
period-one gait of the symmetric walker is a fixed point of one step. Two kinds
of section, chosen by the controller's rate (:func:`section_kind`, see
``docs/gait_analysis.md``):

``crossing`` (an autonomous closed loop: Meta's PD inside the physics loop at
2 kHz with the default 0.5 ms physics, a passive spring, or any controller at physics rate)
    the instant the landing foot's lowest point reaches the floor, located between
    two physics steps by linear interpolation. The system is autonomous, so the
    section removes the time along the orbit; the landing foot rests exactly on
    the floor and both knees are latched straight at that instant.

``tick`` (a controller sampled once per control step of several physics steps,
e.g. a learned policy or the PD at 25 Hz)
    the last control tick before a counted heel strike. The control clock is part
    of the system, so the section is on the clock; the tick before the strike (not
    the one after) keeps the violent first milliseconds of the impact out of the
    section state. The time since the previous heel strike is then a coordinate
    (it does not act on the dynamics but gives the step time).

Coordinates (:data:`SECTION_COORDS`, angles absolute against the floor normal,
rad and rad/s, heights in m, time in s): the stance and swing thigh angles, the
swing knee angle, both ankle joint angles, the height of the stance foot's lowest
point above the floor, the hip velocity (forward, up), the rates of the same
angles, the time since the heel strike, and the heights of the swing foot's heel
and toe spheres above the floor. Removed by the constraints: the
forward position (the gait is invariant to it), the body angle (the bisecting
hip holds it at the mean of the thigh angles) and the stance knee (latched).
On a ``crossing`` section the stance foot height, the swing knee and its rate
and the time are fixed at zero, and the swing (trailing) foot, which is on the
stiff floor contact at the strike, is given by its heel and toe heights instead
of the swing thigh and ankle angles (which follow from them), leaving 10 free
coordinates; on a ``tick`` section the swing knee is latched (angle and rate
zero) and the angles are used, leaving 12.

The module uses the Walker's public interface only: joint addresses by name,
``snapshot`` / ``restore``, ``set_gait_state`` to place a section state, and
``step_traced`` to replay the control step of a heel strike physics step by
physics step (so the walker itself can run at a coarse control rate).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from metawalker.robot.params import GRAVITY_MPS2
from metawalker.robot.terrain import TileTerrain
from metawalker.sim import SimStatus
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, Walker
from metawalker.task import Controller, Outcome, use_controller

SectionKind = Literal["crossing", "tick"]

SECTION_COORDS: tuple[str, ...] = (
    "stance_thigh_rad",
    "swing_thigh_rad",
    "swing_knee_rad",
    "stance_ankle_rad",
    "swing_ankle_rad",
    "stance_foot_height_m",
    "hip_vx_mps",
    "hip_vz_mps",
    "stance_thigh_rate_rps",
    "swing_thigh_rate_rps",
    "swing_knee_rate_rps",
    "stance_ankle_rate_rps",
    "swing_ankle_rate_rps",
    "time_since_strike_s",
    "swing_heel_height_m",
    "swing_toe_height_m",
)
"""Names of the section coordinates, in the order of a full section vector."""

_I = {name: i for i, name in enumerate(SECTION_COORDS)}
_FIXED_ON_CROSSING = ("swing_knee_rad", "stance_foot_height_m", "swing_knee_rate_rps", "time_since_strike_s")
_FIXED_ON_TICK = ("swing_knee_rad", "swing_knee_rate_rps")
_FIXED = {"crossing": _FIXED_ON_CROSSING, "tick": _FIXED_ON_TICK}
_DERIVED = {
    "crossing": ("swing_thigh_rad", "swing_ankle_rad"),
    "tick": ("swing_heel_height_m", "swing_toe_height_m"),
}
"""Coordinates of a full section vector that follow from the free ones. On a ``crossing``
section the trailing foot is on (or just leaving) the stiff floor contact at the strike,
whose sag under load is a few micrometres: its heel and toe heights are the coordinates,
and the swing thigh and ankle angles follow, so that perturbing any other coordinate
never presses that foot into the floor (see ``docs/gait_analysis.md``). On a ``tick``
section (the landing foot in the air) the angles are the coordinates."""
FREE_COORDS: dict[str, tuple[int, ...]] = {
    kind: tuple(i for i, n in enumerate(SECTION_COORDS) if n not in fixed and n not in _DERIVED[kind])
    for kind, fixed in _FIXED.items()
}
"""Indices of the free coordinates of each section kind."""

_FD_SCALE = np.array([1, 1, 1, 1, 1, 0.01, 1, 1, 1, 1, 1, 1, 1, 1, 1e-4, 1e-4], dtype=float)
"""Finite-difference step of each coordinate, in units of the ``fd_step`` argument (the
trailing foot's heights: 0.1-0.2 um, a tenth of the contact's static sag)."""

LANDING_CLEARANCE_M = 1e-9
"""Height of the landing foot above the floor when a ``crossing`` section state is placed (m)."""

TICK_RESIDUAL_TOLERANCE = 1e-2
"""On a ``tick`` section the map jumps by a few 1e-3 (the heel contact starts on the
physics grid, the control clock ticks every 40 ms): Newton's residual stops at that
level, and a point within this max-norm residual is taken as the gait (rad, rad/s, m, s)."""

ANALYSIS_PHYSICS_DT_S = 1e-4
"""The physics step (s) the heel-strike analysis is documented at: there its multipliers
agree with a kicked walk's at half the step (``docs/gait_analysis.md``, "Convergence");
at the model's 0.5 ms the map's contact-timing jumps bias the differences."""

OUTPUT_NAMES = ("step_time_s", "step_length_m")
"""The gait indicators of the gait sensitivity norm, in the order of the output vectors."""


class StepFailedError(RuntimeError):
    """The step from a section state did not reach the next section.

    :param reason: ``fall``, ``blowup``, ``timeout`` (no heel strike within the time
        limit) or ``uncounted`` (a heel strike the footstep rule refuses).
    """

    def __init__(self, reason: str, time_s: float) -> None:
        super().__init__(f"step failed: {reason} after {time_s:.3f} s")
        self.reason = reason
        self.time_s = time_s


# --------------------------------------------------------------------------------------------
# The Walker as the analysis uses it: addresses by name, placing a state, records
# --------------------------------------------------------------------------------------------

FAILURE_REASONS = {SimStatus.FELL: Outcome.FELL.value, SimStatus.BLEW_UP: Outcome.BLEW_UP.value}
"""The name of a failed step's reason, as the episode outcomes write it."""


class _Addr:
    """qpos and qvel addresses of the joints the section uses, looked up by name."""

    def __init__(self, walker: Walker) -> None:
        q, v = walker.qpos_address, walker.dof_address
        self.nq, self.nv = walker.model.nq, walker.model.nv
        self.qx, self.qz, self.qp = q("root_x"), q("root_z"), q("root_pitch")
        self.vx, self.vz, self.vp = v("root_x"), v("root_z"), v("root_pitch")
        self.qhip = (q("hip_L"), q("hip_R"))
        self.qknee = (q("knee_L"), q("knee_R"))
        self.qankle = (q("ankle_L"), q("ankle_R"))
        self.vhip = (v("hip_L"), v("hip_R"))
        self.vknee = (v("knee_L"), v("knee_R"))
        self.vankle = (v("ankle_L"), v("ankle_R"))


def section_kind(walker: Walker, controller: Controller) -> SectionKind:
    """The section a controller on a walker is analysed on.

    ``crossing`` when the closed loop is autonomous: the controller runs inside the
    physics loop at every physics step (Meta's PD at 2 kHz with 0.5 ms physics, a hip
    spring), at any control rate of the walker; or it is sampled once per control
    step and the control step is one physics step. ``tick`` for a controller sampled
    once per control step of several physics steps. An in-loop PD slower than the
    physics has a clock of its own that no section here follows: analyse it sampled
    per control step instead (``PDController(rate_hz=R, in_loop=False)`` on a Walker
    at ``R`` Hz, the same law on the same clock); ``ValueError`` otherwise.
    """
    inner = getattr(controller, "inner_pd", None)
    if inner is not None:
        rate = inner[1]
        if rate is None or round(1.0 / (rate * walker.physics.physics_dt_s)) == 1:
            return "crossing"
        raise ValueError(
            f"an in-loop PD at {rate:g} Hz is slower than the physics: analyse it sampled per "
            f"control step on a walker at {rate:g} Hz (in_loop=False)"
        )
    return "crossing" if walker.n_substeps == 1 else "tick"


def _place(
    walker: Walker,
    qpos: np.ndarray,
    qvel: np.ndarray,
    *,
    swing_latched: bool,
    release_pending: bool,
    knee_flexed: bool,
    since_strike_s: float,
) -> None:
    """Put the walker in a given state, the left leg standing, with the robot's logic set to
    match (counters, work and clock restart at 0)."""
    walker.reset()
    d = walker.data
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    mujoco.mj_forward(walker.model, d)
    walker.set_gait_state(
        "L",
        swing_knee_latched=swing_latched,
        knee_release_in_s=walker.gait.knee_release_delay_s if release_pending else None,
        swing_knee_flexed=knee_flexed,
        since_heel_strike_s=since_strike_s,
    )


def _record(walker: Walker) -> tuple:
    """``(time, qpos, qvel, motor work, footsteps)`` of the walker's current physics state."""
    d = walker.data
    return (float(d.time), d.qpos.copy(), d.qvel.copy(), walker.motor_work_j, walker.footsteps)


def set_slope(walker: Walker, slope_rad: float) -> None:
    """Tilt gravity so that the walker's flat floor is a slope of ``slope_rad`` (rad,
    positive downhill in the walking direction).

    Exactly equivalent to walking down a uniform slope, in a frame whose x axis runs
    along it: angles are then measured from the floor's normal. Used instead of the
    ``ramp`` terrain because a uniform slope has no start edge and keeps the flat
    floor's contact pairs.
    """
    walker.model.opt.gravity[:] = (
        GRAVITY_MPS2 * math.sin(slope_rad),
        0.0,
        -GRAVITY_MPS2 * math.cos(slope_rad),
    )


# --------------------------------------------------------------------------------------------
# Geometry on a scratch copy of the data (never disturbs the running simulation)
# --------------------------------------------------------------------------------------------


class _Geometry:
    def __init__(self, walker: Walker) -> None:
        m = walker.model
        self.walker = walker
        self.scratch = mujoco.MjData(m)
        self.spheres = [(m.geom(f"heel_{s}").id, m.geom(f"toe_{s}").id) for s in "LR"]
        self.feet = [m.body(f"foot_{s}").id for s in "LR"]
        self.radius = walker.params.foot.radius_m
        self.addr = _Addr(walker)

    def _kin(self, qpos: np.ndarray) -> mujoco.MjData:
        d = self.scratch
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.walker.model, d)
        return d

    def lowest_point(self, qpos: np.ndarray, side: int) -> tuple[float, float]:
        """Forward position and height above the floor (m) of a foot's lowest point."""
        d = self._kin(qpos)
        best = (0.0, math.inf)
        for g in self.spheres[side]:
            x = float(d.geom_xpos[g, 0])
            h = float(d.geom_xpos[g, 2]) - self.radius - self.walker.floor_height_at(x)
            if h < best[1]:
                best = (x, h)
        return best

    def heel(self, qpos: np.ndarray, side: int) -> tuple[float, float]:
        """Forward position and height above the floor (m) of a foot's heel sphere bottom."""
        d = self._kin(qpos)
        g = self.spheres[side][0]
        x = float(d.geom_xpos[g, 0])
        return x, float(d.geom_xpos[g, 2]) - self.radius - self.walker.floor_height_at(x)

    def sphere_heights(self, qpos: np.ndarray, side: int) -> tuple[float, float]:
        """Heights above the floor (m) of the bottoms of a foot's heel and toe spheres."""
        d = self._kin(qpos)
        out = []
        for g in self.spheres[side]:
            x = float(d.geom_xpos[g, 0])
            out.append(float(d.geom_xpos[g, 2]) - self.radius - self.walker.floor_height_at(x))
        return out[0], out[1]

    def ankle_x(self, qpos: np.ndarray) -> tuple[float, float]:
        d = self._kin(qpos)
        return float(d.xpos[self.feet[0], 0]), float(d.xpos[self.feet[1], 0])


# --------------------------------------------------------------------------------------------
# Section coordinates
# --------------------------------------------------------------------------------------------


def _reduce(geo: _Geometry, qpos: np.ndarray, qvel: np.ndarray, stance: int, since_s: float) -> np.ndarray:
    """Full section vector of a MuJoCo state, ``stance`` being the leg that has just landed."""
    sw, ad = 1 - stance, geo.addr
    p, pv = qpos[ad.qp], qvel[ad.vp]
    x = np.empty(len(SECTION_COORDS))
    x[0] = p + qpos[ad.qhip[stance]]
    x[1] = p + qpos[ad.qhip[sw]]
    x[2] = qpos[ad.qknee[sw]]
    x[3] = qpos[ad.qankle[stance]]
    x[4] = qpos[ad.qankle[sw]]
    x[5] = geo.heel(qpos, stance)[1]
    x[6] = qvel[ad.vx]
    x[7] = qvel[ad.vz]
    x[8] = pv + qvel[ad.vhip[stance]]
    x[9] = pv + qvel[ad.vhip[sw]]
    x[10] = qvel[ad.vknee[sw]]
    x[11] = qvel[ad.vankle[stance]]
    x[12] = qvel[ad.vankle[sw]]
    x[13] = since_s
    x[14], x[15] = geo.sphere_heights(qpos, sw)
    return x


def _lift(geo: _Geometry, x: np.ndarray, feet_heights: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo ``qpos, qvel`` of a full section vector, the left leg standing with the
    bottom of its heel at forward position 0 and ``stance_foot_height_m`` above the floor.

    ``feet_heights``: the swing thigh and ankle angles are solved (Newton, from the values
    in ``x``) so that the swing foot's heel and toe spheres are at ``swing_heel_height_m``
    and ``swing_toe_height_m`` above the floor; ``x`` is updated with them.
    """
    if feet_heights:
        target = x[[14, 15]]
        for _ in range(20):
            qpos, _ = _lift(geo, x)
            r = np.array(geo.sphere_heights(qpos, 1)) - target
            if np.max(np.abs(r)) < 1e-14:
                break
            jac = np.empty((2, 2))
            for k, i in enumerate((1, 4)):
                xp = x.copy()
                xp[i] += 1e-7
                jac[:, k] = (np.array(geo.sphere_heights(_lift(geo, xp)[0], 1)) - target - r) / 1e-7
            x[[1, 4]] -= np.linalg.solve(jac, r)
        else:
            raise StepFailedError("placement", 0.0)
    ad = geo.addr
    qpos = np.zeros(ad.nq)
    qvel = np.zeros(ad.nv)
    pitch = 0.5 * (x[0] + x[1])
    qpos[ad.qp] = pitch
    qpos[ad.qhip[0]] = x[0] - pitch
    qpos[ad.qhip[1]] = x[1] - pitch
    qpos[ad.qknee[1]] = x[2]
    qpos[ad.qankle[0]] = x[3]
    qpos[ad.qankle[1]] = x[4]
    cx, h = geo.heel(qpos, 0)
    qpos[ad.qx] = -cx
    qpos[ad.qz] = x[5] - h + geo.walker.floor_height_at(0.0)
    pv = 0.5 * (x[8] + x[9])
    qvel[ad.vx] = x[6]
    qvel[ad.vz] = x[7]
    qvel[ad.vp] = pv
    qvel[ad.vhip[0]] = x[8] - pv
    qvel[ad.vhip[1]] = x[9] - pv
    qvel[ad.vknee[1]] = x[10]
    qvel[ad.vankle[0]] = x[11]
    qvel[ad.vankle[1]] = x[12]
    return qpos, qvel


# --------------------------------------------------------------------------------------------
# One step
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepOutcome:
    """One step from a section to the next.

    :param section: the full section vector at the next section (see :data:`SECTION_COORDS`).
    :param strike_time_s: walker time of the step's heel strike (the interpolated instant
        the landing foot's lowest point reaches the floor, s): on a ``crossing`` section the
        strike ending the step, on a ``tick`` section the one just after its start.
    :param section_time_s: walker time of the next section (s).
    :param step_length_m: forward distance between the ankles at that heel strike (m).
    :param work_j: motor work from the start to the next section (J).
    :param hip_x_m: forward hip position at the next section (m).
    :param clean_crossing: False when no crossing of the floor by the landing foot was
        found just before the heel strike (it was scuffing); the strike time is then the
        detection time.
    """

    section: np.ndarray
    strike_time_s: float
    section_time_s: float
    step_length_m: float
    work_j: float
    hip_x_m: float
    clean_crossing: bool


def _strike(walker: Walker, controller: Controller, geo: _Geometry, ring: deque, t_limit: float):
    """Run to the next counted heel strike; return the interpolated crossing of the floor by
    the landing foot ``(t, qpos, qvel, work, clean)``, the landing leg and the tick records.

    ``ring`` holds the records at the starts of the last few control steps (the last one
    the start of the step about to be taken). On a walker whose control step is several
    physics steps, the control steps from the one in which the landing foot reached the
    floor to the one in which the heel strike was detected are replayed physics step by
    physics step, so the crossing is always interpolated between two neighbouring physics
    steps (the foot can reach the floor a control step or more before the switch reads it).
    """
    replay = walker.n_substeps > 1
    taken: deque[tuple] = deque(maxlen=ring.maxlen)  # (snapshot, motor torque) of each step
    while True:
        stance_before = 1 if walker.mirrored else 0
        tau = float(controller.torque(walker.obs))
        if replay:
            taken.append((walker.snapshot(), -tau if stance_before else tau))
        res = walker.step_symmetric(tau)
        if res.status != SimStatus.RUNNING:
            raise StepFailedError(FAILURE_REASONS[res.status], walker.time_s)
        if res.touchdowns and not res.footsteps:
            raise StepFailedError("uncounted", walker.time_s)
        if res.footsteps:
            break
        ring.append(_record(walker))
        if walker.time_s >= t_limit:
            raise StepFailedError(Outcome.TIMED_OUT.value, walker.time_s)
    landing = 1 - stance_before
    end = _record(walker)
    ticks = list(ring)
    if replay:
        # ring[-k] is the start of the step taken[-k]. Replay from the start of the last
        # control step in which the landing foot went from above the floor to on or below it
        # (the strike's own step if none), through the strike's step (the same torques in
        # the motor's frame, ignored when the PD runs in the loop).
        starts = list(ring)[-len(taken) :]
        h = [geo.lowest_point(r[1], landing)[1] for r in (*starts, end)]
        first = next((k for k in range(len(starts) - 1, -1, -1) if h[k] > 0.0 >= h[k + 1]), len(starts) - 1)
        walker.restore(taken[first][0])
        rows: list[tuple] = []
        for _, motor_tau in list(taken)[first:]:
            walker.step_traced(motor_tau, lambda w: rows.append(_record(w)))
        if not (np.array_equal(rows[-1][1], end[1]) and np.array_equal(rows[-1][2], end[2])):
            raise RuntimeError("replaying a control step did not reproduce it")
        n0 = end[4] - 1
        detect = next(i for i, r in enumerate(rows) if r[4] > n0)
        hist = [starts[first], *rows[: detect + 1]]
    else:
        hist = [*ring, end]
    ring.clear()
    ring.append(end)
    heights = [geo.lowest_point(r[1], landing)[1] for r in hist]
    j = next((i for i in range(len(hist) - 2, -1, -1) if heights[i] > 0.0 >= heights[i + 1]), None)
    if j is None:
        a = b = hist[-1]
        s, clean = 0.0, False
    else:
        a, b = hist[j], hist[j + 1]
        s, clean = heights[j] / (heights[j] - heights[j + 1]), True
    cross = (
        (1 - s) * a[0] + s * b[0],
        (1 - s) * a[1] + s * b[1],
        (1 - s) * a[2] + s * b[2],
        (1 - s) * a[3] + s * b[3],
        clean,
    )
    return cross, landing, ticks


def _advance(
    walker: Walker,
    controller: Controller,
    geo: _Geometry,
    kind: SectionKind,
    max_step_s: float,
    *,
    strikes: int,
    prev_strike_s: float,
) -> StepOutcome:
    """Run the walker from its current state through ``strikes`` counted heel strikes and
    return the section of the last one (its crossing, or the last tick before it)."""
    ring: deque[tuple] = deque([_record(walker)], maxlen=4)
    first = None
    for _ in range(strikes):
        cross, landing, ticks = _strike(walker, controller, geo, ring, walker.time_s + max_step_s)
        ax = geo.ankle_x(cross[1])
        length = ax[landing] - ax[1 - landing]
        if first is None:
            first = (cross[0], length, cross[4])
        last_prev, prev_strike_s = prev_strike_s, cross[0]
    t_strike, q, v, work, clean = cross
    if kind == "crossing":
        sec = _reduce(geo, q, v, landing, 0.0)
        sec[[_I[n] for n in _FIXED_ON_CROSSING]] = 0.0
        return StepOutcome(sec, first[0], t_strike, first[1], work, float(q[geo.addr.qx]), first[2] and clean)
    tick = next(r for r in reversed(ticks) if r[0] <= t_strike)
    sec = _reduce(geo, tick[1], tick[2], 1 - landing, tick[0] - last_prev)
    sec[[_I[n] for n in _FIXED_ON_TICK]] = 0.0
    return StepOutcome(
        sec, first[0], tick[0], first[1], tick[3], float(tick[1][geo.addr.qx]), first[2] and clean
    )


class SectionMap:
    """The step-to-step map of a walker and controller on a given section.

    :param walker: the walker (its terrain, control rate, physics and gait logic are used
        as they are; its state is overwritten).
    :param controller: a memoryless controller (it is reset at every section).
    :param kind: ``crossing`` or ``tick``; by default :func:`section_kind`.
    :param max_step_s: a step without a counted heel strike within this time fails (s).
    """

    def __init__(
        self,
        walker: Walker,
        controller: Controller,
        kind: SectionKind | None = None,
        max_step_s: float = 3.0,
    ) -> None:
        self.walker = walker
        self.controller = controller
        self.kind: SectionKind = kind or section_kind(walker, controller)
        self.free = FREE_COORDS[self.kind]
        self.max_step_s = max_step_s
        self.geo = _Geometry(walker)
        self.evaluations = 0
        self.start_hip_x_m = 0.0
        use_controller(walker, controller)

    def full(self, xfree: np.ndarray, template: np.ndarray | None = None) -> np.ndarray:
        """A full section vector with the free coordinates ``xfree`` (fixed ones zero or
        taken from ``template``)."""
        x = np.zeros(len(SECTION_COORDS)) if template is None else np.array(template, dtype=float)
        x[[_I[n] for n in _FIXED[self.kind]]] = 0.0
        x[list(self.free)] = xfree
        return x

    def place(self, x: np.ndarray) -> None:
        """Put the walker in the full section state ``x`` (left leg standing, clock at 0).

        On a ``crossing`` section the landing foot is placed :data:`LANDING_CLEARANCE_M`
        above the floor, so that its contact starts at the first physics step, never at
        the whim of rounding.
        """
        since = float(x[_I["time_since_strike_s"]])
        if self.kind == "crossing":
            x = np.array(x, dtype=float)
            x[_I["stance_foot_height_m"]] = LANDING_CLEARANCE_M
            # Just after the heel strike: the new swing knee is released (or its release pending).
            pending = self.walker.gait.knee_release_delay_s > 0
            latched, flexed = pending, False
        else:
            # Just before the heel strike: the swing knee has flexed and latched again.
            latched, pending, flexed = True, False, True
        qpos, qvel = _lift(self.geo, np.array(x, dtype=float), feet_heights=self.kind == "crossing")
        _place(
            self.walker,
            qpos,
            qvel,
            swing_latched=latched,
            release_pending=pending,
            knee_flexed=flexed,
            since_strike_s=since,
        )
        self.start_hip_x_m = self.walker.hip_x_m
        self.controller.reset(self.walker.obs)

    def step(self, x: np.ndarray) -> StepOutcome:
        """Map the full section state ``x`` through one step; raises :class:`StepFailedError`."""
        self.place(x)
        self.evaluations += 1
        strikes = 1 if self.kind == "crossing" else 2
        since = float(x[_I["time_since_strike_s"]])
        return _advance(
            self.walker,
            self.controller,
            self.geo,
            self.kind,
            self.max_step_s,
            strikes=strikes,
            prev_strike_s=-since,
        )

    def outputs(self, x: np.ndarray, out: StepOutcome) -> np.ndarray:
        """The gait indicators of the step from ``x``: step time (s) and step length (m).

        The step time runs from the heel strike that precedes the section ``x`` to the one
        ending the step.
        """
        t_prev = -float(x[_I["time_since_strike_s"]])
        return np.array([out.strike_time_s - t_prev, out.step_length_m])

    def __call__(
        self, xfree: np.ndarray, template: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Free coordinates of the next section and the step's gait indicators."""
        x = self.full(xfree, template)
        out = self.step(x)
        return out.section[list(self.free)], self.outputs(x, out)

    def jacobian(
        self,
        xfree: np.ndarray,
        fd_step: float,
        template: np.ndarray | None = None,
        samples: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Finite-difference Jacobians of the map and of the gait indicators with respect to
        the free coordinates: ``(A, C)``.

        ``samples = 1``: central differences with step ``fd_step`` (scaled per coordinate).
        ``samples = k > 1``: per coordinate, the least-squares slope through ``2 k``
        evaluations at ``+-fd_step * j / k``, j = 1..k (for maps with small jumps).
        """
        n = len(self.free)
        a = np.zeros((n, n))
        c = np.zeros((len(OUTPUT_NAMES), n))
        scale = _FD_SCALE[list(self.free)] * fd_step
        for i in range(n):
            den = 0.0
            for j in range(1, samples + 1):
                e = np.zeros(n)
                e[i] = scale[i] * j / samples
                xp, gp = self(xfree + e, template)
                xm, gm = self(xfree - e, template)
                a[:, i] += (xp - xm) * e[i]
                c[:, i] += (gp - gm) * e[i]
                den += 2 * e[i] ** 2
            a[:, i] /= den
            c[:, i] /= den
        return a, c


# --------------------------------------------------------------------------------------------
# Walks and fixed points
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SectionRecord:
    """A section reached during an uninterrupted walk.

    :param section: the full section vector.
    :param time_s: walker time of the section (s).
    :param step_time_s: time since the previous heel strike (s).
    :param step_length_m: length of the step ending at this section (m).
    """

    section: np.ndarray
    time_s: float
    step_time_s: float
    step_length_m: float


def walk_section_states(
    walker: Walker,
    controller: Controller,
    *,
    initial: InitialCondition = PAPER_INITIAL,
    duration_s: float = 60.0,
    max_steps: int | None = None,
    kind: SectionKind | None = None,
    max_step_s: float = 3.0,
) -> tuple[list[SectionRecord], str]:
    """Walk from ``initial`` without interruption and record every section.

    Returns the records and how the walk ended (``duration``, ``steps``, or the
    :class:`StepFailedError` reason).
    """
    kind = kind or section_kind(walker, controller)
    geo = _Geometry(walker)
    use_controller(walker, controller)
    walker.reset(initial)
    controller.reset(walker.obs)
    records: list[SectionRecord] = []
    t_prev = 0.0
    while walker.time_s < duration_s and (max_steps is None or len(records) < max_steps):
        try:
            out = _advance(walker, controller, geo, kind, max_step_s, strikes=1, prev_strike_s=t_prev)
        except StepFailedError as exc:
            return records, exc.reason
        records.append(
            SectionRecord(out.section, out.section_time_s, out.strike_time_s - t_prev, out.step_length_m)
        )
        t_prev = out.strike_time_s
    return records, "duration" if max_steps is None or len(records) < max_steps else "steps"


@dataclass
class LimitCycle:
    """A period-one gait: a fixed point of the step-to-step map and its linearisation.

    :param kind: the section kind (``crossing`` or ``tick``).
    :param coords: names of the free coordinates (the order of ``x`` and of the Jacobians).
    :param x: the fixed point's free coordinates.
    :param section: the full section vector of the fixed point.
    :param converged: whether Newton reached ``residual <= tol``.
    :param residual: max-norm of ``P(x) - x`` at the returned point.
    :param step_length_m: forward distance between the ankles at heel strike (m).
    :param step_period_s: time between heel strikes (s).
    :param speed_mps: forward hip distance per step over the step period (m/s).
    :param work_per_step_j: motor work per step (J).
    :param cost_of_transport: motor work / (m g d) over a step.
    :param jacobian: ``A``, the Jacobian of the map at the fixed point.
    :param output_jacobian: ``C``, the Jacobian of (step time, step length) at the fixed point.
    :param multipliers: eigenvalues of ``A`` (Floquet multipliers), largest modulus first.
    :param iterations: Newton iterations.
    :param evaluations: step-map evaluations.
    :param wall_s: wall-clock time of the search (s).
    :param fd_step: finite-difference step of the Jacobians (rad, rad/s; see ``_FD_SCALE``).
    :param message: what went wrong, when not converged.
    """

    kind: SectionKind
    coords: tuple[str, ...]
    x: np.ndarray
    section: np.ndarray
    converged: bool
    residual: float
    step_length_m: float = math.nan
    step_period_s: float = math.nan
    speed_mps: float = math.nan
    work_per_step_j: float = math.nan
    cost_of_transport: float = math.nan
    jacobian: np.ndarray | None = None
    output_jacobian: np.ndarray | None = None
    multipliers: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    iterations: int = 0
    evaluations: int = 0
    wall_s: float = 0.0
    fd_step: float = 0.0
    message: str = ""

    @property
    def max_multiplier(self) -> float:
        """Largest modulus of the Floquet multipliers (``nan`` if not computed)."""
        return float(np.max(np.abs(self.multipliers))) if self.multipliers.size else math.nan

    @property
    def found(self) -> bool:
        """A gait was found: Newton converged, or (``tick`` section) came to within the
        sampled map's own jumps (:data:`TICK_RESIDUAL_TOLERANCE`)."""
        return self.converged or (
            self.kind == "tick" and self.jacobian is not None and self.residual <= TICK_RESIDUAL_TOLERANCE
        )

    @property
    def stable(self) -> bool:
        """True for a found gait with every multiplier inside the unit circle."""
        return self.found and self.max_multiplier < 1.0

    def summary(self) -> dict:
        """A JSON-ready dict of the main numbers."""
        return {
            "kind": self.kind,
            "converged": self.converged,
            "found": self.found,
            "stable": self.stable,
            "residual": self.residual,
            "step_length_m": self.step_length_m,
            "step_period_s": self.step_period_s,
            "speed_mps": self.speed_mps,
            "cost_of_transport": self.cost_of_transport,
            "max_multiplier": self.max_multiplier,
            "multipliers": [[float(z.real), float(z.imag)] for z in self.multipliers],
            "section": dict(zip(SECTION_COORDS, map(float, self.section), strict=True)),
            "iterations": self.iterations,
            "evaluations": self.evaluations,
            "wall_s": self.wall_s,
            "message": self.message,
        }


def find_limit_cycle(
    walker: Walker,
    controller: Controller,
    *,
    guess: np.ndarray | None = None,
    initial: InitialCondition = PAPER_INITIAL,
    warmup_steps: int = 20,
    kind: SectionKind | None = None,
    tol: float = 1e-9,
    max_iter: int = 40,
    max_jacobians: int = 3,
    fd_step: float = 2e-3,
    fd_samples: int = 3,
    newton_fd_step: float = 1e-3,
    max_step_s: float = 3.0,
) -> LimitCycle:
    """Find a period-one gait of ``controller`` on ``walker`` by Newton's method.

    :param walker: the walker (terrain, control rate, physics, gait logic; slope via
        :func:`set_slope`). Its state is overwritten. An autonomous closed loop (the PD
        inside the physics loop at physics rate, or any controller with a control step of
        one physics step) is analysed on the ``crossing`` section, a
        controller sampled per control step on the ``tick`` section.
    :param controller: a memoryless hip controller (stance/swing torque, N m).
    :param guess: a full section vector to start from; by default the section reached
        after ``warmup_steps`` steps of a walk from ``initial``.
    :param kind: force the section kind.
    :param tol: convergence threshold on ``max |P(x) - x|`` (rad, rad/s, m, s).
    :param max_iter: Newton iterations at most.
    :param fd_step: finite-difference step of the Jacobian at the fixed point (rad or
        rad/s; times 0.01 in m for the foot height; s for the time).
    :param fd_samples: least-squares samples per side and coordinate of that Jacobian
        (see :meth:`SectionMap.jacobian`); the ``crossing`` map has jumps of up to a few
        1e-4 where a contact during the step (the stance toe slapping down and rocking)
        starts one 0.5 ms physics step earlier or later, which a single central
        difference can straddle.
    :param newton_fd_step: central-difference step of the Newton iterations' Jacobian.
    :param max_jacobians: Newton Jacobians at most (the chord method reuses them).
    :param max_step_s: a step longer than this fails (s).
    :returns: a :class:`LimitCycle`; ``converged`` says whether a fixed point was found.
    """
    t0 = time.perf_counter()
    sm = SectionMap(walker, controller, kind, max_step_s)
    coords = tuple(SECTION_COORDS[i] for i in sm.free)
    if guess is None:
        recs, ended = walk_section_states(
            walker, controller, initial=initial, duration_s=1e9, max_steps=warmup_steps, kind=sm.kind
        )
        if len(recs) < 2:
            x0 = recs[-1].section if recs else np.zeros(len(SECTION_COORDS))
            return LimitCycle(
                sm.kind,
                coords,
                x0[list(sm.free)],
                x0,
                False,
                math.inf,
                wall_s=time.perf_counter() - t0,
                message=f"warm-up walk ended by {ended}",
            )
        guess = recs[-1].section
    template = sm.full(np.asarray(guess, dtype=float)[list(sm.free)], guess)
    x = template[list(sm.free)].copy()
    n = len(x)
    it = jacobians = 0
    message = ""
    history: list[float] = []
    try:
        px, _ = sm(x, template)
        r = px - x
        res = float(np.max(np.abs(r)))
        history.append(res)
        a, _ = sm.jacobian(x, newton_fd_step, template)
        jacobians, fresh = 1, True
        while res > tol and it < max_iter:
            it += 1
            dx = np.linalg.solve(a - np.eye(n), -r)
            lam, accepted = 1.0, False
            while lam >= 1 / 8:
                try:
                    pn, _ = sm(x + lam * dx, template)
                except StepFailedError:
                    lam /= 2
                    continue
                rn = pn - (x + lam * dx)
                resn = float(np.max(np.abs(rn)))
                if resn < res:
                    x, r, res, accepted = x + lam * dx, rn, resn, True
                    break
                lam /= 2
            history.append(res)
            if accepted:
                fresh = False
                continue
            if fresh or jacobians >= max_jacobians:
                message = f"the residual stopped decreasing at {res:.2e} (iteration {it})"
                break
            a, _ = sm.jacobian(x, newton_fd_step, template)
            jacobians, fresh = jacobians + 1, True
    except StepFailedError as exc:
        full = sm.full(x, template)
        return LimitCycle(
            sm.kind,
            coords,
            x,
            full,
            False,
            math.inf,
            iterations=it,
            evaluations=sm.evaluations,
            wall_s=time.perf_counter() - t0,
            message=f"step failed ({exc.reason})",
        )
    converged = res <= tol
    full = sm.full(x, template)
    try:
        out = sm.step(full)
        g = sm.outputs(full, out)
        a, c = sm.jacobian(x, fd_step, template, samples=fd_samples)
    except StepFailedError as exc:
        return LimitCycle(
            sm.kind,
            coords,
            x,
            full,
            False,
            res,
            iterations=it,
            evaluations=sm.evaluations,
            wall_s=time.perf_counter() - t0,
            message=f"a step near the fixed point failed ({exc.reason})",
        )
    mult = np.linalg.eigvals(a)
    mult = mult[np.argsort(-np.abs(mult))]
    dist = out.hip_x_m - sm.start_hip_x_m
    period = out.section_time_s
    mass = walker.params.total_mass_kg
    cot = out.work_j / (mass * GRAVITY_MPS2 * dist) if dist > 0 else math.inf
    if not converged and not message:
        message = f"residual {res:.2e} after {it} iterations"
    return LimitCycle(
        kind=sm.kind,
        coords=coords,
        x=x,
        section=full,
        converged=converged,
        residual=res,
        step_length_m=float(g[1]),
        step_period_s=float(g[0]),
        speed_mps=dist / period,
        work_per_step_j=out.work_j,
        cost_of_transport=cot,
        jacobian=a,
        output_jacobian=c,
        multipliers=mult,
        iterations=it,
        evaluations=sm.evaluations,
        wall_s=time.perf_counter() - t0,
        fd_step=fd_step,
        message=message,
    )


# --------------------------------------------------------------------------------------------
# Gait sensitivity norm
# --------------------------------------------------------------------------------------------


@dataclass
class GaitSensitivity:
    """The gait sensitivity norm of a limit cycle for a floor-height disturbance.

    :param value: the GSN (dimensionless mix of s/m and m/m; see ``docs/gait_analysis.md``).
    :param per_output: the norm of each gait indicator's impulse response alone.
    :param b: ``B``, the response of the next section to a unit floor-height change (per m).
    :param d: ``D``, the response of (step time, step length) of the disturbed step (s/m, m/m).
    :param impulse_response: ``g_k`` for k = 0, 1, ... (rows: steps; columns: step time,
        step length), per metre of floor-height change.
    :param floor_step_m: the finite-difference floor-height change (m).
    :param edge_x_m: where the raised floor starts, ahead of the stance foot (m).
    :param consistency: max |P(x*) - x*| on the floor used for the disturbance, undisturbed.
    """

    value: float
    per_output: dict[str, float]
    b: np.ndarray
    d: np.ndarray
    impulse_response: np.ndarray
    floor_step_m: float
    edge_x_m: float
    consistency: float


def _tile_walker(walker: Walker, edge_x_m: float, step_m: float) -> Walker:
    """The same walker on a floor of two level tiles meeting at ``edge_x_m``.

    The second tile may later be raised by up to ``step_m`` (m) or lowered.
    """
    length = 10.0
    terrain = TileTerrain(step_m, tile_length_m=length, start_x_m=edge_x_m - length, extent_m=2 * length)
    w = Walker(
        walker.params,
        terrain,
        control_hz=walker.control_hz,
        physics=walker.physics,
        gait=walker.gait,
        hip_torque_limit_nm=walker.torque_limit_nm,
    )
    w.model.opt.gravity[:] = walker.model.opt.gravity
    w.set_tile_heights(np.zeros(terrain.n_tiles))
    return w


def gait_sensitivity_norm(
    walker: Walker,
    controller: Controller,
    cycle: LimitCycle,
    *,
    floor_step_m: float | None = None,
    edge_fraction: float = 0.5,
    n_steps: int = 200,
    samples: int | None = None,
) -> GaitSensitivity:
    """The gait sensitivity norm (Hobbelen and Wisse 2007) for a floor-height change.

    Linearised about the fixed point: ``x_{k+1} = A x_k + B e_k`` and
    ``g_k = C x_k + D e_k`` with ``g`` = (step time s, step length m) and ``e_k`` the
    height (m) of the floor the step ``k`` lands on, relative to the floor it started
    on. The floor stays at its new height, so in the floor-relative section
    coordinates the disturbance is an impulse, ``e_0 = 1``; the norm is that of the
    impulse response: ``GSN = sqrt(|D|^2 + sum_{k>=1} |C A^{k-1} B|^2)``.

    ``A`` and ``C`` come from ``cycle``; ``B`` and ``D`` are central differences with the
    floor ahead of ``edge_fraction`` of a step length in front of the stance foot
    raised and lowered by ``floor_step_m`` (a two-tile floor).

    :param walker: the walker the cycle was found on (its settings are copied).
    :param controller: the controller of the cycle.
    :param cycle: a found :class:`LimitCycle` with its Jacobians.
    :param floor_step_m: the floor-height step of the differences (m); default 1 mm on a
        ``crossing`` section, 4 mm on a ``tick`` section (whose map jumps by a few 1e-3).
    :param n_steps: steps of the impulse response summed (stops early when negligible).
    :param samples: least-squares samples per side for ``B`` and ``D`` (heights
        ``+-floor_step_m * j / samples``, as in :meth:`SectionMap.jacobian`); default 1 on a
        ``crossing`` section (a central difference), 3 on a ``tick`` section.
    """
    if cycle.jacobian is None or cycle.output_jacobian is None:
        raise ValueError("the limit cycle has no Jacobians")
    tick = cycle.kind == "tick"
    floor_step_m = floor_step_m if floor_step_m is not None else (4e-3 if tick else 1e-3)
    samples = samples if samples is not None else (3 if tick else 1)
    edge = edge_fraction * cycle.step_length_m
    tw = _tile_walker(walker, edge, floor_step_m)
    sm = SectionMap(tw, controller, cycle.kind)
    x_next, _ = sm(cycle.x, cycle.section)
    consistency = float(np.max(np.abs(x_next - cycle.x)))
    heights = np.zeros(2)
    b = np.zeros(len(cycle.x))
    d = np.zeros(len(OUTPUT_NAMES))
    den = 0.0
    for j in range(1, samples + 1):
        e = floor_step_m * j / samples
        res = []
        for h in (e, -e):
            heights[1] = h
            tw.set_tile_heights(heights)
            res.append(sm(cycle.x, cycle.section))
        b += (res[0][0] - res[1][0]) * e
        d += (res[0][1] - res[1][1]) * e
        den += 2 * e**2
    b /= den
    d /= den
    a, c = cycle.jacobian, cycle.output_jacobian
    rows = [d]
    x = b.copy()
    for _ in range(n_steps):
        g = c @ x
        rows.append(g)
        if np.max(np.abs(g)) < 1e-12 * max(1.0, np.max(np.abs(rows[0]))):
            break
        x = a @ x
    resp = np.array(rows)
    per = {name: float(np.linalg.norm(resp[:, i])) for i, name in enumerate(OUTPUT_NAMES)}
    return GaitSensitivity(float(np.linalg.norm(resp)), per, b, d, resp, floor_step_m, edge, consistency)
