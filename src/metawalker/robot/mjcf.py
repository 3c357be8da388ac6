"""Build the MJCF model of Meta: seven planar bodies, a bisecting hip and one hip motor.

Frame and sign convention (see ``docs/model.md``): x points forward, z up, and
every hinge turns about +y. An absolute link angle is therefore positive when
the top of the link is ahead of its bottom: a stance leg leaning forward over
its foot has a positive angle, a swing leg reaching forward a negative one.

Structure::

    body (upper body)    floating base: slide root_x, slide root_z, hinge root_pitch
      thigh_L, thigh_R   hinge hip_L / hip_R relative to the body
        shank_L/_R       hinge knee_L / knee_R, range [0, max flexion] (hyperextension stop)
          foot_L/_R      hinge ankle_L / ankle_R, passive spring-damper

* Bisecting hip: the joint equality ``hip_L = -hip_R`` keeps the body angle at the
  mean of the two thigh angles.
* Hip motor: one motor on the fixed tendon ``hip_L - hip_R`` (the angle between the
  thighs), so it exerts equal and opposite torques on the thighs and none on the body.
  Positive torque swings the right leg forward relative to the left.
* Knee latches: joint equalities ``knee = 0``, switched on and off at run time.
* Contact: only the heel and toe spheres (circles in the sagittal plane) and the
  fall detectors (head, hip, knees) collide, and only with the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from metawalker.robot.params import GRAVITY_MPS2, META, ContactParams, RobotParams
from metawalker.robot.terrain import FlatTerrain, RampTerrain, Terrain, TileTerrain

SIDES = ("L", "R")
"""Leg suffixes: left and right."""

LEG_Y_OFFSET_M = 0.06
"""Sideways offset of each leg from the body plane, for drawing only (m)."""

TILE_HALF_DEPTH_M = 0.25
"""Half the vertical size of a floor tile box (m); tiles are moved, never resized."""

RAMP_HALF_THICKNESS_M = 0.25
"""Half the thickness of the ramp boxes (m)."""

FALL_DETECTORS = ("head", "hip", "knee_L", "knee_R")
"""Names of the touch sensors whose floor contact is a fall."""

FOOT_SENSORS = ("heel_L", "toe_L", "heel_R", "toe_R")
"""Names of the touch sensors of the foot switches, in sensordata order."""

FOOT_GEOMS = FOOT_SENSORS
"""Names of the heel and toe contact spheres (the same names as their sensors)."""


DEFAULT_PHYSICS_DT_S = 0.0005
"""Default MuJoCo time step (s): small enough for the 1.25 ms contact (see ``docs/model.md``)."""
MIN_PHYSICS_DT_S = 1e-5
"""The shortest physics step (s) taken."""
MAX_PHYSICS_DT_S = 0.01
"""The longest physics step (s) taken."""


@dataclass(frozen=True)
class SimOptions:
    """Numerical options of the physics.

    :param physics_dt_s: MuJoCo integration time step (s). *[choice]*
    :param integrator: MuJoCo integrator name. *[choice]* ``implicitfast``.
    :param cone: MuJoCo friction cone, ``pyramidal`` or ``elliptic``. *[choice]* ``pyramidal``.
    """

    physics_dt_s: float = DEFAULT_PHYSICS_DT_S
    integrator: str = "implicitfast"
    cone: str = "pyramidal"

    def __post_init__(self) -> None:
        if not (MIN_PHYSICS_DT_S <= self.physics_dt_s <= MAX_PHYSICS_DT_S):
            raise ValueError(
                f"physics_dt_s must be in [{MIN_PHYSICS_DT_S:g}, {MAX_PHYSICS_DT_S:g}] s, got {self.physics_dt_s}"
            )
        if self.integrator not in ("Euler", "implicit", "implicitfast", "RK4"):
            raise ValueError(f"unknown integrator {self.integrator!r}")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"unknown friction cone {self.cone!r}; use 'pyramidal' or 'elliptic'")


def _f(x: float) -> str:
    return f"{x:.9g}"


def _vec(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def ramp_box_pose(terrain: RampTerrain) -> tuple[tuple[float, float, float], float]:
    """Centre (x, y, z) in m and pitch (rad about +y) of the ramp box for ``terrain``.

    The box's top face starts at (start_x_m, 0) and rises at the terrain's slope.
    """
    half_len = terrain.extent_m / 2
    # A rotation about +y by -slope tilts the box's +x axis upwards by `slope`.
    pitch = -terrain.slope_rad
    ux, uz = math.cos(terrain.slope_rad), math.sin(terrain.slope_rad)
    nx, nz = -math.sin(terrain.slope_rad), math.cos(terrain.slope_rad)
    cx = terrain.start_x_m + half_len * ux - RAMP_HALF_THICKNESS_M * nx
    cz = half_len * uz - RAMP_HALF_THICKNESS_M * nz
    return (cx, 0.0, cz), pitch


def _floor_xml(terrain: Terrain, tiles_at_top: bool = True) -> str:
    floor_cls = 'class="floor"'
    if isinstance(terrain, FlatTerrain):
        return f'<geom name="floor" type="plane" size="0 0 1" {floor_cls} material="floor"/>'
    if isinstance(terrain, TileTerrain):
        # At the terrain's highest top, MuJoCo's broad and mid phase (which keep the bounding
        # volumes of static geoms as compiled) see every height from TILE_HALF_DEPTH_M below
        # the top up to it; the Walker then sets the drawn heights.
        heights = (
            np.full(terrain.n_tiles, terrain.max_height_m) if tiles_at_top else terrain.initial_heights()
        )
        half = terrain.tile_length_m / 2
        rows = []
        for i, top in enumerate(heights):
            x = terrain.start_x_m + (i + 0.5) * terrain.tile_length_m
            mat = "tile_a" if i % 2 == 0 else "tile_b"
            rows.append(
                f'<geom name="tile_{i}" type="box" size="{_vec(half, 0.5, TILE_HALF_DEPTH_M)}" '
                f'pos="{_vec(x, 0, top - TILE_HALF_DEPTH_M)}" {floor_cls} material="{mat}"/>'
            )
        return "\n    ".join(rows)
    if isinstance(terrain, RampTerrain):
        # The level part reaches 10 m behind the start position, wherever the ramp starts.
        level_len = max(terrain.start_x_m + 10.0, 1.0)
        level_x = terrain.start_x_m - level_len / 2
        (cx, _, cz), pitch = ramp_box_pose(terrain)
        return (
            f'<geom name="ramp_level" type="box" size="{_vec(level_len / 2, 0.5, RAMP_HALF_THICKNESS_M)}" '
            f'pos="{_vec(level_x, 0, -RAMP_HALF_THICKNESS_M)}" {floor_cls} material="floor"/>\n    '
            # A mocap body, so that the slope can be changed at run time.
            f'<body name="ramp" mocap="true" pos="{_vec(cx, 0, cz)}" euler="{_vec(0, pitch, 0)}">'
            f'<geom name="ramp" type="box" size="{_vec(terrain.extent_m / 2, 0.5, RAMP_HALF_THICKNESS_M)}" '
            f'{floor_cls} material="tile_b"/></body>'
        )
    raise TypeError(f"unknown terrain {terrain!r}")


def _floor_geom_names(terrain: Terrain) -> tuple[str, ...] | None:
    """The floor geoms to pair explicitly with the robot, or ``None`` to use the broad phase."""
    if isinstance(terrain, FlatTerrain):
        return ("floor",)
    if isinstance(terrain, RampTerrain):
        return ("ramp_level", "ramp")
    return None


def _pairs_xml(floor_geoms: tuple[str, ...] | None, c: ContactParams) -> str:
    if floor_geoms is None:
        return ""
    rows = []
    for floor in floor_geoms:
        for geom in (*FOOT_GEOMS, *FALL_DETECTORS):
            condim = 3 if geom in FOOT_GEOMS else 1
            rows.append(
                f'<pair geom1="{geom}" geom2="{floor}" condim="{condim}" '
                f'friction="{_vec(c.friction, c.friction, 0.005, 0.0001, 0.0001)}" '
                f'solref="{_vec(c.timeconst_s, c.dampratio)}" solimp="{_vec(*c.solimp)}"/>'
            )
    return "<contact>\n    " + "\n    ".join(rows) + "\n  </contact>"


def _leg_xml(p: RobotParams, side: str) -> str:
    y = LEG_Y_OFFSET_M if side == "L" else -LEG_Y_OFFSET_M
    ul, ll, ft = p.upper_leg, p.lower_leg, p.foot
    r = ft.radius_m
    rgba = "0.20 0.45 0.80 1" if side == "L" else "0.85 0.45 0.20 1"
    return f"""
      <body name="thigh_{side}" pos="{_vec(0, y, 0)}">
        <joint name="hip_{side}" type="hinge" axis="0 1 0"/>
        <inertial pos="{_vec(ul.com_forward_m, 0, -ul.com_along_m)}" mass="{_f(ul.mass_kg)}"
                  diaginertia="{_vec(ul.inertia_kgm2, ul.inertia_kgm2, ul.inertia_kgm2)}"/>
        <geom type="capsule" fromto="{_vec(0, 0, 0, 0, 0, -ul.length_m)}" size="0.015" class="visual" rgba="{rgba}"/>
        <body name="shank_{side}" pos="{_vec(0, 0, -ul.length_m)}">
          <joint name="knee_{side}" type="hinge" axis="0 1 0" limited="true"
                 range="{_vec(0, p.knee_max_flexion_rad)}" solreflimit="{_vec(p.knee_stop_timeconst_s, 1)}"/>
          <inertial pos="{_vec(ll.com_forward_m, 0, -ll.com_along_m)}" mass="{_f(ll.mass_kg)}"
                    diaginertia="{_vec(ll.inertia_kgm2, ll.inertia_kgm2, ll.inertia_kgm2)}"/>
          <geom type="capsule" fromto="{_vec(0, 0, 0, 0, 0, -ll.length_m)}" size="0.013" class="visual" rgba="{rgba}"/>
          <geom name="knee_{side}" type="sphere" size="0.025" class="detector"/>
          <site name="knee_{side}" type="sphere" size="0.04"/>
          <body name="foot_{side}" pos="{_vec(0, 0, -ll.length_m)}">
            <joint name="ankle_{side}" type="hinge" axis="0 1 0"
                   stiffness="{_f(p.ankle_stiffness_nm_per_rad)}" damping="{_f(p.ankle_damping_nms_per_rad)}"/>
            <inertial pos="{_vec(ft.com_forward_m, 0, 0)}" mass="{_f(ft.mass_kg)}"
                      diaginertia="{_vec(ft.inertia_kgm2, ft.inertia_kgm2, ft.inertia_kgm2)}"/>
            <geom name="heel_{side}" type="sphere" pos="{_vec(ft.heel_x_m, 0, 0)}" size="{_f(r)}" class="foot" rgba="{rgba}"/>
            <geom name="toe_{side}" type="sphere" pos="{_vec(ft.toe_x_m, 0, 0)}" size="{_f(r)}" class="foot" rgba="{rgba}"/>
            <geom type="capsule" fromto="{_vec(ft.heel_x_m, 0, 0, ft.toe_x_m, 0, 0)}" size="0.008" class="visual" rgba="{rgba}"/>
            <site name="heel_{side}" type="sphere" pos="{_vec(ft.heel_x_m, 0, 0)}" size="{_f(r * 1.6)}"/>
            <site name="toe_{side}" type="sphere" pos="{_vec(ft.toe_x_m, 0, 0)}" size="{_f(r * 1.6)}"/>
          </body>
        </body>
      </body>"""


def build_mjcf(
    params: RobotParams = META,
    terrain: Terrain | None = None,
    options: SimOptions | None = None,
    hip_torque_limit_nm: float | None = None,
    tiles_at_top: bool = True,
) -> str:
    """Return the MJCF XML text of Meta standing on ``terrain``.

    :param params: the robot's physical parameters (Table I and mechanism choices).
    :param terrain: the floor; flat when omitted.
    :param options: physics time step, integrator and friction cone.
    :param hip_torque_limit_nm: the hip motor's torque limit (N m); by default
        ``params.hip_torque_limit_nm`` (8 N m, as for learning in the paper).
    :param tiles_at_top: compile every tile at the terrain's highest top, as the Walker
        needs (it then sets the drawn heights); ``False`` writes the drawn heights, for a
        model that is looked at or run as it is, whose tiles are never moved.
    """
    params.validate()
    terrain = terrain if terrain is not None else FlatTerrain()
    options = options if options is not None else SimOptions()
    limit = params.hip_torque_limit_nm if hip_torque_limit_nm is None else hip_torque_limit_nm
    if not limit > 0:
        raise ValueError(f"hip torque limit must be > 0 N m, got {limit}")
    b, c = params.body, params.contact
    # On a floor of one or two geoms, listing the contact pairs explicitly skips
    # MuJoCo's broad phase (about 12 % of a physics step); a tiled floor has too
    # many geoms for that and keeps the broad phase.
    floor_geoms = _floor_geom_names(terrain)
    explicit = floor_geoms is not None
    collide = 'contype="0" conaffinity="0"' if explicit else None
    hip_z0 = params.leg_length_m + params.foot.radius_m
    solref = _vec(c.timeconst_s, c.dampratio)
    solimp = _vec(*c.solimp)
    eq_ref = _vec(params.constraint_timeconst_s, 1)
    touch = "\n    ".join(
        f'<touch name="{name}" site="{name}"/>' for name in (*FOOT_SENSORS, *FALL_DETECTORS)
    )
    return f"""<mujoco model="meta">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>
  <option timestep="{_f(options.physics_dt_s)}" integrator="{options.integrator}"
          cone="{options.cone}" gravity="{_vec(0, 0, -GRAVITY_MPS2)}"/>
  <visual>
    <global offwidth="960" offheight="540"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.80" rgb2="0.70 0.70 0.68"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" texuniform="true"/>
    <material name="tile_a" rgba="0.72 0.72 0.70 1"/>
    <material name="tile_b" rgba="0.62 0.62 0.60 1"/>
  </asset>
  <default>
    <geom contype="0" conaffinity="0" solref="{solref}" solimp="{solimp}" friction="{_f(c.friction)} 0.005 0.0001"/>
    <default class="visual"><geom contype="0" conaffinity="0" group="1" mass="0"/></default>
    <default class="foot"><geom {collide or 'contype="2" conaffinity="1"'} condim="3" group="2" mass="0"/></default>
    <default class="detector"><geom {collide or 'contype="2" conaffinity="1"'} condim="1" group="3" mass="0"
                                    rgba="0.9 0.1 0.1 0.5"/></default>
    <default class="floor"><geom {collide or 'contype="1" conaffinity="2"'} condim="3" group="0"/></default>
    <site group="4" rgba="0.1 0.8 0.1 0.3"/>
  </default>
  <worldbody>
    <light pos="0 -2 3" dir="0 1 -1" directional="true"/>
    {_floor_xml(terrain, tiles_at_top)}
    <body name="body" pos="{_vec(0, 0, hip_z0)}">
      <camera name="side" mode="trackcom" pos="0 -2.5 0.1" xyaxes="1 0 0 0 0 1"/>
      <joint name="root_x" type="slide" axis="1 0 0"/>
      <joint name="root_z" type="slide" axis="0 0 1" ref="{_f(hip_z0)}"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0"/>
      <inertial pos="{_vec(b.com_forward_m, 0, b.com_along_m)}" mass="{_f(b.mass_kg)}"
                diaginertia="{_vec(b.inertia_kgm2, b.inertia_kgm2, b.inertia_kgm2)}"/>
      <geom type="capsule" fromto="{_vec(0, 0, 0, 0, 0, b.length_m)}" size="0.02" class="visual" rgba="0.3 0.3 0.3 1"/>
      <geom name="head" type="sphere" pos="{_vec(0, 0, b.length_m)}" size="0.03" class="detector"/>
      <site name="head" type="sphere" pos="{_vec(0, 0, b.length_m)}" size="0.05"/>
      <geom name="hip" type="sphere" size="0.03" class="detector"/>
      <site name="hip" type="sphere" size="0.05"/>
      {_leg_xml(params, "L")}
      {_leg_xml(params, "R")}
    </body>
  </worldbody>
  {_pairs_xml(floor_geoms, c)}
  <equality>
    <joint name="bisect_hip" joint1="hip_L" joint2="hip_R" polycoef="0 -1 0 0 0" solref="{eq_ref}"/>
    <joint name="latch_L" joint1="knee_L" polycoef="0 0 0 0 0" solref="{eq_ref}"/>
    <joint name="latch_R" joint1="knee_R" polycoef="0 0 0 0 0" solref="{eq_ref}"/>
  </equality>
  <tendon>
    <fixed name="hip_motor">
      <joint joint="hip_L" coef="1"/>
      <joint joint="hip_R" coef="-1"/>
    </fixed>
  </tendon>
  <actuator>
    <motor name="hip" tendon="hip_motor" gear="1" ctrlrange="{_vec(-limit, limit)}"/>
  </actuator>
  <sensor>
    {touch}
  </sensor>
</mujoco>
"""
