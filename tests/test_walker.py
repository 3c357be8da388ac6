"""The Walker against physics and the paper: initial condition, gait, events, measures."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from conftest import episode_of
from metawalker.control.pd import PDController, ZeroController
from metawalker.robot.params import GRAVITY_MPS2
from metawalker.robot.terrain import parse_terrain
from metawalker.sim import kernel
from metawalker.sim.kernel import SimStatus
from metawalker.sim.walker import PAPER_INITIAL, Walker, steps_per_control
from metawalker.task.episode import run_episode
from metawalker.task.spec import Outcome

KNEE_STOP_TOLERANCE_RAD = 0.005
"""How far past straight the soft knee stop may let a knee go."""

FOOT_PENETRATION_BOUND_M = 0.01
"""Largest foot penetration into the floor allowed while walking."""


def test_initial_condition_matches_the_paper() -> None:
    walker = Walker()
    s = walker.state()
    assert s.thigh_angles == pytest.approx((0.17, -0.5))
    assert s.stance == "L"
    # Every body turns at 0.55 rad/s: joints still, body pitch rate 0.55.
    assert s.thigh_rates == pytest.approx((0.55, 0.55))
    assert s.shank_rates == pytest.approx((0.55, 0.55))
    assert walker.data.qvel[walker.model.joint("root_pitch").dofadr[0]] == pytest.approx(0.55)
    # Stance foot resting on the floor, swing foot above it and ahead.
    low_stance = min(s.points["heel_L"][1], s.points["toe_L"][1]) - 0.02
    low_swing = min(s.points["heel_R"][1], s.points["toe_R"][1]) - 0.02
    assert low_stance == pytest.approx(0.0, abs=1e-9)
    assert low_swing > 0.01
    assert s.points["ankle_R"][0] > s.points["ankle_L"][0] + 0.2
    # The hip moves forward (rigid rotation about the stance contact).
    assert s.hip_velocity_xz[0] > 0.3
    assert s.knee_latched == (True, True)


def test_pd_walk_keeps_the_bisecting_hip_knees_and_contacts_in_bounds(pd_log_60s) -> None:
    log = pd_log_60s
    q, m = log.qpos, log.walker.model

    def col(joint: str) -> np.ndarray:
        return q[:, m.joint(joint).qposadr[0]]

    pitch = col("root_pitch")
    thigh_l = pitch + col("hip_L")
    thigh_r = pitch + col("hip_R")
    assert np.abs(pitch - 0.5 * (thigh_l + thigh_r)).max() < 1e-3
    knees = np.stack([col("knee_L"), col("knee_R")], axis=1)
    assert knees.min() > -KNEE_STOP_TOLERANCE_RAD
    assert -log.min_contact_dist.min() < FOOT_PENETRATION_BOUND_M
    # The swing knees do flex: the latch logic releases them.
    assert knees.max() > 0.3


def test_pd_walks_50_footsteps_in_60_s_at_a_plausible_speed(pd_log_60s) -> None:
    log = pd_log_60s
    assert log.status == SimStatus.RUNNING
    assert len(log.qpos) == round(60.0 / log.walker.physics.physics_dt_s)
    assert log.footsteps >= 50
    speed = log.walker.average_speed_mps
    assert 0.3 <= speed <= 1.0


@pytest.mark.parametrize("rate_hz", [None, 1000.0, 25.0])
def test_pd_walks_at_its_own_rate_and_at_the_learners(rate_hz) -> None:
    """Meta's PD at every physics step, at 1 kHz and sampled at 25 Hz all walk 60 s."""
    walker = Walker()
    pd = PDController(rate_hz=rate_hz)
    summary = run_episode(episode_of(walker, 60.0), pd)
    assert summary.outcome is Outcome.TIMED_OUT
    assert summary.footsteps >= 50
    assert 0.3 <= summary.hip_speed_mps <= 1.0
    assert 0.0 < summary.cost_of_transport < 1.0
    every_step = 1.0 / walker.physics.physics_dt_s
    assert walker.pd_rate_hz == pytest.approx(every_step if rate_hz is None else rate_hz)


def test_pd_at_its_own_rate_spends_less_than_sampled_at_25_hz() -> None:
    own = run_episode(episode_of(Walker(), 30.0), PDController())
    sampled = run_episode(episode_of(Walker(), 30.0), PDController(in_loop=False))
    assert own.cost_of_transport < 0.9 * sampled.cost_of_transport


def test_zero_torque_falls() -> None:
    summary = run_episode(episode_of(Walker(), 30.0), ZeroController())
    assert summary.outcome is Outcome.FELL
    assert summary.time_s < 10.0


def test_motor_work_matches_an_independent_integral(pd_log_60s) -> None:
    """Work from MuJoCo's own logged actuator force and hip joint velocities equals the Walker's."""
    log = pd_log_60s
    m = log.walker.model
    rate = log.qvel[:, m.joint("hip_L").dofadr[0]] - log.qvel[:, m.joint("hip_R").dofadr[0]]
    dt = m.opt.timestep
    start = log.walker  # the walk started from the initial condition
    independent = np.sum(np.abs(log.torque * rate)) * dt
    assert independent == pytest.approx(start.motor_work_j, rel=1e-9)
    positive = np.sum(np.maximum(log.torque * rate, 0.0)) * dt
    assert positive == pytest.approx(start.positive_work_j, rel=1e-9)
    assert 0.3 * independent < positive < independent
    # And the cost of transport follows from it.
    cot = independent / (11.0 * GRAVITY_MPS2 * start.distance_m)
    assert start.cost_of_transport == pytest.approx(cot, rel=1e-9)


def _trajectory(seconds: float, compiled: bool = True) -> np.ndarray:
    walker = Walker()
    if not compiled:
        walker._stepper = kernel.make_stepper(walker.model, walker.data, compiled=False)
    rows = []

    def log(ep) -> None:
        rows.append(np.concatenate([walker.data.qpos, walker.data.qvel, [walker.motor_work_j]]))

    run_episode(episode_of(walker, seconds), PDController(), on_step=log)
    return np.array(rows)


def test_same_run_twice_is_bit_identical() -> None:
    a, b = _trajectory(10.0), _trajectory(10.0)
    assert a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def test_python_fallback_loop_gives_the_same_trajectory() -> None:
    np.testing.assert_array_equal(_trajectory(2.0, compiled=False), _trajectory(2.0))


def test_the_loop_clips_and_holds_the_torque_and_reports_the_hip_displacement() -> None:
    walker = Walker()
    limit = walker.torque_limit_nm
    for asked, applied in ((1e3, limit), (-1e3, -limit), (0.25 * limit, 0.25 * limit)):
        x0 = walker.hip_x_m
        result = walker.step(asked)
        assert walker.data.ctrl[0] == applied
        assert result.hip_dx_m == walker.hip_x_m - x0  # the loop's own subtraction, bit for bit


def _torque_walk(compiled: bool) -> np.ndarray:
    """Rows of (qpos, qvel, hip dx, work) under torques beyond the limit and back, PD off."""
    walker = Walker()
    if not compiled:
        walker._stepper = kernel.make_stepper(walker.model, walker.data, compiled=False)
    rows = []
    for k in range(25):
        result = walker.step(12.0 * np.sin(0.7 * k))
        rows.append(np.concatenate([walker.data.qpos, walker.data.qvel, [result.hip_dx_m, result.work_j]]))
        if result.status != SimStatus.RUNNING:
            break
    return np.array(rows)


def test_python_fallback_loop_applies_torques_like_the_compiled_one() -> None:
    np.testing.assert_array_equal(_torque_walk(compiled=False), _torque_walk(compiled=True))


def test_deepest_contact_is_numpys_minimum_and_inf_without_contacts() -> None:
    for dist in ([0.01, -0.04, 0.0], [-0.5, np.nan], [np.nan, -0.5], [0.002]):
        a = np.array(dist)
        assert np.array_equal(kernel.deepest_contact_m(a), a.min(), equal_nan=True)
    assert kernel.deepest_contact_m(np.zeros(0)) == np.inf
    walker = Walker()
    for _ in range(3):
        walker.step(0.0)
    dist = walker.data.contact.dist  # a strided view into MuJoCo's contacts
    assert walker.data.ncon >= 1 and kernel.deepest_contact_m(dist) == dist.min()


def test_control_step_must_be_a_whole_number_of_physics_steps() -> None:
    with pytest.raises(ValueError, match="does not divide"):
        Walker(control_hz=30.0)
    with pytest.raises(ValueError, match="does not divide"):
        steps_per_control(0.0333, 0.001)
    assert steps_per_control(0.04, 0.001) == 40
    assert Walker(control_hz=40.0).n_substeps == round(0.025 / Walker().physics.physics_dt_s)


def test_footsteps_alternate_stance_and_latch_knees() -> None:
    walker = Walker()
    pd = PDController(in_loop=False)
    obs = walker.reset()
    stances = [walker.stance]
    while walker.footsteps < 6:
        r = walker.step_symmetric(pd.torque(obs))
        assert r.status == SimStatus.RUNNING
        if r.touchdowns:
            stances.append(walker.stance)
            # The new stance knee is latched at heel strike.
            assert walker.knee_latched(walker.stance)
    assert stances[:5] == ["L", "R", "L", "R", "L"]


def test_stretched_steps_do_not_count() -> None:
    """With the 1.2 rad rule set below the gait's hip angle, heel strikes stop counting."""
    from metawalker.sim.walker import GaitLogic

    walker = Walker(gait=GaitLogic(max_hip_angle_rad=0.2))
    summary = run_episode(episode_of(walker, 5.0), PDController())
    assert summary.footsteps == 0
    assert walker.touchdowns >= 1


def test_stepping_after_the_end_is_refused() -> None:
    episode = episode_of(Walker(), 0.04)
    episode.reset()
    assert episode.step(0.0) == (0.0, Outcome.TIMED_OUT)
    with pytest.raises(RuntimeError, match="reset"):
        episode.step(0.0)
    episode.reset(PAPER_INITIAL)
    assert episode.step(0.0)[1] is Outcome.TIMED_OUT


def test_the_walker_refuses_to_step_after_the_physics_stopped() -> None:
    walker = Walker()
    while walker.step(0.0).status == SimStatus.RUNNING:
        pass
    assert walker.status == SimStatus.FELL
    with pytest.raises(RuntimeError, match="reset"):
        walker.step(0.0)


def test_non_finite_torque_is_refused() -> None:
    walker = Walker()
    with pytest.raises(ValueError, match="finite"):
        walker.step(float("nan"))


def test_blowup_is_reported_not_raised() -> None:
    """A physics step far too large for the contacts makes the simulation diverge."""
    from metawalker.robot.mjcf import SimOptions
    from metawalker.robot.params import META, ContactParams

    stiff = META.with_changes(contact=ContactParams(timeconst_s=0.0001, dampratio=0.01))
    walker = Walker(stiff, physics=SimOptions(physics_dt_s=0.01, integrator="Euler"), control_hz=10.0)
    summary = run_episode(episode_of(walker, 30.0), PDController(in_loop=False))
    assert summary.outcome is Outcome.BLEW_UP
    assert summary.time_s < 5.0
    # A sane model under the same controller does not blow up.
    assert run_episode(episode_of(Walker(control_hz=10.0), 5.0), PDController(in_loop=False)).outcome in (
        Outcome.TIMED_OUT,
        Outcome.FELL,
    )


@pytest.mark.parametrize("terrain", ["flat", "tiles:1:3", "ramp:2:0.5"])
def test_the_kernel_reads_the_feet_and_joints_by_name_on_every_floor(terrain: str) -> None:
    """The loop's foot positions are MuJoCo's ``foot_L`` / ``foot_R`` bodies, whatever the floor adds."""
    walker = Walker(terrain=parse_terrain(terrain))
    lay, m, d = walker._lay, walker.model, walker.data
    run_episode(episode_of(walker, 3.0), PDController())
    left, right = walker.foot_positions()
    np.testing.assert_array_equal(left, d.body("foot_L").xpos)
    np.testing.assert_array_equal(right, d.body("foot_R").xpos)
    assert lay[kernel.L_FOOT] == m.body("foot_L").id and lay[kernel.L_FOOT + 1] == m.body("foot_R").id
    for slot, joint in [(kernel.L_QX, "root_x"), (kernel.L_QZ, "root_z"), (kernel.L_QPITCH, "root_pitch")]:
        assert lay[slot] == m.joint(joint).qposadr[0]
    for s, side in enumerate("LR"):
        for qslot, vslot, joint in [
            (kernel.L_QHIP, kernel.L_VHIP, "hip"),
            (kernel.L_QKNEE, kernel.L_VKNEE, "knee"),
            (kernel.L_QANKLE, kernel.L_VANKLE, "ankle"),
        ]:
            assert lay[qslot + s] == m.joint(f"{joint}_{side}").qposadr[0]
            assert lay[vslot + s] == m.joint(f"{joint}_{side}").dofadr[0]
        assert lay[kernel.L_HEEL + s] == m.sensor(f"heel_{side}").adr[0]
        assert lay[kernel.L_TOE + s] == m.sensor(f"toe_{side}").adr[0]
        assert lay[kernel.L_LATCH + s] == m.equality(f"latch_{side}").id
    assert lay[kernel.L_FALL_FIRST] == m.sensor("head").adr[0] and lay[kernel.L_FALL_COUNT] == 4


def test_ramp_step_lengths_are_measured_at_the_feet() -> None:
    """On a ramp floor (an extra body compiled before the robot) step lengths are foot to foot."""
    flat = episode_of(Walker(), 8.0)
    ramp = episode_of(Walker(terrain=parse_terrain("ramp:0:1.5")), 8.0)
    for ep in (flat, ramp):
        ep.record_steps = True
    a, b = run_episode(flat, PDController()), run_episode(ramp, PDController())
    assert a.footsteps >= 8 and a.step_lengths_m == pytest.approx(b.step_lengths_m, abs=1e-3)
    assert 0.3 < a.mean_step_length_m < 0.5


def test_walking_off_a_finite_floor_ends_as_floor_ended() -> None:
    walker = Walker(terrain=parse_terrain("tiles:0:1"))
    summary = run_episode(episode_of(walker, 200.0), PDController())
    assert summary.outcome is Outcome.FLOOR_ENDED
    assert walker.hip_x_m < walker.floor_end_x_m


@pytest.mark.parametrize("terrain", ["flat", "ramp:-3:0.3", "ramp:3:0.3"])
@pytest.mark.parametrize("stiffness", [0.0, 5.0, 20.0])
def test_a_passive_walker_falls_or_walks_but_never_blows_up(terrain: str, stiffness: float) -> None:
    """No torque, or a hip spring in the physics loop: the numbers must hold whatever the robot does."""
    from metawalker.control.pd import hip_spring

    walker = Walker(terrain=parse_terrain(terrain), hip_torque_limit_nm=100.0)
    controller = ZeroController() if stiffness == 0 else hip_spring(stiffness)
    summary = run_episode(episode_of(walker, 10.0), controller)
    assert summary.outcome in (Outcome.FELL, Outcome.TIMED_OUT)


@pytest.mark.slow
def test_the_default_contact_is_within_1_percent_of_the_stiff_contact_limit() -> None:
    """The PD gait at the defaults against the finest step and stiffest contact of the convergence study."""
    from dataclasses import replace

    from metawalker.robot.mjcf import SimOptions
    from metawalker.robot.params import META

    def gait(walker: Walker) -> tuple[float, float, float]:
        episode = episode_of(walker, 60.0)
        episode.record_steps = True
        s = run_episode(episode, PDController(rate_hz=None))
        assert s.outcome is Outcome.TIMED_OUT
        return s.hip_speed_mps, s.mean_step_length_m, s.cost_of_transport

    stiff = META.with_changes(contact=replace(META.contact, timeconst_s=0.0003125))
    limit = gait(Walker(stiff, physics=SimOptions(physics_dt_s=0.00005)))
    default = gait(Walker())
    for d, lim in zip(default, limit, strict=True):
        assert d == pytest.approx(lim, rel=0.01)


@pytest.mark.parametrize("in_loop", [True, False])
def test_a_traced_step_is_the_same_step_physics_step_by_physics_step(in_loop: bool) -> None:
    """step_traced gives step's trajectory bit for bit and calls back once per physics step."""
    pd = PDController(in_loop=in_loop)
    a, b = Walker(), Walker()
    for w in (a, b):
        w.set_pd(*(pd.inner_pd or (None,)))
        w.reset()
    times: list[float] = []
    for _ in range(40):  # 1.6 s: heel strikes, knee latches and releases inside steps
        ra = a.step_symmetric(pd.torque(a.obs))
        tau = pd.torque(b.obs)
        rb = b.step_traced(-tau if b.mirrored else tau, lambda w: times.append(float(w.data.time)))
        assert ra == rb
    assert np.array_equal(a.data.qpos, b.data.qpos) and np.array_equal(a.data.qvel, b.data.qvel)
    assert a.footsteps == b.footsteps >= 1 and a.motor_work_j == b.motor_work_j
    assert len(times) == 40 * a.n_substeps
    assert np.allclose(np.diff(times), a.physics.physics_dt_s)


@pytest.mark.parametrize("terrain", ["flat", "tiles:2:5", "ramp:3", "ramp:-3"])
def test_no_contact_is_deeper_than_the_lowest_sphere_below_the_floor_top(terrain: str) -> None:
    # The Walker reads MuJoCo's contact list for a blow-up's penetration only when this
    # bound says a contact could be that deep: it must hold for every contact.
    walker = Walker(terrain=parse_terrain(terrain))
    d = walker.data
    checked = 0

    def bound_holds() -> None:
        nonlocal checked
        lowest = kernel.lowest_point_m(d.geom_xpos, walker._lay, walker._cfg)
        if d.ncon:
            assert d.contact.dist.min() >= lowest - walker.floor_top_m - 1e-9
            checked += 1

    for depth_m in (0.0, 0.01, 0.035, 0.05):  # the robot pushed into the floor
        walker.reset()
        d.qpos[walker.qpos_address("root_z")] -= depth_m
        mujoco.mj_forward(walker.model, d)
        bound_holds()
    if terrain.startswith("ramp"):  # start on the ramp itself
        walker.reset()
        d.qpos[walker.qpos_address("root_x")] += 3.0
        d.qpos[walker.qpos_address("root_z")] += walker.floor_height_at(3.0) - 0.02
        mujoco.mj_forward(walker.model, d)
        bound_holds()
    walker.reset()
    controller = PDController()
    walker.set_pd(controller.gains, controller.rate_hz)
    for _ in range(250):
        if walker.step(0.0).status != SimStatus.RUNNING:
            break
        bound_holds()
    assert checked > 50


def test_a_foot_deep_in_the_floor_is_a_blow_up() -> None:
    walker = Walker(control_hz=2000.0)  # one physics step: the foot is still deep after it
    walker.data.qpos[walker.qpos_address("root_z")] -= 0.05
    mujoco.mj_forward(walker.model, walker.data)
    assert walker.data.contact.dist.min() < -0.03
    assert walker.step(0.0).status == SimStatus.BLEW_UP


def test_a_fast_foot_is_not_a_blow_up_but_a_runaway_is() -> None:
    # The light foot on its ankle spring whips at about 100 rad/s at toe-off in the
    # model (docs/model.md, "Numerical blow-up"): such a walk goes on.
    walker = Walker()
    ankle = walker.dof_address("ankle_R")
    for _ in range(3):
        walker.step(0.0)
    walker.data.qvel[ankle] = 250.0
    assert walker.step(0.0).status == SimStatus.RUNNING
    assert abs(walker.data.qvel[ankle]) < 100.0  # the spring and damper took it out
    walker.reset()
    walker.data.qvel[ankle] = 5e3  # far beyond anything the model does: numbers failing
    assert walker.step(0.0).status == SimStatus.BLEW_UP


def test_the_model_docs_bounds_are_what_the_pd_walk_measures(pd_log_60s, capsys) -> None:
    """docs/model.md's figures for the 60 s PD walk hold, and are measurements, not loose bounds."""
    import json
    import re
    from pathlib import Path

    from metawalker.cli import main

    text = (Path(__file__).resolve().parents[1] / "docs" / "model.md").read_text()
    body_doc = float(re.search(r"angle stays within (\S+) rad of the mean leg angle", text).group(1))
    knee_doc = float(re.search(r"knee passes straight by more than (\S+) rad", text).group(1))
    speed_doc = float(re.search(r"\((\S+) m/s over the first 10 s", text).group(1))
    log = pd_log_60s
    q, m = log.qpos, log.walker.model

    def col(joint: str) -> np.ndarray:
        return q[:, m.joint(joint).qposadr[0]]

    body = np.abs(col("root_pitch") - 0.5 * (2 * col("root_pitch") + col("hip_L") + col("hip_R"))).max()
    knee = -np.minimum(col("knee_L"), col("knee_R")).min()
    assert body <= body_doc < 1.2 * body
    assert knee <= knee_doc < 1.2 * knee
    assert main(["simulate", "--controller", "pd", "--duration", "10", "--json"]) == 0
    speed = json.loads(capsys.readouterr().out)["hip_speed_mps"]
    assert speed == pytest.approx(speed_doc, abs=5e-4)
