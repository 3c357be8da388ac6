"""The compiled model against Table I, and the terrains."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from metawalker.robot import META, SimOptions, build_mjcf, parse_terrain
from metawalker.robot.terrain import FlatTerrain, RampTerrain, TileTerrain
from metawalker.sim.walker import Walker

# Table I of the paper: mass [kg], inertia [kg m^2], CoM offset in the body frame [m].
TABLE_I = {
    "body": (8.0, 0.11, (0.02, 0.0, 0.2)),
    "thigh_L": (0.7, 0.005, (0.0, 0.0, -0.15)),
    "thigh_R": (0.7, 0.005, (0.0, 0.0, -0.15)),
    "shank_L": (0.7, 0.005, (0.0, 0.0, -0.15)),
    "shank_R": (0.7, 0.005, (0.0, 0.0, -0.15)),
    "foot_L": (0.1, 0.0001, (0.015, 0.0, 0.0)),
    "foot_R": (0.1, 0.0001, (0.015, 0.0, 0.0)),
}


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf())


def test_total_mass_is_11_kg(model: mujoco.MjModel) -> None:
    assert model.body_mass.sum() == pytest.approx(11.0, abs=1e-12)
    assert META.total_mass_kg == pytest.approx(11.0)


@pytest.mark.parametrize("body", sorted(TABLE_I))
def test_each_body_matches_table_i(model: mujoco.MjModel, body: str) -> None:
    mass, inertia, com = TABLE_I[body]
    b = model.body(body)
    assert b.mass[0] == pytest.approx(mass)
    assert b.inertia[1] == pytest.approx(inertia)  # pitch axis (y)
    np.testing.assert_allclose(b.ipos, com, atol=1e-12)


def test_link_lengths_and_foot_geometry(model: mujoco.MjModel) -> None:
    # Knee 0.3 m below the hip, ankle 0.3 m below the knee.
    np.testing.assert_allclose(model.body("shank_L").pos, (0, 0, -0.3))
    np.testing.assert_allclose(model.body("foot_L").pos, (0, 0, -0.3))
    heel, toe = model.geom("heel_L"), model.geom("toe_L")
    assert heel.size[0] == pytest.approx(0.02) and toe.size[0] == pytest.approx(0.02)
    assert toe.pos[0] - heel.pos[0] == pytest.approx(0.06)
    # The ankle sits 0.015 m behind the foot's midpoint.
    assert (heel.pos[0] + toe.pos[0]) / 2 == pytest.approx(0.015)


COLLIDERS = {"heel_L", "toe_L", "heel_R", "toe_R", "head", "hip", "knee_L", "knee_R"}


@pytest.mark.parametrize("spec", ["flat", "ramp:2", "tiles:1"])
def test_only_feet_and_fall_detectors_collide_and_only_with_the_floor(spec: str) -> None:
    m = mujoco.MjModel.from_xml_string(build_mjcf(terrain=parse_terrain(spec)))
    names = [m.geom(i).name for i in range(m.ngeom)]
    floor = {i for i in range(m.ngeom) if m.geom_bodyid[i] == 0 or m.body(m.geom_bodyid[i]).name == "ramp"}
    if m.npair:  # explicit pairs: the broad phase is off for every geom
        assert not m.geom_contype.any() and not m.geom_conaffinity.any()
        pairs = [
            (a, b) if a not in floor else (b, a) for a, b in zip(m.pair_geom1, m.pair_geom2, strict=True)
        ]
        assert {names[a] for a, _ in pairs} == COLLIDERS
        assert {b for _, b in pairs} == floor
        assert len(set(pairs)) == len(COLLIDERS) * len(floor)
    else:
        robot = {names[i] for i in range(m.ngeom) if m.geom_contype[i] == 2}
        assert robot == COLLIDERS
        for i in range(m.ngeom):
            for j in range(m.ngeom):
                can = (m.geom_contype[i] & m.geom_conaffinity[j]) or (
                    m.geom_contype[j] & m.geom_conaffinity[i]
                )
                if can:
                    assert (names[i] in COLLIDERS) != (names[j] in COLLIDERS)  # robot with floor only


def test_motor_limit_default_and_custom() -> None:
    m = mujoco.MjModel.from_xml_string(build_mjcf())
    np.testing.assert_allclose(m.actuator_ctrlrange[0], (-8, 8))
    m10 = mujoco.MjModel.from_xml_string(build_mjcf(hip_torque_limit_nm=10.0))
    np.testing.assert_allclose(m10.actuator_ctrlrange[0], (-10, 10))
    with pytest.raises(ValueError, match="torque limit"):
        build_mjcf(hip_torque_limit_nm=0.0)


def test_hip_motor_exerts_no_torque_on_the_body() -> None:
    """Equal and opposite torques on the thighs: the body's pitch gets none."""
    m = mujoco.MjModel.from_xml_string(build_mjcf())
    d = mujoco.MjData(m)
    d.ctrl[0] = 5.0
    mujoco.mj_forward(m, d)
    assert d.qfrc_actuator[2] == pytest.approx(0.0)
    assert d.qfrc_actuator[3] == pytest.approx(5.0)
    assert d.qfrc_actuator[6] == pytest.approx(-5.0)


@pytest.mark.parametrize(
    ("spec", "kind"),
    [
        ("flat", FlatTerrain),
        ("tiles:1", TileTerrain),
        ("tiles:2.5:7", TileTerrain),
        ("ramp:2", RampTerrain),
        ("ramp:-1.5:3", RampTerrain),
    ],
)
def test_terrain_specs_parse_and_build(spec: str, kind: type) -> None:
    terrain = parse_terrain(spec)
    assert isinstance(terrain, kind)
    mujoco.MjModel.from_xml_string(build_mjcf(terrain=terrain))


@pytest.mark.parametrize(
    "spec", ["hills", "tiles", "tiles:x", "tiles:-1", "tiles:50", "ramp:45", "ramp:nan", "flat:1"]
)
def test_bad_terrain_specs_are_refused(spec: str) -> None:
    with pytest.raises(ValueError, match=r"terrain|tile|ramp"):
        parse_terrain(spec)


def _surface_height(walker: Walker, x: float) -> float:
    geom = np.zeros(1, dtype=np.int32)
    # Rays from high above; the robot's geoms (group 1-3) are excluded.
    dist = mujoco.mj_ray(
        walker.model,
        walker.data,
        np.array([x, 0.0, 3.0]),
        np.array([0.0, 0.0, -1.0]),
        np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8),
        1,
        -1,
        geom,
    )
    return 3.0 - dist


def test_tile_heights_change_without_rebuilding() -> None:
    walker = Walker(terrain=TileTerrain(0.02, seed=3))
    model_before = walker.model
    new = np.linspace(0.0, 0.02, walker.terrain.n_tiles)
    walker.set_tile_heights(new)
    walker.reset()
    assert walker.model is model_before
    t = walker.terrain
    for i in (5, 17, 40):
        x = t.start_x_m + (i + 0.5) * t.tile_length_m
        assert _surface_height(walker, x) == pytest.approx(new[i], abs=1e-9)
        assert walker.floor_height_at(x) == pytest.approx(new[i])
    with pytest.raises(ValueError, match="tile heights"):
        walker.set_tile_heights(new[:3])


def test_ramp_slope_changes_without_rebuilding() -> None:
    walker = Walker(terrain=RampTerrain(0.0))
    walker.set_ramp_slope(math.radians(3.0))
    walker.reset()
    for x in (3.0, 5.0):
        expected = (x - walker.terrain.start_x_m) * math.tan(math.radians(3.0))
        assert _surface_height(walker, x) == pytest.approx(expected, abs=1e-9)
    assert _surface_height(walker, 1.0) == pytest.approx(0.0, abs=1e-9)


def test_restore_keeps_the_floor_as_last_set() -> None:
    """A snapshot holds the robot, not the floor: restored after a ramp change, the new ramp stays."""
    walker = Walker(terrain=RampTerrain(0.0))
    walker.reset()
    snap = walker.snapshot()
    walker.set_ramp_slope(math.radians(3.0))
    walker.restore(snap)
    expected = (5.0 - walker.terrain.start_x_m) * math.tan(math.radians(3.0))
    assert _surface_height(walker, 5.0) == pytest.approx(expected, abs=1e-9)
    assert walker.floor_top_m > 0.0


def test_sim_options_are_validated() -> None:
    with pytest.raises(ValueError, match="physics_dt_s"):
        SimOptions(physics_dt_s=0.5)
    with pytest.raises(ValueError, match="integrator"):
        SimOptions(integrator="leapfrog")
    with pytest.raises(ValueError, match="cone"):
        SimOptions(cone="round")
    assert 'cone="elliptic"' in build_mjcf(options=SimOptions(cone="elliptic"))


def test_contact_impedance_is_validated() -> None:
    from metawalker.robot.params import ContactParams

    with pytest.raises(ValueError, match="solimp"):
        META.with_changes(contact=ContactParams(solimp=(0.9, 1.0, 0.001, 0.5, 2.0)))
    with pytest.raises(ValueError, match="solimp"):
        META.with_changes(contact=ContactParams(solimp=(0.9, 0.95, 0.001)))  # type: ignore[arg-type]


def test_contact_equivalent_in_physical_units() -> None:
    """The figures of docs/model.md: a critically damped 1.25 ms contact, stiffer under static load."""
    from metawalker.robot.contact import measure_contact

    tc = META.contact.timeconst_s
    assert tc == pytest.approx(0.00125)
    # The spring-damper itself, resolved with 20 steps per time constant.
    c = measure_contact(effective_mass_kg=11.0, physics_dt_s=tc / 20)
    assert c.impact_stiffness_npm == pytest.approx(11.0 / tc**2)
    assert c.impact_damping_nspm == pytest.approx(2 * 11.0 / tc)
    # A critically damped spring hit at 1 m/s sinks at most v / (omega e) = v tc / e = 0.46 mm.
    assert c.impact_penetration_m == pytest.approx(tc / math.e, rel=0.1)
    # Weight of 11 kg on one sphere: about 10.8 N / 6e7 N/m, under 5 micrometres.
    assert 0 < c.static_penetration_m < 5e-6
    assert c.static_stiffness_npm > 5 * c.impact_stiffness_npm
    # At the model's own step the impact is resolved more coarsely but stays under 1 mm.
    assert measure_contact(effective_mass_kg=11.0).impact_penetration_m < 1e-3


def test_tiles_raised_at_run_time_carry_the_robot() -> None:
    """Tiles all raised to the terrain's top carry Meta's PD walk as the flat floor does.

    MuJoCo keeps static bounding volumes as compiled: a tile raised above its compiled
    height found no contact and the robot sank and fell.
    """
    from metawalker.control.pd import PDController
    from metawalker.runs import RunConfig, make_episode
    from metawalker.task.episode import run_episode

    config = RunConfig()
    terrain = TileTerrain(0.02, seed=5)
    raised = make_episode(config, terrain.spec(), scheme=False)
    raised.walker.set_tile_heights(np.full(terrain.n_tiles, terrain.max_height_m))
    a = run_episode(raised, PDController())
    b = run_episode(make_episode(config, "flat", scheme=False), PDController())
    assert (a.footsteps, a.ended_by) == (b.footsteps, b.ended_by) == (16, "footsteps")
    assert a.distance_m == pytest.approx(b.distance_m, abs=0.01)
    with pytest.raises(ValueError, match="tile heights must lie in"):
        raised.walker.set_tile_heights(np.full(terrain.n_tiles, terrain.max_height_m + 0.001))


def test_tile_heights_set_at_run_time_walk_like_compiled_ones() -> None:
    """Moving the tiles at run time gives the same walk as a model compiled with those heights.

    The walker sets a terrain's drawn heights after compiling it at its highest top, so
    both walkers here move their tiles; the heights of the one come from its own seed.
    """
    from metawalker.control.pd import PDController
    from metawalker.runs import RunConfig, make_episode
    from metawalker.task.episode import run_episode

    config = RunConfig()
    moved = make_episode(config, TileTerrain(0.005).spec(), scheme=False)
    for seed in (1, 3):
        compiled = make_episode(config, TileTerrain(0.005, seed=seed).spec(), scheme=False)
        moved.walker.set_tile_heights(TileTerrain(0.005, seed=seed).initial_heights())
        a = run_episode(compiled, PDController())
        b = run_episode(moved, PDController())
        assert (a.footsteps, a.ended_by) == (b.footsteps, b.ended_by)
        # The MJCF writes heights to 9 digits: the walks agree to millimetres, not bits.
        assert a.distance_m == pytest.approx(b.distance_m, abs=0.01)
