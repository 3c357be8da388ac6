"""Meta's own low-level logic: what its electronics do at every hardware tick.

One implementation, in plain Python arithmetic over NumPy arrays, for two
users: the simulator's compiled physics loop (:mod:`metawalker.sim.kernel`
compiles these functions with Numba and calls them after every MuJoCo step)
and the on-board runtime (:mod:`metawalker.runtime`, which calls them as they
are, from the robot's sensor readings). So the robot does exactly what the
simulated robot does, bit for bit, given the same readings.

At every hardware tick (every physics step in the simulation, 0.5 ms by default):

* the clock since the last heel strike advances; motor work is integrated as
  ``|torque * (left hip rate - right hip rate)| * dt``;
* a **heel strike** is the swing foot's switch closing while its knee is
  straight and the foot lands at least ``min_step_length_m`` ahead of the
  stance foot, at least ``min_step_interval_s`` after the previous one. Then
  the legs swap roles, the new stance knee latches and the new swing knee is
  released (after ``knee_release_delay_s``). It counts as a **footstep**
  unless the angle between the thighs exceeds ``max_hip_angle_rad``;
* a released swing knee **re-latches** once it has flexed past
  ``knee_flexed_rad`` and come back to straight.

Everything here is a function of what the hardware reads (:class:`Readings`):
the foot switches, the joint encoders and the body's absolute angle. The step
length is forward kinematics of the joint angles (the ankles' horizontal
distance), not a world position.

The logic's state is a float64 array with the ``KS_*`` layout, its settings a
float64 array with the ``LC_*`` layout (:func:`logic_config`), its measures of
the current control step a float64 array with the ``OUT_*`` layout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from metawalker.configtools import check_settings, setting
from metawalker.robot.params import META, RobotParams

DEFAULT_CONTROL_HZ = 25.0
"""Default control rate of the hip controller (Hz). *[choice]*, see ``docs/learner.md``."""

# Logic state (float64 array), reset at every episode start (reset_logic).
KS_STANCE = 0  # 0 = left leg is the stance leg, 1 = right
KS_SWITCH_L = 1  # foot switch state at the previous tick (0/1)
KS_SWITCH_R = 2
KS_UNLATCH_TIMER = 3  # seconds since a pending knee release was scheduled, -1 if none
KS_FLEXED = 4  # 1 once the swing knee has flexed past the threshold since its release
KS_SINCE_TOUCHDOWN = 5  # seconds since the last heel strike
KS_WORK = 6  # motor work since reset (J)
KS_FOOTSTEPS = 7  # counted footsteps since reset
KS_TOUCHDOWNS = 8  # heel strikes since reset (counted or not)
KS_POSITIVE_WORK = 9  # positive motor work since reset (J)
KS_LOGIC_SIZE = 10

# Settings (float64 array), from GaitLogic, the robot's legs and the tick (logic_config).
LC_DT = 0  # hardware tick: the physics step (s)
LC_KNEE_STRAIGHT = 1  # knee angle below which the knee counts as straight (rad)
LC_KNEE_FLEXED = 2  # flexion that arms the re-latch (rad)
LC_MIN_STEP = 3  # minimum forward distance of the landing foot (m)
LC_MAX_HIP_ANGLE = 4  # a footstep with a larger inter-leg angle does not count (rad)
LC_UNLATCH_DELAY = 5  # delay of the swing knee release after heel strike (s)
LC_MIN_INTERVAL = 6  # minimum time between heel strikes (s)
LC_THIGH_M = 7  # hip to knee (m)
LC_SHANK_M = 8  # knee to ankle (m)
LC_SIZE = 9

# Measures of the current control step (float64 array), zeroed at each control step's start.
OUT_FOOTSTEPS = 0  # counted footsteps
OUT_STEP_LENGTH = 1  # summed length of those footsteps (m)
OUT_TOUCHDOWNS = 2  # heel strikes (counted or not)
OUT_WORK = 3  # motor work (J)
OUT_STRETCHED = 4  # heel strikes not counted because of the hip-angle rule
OUT_LOGIC_SIZE = 5

# The learner's 6-D stance/swing state (float64 array, stance_swing_state): absolute angles
# (rad) and rates (rad/s), mirrored whenever the stance leg changes. The one layout that the
# tile coder, the PD controller, the episode's rewards and the Gymnasium environment index by.
STANCE_THIGH = 0  # stance thigh angle (rad)
STANCE_THIGH_RATE = 1  # its rate (rad/s)
SWING_THIGH = 2  # swing thigh angle (rad)
SWING_THIGH_RATE = 3  # its rate (rad/s)
SWING_SHANK = 4  # swing shank angle (rad)
SWING_SHANK_RATE = 5  # its rate (rad/s)
STATE_LAYOUT = (
    ("stance_thigh_angle", "rad", "stance thigh angle (absolute)"),
    ("stance_thigh_rate", "rad/s", "stance thigh angular velocity"),
    ("swing_thigh_angle", "rad", "swing thigh angle (absolute)"),
    ("swing_thigh_rate", "rad/s", "swing thigh angular velocity"),
    ("swing_shank_angle", "rad", "swing shank angle (absolute)"),
    ("swing_shank_rate", "rad/s", "swing shank angular velocity"),
)
"""Each state dimension at its index: (name, unit, description)."""
STATE_NAMES = tuple(name for name, _, _ in STATE_LAYOUT)
"""The six state dimensions' names, in the layout's order."""
STATE_SIZE = len(STATE_LAYOUT)

# What the learner may see beyond the 6-D state (state_extras): each from the robot's own
# encoders and logic, nothing it cannot know (no floor, no time left). Written after the
# six, in the order a run names them, by extra_state.
EXTRA_SWING_FOOT_HEIGHT = 0
EXTRA_SWING_FOOT_REACH = 1
EXTRA_SINCE_HEEL_STRIKE = 2
EXTRA_FOOTSTEPS = 3
EXTRA_STATE_LAYOUT = (
    ("swing_foot_height", "m", "the swing ankle's height above the stance ankle, from the joint angles"),
    ("swing_foot_reach", "m", "the swing ankle's lead over the stance ankle, from the joint angles"),
    ("since_heel_strike", "s", "time since the last heel strike (the foot switches)"),
    ("footsteps", "", "footsteps counted since the start (the logic's count)"),
)
"""Each extra state dimension at its code: (name, unit, description)."""
EXTRA_STATE_NAMES = tuple(name for name, _, _ in EXTRA_STATE_LAYOUT)
"""The extra state dimensions' names, by code."""
EXTRA_STATE_RANGES = (
    (-0.02, 0.27),
    (-0.46, 0.46),
    (0.0, 1.0),
    (0.0, 16.0),
)
"""Default range of occurrence of each extra dimension (its unit), by code: measured on the gain
grid's most tile-robust PD (Kp 40, Kd 2, 0.7 rad) and Meta's PD on the flat floor and 1.5 cm
tiles after the first 5 s (0.5-99.5 % of their decisions: -0.008..0.251 m, -0.442..0.439 m,
0.004..1.544 s, padded; the time's 99.5 % is of slow stumbling steps, cut at 1 s); the
footsteps span the walk problem's 16."""
EXTRA_STATE_TILES = (5, 5, 5, 4)
"""Default tiles over each extra dimension's range, by code."""


MAX_TOUCH_THRESHOLD_N = 100.0
"""The largest foot-switch threshold (N): short of the robot's weight (11 kg, 108 N)."""
MAX_KNEE_STRAIGHT_RAD = 0.1
"""The largest "straight" knee (rad, 5.7 degrees): the smallest flexion that arms a re-latch,
so a knee is never straight and flexed at once."""
MAX_KNEE_FLEXED_RAD = 2.5
"""The largest flexion that arms a re-latch (rad): the knee's stop (``knee_max_flexion_rad``)."""
MAX_KNEE_RELEASE_DELAY_S = 0.5
"""The longest knee-release delay (s): about a whole step; later, the swing leg never unlatches in time."""
MAX_MIN_STEP_LENGTH_M = 0.5
"""The longest minimum step for a heel strike (m): past Meta's walking steps (its PD's are 0.38 m),
short of what its 0.6 m legs reach within the 1.2 rad hip-angle rule (0.68 m)."""
MAX_STEP_INTERVAL_S = 1.0
"""The longest debouncing interval of heel strikes (s): about two steps."""
MAX_BLOWUP_SPEED = 1e6
"""The largest blow-up speed (m/s or rad/s)."""


@dataclass(frozen=True)
class GaitLogic:
    """The robot's own low-level logic, run at the hardware (physics) rate.

    Every field is a run setting (a ``[run]`` key, a ``metawalker learn`` option, a
    ``MetaEnv`` keyword) declared here once, with its unit and range; *[choice]* marks
    values the paper does not give (``docs/model.md``). ``max_speed`` 1000: the light feet
    (0.1 kg, 1e-4 kg m^2 on a 10 N m/rad ankle spring) whip at 50-110 rad/s at toe-off and
    impacts, converged in the physics step, so the former 100 cut real walks short; a
    numerical runaway grows past 1000 within a few steps.
    """

    touch_threshold_n: float = setting(
        0.5,
        "N",
        "robot logic: normal force above which a foot switch or a fall detector reads contact [choice]",
        low=0.0,
        low_open=True,
        high=MAX_TOUCH_THRESHOLD_N,
    )
    knee_straight_rad: float = setting(
        0.02,
        "rad",
        "robot logic: a knee flexed less than this counts as straight (the latch closes) [choice]",
        low=0.0,
        low_open=True,
        high=MAX_KNEE_STRAIGHT_RAD,
        high_open=True,
    )
    knee_flexed_rad: float = setting(
        0.1,
        "rad",
        "robot logic: flexion after which a released knee re-latches on reaching straight again [choice]",
        low=MAX_KNEE_STRAIGHT_RAD,
        high=MAX_KNEE_FLEXED_RAD,
    )
    min_step_length_m: float = setting(
        0.1,
        "m",
        "robot logic (footstep rule): a heel strike needs the landing foot this far ahead of the stance foot",
        low=0.0,
        high=MAX_MIN_STEP_LENGTH_M,
    )
    max_hip_angle_rad: float = setting(
        1.2,
        "rad",
        "robot logic: a heel strike with a wider angle between the thighs is no footstep (the paper's rule)",
        low=0.0,
        low_open=True,
        high=math.pi,
    )
    knee_release_delay_s: float = setting(
        0.0,
        "s",
        "robot logic: delay from heel strike to releasing the new swing leg's knee latch [choice]",
        low=0.0,
        high=MAX_KNEE_RELEASE_DELAY_S,
    )
    min_step_interval_s: float = setting(
        0.1,
        "s",
        "robot logic: heel strikes closer together than this are ignored (switch debouncing) [choice]",
        low=0.0,
        high=MAX_STEP_INTERVAL_S,
    )
    max_speed: float = setting(
        1000.0,
        "m/s or rad/s",
        "the simulator's blow-up check (the robot has none): any generalized velocity above this "
        "ends the episode as blown up [choice]",
        low=0.0,
        low_open=True,
        high=MAX_BLOWUP_SPEED,
    )

    def __post_init__(self) -> None:
        check_settings(self)  # a FieldError (a ValueError) naming the first value outside its range


class Readings(NamedTuple):
    """What Meta's hardware reads at one tick: the inputs of its own logic and of its controller.

    Angles in rad, rates in rad/s; "absolute" is against the vertical, positive
    when the top of a link is ahead of its bottom (every hinge turns about +y,
    x forward, z up). Joint angles are the encoders' relative angles:

    :param foot_switch_l: the left foot's switch (heel or toe on the floor).
    :param foot_switch_r: the right foot's switch.
    :param body_rad: absolute angle of the upper body (an inclinometer or an
        integrated gyro); positive leaning forward.
    :param hip_l_rad: left hip encoder, thigh relative to the upper body; positive
        when the thigh points behind the body's axis (left thigh absolute =
        ``body_rad + hip_l_rad``).
    :param hip_r_rad: right hip encoder.
    :param knee_l_rad: left knee encoder, shank relative to thigh; 0 straight,
        positive flexed (shank absolute = thigh absolute + knee).
    :param knee_r_rad: right knee encoder.
    :param body_rate_rps: the upper body's angular rate (the gyro), rad/s.
    :param hip_rate_l_rps: rate of the left hip encoder.
    :param hip_rate_r_rps: rate of the right hip encoder.
    :param knee_rate_l_rps: rate of the left knee encoder.
    :param knee_rate_r_rps: rate of the right knee encoder.
    :param fallen: a fall detector (head, hip or knee bumper) touches the floor.
    :param hip_x_m: forward position of the hip from an external sensor (m), or
        ``None`` when the robot has none; only the trainer's "hip moves
        backward" penalty uses it (see ``docs/runtime.md``).
    """

    foot_switch_l: bool
    foot_switch_r: bool
    body_rad: float
    hip_l_rad: float
    hip_r_rad: float
    knee_l_rad: float
    knee_r_rad: float
    body_rate_rps: float
    hip_rate_l_rps: float
    hip_rate_r_rps: float
    knee_rate_l_rps: float
    knee_rate_r_rps: float
    fallen: bool = False
    hip_x_m: float | None = None


class Command(NamedTuple):
    """What the actuators get after a tick.

    :param hip_torque_nm: the hip motor's torque on the angle ``left thigh -
        right thigh`` (N m): positive swings the right leg forward relative to
        the left. Already mirrored and clipped to the motor's limit.
    :param knee_latch_l: the left knee latch engaged (True) or released.
    :param knee_latch_r: the right knee latch.
    """

    hip_torque_nm: float
    knee_latch_l: bool
    knee_latch_r: bool


def steps_per_control(control_dt_s: float, physics_dt_s: float) -> int:
    """Whole number of physics (hardware) ticks in one control step; ``ValueError`` otherwise."""
    if not (control_dt_s > 0 and math.isfinite(control_dt_s)):
        raise ValueError(f"control step must be a positive time, got {control_dt_s} s")
    ratio = control_dt_s / physics_dt_s
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-6 * max(1.0, ratio):
        raise ValueError(
            f"the physics step ({physics_dt_s * 1e3:g} ms) does not divide the control "
            f"step ({control_dt_s * 1e3:.6g} ms = {1 / control_dt_s:g} Hz); control rates that "
            f"fit are "
            f"{_nearby_rates(physics_dt_s, control_dt_s)}"
        )
    return n


def _nearby_rates(physics_dt_s: float, control_dt_s: float) -> str:
    good = [hz for hz in range(10, 201) if abs(round(1 / (hz * physics_dt_s)) * hz * physics_dt_s - 1) < 1e-9]
    near = sorted(good, key=lambda hz: abs(hz - 1 / control_dt_s))[:3]
    if not near:  # e.g. a 3 ms step: no whole rate between 10 and 200 Hz fits it
        steps = [dt for dt in (0.0005, 0.001, 0.002, 0.004, 0.005) if dt <= control_dt_s]
        fits = [dt for dt in steps if abs(round(control_dt_s / dt) * dt - control_dt_s) < 1e-9]
        return (
            f"none between 10 and 200 Hz with a {physics_dt_s * 1e3:g} ms physics step; physics steps that "
            f"divide the control step: {', '.join(f'{dt * 1e3:g} ms' for dt in fits) or 'none'}"
        )
    return ", ".join(f"{hz} Hz" for hz in sorted(near)) + " (or a physics step that divides the control step)"


def logic_config(cfg: np.ndarray, gait: GaitLogic, physics_dt_s: float, params: RobotParams = META) -> None:
    """Write the logic's settings into ``cfg[:LC_SIZE]`` (the ``LC_*`` slots).

    :param cfg: a float64 array of at least :data:`LC_SIZE` entries.
    :param gait: the thresholds.
    :param physics_dt_s: the hardware tick (s).
    :param params: the robot, for the leg lengths of the step length.
    """
    cfg[LC_DT] = physics_dt_s
    cfg[LC_KNEE_STRAIGHT] = gait.knee_straight_rad
    cfg[LC_KNEE_FLEXED] = gait.knee_flexed_rad
    cfg[LC_MIN_STEP] = gait.min_step_length_m
    cfg[LC_MAX_HIP_ANGLE] = gait.max_hip_angle_rad
    cfg[LC_UNLATCH_DELAY] = gait.knee_release_delay_s
    cfg[LC_MIN_INTERVAL] = gait.min_step_interval_s
    cfg[LC_THIGH_M] = params.upper_leg.length_m
    cfg[LC_SHANK_M] = params.lower_leg.length_m


def reset_logic(ks: np.ndarray, stance: int) -> None:
    """Start an episode with leg ``stance`` (0 left, 1 right) standing, both knees latched.

    The stance foot's switch is taken as closed and the swing foot's as open,
    whatever they read, so the first heel strike is the swing foot's landing.
    """
    ks[:KS_LOGIC_SIZE] = 0.0
    ks[KS_STANCE] = stance
    ks[KS_SWITCH_L if stance == 0 else KS_SWITCH_R] = 1.0
    ks[KS_UNLATCH_TIMER] = -1.0
    ks[KS_SINCE_TOUCHDOWN] = 1.0


def stance_swing_state(
    body,
    hip_l,
    hip_r,
    knee_l,
    knee_r,
    body_rate,
    hip_rate_l,
    hip_rate_r,
    knee_rate_l,
    knee_rate_r,
    stance,
    obs,
):
    """Write the learner's 6-D state into ``obs``: absolute angles (rad) and rates (rad/s).

    In the :data:`STATE_LAYOUT` (``STANCE_THIGH`` .. ``SWING_SHANK_RATE``), from the
    body's absolute angle and rate and the hip and knee encoders; ``stance`` is 0
    when the left leg stands, 1 when the right.
    """
    if stance == 0:
        st_hip, st_rate, sw_hip, sw_rate, sw_knee, sw_knee_rate = (
            hip_l,
            hip_rate_l,
            hip_r,
            hip_rate_r,
            knee_r,
            knee_rate_r,
        )
    else:
        st_hip, st_rate, sw_hip, sw_rate, sw_knee, sw_knee_rate = (
            hip_r,
            hip_rate_r,
            hip_l,
            hip_rate_l,
            knee_l,
            knee_rate_l,
        )
    obs[STANCE_THIGH] = body + st_hip
    obs[STANCE_THIGH_RATE] = body_rate + st_rate
    obs[SWING_THIGH] = body + sw_hip
    obs[SWING_THIGH_RATE] = body_rate + sw_rate
    obs[SWING_SHANK] = obs[SWING_THIGH] + sw_knee
    obs[SWING_SHANK_RATE] = obs[SWING_THIGH_RATE] + sw_knee_rate


def state_extra_codes(names) -> tuple[int, ...]:
    """The codes (``EXTRA_*``) of the extra state dimensions ``names``, in their order.

    :raises ValueError: a name that is not one of :data:`EXTRA_STATE_NAMES`, or a repeated one.
    """
    codes = []
    for name in names:
        if name not in EXTRA_STATE_NAMES:
            raise ValueError(f"unknown extra state {name!r} (the extras: {', '.join(EXTRA_STATE_NAMES)})")
        if EXTRA_STATE_NAMES.index(name) in codes:
            raise ValueError(f"extra state {name!r} is named twice")
        codes.append(EXTRA_STATE_NAMES.index(name))
    return tuple(codes)


def extra_state(ks, cfg, body, hip_l, hip_r, knee_l, knee_r, codes, obs):
    """Write the extra state dimensions ``codes`` (``EXTRA_*``) at ``obs[STATE_SIZE + j]``.

    From the body's absolute angle and the hip and knee encoders (rad), the logic state
    ``ks`` (stance leg, time since heel strike, footsteps) and its settings ``cfg`` (the
    legs' lengths): the swing ankle's height above the stance ankle and its lead (m), the
    time since the last heel strike (s), the footsteps counted.
    """
    stance = int(ks[KS_STANCE])
    thigh_m, shank_m = cfg[LC_THIGH_M], cfg[LC_SHANK_M]
    for j in range(len(codes)):
        code = codes[j]
        if code == EXTRA_SWING_FOOT_HEIGHT:
            below_l = ankle_below_hip(body, hip_l, knee_l, thigh_m, shank_m)
            below_r = ankle_below_hip(body, hip_r, knee_r, thigh_m, shank_m)
            value = below_l - below_r if stance == 0 else below_r - below_l
        elif code == EXTRA_SWING_FOOT_REACH:
            value = step_length(body, hip_l, hip_r, knee_l, knee_r, 1 - stance, thigh_m, shank_m)
        elif code == EXTRA_SINCE_HEEL_STRIKE:
            value = ks[KS_SINCE_TOUCHDOWN]
        else:
            value = ks[KS_FOOTSTEPS]
        obs[STATE_SIZE + j] = value


def ankle_below_hip(body, hip, knee, thigh_m, shank_m):
    """How far a leg's ankle is below the hip (m): ``thigh_m cos(thigh) + shank_m cos(shank)``
    (angles as :func:`ankle_behind_hip` takes them)."""
    thigh = body + hip
    return thigh_m * math.cos(thigh) + shank_m * math.cos(thigh + knee)


def ankle_behind_hip(body, hip, knee, thigh_m, shank_m):
    """How far a leg's ankle is behind the hip (m): ``thigh_m sin(thigh) + shank_m sin(shank)``.

    ``body`` is the body's absolute angle, ``hip`` and ``knee`` the leg's joint
    angles (rad); the thigh's absolute angle is ``body + hip``, the shank's
    ``body + hip + knee``.
    """
    thigh = body + hip
    return thigh_m * math.sin(thigh) + shank_m * math.sin(thigh + knee)


def step_length(body, hip_l, hip_r, knee_l, knee_r, swing, thigh_m, shank_m):
    """Forward distance of the swing leg's ankle ahead of the stance leg's (m), from the joint angles.

    ``swing`` is the swing leg (0 left, 1 right); see :func:`ankle_behind_hip`.
    """
    behind_l = ankle_behind_hip(body, hip_l, knee_l, thigh_m, shank_m)
    behind_r = ankle_behind_hip(body, hip_r, knee_r, thigh_m, shank_m)
    if swing == 1:
        return behind_l - behind_r
    return behind_r - behind_l


def logic_tick(
    ks,
    cfg,
    out,
    latches,
    latch_l,
    latch_r,
    torque,
    fallen,
    on_l,
    on_r,
    hip_l,
    hip_r,
    knee_l,
    knee_r,
    hip_rate_l,
    hip_rate_r,
    prev_body,
    prev_hip_l,
    prev_hip_r,
    prev_knee_l,
    prev_knee_r,
):
    """One hardware tick of the robot's logic; returns 1 if a fall detector fired, else 0.

    :param ks: the logic state (``KS_*``), updated.
    :param cfg: the settings (``LC_*``).
    :param out: the control step's measures (``OUT_*``), accumulated.
    :param latches: knee-latch commands (1 engaged, 0 released), written at
        ``latches[latch_l]`` and ``latches[latch_r]``.
    :param torque: the motor torque held during the tick (N m; on ``left thigh -
        right thigh``).
    :param fallen: a fall detector reads contact: the work of the tick is
        counted, nothing else is done.
    :param on_l: left foot switch, 1.0 closed, 0.0 open (``on_r`` the right).
    :param hip_l: hip encoder angles (rad), ``knee_l``/``knee_r`` knee encoders,
        ``hip_rate_l``/``hip_rate_r`` hip encoder rates (rad/s), all of this tick.
    :param prev_body: the body angle and joint angles of the previous tick
        (``prev_*``, rad): the step length of a heel strike is measured at the
        instant the foot switch reading describes (in the simulation the switch
        reports the contact at the start of the physics step).
    """
    dt = cfg[LC_DT]
    ks[KS_SINCE_TOUCHDOWN] += dt
    power = torque * (hip_rate_l - hip_rate_r)
    dw = abs(power) * dt
    out[OUT_WORK] += dw
    ks[KS_WORK] += dw
    if power > 0.0:
        ks[KS_POSITIVE_WORK] += power * dt
    if fallen:
        return 1
    stance = int(ks[KS_STANCE])
    swing = 1 - stance
    swing_on = on_r if swing == 1 else on_l
    swing_was_on = ks[KS_SWITCH_R] if swing == 1 else ks[KS_SWITCH_L]
    if swing_on > 0.0 and swing_was_on == 0.0 and ks[KS_SINCE_TOUCHDOWN] >= cfg[LC_MIN_INTERVAL]:
        # A heel strike: the swing knee is straight and the foot lands ahead.
        swing_knee = knee_r if swing == 1 else knee_l
        if swing_knee <= cfg[LC_KNEE_STRAIGHT]:
            step = step_length(
                prev_body,
                prev_hip_l,
                prev_hip_r,
                prev_knee_l,
                prev_knee_r,
                swing,
                cfg[LC_THIGH_M],
                cfg[LC_SHANK_M],
            )
            if step >= cfg[LC_MIN_STEP]:
                ks[KS_STANCE] = swing
                latches[latch_r if swing == 1 else latch_l] = 1
                ks[KS_UNLATCH_TIMER] = 0.0
                ks[KS_FLEXED] = 0.0
                ks[KS_SINCE_TOUCHDOWN] = 0.0
                ks[KS_TOUCHDOWNS] += 1.0
                out[OUT_TOUCHDOWNS] += 1.0
                if abs(hip_l - hip_r) <= cfg[LC_MAX_HIP_ANGLE]:
                    ks[KS_FOOTSTEPS] += 1.0
                    out[OUT_FOOTSTEPS] += 1.0
                    out[OUT_STEP_LENGTH] += step
                else:
                    out[OUT_STRETCHED] += 1.0
                stance = swing
                swing = 1 - stance
    ks[KS_SWITCH_L] = on_l
    ks[KS_SWITCH_R] = on_r
    # Knee latch of the swing leg: release shortly after heel strike, re-latch
    # once the knee has flexed and swung back to straight.
    latch = latch_r if swing == 1 else latch_l
    if ks[KS_UNLATCH_TIMER] >= 0.0:
        if ks[KS_UNLATCH_TIMER] >= cfg[LC_UNLATCH_DELAY]:
            latches[latch] = 0
            ks[KS_UNLATCH_TIMER] = -1.0
        else:
            ks[KS_UNLATCH_TIMER] += dt
    elif latches[latch] == 0:
        knee = knee_r if swing == 1 else knee_l
        if knee > cfg[LC_KNEE_FLEXED]:
            ks[KS_FLEXED] = 1.0
        elif ks[KS_FLEXED] > 0.0 and knee <= cfg[LC_KNEE_STRAIGHT]:
            latches[latch] = 1
    return 0


__all__ = [
    "DEFAULT_CONTROL_HZ",
    "Command",
    "GaitLogic",
    "Readings",
    "ankle_behind_hip",
    "ankle_below_hip",
    "extra_state",
    "logic_config",
    "logic_tick",
    "reset_logic",
    "stance_swing_state",
    "state_extra_codes",
    "step_length",
    "steps_per_control",
]
