"""The compiled inner loop: physics steps plus the robot's own fast logic.

One call advances the simulation by one control step (a whole number of MuJoCo
steps) and, at every physics step, does what the robot's hardware does at its
own rate: read the foot switches, detect heel strikes, operate the knee
latches, integrate motor work and watch for falls and numerical blow-up.
Nothing here knows about learning or rewards.

The loop is compiled with Numba and calls MuJoCo's C ``mj_step`` directly
through ``ctypes``, so the only per-physics-step cost beyond MuJoCo itself is a
few dozen floating-point operations. Where the MuJoCo shared library cannot be
loaded, the same code runs as plain Python around ``mujoco.mj_step`` (correct,
but several times slower); :data:`COMPILED` says which is in use.
"""

from __future__ import annotations

import ctypes
import glob
import os
from collections.abc import Callable

import mujoco

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; kept for robustness
    numba = None

# qpos / qvel layout (all joints are 1-dof, so the two coincide).
Q_X, Q_Z, Q_PITCH = 0, 1, 2
Q_HIP = (3, 6)
Q_KNEE = (4, 7)
Q_ANKLE = (5, 8)
NQ = 9

# sensordata layout (see robot.mjcf.FOOT_SENSORS, FALL_DETECTORS).
S_HEEL = (0, 2)
S_TOE = (1, 3)
S_FALL_FIRST, S_FALL_LAST = 4, 7

# equality constraint layout.
EQ_LATCH = (1, 2)

# Persistent kernel state (float64 array), reset at every episode start.
KS_STANCE = 0  # 0 = left leg is the stance leg, 1 = right
KS_SWITCH_L = 1  # foot switch state at the previous physics step (0/1)
KS_SWITCH_R = 2
KS_UNLATCH_TIMER = 3  # seconds since a pending knee release was scheduled, -1 if none
KS_FLEXED = 4  # 1 once the swing knee has flexed past the threshold since its release
KS_SINCE_TOUCHDOWN = 5  # seconds since the last heel strike
KS_WORK = 6  # motor work since reset (J)
KS_FOOTSTEPS = 7  # counted footsteps since reset
KS_TOUCHDOWNS = 8  # heel strikes since reset (counted or not)
KS_STATUS = 9  # 0 running, 1 fell, 2 numerical blow-up
KS_SIZE = 10

# Configuration (float64 array), fixed for a Walker.
CFG_DT = 0  # physics step (s)
CFG_TORQUE = 1  # hip torque applied during this control step (N m, tendon frame)
CFG_TOUCH_N = 2  # foot switch / fall detector force threshold (N)
CFG_KNEE_STRAIGHT = 3  # knee angle below which the knee counts as straight (rad)
CFG_KNEE_FLEXED = 4  # flexion that arms the re-latch (rad)
CFG_MIN_STEP = 5  # minimum forward distance of the landing foot (m)
CFG_MAX_HIP_ANGLE = 6  # a footstep with a larger inter-leg angle does not count (rad)
CFG_UNLATCH_DELAY = 7  # delay of the swing knee release after heel strike (s)
CFG_MIN_INTERVAL = 8  # minimum time between heel strikes (s)
CFG_MAX_SPEED = 9  # any |qvel| above this is a blow-up (m/s or rad/s)
CFG_SIZE = 10

# Per-call output (float64 array).
OUT_FOOTSTEPS = 0  # counted footsteps in this control step
OUT_STEP_LENGTH = 1  # summed length of those footsteps (m)
OUT_TOUCHDOWNS = 2  # heel strikes in this control step (counted or not)
OUT_WORK = 3  # motor work in this control step (J)
OUT_STATUS = 4  # 0 running, 1 fell, 2 blow-up
OUT_STRETCHED = 5  # heel strikes not counted because of the hip-angle rule
OUT_SIZE = 6

# Stance/swing state written after each call (the learner's 6-D state).
OBS_SIZE = 6


def _jit(fn: Callable) -> Callable:
    return numba.njit(cache=True)(fn) if numba is not None else fn


def _load_mj_step() -> Callable | None:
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
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        fn.restype = None
        return fn
    return None


@_jit
def _write_obs(qpos, qvel, stance, obs):
    """Write the stance/swing state: absolute angles (rad) and rates (rad/s) of the
    stance thigh, swing thigh and swing shank."""
    swing = 1 - stance
    pitch, pitch_v = qpos[Q_PITCH], qvel[Q_PITCH]
    obs[0] = pitch + qpos[Q_HIP[stance]]
    obs[1] = pitch_v + qvel[Q_HIP[stance]]
    obs[2] = pitch + qpos[Q_HIP[swing]]
    obs[3] = pitch_v + qvel[Q_HIP[swing]]
    obs[4] = obs[2] + qpos[Q_KNEE[swing]]
    obs[5] = obs[3] + qvel[Q_KNEE[swing]]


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
    xpos,
    ks,
    cfg,
    out,
    obs,
):
    dt = cfg[CFG_DT]
    torque = cfg[CFG_TORQUE]
    touch = cfg[CFG_TOUCH_N]
    for i in range(OUT_SIZE):
        out[i] = 0.0
    status = 0
    for _ in range(n_substeps):
        step_fn(model_ptr, data_ptr)
        ks[KS_SINCE_TOUCHDOWN] += dt
        # Numerical blow-up: non-finite or runaway velocities.
        for j in range(NQ):
            v = qvel[j]
            if not (abs(v) < cfg[CFG_MAX_SPEED]):
                status = 2
        if not (abs(qpos[Q_Z]) < 10.0):
            status = 2
        if status != 0:
            break
        dw = abs(torque * (qvel[Q_HIP[0]] - qvel[Q_HIP[1]])) * dt
        out[OUT_WORK] += dw
        ks[KS_WORK] += dw
        for s in range(S_FALL_FIRST, S_FALL_LAST + 1):
            if sensordata[s] > touch:
                status = 1
        if status != 0:
            break
        stance = int(ks[KS_STANCE])
        swing = 1 - stance
        on_l = 1.0 if sensordata[S_HEEL[0]] + sensordata[S_TOE[0]] > touch else 0.0
        on_r = 1.0 if sensordata[S_HEEL[1]] + sensordata[S_TOE[1]] > touch else 0.0
        swing_on = on_r if swing == 1 else on_l
        swing_was_on = ks[KS_SWITCH_R] if swing == 1 else ks[KS_SWITCH_L]
        if swing_on > 0.0 and swing_was_on == 0.0 and ks[KS_SINCE_TOUCHDOWN] >= cfg[CFG_MIN_INTERVAL]:
            # A heel strike: the swing knee is straight and the foot lands ahead.
            step = xpos[3 * swing + 4, 0] - xpos[3 * stance + 4, 0]
            if qpos[Q_KNEE[swing]] <= cfg[CFG_KNEE_STRAIGHT] and step >= cfg[CFG_MIN_STEP]:
                ks[KS_STANCE] = swing
                eq_active[EQ_LATCH[swing]] = 1
                ks[KS_UNLATCH_TIMER] = 0.0
                ks[KS_FLEXED] = 0.0
                ks[KS_SINCE_TOUCHDOWN] = 0.0
                ks[KS_TOUCHDOWNS] += 1.0
                out[OUT_TOUCHDOWNS] += 1.0
                if abs(qpos[Q_HIP[0]] - qpos[Q_HIP[1]]) <= cfg[CFG_MAX_HIP_ANGLE]:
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
        if ks[KS_UNLATCH_TIMER] >= 0.0:
            if ks[KS_UNLATCH_TIMER] >= cfg[CFG_UNLATCH_DELAY]:
                eq_active[EQ_LATCH[swing]] = 0
                ks[KS_UNLATCH_TIMER] = -1.0
            else:
                ks[KS_UNLATCH_TIMER] += dt
        elif eq_active[EQ_LATCH[swing]] == 0:
            knee = qpos[Q_KNEE[swing]]
            if knee > cfg[CFG_KNEE_FLEXED]:
                ks[KS_FLEXED] = 1.0
            elif ks[KS_FLEXED] > 0.0 and knee <= cfg[CFG_KNEE_STRAIGHT]:
                eq_active[EQ_LATCH[swing]] = 1
    ks[KS_STATUS] = status
    out[OUT_STATUS] = status
    _write_obs(qpos, qvel, int(ks[KS_STANCE]), obs)
    return status


MJ_STEP = _load_mj_step()
COMPILED = MJ_STEP is not None
"""True when the inner loop runs compiled (Numba + MuJoCo's C ``mj_step``)."""

write_obs = _write_obs


def make_stepper(model: mujoco.MjModel, data: mujoco.MjData, compiled: bool = True) -> Callable[..., int]:
    """Return ``f(n_substeps, ks, cfg, out, obs) -> status`` advancing ``data``.

    The compiled kernel when available (and ``compiled``), else the identical
    Python loop around ``mujoco.mj_step``.
    """
    views = (data.qpos, data.qvel, data.sensordata, data.eq_active, data.xpos)
    if compiled and COMPILED:
        kernel = _control_step
        fn, mp, dp = MJ_STEP, model._address, data._address

        def stepper(n, ks, cfg, out, obs):
            return kernel(fn, mp, dp, n, *views, ks, cfg, out, obs)

        return stepper

    _python_kernel = getattr(_control_step, "py_func", _control_step)

    def py_step(_m, _d):
        mujoco.mj_step(model, data)

    def stepper_py(n, ks, cfg, out, obs):
        return _python_kernel(py_step, 0, 0, n, *views, ks, cfg, out, obs)

    return stepper_py


__all__ = ["COMPILED", "make_stepper", "write_obs"]
