"""Gait analysis: the step-to-step map, its fixed points, multipliers and the gait sensitivity norm."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from metawalker.analysis import (
    SECTION_COORDS,
    SectionMap,
    find_limit_cycle,
    gait_sensitivity_norm,
    section_kind,
    set_slope,
    walk_section_states,
)
from metawalker.control import PDController, ZeroController
from metawalker.sim import Walker


@pytest.fixture(scope="module")
def pd_cycle_in_loop():
    """Meta's PD in the physics loop at every physics step, the walker stepped at its default 25 Hz."""
    walker = Walker()
    controller = PDController()
    return walker, controller, find_limit_cycle(walker, controller)


def _idx(cycle) -> list[int]:
    return [SECTION_COORDS.index(n) for n in cycle.coords]


def test_section_lift_and_reduce_are_inverse() -> None:
    walker = Walker()
    controller = PDController()
    recs, _ = walk_section_states(walker, controller, max_steps=5)
    sm = SectionMap(walker, controller)
    x = recs[-1].section
    sm.place(x)
    from metawalker.analysis.gait import _reduce

    back = _reduce(sm.geo, walker.data.qpos, walker.data.qvel, 0, 0.0)
    free = list(sm.free)
    assert np.allclose(back[free], x[free], atol=1e-12)
    # The bisecting hip holds exactly in the placed state.
    q = walker.data.qpos
    assert q[walker.qpos_address("hip_L")] == pytest.approx(-q[walker.qpos_address("hip_R")], abs=1e-15)


def _physics_hz(walker: Walker | None = None) -> float:
    """The rate of one control step per physics step (Hz)."""
    return 1.0 / (walker or Walker()).physics.physics_dt_s


def test_the_section_follows_the_controllers_clock() -> None:
    assert section_kind(Walker(), PDController()) == "crossing"  # in the loop, every physics step
    # Sampled once per control step, the control step being one physics step.
    assert section_kind(Walker(control_hz=_physics_hz()), PDController(in_loop=False)) == "crossing"
    # Sampled once per control step of two physics steps: the control clock matters.
    assert section_kind(Walker(control_hz=_physics_hz() / 2), PDController(in_loop=False)) == "tick"
    assert section_kind(Walker(), PDController(in_loop=False)) == "tick"  # sampled at 25 Hz
    assert section_kind(Walker(), ZeroController()) == "tick"
    with pytest.raises(ValueError, match="slower than the physics"):
        section_kind(Walker(), PDController(rate_hz=100.0))


def test_the_in_loop_pd_map_does_not_depend_on_the_walkers_control_rate(pd_cycle_in_loop) -> None:
    """Stepped at 25 Hz or at half the physics rate (the control steps from the foot reaching
    the floor to the strike replayed physics step by physics step) or at the physics rate:
    the same step-to-step map, bit for bit."""
    _, controller, cycle = pd_cycle_in_loop
    x = cycle.x + 1e-3
    fine = SectionMap(Walker(control_hz=_physics_hz()), controller)(x, cycle.section)
    for hz in (25.0, _physics_hz() / 2):
        coarse = SectionMap(Walker(control_hz=hz), controller)(x, cycle.section)
        assert np.array_equal(coarse[0], fine[0]), hz
        assert np.array_equal(coarse[1], fine[1]), hz


def test_pd_fixed_point_at_physics_rate(pd_cycle_in_loop) -> None:
    walker, controller, cycle = pd_cycle_in_loop
    assert cycle.converged, cycle.message
    assert cycle.kind == "crossing"
    # Reproduces itself after one step.
    sm = SectionMap(walker, controller, cycle.kind)
    nxt, _ = sm(cycle.x, cycle.section)
    assert np.max(np.abs(nxt - cycle.x)) < 1e-6
    assert cycle.max_multiplier < 1.0
    assert 0.3 < cycle.step_length_m < 0.5
    assert 0.5 < cycle.step_period_s < 0.9
    assert cycle.speed_mps == pytest.approx(0.59, abs=0.05)
    assert 0.0 < cycle.cost_of_transport < 0.2
    assert cycle.wall_s < 30.0


def test_gait_sensitivity_norm_is_finite_and_step_size_independent(pd_cycle_in_loop) -> None:
    walker, controller, cycle = pd_cycle_in_loop
    gsn = gait_sensitivity_norm(walker, controller, cycle)
    half = gait_sensitivity_norm(walker, controller, cycle, floor_step_m=gsn.floor_step_m / 2)
    assert gsn.consistency < 1e-6  # the two-tile floor reproduces the flat floor's fixed point
    assert 0.1 < gsn.value < 100.0
    assert half.value == pytest.approx(gsn.value, rel=0.05)
    # A raised floor is met earlier: the disturbed step is shorter in time.
    assert gsn.d[0] < 0


def test_a_step_on_a_slope_that_falls_is_reported_not_raised() -> None:
    walker = Walker(control_hz=1000.0)
    set_slope(walker, 0.05)
    recs, ended = walk_section_states(walker, ZeroController(), duration_s=10.0)
    assert ended in ("fall", "timeout", "uncounted")
    assert len(recs) <= 2


@pytest.mark.slow
def test_pd_walk_converges_to_the_fixed_point(pd_cycle_in_loop) -> None:
    walker, controller, cycle = pd_cycle_in_loop
    recs, ended = walk_section_states(walker, controller, duration_s=60.0)
    assert ended == "duration"
    dev = [float(np.max(np.abs(r.section[_idx(cycle)] - cycle.x))) for r in recs]
    # The walk approaches the fixed point to within the map's small jumps (contacts on the physics grid).
    assert max(dev[-10:]) < 0.02
    assert max(dev[-10:]) < 0.1 * dev[0]


@pytest.mark.slow
def test_pd_multipliers_do_not_depend_on_the_difference_step(pd_cycle_in_loop) -> None:
    """Stable at both difference steps. The map jumps by up to a few 1e-4 where the stance
    toe's contact starts a 0.5 ms physics step earlier or later, so the largest multiplier
    moves with the step (0.47 at 2e-3, 0.22 at 1e-3; docs/gait_analysis.md)."""
    walker, controller, cycle = pd_cycle_in_loop
    half = find_limit_cycle(walker, controller, guess=cycle.section, fd_step=cycle.fd_step / 2, max_iter=0)
    assert cycle.max_multiplier < 1.0 and half.max_multiplier < 1.0
    assert abs(half.max_multiplier - cycle.max_multiplier) < 0.35


@pytest.mark.slow
def test_pd_cycle_at_25_hz_is_stable_to_within_the_maps_jumps() -> None:
    walker = Walker(control_hz=25.0)
    controller = PDController(in_loop=False)  # sampled once per 40 ms control step
    cycle = find_limit_cycle(walker, controller)
    assert cycle.kind == "tick"
    # The sampled-data map jumps by a few 1e-3 (contacts on the physics grid vs the
    # 40 ms control clock): the residual reaches that level, not 1e-6.
    assert cycle.found and cycle.residual < 1e-2
    assert cycle.step_period_s == pytest.approx(0.72, abs=0.01)  # 18 control periods
    # Its finite-difference multipliers are set by the jumps (docs/gait_analysis.md), so
    # the stability is checked on the walk: it stays near the point.
    recs, ended = walk_section_states(walker, controller, duration_s=30.0)
    assert ended == "duration"
    dev = [float(np.max(np.abs(r.section[_idx(cycle)] - cycle.x))) for r in recs]
    assert max(dev[-10:]) < 0.03


def test_analyze_gait_cli_reports_a_stable_pd_gait(capsys: pytest.CaptureFixture[str]) -> None:
    from metawalker.cli import main

    assert main(["analyze", "gait", "--controller", "pd", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for key in (
        "section",
        "fixed_point",
        "step_length_m",
        "step_period_s",
        "speed_mps",
        "cost_of_transport",
        "multipliers",
        "max_multiplier",
        "stable",
        "gsn",
        "gsn_per_output",
    ):
        assert key in r, key
    assert r["section"] == "crossing" and r["converged"] and r["stable"]
    assert r["pd_rate_hz"] == pytest.approx(2000.0)
    assert 0.0 <= r["max_multiplier"] < 1.0
    assert max(math.hypot(re, im) for re, im in r["multipliers"]) == pytest.approx(r["max_multiplier"])
    assert 0.3 < r["step_length_m"] < 0.5 and 0.1 < r["gsn"] < 100.0
    assert set(r["fixed_point"]) <= set(SECTION_COORDS)


def test_analyze_gait_cli_says_so_in_one_line_when_there_is_no_gait(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from metawalker.cli import main

    assert main(["analyze", "gait", "--controller", "zero"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no limit cycle" in err and "Traceback" not in err


@pytest.mark.slow
def test_the_linearised_floor_response_matches_the_simulated_one(pd_cycle_in_loop) -> None:
    """The GSN's impulse response against the nonlinear map: from the fixed point, one step
    onto a floor raised or lowered by 2 mm and the next step on that floor, simulated. The
    disturbed step (D) and the next one (C B, which dominates the GSN) agree."""
    from metawalker.analysis.gait import _tile_walker

    walker, controller, cycle = pd_cycle_in_loop
    gsn = gait_sensitivity_norm(walker, controller, cycle)
    tw = _tile_walker(walker, 0.5 * cycle.step_length_m)
    disturbed, flat = SectionMap(tw, controller, cycle.kind), SectionMap(walker, controller, cycle.kind)
    e, seq = 2e-3, []
    for h in (e, -e):
        tw.set_tile_heights(np.array([0.0, h]))
        x1, g0 = disturbed(cycle.x, cycle.section)
        seq.append((g0, flat(x1, cycle.section)[1]))
    g0 = (seq[0][0] - seq[1][0]) / (2 * e)
    g1 = (seq[0][1] - seq[1][1]) / (2 * e)
    assert np.allclose(g0, gsn.impulse_response[0], rtol=0.02, atol=0.02)
    assert np.allclose(g1, gsn.impulse_response[1], rtol=0.25, atol=0.3)


# --------------------------------------------------------------------------------------------
# The second method: a kicked walk on the mid-swing section
# --------------------------------------------------------------------------------------------


def test_a_kick_keeps_the_stance_foot_still_and_the_hip_bisecting() -> None:
    import mujoco

    from metawalker.analysis.kicks import _MidSwing

    walker = Walker()
    walker.reset()
    for _ in range(5):
        walker.step(0.0)
    ms = _MidSwing(walker)
    stance = 1 if walker.mirrored else 0
    basis = ms.kick_basis(stance)
    assert basis.shape == (walker.model.nv, 4)
    jacp, jacr = np.zeros((3, walker.model.nv)), np.zeros((3, walker.model.nv))
    mujoco.mj_jacBody(walker.model, walker.data, jacp, jacr, ms.foot[stance])
    assert np.max(np.abs(jacp[[0, 2]] @ basis)) < 1e-12 and np.max(np.abs(jacr[1] @ basis)) < 1e-12
    assert np.max(np.abs(basis[ms.vhip[0]] + basis[ms.vhip[1]])) < 1e-12
    assert np.max(np.abs(basis[ms.vknee[stance]])) < 1e-12


def test_the_kicked_walk_is_reproducible_and_fits_a_stable_map() -> None:
    from metawalker.analysis import floquet_by_kicks

    runs = [floquet_by_kicks(Walker(), PDController(), kicks=12, seed=3) for _ in range(2)]
    assert np.array_equal(runs[0].multipliers, runs[1].multipliers)
    assert runs[0].max_multiplier_sd == runs[1].max_multiplier_sd
    k = runs[0]
    assert k.pairs == 12 * 3 and 1 <= k.rank <= 12
    assert 0.0 < k.max_multiplier < 1.0 and k.max_multiplier_sd > 0.0
    other = floquet_by_kicks(Walker(), PDController(), kicks=12, seed=4)
    assert not np.array_equal(other.multipliers, k.multipliers)
    with pytest.raises(ValueError, match="kick size"):
        floquet_by_kicks(Walker(), PDController(), kick_rps=math.nan)
    with pytest.raises(ValueError, match="at least 12 kicks"):
        floquet_by_kicks(Walker(), PDController(), kicks=11)


def test_analyze_gait_cli_kicks_and_names_the_analysis_step(capsys: pytest.CaptureFixture[str]) -> None:
    from metawalker.cli import main

    assert main(["analyze", "gait", "--kicks", "12", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["kicks"]["kicks"] == 12 and r["kicks"]["pairs"] == 36 and r["kicks"]["section"] == "mid-swing"
    assert 0.0 < r["kicks"]["max_multiplier"] < 1.0
    assert r["physics_dt_s"] == pytest.approx(5e-4) and r["walked_pd_rate_hz"] is None
    assert main(["analyze", "gait", "--kicks", "12"]) == 0
    out = capsys.readouterr().out
    assert "mid-swing, kicked" in out and "--physics-dt-s 0.0001" in out


@pytest.mark.parametrize("bad", ["-1", "5", "1001", "x"])
def test_analyze_gait_refuses_a_bad_kick_count(bad: str, capsys: pytest.CaptureFixture[str]) -> None:
    from metawalker.cli import main

    assert main(["analyze", "gait", "--kicks", bad]) == 2
    err = capsys.readouterr().err
    assert "--kicks" in err and "Traceback" not in err


@pytest.mark.slow
def test_meta_pd_at_the_analysis_step_finds_its_cycle(capsys: pytest.CaptureFixture[str]) -> None:
    """Meta's 2 kHz PD on the 0.1 ms analysis step: the heel-strike map runs the law at every
    physics step (sampled per 0.5 ms control tick it fell: 'no limit cycle found'), the
    kicked walk at 2 kHz; both say the same gait."""
    from metawalker.analysis import ANALYSIS_PHYSICS_DT_S
    from metawalker.cli import main

    args = ["analyze", "gait", "--physics-dt-s", f"{ANALYSIS_PHYSICS_DT_S:g}", "--kicks", "12", "--json"]
    assert main(args) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["section"] == "crossing" and r["converged"] and r["stable"]
    assert r["pd_rate_hz"] == pytest.approx(1 / ANALYSIS_PHYSICS_DT_S)
    assert r["walked_pd_rate_hz"] == pytest.approx(2000.0)
    assert abs(r["max_multiplier"] - r["kicks"]["max_multiplier"]) < 0.1
    assert r["gsn"] is not None


@pytest.mark.slow
def test_heel_strike_multipliers_agree_with_a_fine_step_kicked_walk_at_the_analysis_step() -> None:
    """The documented analysis (heel-strike map, least-squares differences) at the analysis
    step against the independent estimate (34 kicks, mid-swing section) at half of it:
    within 0.05 (docs/gait_analysis.md, 'Convergence'). At the model's 0.5 ms step the
    heel-strike map's contact-timing jumps put it 0.14 off."""
    from metawalker.analysis import ANALYSIS_PHYSICS_DT_S, floquet_by_kicks
    from metawalker.robot.mjcf import SimOptions

    pd = PDController(rate_hz=None)  # at every physics step
    cycle = find_limit_cycle(Walker(physics=SimOptions(physics_dt_s=ANALYSIS_PHYSICS_DT_S)), pd)
    fine = floquet_by_kicks(Walker(physics=SimOptions(physics_dt_s=ANALYSIS_PHYSICS_DT_S / 2)), pd)
    assert cycle.converged and fine.max_multiplier_sd < 0.05
    assert abs(cycle.max_multiplier - fine.max_multiplier) < 0.05


def test_analyze_gait_refuses_a_pd_rate_the_physics_step_does_not_divide(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from metawalker.cli import main

    assert main(["analyze", "gait", "--controller", "pd:4000", "--physics-dt-s", "0.0001"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pd:4000" in err and "does not divide" in err
