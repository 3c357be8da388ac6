"""The Walker: Meta in MuJoCo, stepped one control step at a time.

A :class:`Walker` owns one compiled MuJoCo model and data. It resets to the
paper's initial condition, applies a hip torque for one control step, and does
at physics rate what the robot's own hardware does: foot switches, heel-strike
detection, knee latches, motor work, and (when switched on) Meta's PD hip
controller at its own rate. It reports what the physics says (running, fell,
blew up) and measures (hip position and speed, motor work, cost of transport).
It knows nothing of learning, rewards or episodes: how long an episode lasts
and what ends it is the task's business (:mod:`metawalker.task`).

By default the motor is ideal: the torque given to a control step (or Meta's
PD output) acts at once and exactly. :meth:`Walker.set_actuation` puts a
modelled motor in between, at physics rate (a delay, a lag, a torque gain per
control step, noisy and quantised readings for the PD), for studies of how a
controller transfers to the real robot; it costs nothing when it is off.

Angles are absolute (against the vertical), positive when the top of a link is
ahead of its bottom; torques are in N m; the hip torque is the motor torque on
the angle ``left thigh - right thigh``, so a positive torque swings the right
leg forward relative to the left.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple, Protocol

import mujoco
import numpy as np

from metawalker.robot import logic as L  # noqa: N812 - the logic's layout constants read as L.KS_STANCE
from metawalker.robot.ends import MAX_PENETRATION_M, clock_jumped, too_deep
from metawalker.robot.logic import (
    DEFAULT_CONTROL_HZ,
    GaitLogic,
    Readings,
    state_extra_codes,
    steps_per_control,
)
from metawalker.robot.mjcf import TILE_HALF_DEPTH_M, SimOptions, build_mjcf, ramp_box_pose
from metawalker.robot.params import GRAVITY_MPS2, META, RobotParams
from metawalker.robot.terrain import FlatTerrain, RampTerrain, Terrain, TileTerrain
from metawalker.sim import kernel as K  # noqa: N812 - the kernel layout constants read as K.L_QX
from metawalker.sim.kernel import SimStatus

Side = Literal["L", "R"]

_RUNNING, _BLEW_UP = int(SimStatus.RUNNING), int(SimStatus.BLEW_UP)
_STATUS_OF_CODE = {int(status): status for status in SimStatus}


@dataclass(frozen=True)
class InitialCondition:
    """The state a learning run starts from (the paper's section III-E).

    :param stance_thigh_rad: absolute angle of the stance (left) leg (rad); positive:
        the hip is ahead of the foot.
    :param swing_thigh_rad: absolute angle of the swing (right) leg (rad); negative:
        the foot reaches forward.
    :param angular_velocity_rps: angular velocity of every body part (rad/s),
        positive = rotating forward, about the stance foot's contact point.
    :param stance: which leg stands on the floor.
    """

    stance_thigh_rad: float = 0.17
    swing_thigh_rad: float = -0.5
    angular_velocity_rps: float = 0.55
    stance: Side = "L"


PAPER_INITIAL = InitialCondition()
"""Left leg 0.17 rad, right leg -0.5 rad, 0.55 rad/s for all bodies."""


class StepResult(NamedTuple):
    """What happened during one control step.

    :param footsteps: counted footsteps (heel strikes passing the 1.2 rad rule).
    :param step_length_m: summed forward length of those footsteps (m).
    :param touchdowns: heel strikes, counted or not.
    :param work_j: motor work, integral of ``|torque * hip angular velocity|`` (J).
    :param hip_dx_m: forward displacement of the hip (m).
    :param status: what the physics says after the step.
    """

    footsteps: int
    step_length_m: float
    touchdowns: int
    work_j: float
    hip_dx_m: float
    status: SimStatus = SimStatus.RUNNING


@dataclass(frozen=True)
class WalkerSnapshot:
    """A Walker's whole state, from :meth:`Walker.snapshot`.

    :param physics: MuJoCo's integration state (``mjSTATE_INTEGRATION``: time, positions,
        velocities, actuation, equality switches).
    :param logic: the robot's own logic (stance, switches, latch timers, work, footsteps).
    :param torque_nm: the motor torque being applied.
    :param control_steps: control steps since reset.
    :param status: what the physics said last.
    :param start_x_m: hip position at reset (m).
    :param motor: the modelled motor's state (actuation state, then the delay line), or
        ``None`` for the ideal motor.
    """

    physics: np.ndarray
    logic: np.ndarray
    torque_nm: float
    control_steps: int
    status: SimStatus
    start_x_m: float
    motor: np.ndarray | None = None


MAX_DELAY_STEPS = 4000
"""The longest motor delay a Walker models (physics steps: 2 s at the default 0.5 ms step)."""


def lag_factor(physics_dt_s: float, lag_s: float) -> float:
    """The share of the gap to its command that a first-order lag of time constant ``lag_s`` (s)
    closes in one physics step (``1 - exp(-dt / lag)``, exact for a command held over the step);
    1 without a lag."""
    return 1.0 if lag_s == 0 else -math.expm1(-physics_dt_s / lag_s)


@dataclass(frozen=True)
class Actuation:
    """A modelled motor between the controller and the hip (see :meth:`Walker.set_actuation`).

    :param delay_steps: physics steps from a torque's choice (the start of a control step,
        or a sample of Meta's in-loop PD) to the step where it first acts. Before the first
        choice has arrived the motor gives 0 N m.
    :param lag_s: time constant of a first-order lag of the motor torque behind the
        delayed command (s), integrated exactly over each physics step (zero-order hold);
        0: none.
    :param pd_angle_quantum_rad: resolution of the in-loop PD's reading of the angle between
        the thighs (rad), e.g. ``2 pi / 4096`` for a 12-bit encoder; 0: exact.
    """

    delay_steps: int = 0
    lag_s: float = 0.0
    pd_angle_quantum_rad: float = 0.0

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first impossible value."""
        d = self.delay_steps
        if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= MAX_DELAY_STEPS:
            raise ValueError(
                f"motor delay must be a whole number of physics steps in [0, {MAX_DELAY_STEPS}], got {d!r}"
            )
        for name in ("lag_s", "pd_angle_quantum_rad"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"actuation {name} must be a finite value >= 0, got {value!r}")


class JointReadings(NamedTuple):
    """Joint readings by name: the body and thighs absolute, knees and ankles relative.

    Angles in rad (or rates in rad/s); pairs are (left, right).
    """

    body: float
    thighs: tuple[float, float]
    knees: tuple[float, float]
    ankles: tuple[float, float]


class PDLaw(Protocol):
    """The gains of a PD law on the swing thigh's lead over the stance thigh."""

    @property
    def kp_nm_per_rad(self) -> float: ...

    @property
    def kd_nms_per_rad(self) -> float: ...

    @property
    def reference_rad(self) -> float: ...


@dataclass(frozen=True)
class WalkerState:
    """A full snapshot, for logging and drawing (slow path; not used in learning).

    Angles in rad, rates in rad/s, positions in m (x forward, z up).
    """

    time_s: float
    stance: Side
    hip_xz: tuple[float, float]
    hip_velocity_xz: tuple[float, float]
    body_angle: float
    thigh_angles: tuple[float, float]
    shank_angles: tuple[float, float]
    foot_angles: tuple[float, float]
    thigh_rates: tuple[float, float]
    shank_rates: tuple[float, float]
    knee_angles: tuple[float, float]
    knee_latched: tuple[bool, bool]
    foot_switches: tuple[bool, bool]
    points: dict[str, tuple[float, float]]
    footsteps: int
    motor_work_j: float


class Walker:
    """Meta on a floor, stepped by control steps with a given hip torque.

    :param params: the robot (Table I and mechanism choices).
    :param terrain: the floor; flat by default.
    :param control_hz: control rate (Hz); its period must be a whole number of
        physics steps, anything else raises ``ValueError``.
    :param physics: physics time step (s) and integrator.
    :param gait: the robot's low-level logic (foot switches, latches, footstep rule).
    :param hip_torque_limit_nm: motor torque limit (N m); default from ``params``.
    """

    def __init__(
        self,
        params: RobotParams = META,
        terrain: Terrain | None = None,
        *,
        control_hz: float = DEFAULT_CONTROL_HZ,
        physics: SimOptions | None = None,
        gait: GaitLogic | None = None,
        hip_torque_limit_nm: float | None = None,
    ) -> None:
        self.params = params
        self.terrain: Terrain = terrain if terrain is not None else FlatTerrain()
        self.physics = physics if physics is not None else SimOptions()
        self.gait = gait if gait is not None else GaitLogic()
        if not (isinstance(control_hz, int | float) and math.isfinite(control_hz) and control_hz > 0):
            raise ValueError(f"control rate must be a positive number of Hz, got {control_hz!r}")
        self.control_hz = float(control_hz)
        self.control_dt_s = 1.0 / self.control_hz
        self._half_control_dt_s = 0.5 * self.control_dt_s
        self.n_substeps = steps_per_control(self.control_dt_s, self.physics.physics_dt_s)
        self.torque_limit_nm = (
            params.hip_torque_limit_nm if hip_torque_limit_nm is None else hip_torque_limit_nm
        )
        if not (math.isfinite(self.torque_limit_nm) and self.torque_limit_nm > 0):
            raise ValueError(f"hip torque limit must be a positive number of N m, got {self.torque_limit_nm}")
        self.xml = build_mjcf(params, self.terrain, self.physics, self.torque_limit_nm)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self._stepper = self._ideal_stepper = K.make_stepper(self.model, self.data)
        self._actuation: Actuation | None = None
        self._act: np.ndarray | None = None
        self._line = np.zeros(1)
        self._noise = np.zeros((0, 2))
        self._lay = K.model_layout(self.model)
        lay = self._lay
        self._q_x, self._q_z, self._q_pitch = int(lay[K.L_QX]), int(lay[K.L_QZ]), int(lay[K.L_QPITCH])
        self._v_x, self._v_z, self._v_pitch = int(lay[K.L_VX]), int(lay[K.L_VZ]), int(lay[K.L_VPITCH])
        self._foot_geoms = tuple(
            tuple(self.model.geom(f"{part}_{side}").id for part in ("heel", "toe")) for side in "LR"
        )
        # Views of mjData (valid for the data's lifetime), read at every step.
        self._qpos, self._qvel = self.data.qpos, self.data.qvel
        self._ks = np.zeros(K.KS_SIZE)
        self._out = np.zeros(K.OUT_SIZE)
        self._obs = np.zeros(K.OBS_SIZE)
        self._extras: tuple[int, ...] = ()
        g = self.gait
        self._cfg = np.zeros(K.CFG_SIZE)
        self._residual = False
        L.logic_config(self._cfg, g, self.physics.physics_dt_s, params)
        self._cfg[K.CFG_TOUCH_N] = g.touch_threshold_n
        self._cfg[K.CFG_MAX_SPEED] = g.max_speed
        self._cfg[K.CFG_TORQUE_LIMIT] = self.torque_limit_nm
        for k in range(K.N_COLLIDERS):
            self._cfg[K.CFG_COLLIDER_R + k] = self.model.geom_size[lay[K.L_COLLIDER + k], 0]
        self._tile_geoms: np.ndarray | None = None
        if isinstance(self.terrain, TileTerrain):
            self._tile_geoms = np.array(
                [self.model.geom(f"tile_{i}").id for i in range(self.terrain.n_tiles)]
            )
            self.set_tile_heights(self.terrain.initial_heights())
        self._ramp_body = self.model.body("ramp").id if isinstance(self.terrain, RampTerrain) else -1
        self._set_penetration_gate()
        self._steps = 0
        self._status = SimStatus.RUNNING
        self._start_x = 0.0
        self.reset()

    # ------------------------------------------------------------------ terrain
    def set_tile_heights(self, heights_m: np.ndarray) -> None:
        """Move the floor tiles to new top heights (m) without rebuilding the model."""
        if self._tile_geoms is None:
            raise ValueError(f"terrain {self.terrain.spec()!r} has no tiles")
        heights = np.asarray(heights_m, dtype=float)
        if heights.shape != self._tile_geoms.shape or not np.all(np.isfinite(heights)):
            raise ValueError(f"need {self._tile_geoms.size} finite tile heights, got {heights.shape}")
        # The tiles' bounding volumes were compiled at the terrain's highest top (robot.mjcf).
        top = self.terrain.max_height_m
        if heights.max() > top + 1e-12 or heights.min() < top - TILE_HALF_DEPTH_M:
            raise ValueError(
                f"tile heights must lie in [{(top - TILE_HALF_DEPTH_M) * 100:g}, {top * 100:g}] cm for "
                f"terrain {self.terrain.spec()!r}, got {heights.min() * 100:g} to "
                f"{heights.max() * 100:g} cm; "
                "build the walker on a terrain with the larger maximum height"
            )
        self.model.geom_pos[self._tile_geoms, 2] = heights - TILE_HALF_DEPTH_M
        self._tile_heights = heights.copy()
        self._set_penetration_gate()

    @property
    def tile_heights_m(self) -> np.ndarray | None:
        """Current tile top heights (m), or ``None`` for a terrain without tiles."""
        return None if self._tile_geoms is None else self._tile_heights.copy()

    def set_ramp_slope(self, slope_rad: float) -> None:
        """Change the ramp's slope (rad, positive uphill) without rebuilding the model."""
        if not isinstance(self.terrain, RampTerrain):
            raise ValueError(f"terrain {self.terrain.spec()!r} has no ramp")
        self.terrain = RampTerrain(slope_rad, self.terrain.start_x_m, self.terrain.extent_m)
        pos, pitch = ramp_box_pose(self.terrain)
        quat = np.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0])
        # The model's pose is what reset() restores; the data's is the current one.
        self.model.body_pos[self._ramp_body] = pos
        self.model.body_quat[self._ramp_body] = quat
        mocap = self.model.body_mocapid[self._ramp_body]
        self.data.mocap_pos[mocap] = pos
        self.data.mocap_quat[mocap] = quat
        self._set_penetration_gate()

    def _set_penetration_gate(self) -> None:
        # Below this lowest sphere point (m) a contact could be a blow-up's penetration; the
        # 1 um keeps the exact check on for contacts MuJoCo rounds differently from the bound.
        self._deep_below_m = self.floor_top_m - MAX_PENETRATION_M + 1e-6

    def too_deep(self, lowest_m: float | None = None) -> bool:
        """Whether a contact is deeper in the floor than the rulebook allows now
        (:func:`metawalker.robot.ends.too_deep`): a blow-up when checked at the end of a
        control step.

        MuJoCo's contact list (costly to read from Python) is read only when a
        floor-touching sphere's lowest point, ``lowest_m`` (m; default: computed
        now), lies deep enough for it.
        """
        if lowest_m is None:
            lowest_m = float(K.lowest_point_m(self.data.geom_xpos, self._lay, self._cfg))
        return not lowest_m >= self._deep_below_m and too_deep(K.deepest_contact_m(self.data.contact.dist))

    @property
    def floor_top_m(self) -> float:
        """Height of the floor's highest point (m): no contact of a sphere whose lowest point
        is at ``z`` goes deeper into the floor than ``floor_top_m - z``."""
        terrain = self.terrain
        if isinstance(terrain, TileTerrain):
            return float(self._tile_heights.max())
        if isinstance(terrain, RampTerrain):
            return max(0.0, terrain.extent_m * math.sin(terrain.slope_rad))
        return 0.0

    def floor_height_at(self, x_m: float) -> float:
        """Height of the floor's top surface at forward position ``x_m`` (m)."""
        if isinstance(self.terrain, TileTerrain):
            return float(self._tile_heights[self.terrain.tile_index(x_m)])
        return self.terrain.height_at(x_m)

    # ------------------------------------------------------------------ episode
    def reset(self, initial: InitialCondition = PAPER_INITIAL) -> np.ndarray:
        """Put the robot in ``initial`` with the stance foot's lowest point on the floor.

        Returns the stance/swing state (see :attr:`obs`).
        """
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        stance = 0 if initial.stance == "L" else 1
        thigh = [0.0, 0.0]
        thigh[stance] = initial.stance_thigh_rad
        thigh[1 - stance] = initial.swing_thigh_rad
        pitch = 0.5 * (thigh[0] + thigh[1])
        qx, qz = self._q_x, self._q_z
        d.qpos[self._q_pitch] = pitch
        d.qpos[self._joint_q("hip", 0)] = thigh[0] - pitch
        d.qpos[self._joint_q("hip", 1)] = thigh[1] - pitch
        d.qpos[qx] = 0.0
        d.qpos[qz] = 0.0
        d.eq_active[:] = 1
        mujoco.mj_kinematics(m, d)
        r = self.params.foot.radius_m
        low = min(self._foot_geoms[stance], key=lambda g: d.geom_xpos[g, 2])
        cx, cz = d.geom_xpos[low, 0], d.geom_xpos[low, 2] - r
        # Contact point at x = 0, resting on the floor there.
        d.qpos[qx] = -cx
        d.qpos[qz] = self.floor_height_at(0.0) - cz
        w = initial.angular_velocity_rps
        # The hip (the body frame's origin) relative to the contact point (0, floor).
        hip_rel_x = float(d.qpos[qx])
        hip_rel_z = float(d.qpos[qz]) - self.floor_height_at(0.0)
        # Rigid rotation at w about +y through the contact point: v = w * (r_z, -r_x).
        d.qvel[:] = 0.0
        d.qvel[self._v_x] = w * hip_rel_z
        d.qvel[self._v_z] = -w * hip_rel_x
        d.qvel[self._v_pitch] = w
        mujoco.mj_forward(m, d)
        self._ks[:] = 0.0
        L.reset_logic(self._ks, stance)
        self._cfg[K.CFG_TORQUE] = 0.0
        if self._act is not None:
            self._reset_motor()
        self._write_obs(stance)
        self._steps = 0
        self._status = SimStatus.RUNNING
        self._start_x = float(d.qpos[qx])
        return self._obs

    # ------------------------------------------------------------------ snapshots
    def snapshot(self) -> WalkerSnapshot:
        """The Walker's whole state (physics, latches, the robot's own logic, clocks), to restore later."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, physics, spec)
        motor = None if self._act is None else np.concatenate([self._act, self._line])
        return WalkerSnapshot(
            physics, self._ks.copy(), self._cfg[K.CFG_TORQUE], self._steps, self._status, self._start_x, motor
        )

    def restore(self, snap: WalkerSnapshot) -> np.ndarray:
        """Put the Walker back into ``snap`` (taken from this Walker); returns the stance/swing state.

        The floor is not part of a snapshot: tiles and ramp stay as last set
        (:meth:`set_tile_heights`, :meth:`set_ramp_slope`), so a snapshot can be
        replayed on another floor.
        """
        mujoco.mj_setState(self.model, self.data, snap.physics, mujoco.mjtState.mjSTATE_INTEGRATION)
        if self._ramp_body >= 0:  # the integration state carries the ramp's mocap pose
            mocap = self.model.body_mocapid[self._ramp_body]
            self.data.mocap_pos[mocap] = self.model.body_pos[self._ramp_body]
            self.data.mocap_quat[mocap] = self.model.body_quat[self._ramp_body]
        mujoco.mj_forward(self.model, self.data)
        self._ks[:] = snap.logic
        self._cfg[K.CFG_TORQUE] = snap.torque_nm
        self._steps = snap.control_steps
        self._status = snap.status
        self._start_x = snap.start_x_m
        if (snap.motor is None) != (self._act is None) or (
            snap.motor is not None and snap.motor.size != self._act.size + self._line.size
        ):
            raise ValueError("the snapshot was taken with another motor model (set_actuation)")
        if snap.motor is not None:
            self._act[:] = snap.motor[: K.ACT_SIZE]
            self._line[:] = snap.motor[K.ACT_SIZE :]
        self._write_obs(int(self._ks[L.KS_STANCE]))
        return self._obs

    def set_gait_state(
        self,
        stance: Side,
        *,
        swing_knee_latched: bool,
        knee_release_in_s: float | None = None,
        swing_knee_flexed: bool = False,
        since_heel_strike_s: float = 1.0,
    ) -> np.ndarray:
        """Set the robot's own logic by hand (for analyses that place the robot in a chosen state).

        :param stance: the stance leg (its knee is latched).
        :param swing_knee_latched: whether the swing knee's latch is engaged.
        :param knee_release_in_s: a pending release of the swing knee latch after this
            many seconds (``None``: none pending).
        :param swing_knee_flexed: the released swing knee has flexed (it re-latches at straight).
        :param since_heel_strike_s: time since the last heel strike (s), for switch debouncing.

        The foot switches are read from the current contacts. Returns the stance/swing state.
        """
        s = 0 if stance == "L" else 1
        ks, lay, d = self._ks, self._lay, self.data
        d.eq_active[lay[K.L_LATCH + s]] = 1
        d.eq_active[lay[K.L_LATCH + 1 - s]] = 1 if swing_knee_latched else 0
        left, right = self.foot_switches()
        ks[L.KS_STANCE] = s
        ks[L.KS_SWITCH_L], ks[L.KS_SWITCH_R] = float(left), float(right)
        delay = self.gait.knee_release_delay_s
        ks[L.KS_UNLATCH_TIMER] = -1.0 if knee_release_in_s is None else max(0.0, delay - knee_release_in_s)
        ks[L.KS_FLEXED] = 1.0 if swing_knee_flexed else 0.0
        ks[L.KS_SINCE_TOUCHDOWN] = since_heel_strike_s
        self._write_obs(s)
        return self._obs

    def qpos_address(self, joint: str) -> int:
        """Index of ``joint`` (``root_x``, ``hip_L``, ``knee_R``, ...) in ``data.qpos``."""
        return int(self.model.joint(joint).qposadr[0])

    def dof_address(self, joint: str) -> int:
        """Index of ``joint`` in ``data.qvel``."""
        return int(self.model.joint(joint).dofadr[0])

    def _joint_q(self, joint: str, side: int) -> int:
        """qpos address of ``joint`` (``hip``, ``knee``, ``ankle``) of leg ``side`` (0 = left)."""
        return int(self._lay[{"hip": K.L_QHIP, "knee": K.L_QKNEE, "ankle": K.L_QANKLE}[joint] + side])

    def _joint_v(self, joint: str, side: int) -> int:
        """dof address of ``joint`` of leg ``side`` (0 = left)."""
        return int(self._lay[{"hip": K.L_VHIP, "knee": K.L_VKNEE, "ankle": K.L_VANKLE}[joint] + side])

    # ------------------------------------------------------------------ Meta's PD
    def _write_obs(self, stance: int) -> None:
        K.write_obs(self.data.qpos, self.data.qvel, self._lay, stance, self._obs)
        if self._extras:
            self._write_extras()

    def _write_extras(self) -> None:
        q, lay = self._qpos, self._lay
        L.extra_state(
            self._ks,
            self._cfg,
            q[self._q_pitch],
            q[lay[K.L_QHIP]],
            q[lay[K.L_QHIP + 1]],
            q[lay[K.L_QKNEE]],
            q[lay[K.L_QKNEE + 1]],
            self._extras,
            self._obs,
        )

    def set_state_extras(self, names: tuple[str, ...]) -> np.ndarray:
        """Append the extra state dimensions ``names`` (:data:`metawalker.robot.logic.EXTRA_STATE_NAMES`)
        to :attr:`obs`, in that order (``()``: the 6-D state alone); returns the new state array.

        The state array is replaced when its size changes: take :attr:`obs` (or the
        :meth:`reset` that follows) after this call.
        """
        codes = state_extra_codes(names)
        if codes != self._extras:
            self._extras = codes
            obs = np.zeros(K.OBS_SIZE + len(codes))
            obs[: K.OBS_SIZE] = self._obs[: K.OBS_SIZE]
            self._obs = obs
            if codes:
                self._write_extras()
        return self._obs

    def set_pd(self, gains: PDLaw | None, rate_hz: float | None = None, residual: bool = False) -> None:
        """Run Meta's PD hip controller inside the physics loop at its own rate.

        With ``gains`` set, every ``1 / rate_hz`` seconds of physics the motor
        torque is recomputed from the current stance/swing state as
        ``clip(kp * (reference - lead) - kd * lead_rate)`` (``lead``: the swing
        thigh's angle ahead of the stance thigh, rad) and mirrored onto the
        motor by the current stance leg, as the prototype's own electronics did;
        the torque given to :meth:`step` is then ignored. ``rate_hz=None`` runs
        it at every physics step. ``gains=None`` switches it off (the torque
        given to :meth:`step` is held for the whole control step).

        ``residual``: the torque given to :meth:`step` is not ignored but read as an
        offset (N m, in the swing leg's frame at the control step's start) added to the
        PD law before its clip, and mirrored with it at every physics step: a learner's
        residual on Meta's PD.
        """
        cfg = self._cfg
        self._residual = gains is not None and residual
        cfg[K.CFG_PD_OFFSET] = 0.0
        if gains is None:
            cfg[K.CFG_PD_EVERY] = 0.0
            return
        every = 1 if rate_hz is None else steps_per_control(1.0 / rate_hz, self.physics.physics_dt_s)
        for value in (gains.kp_nm_per_rad, gains.kd_nms_per_rad, gains.reference_rad):
            if not math.isfinite(value):
                raise ValueError(f"PD gains and reference must be finite, got {gains}")
        cfg[K.CFG_PD_EVERY] = float(every)
        cfg[K.CFG_PD_KP] = gains.kp_nm_per_rad
        cfg[K.CFG_PD_KD] = gains.kd_nms_per_rad
        cfg[K.CFG_PD_REF] = gains.reference_rad
        self._ks[K.KS_PD_COUNTDOWN] = 0.0

    @property
    def pd_rate_hz(self) -> float | None:
        """Rate of the in-loop PD controller (Hz), or ``None`` when it is off."""
        every = self._cfg[K.CFG_PD_EVERY]
        return None if every == 0 else 1.0 / (every * self.physics.physics_dt_s)

    # ------------------------------------------------------------------ the motor
    def set_actuation(self, actuation: Actuation | None) -> None:
        """Model the motor at physics rate (``actuation``), or make it ideal again (``None``).

        With an :class:`Actuation`, every physics step applies the command chosen
        ``delay_steps`` physics steps earlier (the control step's torque, or Meta's PD
        output when the PD runs in the loop), through the lag, times
        :attr:`torque_gain`, clipped to the motor's limit; the in-loop PD reads the
        angle between the thighs and its rate with :attr:`pd_sensor_noise` added and the
        angle quantised. With every value at zero, and the gain and noise untouched,
        the walk is the ideal motor's, bit for bit. The motor starts at rest (0 N m,
        an empty delay line, gain 1, no noise) now and at every :meth:`reset`.
        ``None`` (the default) runs the ideal motor's loop, which does none of this.
        """
        if actuation is None:
            self._actuation, self._act = None, None
            self._stepper = self._ideal_stepper
            return
        actuation.validate()
        self._actuation = actuation
        self._act = np.zeros(K.ACT_SIZE)
        self._line = np.zeros(actuation.delay_steps + 1)
        self._noise = np.zeros((self.n_substeps, 2))
        self._stepper = K.make_actuated_stepper(self.model, self.data, self._act, self._line, self._noise)
        self._reset_motor()

    def _reset_motor(self) -> None:
        act, a = self._act, self._actuation
        act[:] = 0.0
        act[K.ACT_GAIN] = 1.0
        act[K.ACT_DELAY] = a.delay_steps
        lag = a.lag_s
        act[K.ACT_ALPHA] = lag_factor(self.physics.physics_dt_s, lag)
        act[K.ACT_QUANTUM] = a.pd_angle_quantum_rad
        self._line[:] = 0.0
        self._noise[:] = 0.0

    @property
    def actuation(self) -> Actuation | None:
        """The modelled motor, or ``None`` for the ideal one."""
        return self._actuation

    def _motor_state(self) -> np.ndarray:
        if self._act is None:
            raise RuntimeError("the ideal motor has no gain or sensor noise: call set_actuation() first")
        return self._act

    @property
    def torque_gain(self) -> float:
        """Factor on the motor torque in the coming control steps (torque ripple; 1 after reset)."""
        return float(self._motor_state()[K.ACT_GAIN])

    @torque_gain.setter
    def torque_gain(self, gain: float) -> None:
        if not (math.isfinite(gain) and gain >= 0):
            raise ValueError(f"torque gain must be a finite factor >= 0, got {gain!r}")
        self._motor_state()[K.ACT_GAIN] = gain

    @property
    def pd_sensor_noise(self) -> np.ndarray:
        """The in-loop PD's reading errors in the coming control step, written in place.

        Shape ``(n_substeps, 2)``: row ``i`` is added at the ``i``-th physics step of the
        control step to the angle between the thighs (rad) and to its rate (rad/s).
        """
        self._motor_state()
        return self._noise

    # ------------------------------------------------------------------ stepping
    def step(self, hip_torque_nm: float) -> StepResult:
        """Apply ``hip_torque_nm`` (motor frame, clipped to the limit) for one control step."""
        self._begin_step(hip_torque_nm)
        status = self._stepper(self.n_substeps, self._lay, self._ks, self._cfg, self._out, self._obs)
        return self._end_step(status)

    def step_traced(self, hip_torque_nm: float, on_physics_step: Callable[[Walker], None]) -> StepResult:
        """:meth:`step`, calling ``on_physics_step(self)`` after every physics step inside it.

        The same trajectory as :meth:`step`, bit for bit (the compiled loop is called
        once per physics step instead of once per control step), for analyses that
        need the states between control ticks (e.g. where a foot meets the floor).
        Inside the callback ``data`` holds the state after that physics step
        (``data.time`` is its time) and :attr:`time_s`, :attr:`control_steps` still
        count the control step as not yet taken. Slow: for analyses, not learning.
        """
        self._begin_step(hip_torque_nm)
        x0 = self._qpos[self._q_x]
        out, total = self._out, np.zeros(K.OUT_SIZE)
        status = SimStatus.RUNNING
        for _ in range(self.n_substeps):
            status = self._stepper(1, self._lay, self._ks, self._cfg, out, self._obs)
            total += out
            on_physics_step(self)
            if status != SimStatus.RUNNING:
                break
        total[K.OUT_STATUS] = status
        total[K.OUT_HIP_DX] = self._qpos[self._q_x] - x0
        total[K.OUT_LOWEST] = out[K.OUT_LOWEST]
        out[:] = total
        return self._end_step(status)

    def _begin_step(self, hip_torque_nm: float) -> None:
        """Check the torque for a control step and hand it on, to be clipped to the motor's
        limit (by the loop for the ideal motor, here for the modelled one) and ignored
        while Meta's PD runs."""
        if self._status != SimStatus.RUNNING:
            raise RuntimeError(f"the simulation has stopped ({self._status.name}); call reset() first")
        tau = float(hip_torque_nm)
        if not math.isfinite(tau):
            raise ValueError(f"hip torque must be finite, got {hip_torque_nm!r}")
        if self._residual:
            self._cfg[K.CFG_PD_OFFSET] = tau if self._ks[K.KS_STANCE] == 0 else -tau
        if self._act is None:
            self._cfg[K.CFG_TORQUE_COMMAND] = tau
        else:
            self._act[K.ACT_SUBSTEP] = 0.0
            if self._cfg[K.CFG_PD_EVERY] == 0:
                limit = self.torque_limit_nm
                self._act[K.ACT_COMMAND] = limit if tau > limit else (-limit if tau < -limit else tau)

    def _end_step(self, status: int) -> StepResult:
        """Count the control step, look for blow-ups the loop cannot see, and report it."""
        d = self.data
        self._steps += 1
        out = self._out.tolist()  # Python floats, in one call
        if status == _RUNNING and (
            clock_jumped(d.time, self._steps * self.control_dt_s, self._half_control_dt_s)
            or self.too_deep(out[K.OUT_LOWEST])
        ):
            status = _BLEW_UP
        self._status = _STATUS_OF_CODE[status]
        if self._extras:
            self._write_extras()
        return StepResult(
            int(out[L.OUT_FOOTSTEPS]),
            out[L.OUT_STEP_LENGTH],
            int(out[L.OUT_TOUCHDOWNS]),
            out[L.OUT_WORK],
            out[K.OUT_HIP_DX],
            self._status,
        )

    def step_symmetric(self, swing_torque_nm: float) -> StepResult:
        """One control step with a torque in stance/swing terms (N m).

        Positive ``swing_torque_nm`` swings the swing leg forward relative to the
        stance leg, whichever leg that is: the motor torque is negated when the
        right leg stands (the paper's mirroring).
        """
        return self.step(-swing_torque_nm if self._ks[L.KS_STANCE] != 0 else swing_torque_nm)

    def motor_torque(self, swing_torque_nm: float) -> float:
        """The motor torque (N m) that :meth:`step_symmetric` applies for ``swing_torque_nm``."""
        return -swing_torque_nm if self._ks[K.KS_STANCE] != 0 else swing_torque_nm

    # ------------------------------------------------------------------ readings
    @property
    def obs(self) -> np.ndarray:
        """The stance/swing state, updated in place by every step (rad, rad/s).

        ``[stance thigh angle, its rate, swing thigh angle, its rate,
        swing shank angle, its rate]``, all absolute, then the extra dimensions of
        :meth:`set_state_extras` (none unless set).
        """
        return self._obs

    @property
    def status(self) -> SimStatus:
        """What the physics said after the last step (``RUNNING`` after a reset)."""
        return self._status

    @property
    def stance(self) -> Side:
        """The current stance leg."""
        return "L" if self._ks[L.KS_STANCE] == 0 else "R"

    @property
    def mirrored(self) -> bool:
        """True when the right leg is the stance leg (the learner's mirrored case)."""
        return self._ks[L.KS_STANCE] != 0

    @property
    def control_steps(self) -> int:
        """Control steps taken since reset."""
        return self._steps

    @property
    def time_s(self) -> float:
        """Simulated time since reset (s)."""
        return self._steps * self.control_dt_s

    @property
    def hip_x_m(self) -> float:
        """Forward position of the hip (m)."""
        return float(self._qpos[self._q_x])

    @property
    def hip_height_m(self) -> float:
        """Height of the hip above the floor under it (m)."""
        return float(self._qpos[self._q_z]) - self.floor_height_at(self.hip_x_m)

    @property
    def hip_speed_mps(self) -> float:
        """Instantaneous forward speed of the hip (m/s)."""
        return float(self._qvel[self._v_x])

    @property
    def distance_m(self) -> float:
        """Forward distance of the hip since reset (m)."""
        return self.hip_x_m - self._start_x

    @property
    def average_speed_mps(self) -> float:
        """Average forward hip speed since reset (m/s)."""
        t = self.time_s
        return self.distance_m / t if t > 0 else 0.0

    @property
    def footsteps(self) -> int:
        """Counted footsteps since reset."""
        return int(self._ks[L.KS_FOOTSTEPS])

    @property
    def touchdowns(self) -> int:
        """Heel strikes since reset, counted as footsteps or not."""
        return int(self._ks[L.KS_TOUCHDOWNS])

    @property
    def motor_work_j(self) -> float:
        """Motor work since reset (J): integral of ``|torque * hip angular velocity|``."""
        return float(self._ks[L.KS_WORK])

    @property
    def positive_work_j(self) -> float:
        """Positive motor work since reset (J): integral of ``max(torque * hip angular velocity, 0)``."""
        return float(self._ks[L.KS_POSITIVE_WORK])

    @property
    def cost_of_transport(self) -> float:
        """Specific cost of transport since reset: work / (m g d); ``inf`` for d <= 0."""
        return specific_cost_of_transport(self.motor_work_j, self.params.total_mass_kg, self.distance_m)

    @property
    def positive_work_cost_of_transport(self) -> float:
        """Positive-work cost of transport since reset; ``inf`` for d <= 0."""
        return specific_cost_of_transport(self.positive_work_j, self.params.total_mass_kg, self.distance_m)

    @property
    def floor_end_x_m(self) -> float:
        """Forward position where the floor ends (m); ``inf`` for an endless floor."""
        return self.terrain.end_x_m

    def joint_angles(self) -> JointReadings:
        """Body and thigh angles (absolute) and knee and ankle angles (relative), rad."""
        q, p = self.data.qpos, float(self.data.qpos[self._q_pitch])
        return JointReadings(
            p,
            tuple(p + float(q[self._joint_q("hip", s)]) for s in (0, 1)),
            tuple(float(q[self._joint_q("knee", s)]) for s in (0, 1)),
            tuple(float(q[self._joint_q("ankle", s)]) for s in (0, 1)),
        )

    def joint_rates(self) -> JointReadings:
        """The rates of :meth:`joint_angles` (rad/s)."""
        v, p = self.data.qvel, float(self.data.qvel[self._v_pitch])
        return JointReadings(
            p,
            tuple(p + float(v[self._joint_v("hip", s)]) for s in (0, 1)),
            tuple(float(v[self._joint_v("knee", s)]) for s in (0, 1)),
            tuple(float(v[self._joint_v("ankle", s)]) for s in (0, 1)),
        )

    def foot_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (x, y, z; m) of the left and right foot bodies (the ankles)."""
        xpos = self.data.xpos
        return xpos[self._lay[K.L_FOOT]].copy(), xpos[self._lay[K.L_FOOT + 1]].copy()

    def knee_latched(self, side: Side) -> bool:
        """Whether the knee latch of ``side`` is engaged."""
        return bool(self.data.eq_active[self._lay[K.L_LATCH + (0 if side == "L" else 1)]])

    def foot_switches(self) -> tuple[bool, bool]:
        """Left and right foot switch readings (contact force above threshold)."""
        s, thr, lay = self.data.sensordata, self.gait.touch_threshold_n, self._lay
        return (
            bool(s[lay[K.L_HEEL]] + s[lay[K.L_TOE]] > thr),
            bool(s[lay[K.L_HEEL + 1]] + s[lay[K.L_TOE + 1]] > thr),
        )

    def readings(self) -> Readings:
        """What the robot's hardware reads now, as the physics loop's logic read it.

        Foot switches and fall detectors from the touch sensors (MuJoCo computes
        them at the start of a physics step, so after a step they describe the
        contact one step back), the body's absolute angle and rate, the hip and
        knee encoders and their rates, and the hip's forward position (m). Inside
        :meth:`step_traced`'s callback these are the inputs the loop's logic had at
        that physics step, bit for bit; :mod:`metawalker.runtime` takes them.
        """
        q, v, s, lay = self.data.qpos, self.data.qvel, self.data.sensordata, self._lay
        thr = self.gait.touch_threshold_n
        first = int(lay[K.L_FALL_FIRST])
        left, right = self.foot_switches()
        return Readings(
            foot_switch_l=left,
            foot_switch_r=right,
            body_rad=float(q[self._q_pitch]),
            hip_l_rad=float(q[lay[K.L_QHIP]]),
            hip_r_rad=float(q[lay[K.L_QHIP + 1]]),
            knee_l_rad=float(q[lay[K.L_QKNEE]]),
            knee_r_rad=float(q[lay[K.L_QKNEE + 1]]),
            body_rate_rps=float(v[self._v_pitch]),
            hip_rate_l_rps=float(v[lay[K.L_VHIP]]),
            hip_rate_r_rps=float(v[lay[K.L_VHIP + 1]]),
            knee_rate_l_rps=float(v[lay[K.L_VKNEE]]),
            knee_rate_r_rps=float(v[lay[K.L_VKNEE + 1]]),
            fallen=bool(any(s[first + i] > thr for i in range(int(lay[K.L_FALL_COUNT])))),
            hip_x_m=float(q[self._q_x]),
        )

    def state(self) -> WalkerState:
        """A full named snapshot of the robot (slow; for logging and drawing)."""
        d, m = self.data, self.model
        angles, rates = self.joint_angles(), self.joint_rates()
        shanks = tuple(angles.thighs[s] + angles.knees[s] for s in (0, 1))
        feet = tuple(shanks[s] + angles.ankles[s] for s in (0, 1))
        shank_rates = tuple(rates.thighs[s] + rates.knees[s] for s in (0, 1))

        def xz(body: str) -> tuple[float, float]:
            p = d.xpos[m.body(body).id]
            return (float(p[0]), float(p[2]))

        def gxz(geom: str) -> tuple[float, float]:
            p = d.geom_xpos[m.geom(geom).id]
            return (float(p[0]), float(p[2]))

        points = {"hip": xz("body"), "head": gxz("head")}
        for s in "LR":
            points[f"knee_{s}"] = xz(f"shank_{s}")
            points[f"ankle_{s}"] = xz(f"foot_{s}")
            points[f"heel_{s}"] = gxz(f"heel_{s}")
            points[f"toe_{s}"] = gxz(f"toe_{s}")
        return WalkerState(
            time_s=self.time_s,
            stance=self.stance,
            hip_xz=(self.hip_x_m, float(d.qpos[self._q_z])),
            hip_velocity_xz=(self.hip_speed_mps, float(d.qvel[self._v_z])),
            body_angle=angles.body,
            thigh_angles=angles.thighs,
            shank_angles=shanks,
            foot_angles=feet,
            thigh_rates=rates.thighs,
            shank_rates=shank_rates,
            knee_angles=angles.knees,
            knee_latched=(self.knee_latched("L"), self.knee_latched("R")),
            foot_switches=self.foot_switches(),
            points=points,
            footsteps=self.footsteps,
            motor_work_j=self.motor_work_j,
        )


def specific_cost_of_transport(work_j: float, mass_kg: float, distance_m: float) -> float:
    """Specific cost of transport ``work / (m g d)`` (dimensionless); ``inf`` if d <= 0."""
    if distance_m <= 0:
        return math.inf
    return work_j / (mass_kg * GRAVITY_MPS2 * distance_m)
