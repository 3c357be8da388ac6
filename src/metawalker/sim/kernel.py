"""The compiled inner loop: physics steps plus the robot's own fast logic.

One call advances the simulation by one control step (a whole number of MuJoCo
steps) and, at every physics step, does what the robot's hardware does at its
own rate: read the foot switches, detect heel strikes, operate the knee
latches, run Meta's PD hip controller when it is switched on, integrate motor
work and watch for falls and numerical blow-up. Nothing here knows about
learning, rewards or episodes.

The robot's logic itself (heel strikes, footsteps, latches, motor work, the
stance/swing state) is :mod:`metawalker.robot.logic`, plain Python shared with
the on-board runtime and compiled here: this loop reads from MuJoCo what the
hardware would read (foot switches from the touch sensors, the joint encoders,
the body angle) and hands it over, so the robot and the simulated robot run
the same arithmetic.

Every model address the loop touches (joints, sensors, equalities, geoms) is looked up
by name when the Walker compiles its model (:func:`model_layout`) and passed in
as an integer array, so the loop is right on every floor, whatever bodies the
floor adds to the model.

A second loop (:func:`make_actuated_stepper`) models the motor between the
controller and the hip at physics rate, for the transfer studies: a delay of
whole physics steps, a first-order lag, a torque gain per control step, and
noisy, quantised readings for Meta's PD. It runs the same per-physics-step
logic, one physics step per call of the first loop, so with none of these
it gives the same trajectory bit for bit; the Walker uses it only when asked
(``Walker.set_actuation``), and the default loop is untouched.

The loop is compiled with Numba and calls MuJoCo's C ``mj_step`` directly at
its address in the shared library (found through ``ctypes`` once, passed as an
integer, so a call converts no ``ctypes`` object), so the only per-physics-step
cost beyond MuJoCo itself is a few dozen floating-point operations. Where the MuJoCo shared library cannot be
loaded, the same code runs as plain Python around ``mujoco.mj_step`` (correct,
but several times slower); :data:`COMPILED` says which is in use.
"""

from __future__ import annotations

import ctypes
import enum
import glob
import os
from collections.abc import Callable

import mujoco
import numpy as np

try:
    import numba
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic, overload
except ImportError:  # pragma: no cover - numba is a dependency; kept for robustness
    numba = None

from metawalker.jitcache import drop_stale_cache
from metawalker.robot import ends, logic
from metawalker.robot.ends import ran_away
from metawalker.robot.logic import (
    KS_LOGIC_SIZE,
    KS_STANCE,
    LC_SIZE,
    OUT_LOGIC_SIZE,
    logic_tick,
    stance_swing_state,
)
from metawalker.robot.mjcf import FALL_DETECTORS, FOOT_SENSORS, SIDES


class SimStatus(enum.IntEnum):
    """What the physics says after a control step."""

    RUNNING = 0
    FELL = 1  # the head, the hip or a knee touched the floor
    BLEW_UP = 2  # non-finite or runaway state: the numbers, not the robot, failed


_RUNNING, _FELL, _BLEW_UP = int(SimStatus.RUNNING), int(SimStatus.FELL), int(SimStatus.BLEW_UP)

# Model layout (int64 array, one per compiled model): addresses found by name.
L_QX, L_QZ, L_QPITCH = 0, 1, 2  # qpos addresses of the floating base
L_QHIP, L_QKNEE, L_QANKLE = 3, 5, 7  # qpos addresses, left then right
L_VX, L_VZ, L_VPITCH = 9, 10, 11  # dof (qvel) addresses of the floating base
L_VHIP, L_VKNEE, L_VANKLE = 12, 14, 16  # dof addresses, left then right
L_HEEL, L_TOE = 18, 20  # sensordata addresses of the foot switches, left then right
L_FALL_FIRST, L_FALL_COUNT = 22, 23  # first fall-detector sensor address, and their number
L_LATCH = 24  # equality ids of the knee latches, left then right
L_FOOT = 26  # body ids of the feet, left then right
L_COLLIDER = 28  # geom ids of the spheres that touch the floor: feet, then fall detectors
N_COLLIDERS = len(FOOT_SENSORS) + len(FALL_DETECTORS)
L_SIZE = L_COLLIDER + N_COLLIDERS

# Persistent state (float64 array), reset at every episode start: the robot's logic
# (``KS_*`` of metawalker.robot.logic, slots 0 .. KS_LOGIC_SIZE - 1), then the simulator's.
KS_STATUS = KS_LOGIC_SIZE  # a SimStatus
KS_PD_COUNTDOWN = KS_LOGIC_SIZE + 1  # physics steps until the PD controller samples again
KS_SIZE = KS_LOGIC_SIZE + 2

# Configuration (float64 array), fixed for a Walker except the torque and the PD: the
# robot's logic (``LC_*`` of metawalker.robot.logic), then the simulator's.
CFG_TORQUE = LC_SIZE  # motor torque applied now (N m, tendon frame)
CFG_TOUCH_N = LC_SIZE + 1  # foot switch / fall detector force threshold (N)
CFG_MAX_SPEED = LC_SIZE + 2  # any |qvel| above this is a blow-up (m/s or rad/s)
CFG_PD_EVERY = LC_SIZE + 3  # physics steps between PD samples; 0: the PD is off, the torque is held
CFG_PD_KP = LC_SIZE + 4  # PD gain on the swing thigh's lead over the stance thigh (N m/rad)
CFG_PD_KD = LC_SIZE + 5  # PD gain on its rate (N m s/rad)
CFG_PD_REF = LC_SIZE + 6  # PD reference lead (rad)
CFG_TORQUE_LIMIT = LC_SIZE + 7  # motor torque limit (N m)
CFG_TORQUE_COMMAND = LC_SIZE + 8  # the controller's motor torque (N m); clipped and held while the PD is off
CFG_PD_OFFSET = LC_SIZE + 9  # a residual added to the PD law before its clip (N m, swing-leg frame)
CFG_COLLIDER_R = LC_SIZE + 10  # radii of the L_COLLIDER spheres (m), in that order
CFG_SIZE = CFG_COLLIDER_R + N_COLLIDERS

# Actuation state (float64 array) of the second loop; see make_actuated_stepper.
ACT_COMMAND = 0  # the controller's motor torque for this control step (N m), or the PD's latest
ACT_GAIN = 1  # torque gain in this control step (torque ripple; 1: none)
ACT_DELAY = 2  # physics steps from a torque's choice to its effect
ACT_ALPHA = 3  # first-order lag per physics step, 1 - exp(-dt / tau); 1: no lag
ACT_LAGGED = 4  # the lag's output (N m)
ACT_HEAD = 5  # where the delay line writes next
ACT_SUBSTEP = 6  # physics steps into the control step (the row of the PD's sensor noise)
ACT_QUANTUM = 7  # resolution of the PD's reading of the angle between the thighs (rad); 0: exact
ACT_SIZE = 8

# Per-call output (float64 array): the robot's measures (``OUT_*`` of metawalker.robot.logic),
# then what the physics says.
OUT_STATUS = OUT_LOGIC_SIZE  # a SimStatus
OUT_HIP_DX = OUT_LOGIC_SIZE + 1  # forward displacement of the hip in this call (m)
OUT_LOWEST = OUT_LOGIC_SIZE + 2  # lowest point of the floor-touching spheres at the last collision pass (m)
OUT_SIZE = OUT_LOGIC_SIZE + 3

# Stance/swing state written after each call (the learner's 6-D state).
OBS_SIZE = 6


def model_layout(model: mujoco.MjModel) -> np.ndarray:
    """The addresses the inner loop uses, looked up by name in ``model``."""
    lay = np.zeros(L_SIZE, dtype=np.int64)
    for slot, joint in ((L_QX, "root_x"), (L_QZ, "root_z"), (L_QPITCH, "root_pitch")):
        lay[slot] = model.joint(joint).qposadr[0]
        lay[slot + L_VX - L_QX] = model.joint(joint).dofadr[0]
    for s, side in enumerate(SIDES):
        for qslot, vslot, joint in (
            (L_QHIP, L_VHIP, "hip"),
            (L_QKNEE, L_VKNEE, "knee"),
            (L_QANKLE, L_VANKLE, "ankle"),
        ):
            lay[qslot + s] = model.joint(f"{joint}_{side}").qposadr[0]
            lay[vslot + s] = model.joint(f"{joint}_{side}").dofadr[0]
        lay[L_HEEL + s] = model.sensor(f"heel_{side}").adr[0]
        lay[L_TOE + s] = model.sensor(f"toe_{side}").adr[0]
        lay[L_LATCH + s] = model.equality(f"latch_{side}").id
        lay[L_FOOT + s] = model.body(f"foot_{side}").id
    for k, name in enumerate((*FOOT_SENSORS, *FALL_DETECTORS)):
        geom = model.geom(name)
        if geom.type[0] != mujoco.mjtGeom.mjGEOM_SPHERE:
            raise ValueError(f"geom {name} must be a sphere")
        lay[L_COLLIDER + k] = geom.id
    fall = [int(model.sensor(name).adr[0]) for name in FALL_DETECTORS]
    if fall != list(range(fall[0], fall[0] + len(fall))):
        raise ValueError("the fall detector sensors must be consecutive in sensordata")
    lay[L_FALL_FIRST], lay[L_FALL_COUNT] = fall[0], len(fall)
    for name in FOOT_SENSORS:
        if model.sensor(name).dim[0] != 1:
            raise ValueError(f"sensor {name} must be a scalar touch sensor")
    return lay


def _jit(fn: Callable) -> Callable:
    return numba.njit(cache=True)(fn) if numba is not None else fn


if numba is not None:
    # The robot's logic is plain Python shared with the on-board runtime, compiled
    # here where the loop calls it (and the cache dropped when its source changed).
    from numba.extending import register_jitable

    for _shared in (
        logic.logic_tick,
        logic.step_length,
        logic.ankle_behind_hip,
        logic.stance_swing_state,
        ends.ran_away,
    ):
        register_jitable(_shared)
    drop_stale_cache(__file__, [logic.__file__, ends.__file__])


def _load_mj_step() -> int | None:
    """The address of ``mj_step`` in MuJoCo's shared library, or ``None``."""
    if numba is None:
        return None
    libdir = os.path.dirname(mujoco.__file__)
    candidates = sorted(
        glob.glob(os.path.join(libdir, "libmujoco.so*"))
        + glob.glob(os.path.join(libdir, "libmujoco*.dylib"))
        + glob.glob(os.path.join(libdir, "mujoco.dll"))
    )
    for path in candidates:
        try:
            lib = ctypes.CDLL(path)
            fn = lib.mj_step
        except (OSError, AttributeError):
            continue
        return ctypes.cast(fn, ctypes.c_void_p).value
    return None


def _mj_step(step_fn, model_ptr, data_ptr):
    """One MuJoCo step. Compiled, ``step_fn`` is the address of C ``mj_step``; in the
    Python fallback it is a callable taking the two (unused) pointers."""
    step_fn(model_ptr, data_ptr)


if numba is not None:

    @intrinsic
    def _call_at(typingctx, address, model_ptr, data_ptr):
        """Call the C function ``void f(const mjModel*, mjData*)`` at ``address``."""
        sig = types.void(types.intp, types.intp, types.intp)

        def codegen(context, builder, signature, args):
            fn_address, m, d = args
            ptr = ir.IntType(8).as_pointer()
            fn_type = ir.FunctionType(ir.VoidType(), [ptr, ptr])
            fn = builder.inttoptr(fn_address, fn_type.as_pointer())
            builder.call(fn, [builder.inttoptr(m, ptr), builder.inttoptr(d, ptr)])
            return context.get_dummy_value()

        return sig, codegen

    @overload(_mj_step)
    def _mj_step_compiled(step_fn, model_ptr, data_ptr):
        if isinstance(step_fn, types.Integer):
            return lambda step_fn, model_ptr, data_ptr: _call_at(step_fn, model_ptr, data_ptr)
        return None


@_jit
def _write_obs(qpos, qvel, lay, stance, obs):
    """Write the stance/swing state: absolute angles (rad) and rates (rad/s) of the
    stance thigh, swing thigh and swing shank (:func:`metawalker.robot.logic.stance_swing_state`)."""
    stance_swing_state(
        qpos[lay[L_QPITCH]],
        qpos[lay[L_QHIP]],
        qpos[lay[L_QHIP + 1]],
        qpos[lay[L_QKNEE]],
        qpos[lay[L_QKNEE + 1]],
        qvel[lay[L_VPITCH]],
        qvel[lay[L_VHIP]],
        qvel[lay[L_VHIP + 1]],
        qvel[lay[L_VKNEE]],
        qvel[lay[L_VKNEE + 1]],
        stance,
        obs,
    )


@_jit
def _pd_law(lead, lead_rate, stance, cfg):
    """Meta's PD law on the motor for the swing thigh's lead (rad) and its rate (rad/s),
    plus the residual offset a learner chose (swing-leg frame, 0 without one)."""
    tau = cfg[CFG_PD_KP] * (cfg[CFG_PD_REF] - lead) - cfg[CFG_PD_KD] * lead_rate
    offset = cfg[CFG_PD_OFFSET]
    if offset != 0.0:
        tau += offset
    limit = cfg[CFG_TORQUE_LIMIT]
    tau = limit if tau > limit else (-limit if tau < -limit else tau)
    # Motor frame: positive swings the right leg forward relative to the left.
    return -tau if stance == 1 else tau


@_jit
def _pd_torque(qpos, qvel, lay, stance, cfg):
    """Meta's PD law on the motor: the swing thigh pulled to the reference lead."""
    swing = 1 - stance
    lead = qpos[lay[L_QHIP + stance]] - qpos[lay[L_QHIP + swing]]
    lead_rate = qvel[lay[L_VHIP + stance]] - qvel[lay[L_VHIP + swing]]
    return _pd_law(lead, lead_rate, stance, cfg)


@_jit
def _control_step(
    step_fn,
    model_ptr,
    data_ptr,
    n_substeps,
    qpos,
    qvel,
    sensordata,
    eq_active,
    ctrl,
    geom_xpos,
    lay,
    ks,
    cfg,
    out,
    obs,
):
    touch = cfg[CFG_TOUCH_N]
    pd_every = int(cfg[CFG_PD_EVERY])
    q_z = lay[L_QZ]
    q_pitch, q_hip_l, q_hip_r, q_knee_l, q_knee_r = (
        lay[L_QPITCH],
        lay[L_QHIP],
        lay[L_QHIP + 1],
        lay[L_QKNEE],
        lay[L_QKNEE + 1],
    )
    latch_l, latch_r = lay[L_LATCH], lay[L_LATCH + 1]
    first_fall = lay[L_FALL_FIRST]
    x_start = qpos[lay[L_QX]]
    for i in range(OUT_SIZE):
        out[i] = 0.0
    if pd_every == 0:
        # The controller's torque, clipped to the motor's limit, held for the whole call.
        limit = cfg[CFG_TORQUE_LIMIT]
        command = cfg[CFG_TORQUE_COMMAND]
        cfg[CFG_TORQUE] = limit if command > limit else (-limit if command < -limit else command)
        ctrl[0] = cfg[CFG_TORQUE]
    status = _RUNNING
    for _ in range(n_substeps):
        if pd_every > 0:
            if ks[KS_PD_COUNTDOWN] <= 0.0:
                cfg[CFG_TORQUE] = _pd_torque(qpos, qvel, lay, int(ks[KS_STANCE]), cfg)
                ctrl[0] = cfg[CFG_TORQUE]
                ks[KS_PD_COUNTDOWN] = pd_every
            ks[KS_PD_COUNTDOWN] -= 1.0
        torque = cfg[CFG_TORQUE]
        # The joint angles of the state the sensors will describe after the step
        # (MuJoCo computes them before integrating): the step length's instant.
        prev_body, prev_hip_l, prev_hip_r = qpos[q_pitch], qpos[q_hip_l], qpos[q_hip_r]
        prev_knee_l, prev_knee_r = qpos[q_knee_l], qpos[q_knee_r]
        _mj_step(step_fn, model_ptr, data_ptr)
        # Numerical blow-up (the rulebook's): non-finite or runaway velocities, the body far off.
        if ran_away(qvel, qpos[q_z], cfg[CFG_MAX_SPEED]):
            status = _BLEW_UP
            break
        # What the robot's hardware reads: foot switches, fall detectors, encoders.
        fallen = False
        for s in range(first_fall, first_fall + lay[L_FALL_COUNT]):
            if sensordata[s] > touch:
                fallen = True
        on_l = 1.0 if sensordata[lay[L_HEEL]] + sensordata[lay[L_TOE]] > touch else 0.0
        on_r = 1.0 if sensordata[lay[L_HEEL + 1]] + sensordata[lay[L_TOE + 1]] > touch else 0.0
        if logic_tick(
            ks,
            cfg,
            out,
            eq_active,
            latch_l,
            latch_r,
            torque,
            fallen,
            on_l,
            on_r,
            qpos[q_hip_l],
            qpos[q_hip_r],
            qpos[q_knee_l],
            qpos[q_knee_r],
            qvel[lay[L_VHIP]],
            qvel[lay[L_VHIP + 1]],
            prev_body,
            prev_hip_l,
            prev_hip_r,
            prev_knee_l,
            prev_knee_r,
        ):
            status = _FELL
            break
    ks[KS_STATUS] = status
    out[OUT_STATUS] = status
    out[OUT_HIP_DX] = qpos[lay[L_QX]] - x_start
    out[OUT_LOWEST] = _lowest_point(geom_xpos, lay, cfg)
    _write_obs(qpos, qvel, lay, int(ks[KS_STANCE]), obs)
    return status


@_jit
def _lowest_point(geom_xpos, lay, cfg):
    """The lowest point (m) of the floor-touching spheres where MuJoCo last found contacts.

    No contact of a sphere whose lowest point is at ``z`` with a floor whose highest
    point is ``top`` is deeper than ``top - z``: the Walker reads MuJoCo's contact
    list only when this could be a blow-up's penetration.
    """
    lowest = np.inf
    for k in range(N_COLLIDERS):
        z = geom_xpos[lay[L_COLLIDER + k], 2] - cfg[CFG_COLLIDER_R + k]
        if z != z or z < lowest:  # NaN, once seen, stays
            lowest = z
            if z != z:
                break
    return lowest


@_jit
def _actuated_torque(qpos, qvel, lay, ks, cfg, act, line, noise, pd_every):
    """The motor torque (N m) in the coming physics step, and the actuation state advanced by it.

    The command (the control step's, or the PD's when it samples, from readings with
    ``noise`` added and quantised) goes through the delay line, then the lag, then the
    gain, and is clipped to the motor's limit.
    """
    k = int(act[ACT_SUBSTEP])
    if pd_every > 0:
        if ks[KS_PD_COUNTDOWN] <= 0.0:
            stance = int(ks[KS_STANCE])
            swing = 1 - stance
            row = k if k < noise.shape[0] else noise.shape[0] - 1
            lead = qpos[lay[L_QHIP + stance]] - qpos[lay[L_QHIP + swing]] + noise[row, 0]
            quantum = act[ACT_QUANTUM]
            if quantum > 0.0:
                lead = np.floor(lead / quantum + 0.5) * quantum
            lead_rate = qvel[lay[L_VHIP + stance]] - qvel[lay[L_VHIP + swing]] + noise[row, 1]
            act[ACT_COMMAND] = _pd_law(lead, lead_rate, stance, cfg)
            ks[KS_PD_COUNTDOWN] = pd_every
        ks[KS_PD_COUNTDOWN] -= 1.0
    torque = act[ACT_COMMAND]
    if act[ACT_DELAY] > 0.0:
        # A line of delay + 1 slots: the slot after the one written was written delay steps ago.
        head = int(act[ACT_HEAD])
        line[head] = torque
        head = head + 1 if head + 1 < line.shape[0] else 0
        act[ACT_HEAD] = head
        torque = line[head]
    if act[ACT_ALPHA] < 1.0:
        act[ACT_LAGGED] += act[ACT_ALPHA] * (torque - act[ACT_LAGGED])
        torque = act[ACT_LAGGED]
    if act[ACT_GAIN] != 1.0:
        torque *= act[ACT_GAIN]
        limit = cfg[CFG_TORQUE_LIMIT]
        torque = limit if torque > limit else (-limit if torque < -limit else torque)
    act[ACT_SUBSTEP] = k + 1
    return torque


@_jit
def _actuated_step(
    step_fn,
    model_ptr,
    data_ptr,
    n_substeps,
    qpos,
    qvel,
    sensordata,
    eq_active,
    ctrl,
    geom_xpos,
    lay,
    ks,
    cfg,
    out,
    obs,
    act,
    line,
    noise,
    part,
):
    # The PD is sampled here, on the readings; the inner loop applies the torque it is given.
    pd_every = int(cfg[CFG_PD_EVERY])
    cfg[CFG_PD_EVERY] = 0.0
    x_start = qpos[lay[L_QX]]
    for i in range(OUT_SIZE):
        out[i] = 0.0
    status = _RUNNING
    for _ in range(n_substeps):
        # Within the motor's limit already (clipped commands, their lag and gain clipped): the
        # inner loop's clip leaves it as it is.
        cfg[CFG_TORQUE_COMMAND] = _actuated_torque(qpos, qvel, lay, ks, cfg, act, line, noise, pd_every)
        views = (qpos, qvel, sensordata, eq_active, ctrl, geom_xpos)
        status = _control_step(step_fn, model_ptr, data_ptr, 1, *views, lay, ks, cfg, part, obs)
        for i in range(OUT_LOGIC_SIZE):
            out[i] += part[i]
        if status != _RUNNING:
            break
    cfg[CFG_PD_EVERY] = pd_every
    out[OUT_STATUS] = status
    out[OUT_HIP_DX] = qpos[lay[L_QX]] - x_start
    out[OUT_LOWEST] = part[OUT_LOWEST]
    return status


@_jit
def _deepest_contact(dist):
    """The smallest contact distance (m; negative: penetration): NaN if any is NaN, inf without contacts."""
    return dist.min() if dist.size else np.inf


MJ_STEP_ADDRESS = _load_mj_step()
COMPILED = MJ_STEP_ADDRESS is not None
"""True when the inner loop runs compiled (Numba + MuJoCo's C ``mj_step``)."""

write_obs = _write_obs
deepest_contact_m = _deepest_contact
lowest_point_m = _lowest_point


def make_stepper(model: mujoco.MjModel, data: mujoco.MjData, compiled: bool = True) -> Callable[..., int]:
    """Return ``f(n_substeps, lay, ks, cfg, out, obs) -> status`` advancing ``data``.

    The compiled kernel when available (and ``compiled``), else the identical
    Python loop around ``mujoco.mj_step``.
    """
    views = (data.qpos, data.qvel, data.sensordata, data.eq_active, data.ctrl, data.geom_xpos)
    if compiled and COMPILED:
        kernel = _control_step
        fn, mp, dp = MJ_STEP_ADDRESS, model._address, data._address

        def stepper(n, lay, ks, cfg, out, obs):
            return kernel(fn, mp, dp, n, *views, lay, ks, cfg, out, obs)

        return stepper

    _python_kernel = getattr(_control_step, "py_func", _control_step)

    def py_step(_m, _d):
        mujoco.mj_step(model, data)

    def stepper_py(n, lay, ks, cfg, out, obs):
        return _python_kernel(py_step, 0, 0, n, *views, lay, ks, cfg, out, obs)

    return stepper_py


def make_actuated_stepper(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    act: np.ndarray,
    line: np.ndarray,
    noise: np.ndarray,
    compiled: bool = True,
) -> Callable[..., int]:
    """Like :func:`make_stepper`, with the motor modelled at physics rate.

    ``act`` is the actuation state (``ACT_*``), ``line`` the delay line (``delay + 1``
    torques, N m), ``noise`` the PD's reading errors in this control step, one row per
    physics step: (angle between the thighs in rad, its rate in rad/s). At every
    physics step the command (``act[ACT_COMMAND]``, or Meta's PD when it is on and
    samples) is delayed by ``act[ACT_DELAY]`` steps, lagged, multiplied by
    ``act[ACT_GAIN]``, clipped, applied, and then the first loop's logic runs for that
    one step. The caller sets ``act[ACT_SUBSTEP] = 0`` at every control step.
    """
    views = (data.qpos, data.qvel, data.sensordata, data.eq_active, data.ctrl, data.geom_xpos)
    part = np.zeros(OUT_SIZE)
    if compiled and COMPILED:
        kernel = _actuated_step
        fn, mp, dp = MJ_STEP_ADDRESS, model._address, data._address

        def stepper(n, lay, ks, cfg, out, obs):
            return kernel(fn, mp, dp, n, *views, lay, ks, cfg, out, obs, act, line, noise, part)

        return stepper

    inner = make_stepper(model, data, compiled=False)
    torque_of = getattr(_actuated_torque, "py_func", _actuated_torque)
    qpos, qvel = data.qpos, data.qvel

    def stepper_py(n, lay, ks, cfg, out, obs):
        # The same loop as _actuated_step, around mujoco.mj_step.
        pd_every = int(cfg[CFG_PD_EVERY])
        cfg[CFG_PD_EVERY] = 0.0
        out[:] = 0.0
        x_start = qpos[lay[L_QX]]
        status = _RUNNING
        try:
            for _ in range(n):
                cfg[CFG_TORQUE_COMMAND] = torque_of(qpos, qvel, lay, ks, cfg, act, line, noise, pd_every)
                status = inner(1, lay, ks, cfg, part, obs)
                out[:OUT_LOGIC_SIZE] += part[:OUT_LOGIC_SIZE]
                if status != _RUNNING:
                    break
        finally:
            cfg[CFG_PD_EVERY] = pd_every
        out[OUT_STATUS] = status
        out[OUT_HIP_DX] = qpos[lay[L_QX]] - x_start
        out[OUT_LOWEST] = part[OUT_LOWEST]
        return status

    return stepper_py


__all__ = [
    "COMPILED",
    "SimStatus",
    "deepest_contact_m",
    "lowest_point_m",
    "make_actuated_stepper",
    "make_stepper",
    "model_layout",
    "write_obs",
]
