"""Swing-foot clearance, failure modes, and the tile floor's heights and schedule."""

from __future__ import annotations

import numpy as np
import pytest

from metawalker.analysis.footfall import (
    FootRecord,
    failure_mode,
    record_clearances,
    record_walk,
    swing_clearances,
    swing_contact_location,
)
from metawalker.control.pd import PDController
from metawalker.learning.qlambda import QLambdaAgent
from metawalker.robot.terrain import TileTerrain
from metawalker.runs import RunConfig, Session, make_coder, make_episode
from metawalker.task.episode import run_episode
from metawalker.task.spec import Outcome

N = 101  # samples per hand-built swing


def _swings(n_phases: int) -> dict[str, np.ndarray]:
    """Stance phases of N samples; in each the swing ankle goes from 0.2 m behind the stance
    ankle to 0.2 m ahead and the foot's clearance is 10 mm + 20 mm sin(pi s), s in [0, 1]."""
    s = np.linspace(0.0, 1.0, N)
    return {
        "stance": np.repeat(np.arange(n_phases) % 2, N),
        "time_s": np.arange(n_phases * N) * 0.005,
        "swing_ankle_x": np.tile(-0.2 + 0.4 * s, n_phases),
        "stance_ankle_x": np.zeros(n_phases * N),
        "swing_clearance": np.tile(0.010 + 0.020 * np.sin(np.pi * s), n_phases),
    }


def test_clearance_of_a_hand_built_swing() -> None:
    mid, low = swing_clearances(**_swings(4))
    # Four stance phases: the two in the middle are complete swings.
    assert mid.shape == low.shape == (2,)
    # The ankles pass at s = 0.5, the top of the arc; the middle half starts at s = 0.25.
    assert mid == pytest.approx([0.030, 0.030], abs=1e-12)
    assert low == pytest.approx([0.010 + 0.020 * np.sin(np.pi / 4)] * 2, abs=1e-12)


def test_a_swing_that_never_passes_the_stance_ankle_has_no_mid_swing_clearance() -> None:
    arrays = _swings(3)
    arrays["swing_ankle_x"] = arrays["swing_ankle_x"] - 0.5
    mid, low = swing_clearances(**arrays)
    assert np.isnan(mid).all() and np.isfinite(low).all()


def _record(**over: object) -> FootRecord:
    a = _swings(3)
    n = a["stance"].size
    switch = np.zeros(n, dtype=bool)
    switch[2 * N : 2 * N + 5] = True  # double support after the last stance change
    fields = {
        "time_s": a["time_s"],
        "stance": a["stance"],
        "hip_x": np.full(n, 0.05),
        "stance_ankle_x": a["stance_ankle_x"],
        "swing_ankle_x": a["swing_ankle_x"],
        "swing_clearance": a["swing_clearance"],
        "swing_low_x": a["swing_ankle_x"] + 1.23,
        "swing_switch": switch,
        "footsteps": np.repeat([0, 1, 2], N),
        "step_lengths": np.array([0.38, 0.38]),
        "min_step_m": 0.1,
    }
    fields.update(over)
    return FootRecord(**fields)  # type: ignore[arg-type]


def test_failure_modes_of_hand_built_falls() -> None:
    assert failure_mode(_record(), Outcome.FELL) == "forward"
    assert failure_mode(_record(), Outcome.FOOTSTEPS) is None
    behind = _record(hip_x=np.full(3 * N, -0.05))
    assert failure_mode(behind, Outcome.FELL) == "backward"
    stub = _record().swing_switch.copy()
    stub[2 * N + 40] = True  # mid-swing, the swing ankle 0.04 m behind the stance ankle
    assert failure_mode(_record(swing_switch=stub), Outcome.FELL) == "toe_stub"
    late = _record().swing_switch.copy()
    late[2 * N + 90] = True  # 0.16 m ahead, no heel strike: the knee was not straight
    assert failure_mode(_record(swing_switch=late), Outcome.FELL) == "bent_knee_touchdown"
    # The switch flickers at toe-off: open for one sample with the foot still on the floor.
    flicker = _record().swing_switch.copy()
    flicker[2 * N + 6 : 2 * N + 9] = True
    low = _record().swing_clearance.copy()
    low[2 * N : 2 * N + 10] = 0.001
    assert failure_mode(_record(swing_switch=flicker, swing_clearance=low), Outcome.FELL) == "forward"
    short = _record(step_lengths=np.array([0.38, 0.38, 0.38, 0.15]))
    assert failure_mode(short, Outcome.FELL) == "early_heel_strike"


def test_swing_contact_location_of_a_hand_built_fall() -> None:
    assert swing_contact_location(_record()) is None
    stub = _record().swing_switch.copy()
    stub[2 * N + 40] = True  # 0.04 m behind the stance ankle, 35 samples after lift-off
    record = _record(swing_switch=stub)
    where = swing_contact_location(record)
    assert where == pytest.approx({"ahead_m": -0.2 + 0.4 * 0.4, "after_liftoff_s": 35 * 0.005})
    # The foot's lowest point is at 1.23 m - 0.04 m = 1.19 m; tiles of 0.3 m from -1.2 m
    # have edges at -1.2 m + 0.3 m k: the nearest is 1.2 m (k = 8), 1 cm ahead of the foot.
    terrain = TileTerrain(0.01, tile_length_m=0.3, start_x_m=-1.2)
    heights = np.full(terrain.n_tiles, 0.002)
    heights[8] = 0.009  # the tile from 1.2 m
    where = swing_contact_location(record, terrain, heights)
    assert where["edge_m"] == pytest.approx(-0.01)
    assert where["edge_rise_m"] == pytest.approx(0.007)


def test_a_recorded_walk_is_the_untraced_walk_and_clears_the_floor() -> None:
    episode = make_episode(RunConfig(), "flat", scheme=False)
    plain = run_episode(episode, PDController())
    summary, record = record_walk(episode, PDController())
    assert (summary.footsteps, summary.distance_m, summary.motor_work_j) == (
        plain.footsteps,
        plain.distance_m,
        plain.motor_work_j,
    )
    mid, low = record_clearances(record)
    assert mid.size == summary.footsteps - 1
    # Meta's PD lifts the swing foot 2-4 cm at mid-swing, never touching the floor.
    assert np.all((mid > 0.02) & (mid < 0.04)) and np.all(low > 0.005)


def test_tile_heights_are_uniform_between_zero_and_the_maximum() -> None:
    terrain = TileTerrain(0.01, seed=3)
    h = np.concatenate([terrain.draw_heights(np.random.default_rng(i)) for i in range(100)])
    assert h.min() >= 0.0 and h.max() <= 0.01
    # Uniform on [0, H]: mean H/2, every tenth of the range about equally often.
    assert h.mean() == pytest.approx(0.005, rel=0.01)
    counts, _ = np.histogram(h, bins=10, range=(0.0, 0.01))
    assert np.all(np.abs(counts / h.size - 0.1) < 0.01)
    assert 0.29 <= terrain.tile_length_m < 0.38  # shorter than Meta's step: each step meets another tile


def test_tile_heights_change_before_every_learning_run_and_only_then() -> None:
    config = RunConfig(terrain="tiles:1:0", seed=4)
    session = Session(config, QLambdaAgent(make_coder(config), config.learner, config.seed))
    walker = session.episode.walker
    calls: list[np.ndarray] = []
    original = walker.set_tile_heights

    def spy(heights: np.ndarray) -> None:
        calls.append(np.array(heights))
        original(heights)

    walker.set_tile_heights = spy  # type: ignore[method-assign]
    for _ in range(3):
        session.learning_run()
    assert len(calls) == 3  # once per run, before it
    assert not np.array_equal(calls[0], calls[1]) and not np.array_equal(calls[1], calls[2])
    assert np.array_equal(walker.tile_heights_m, calls[-1])


def test_analyze_footfall_cli(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from metawalker.cli import main

    assert main(["analyze", "footfall", "--terrain", "flat", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["walks"], out["successes"]) == (1, 1)
    assert sum(out["failure_modes"].values()) == 0
    assert 0.02 < out["mid_swing_clearance_m"]["median"] < 0.04
    # Two floors of 2 cm tiles: Meta's PD stubs its toe on at least one.
    assert main(["analyze", "footfall", "--terrain", "tiles:2", "--floors", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["walks"] == 2 and out["successes"] + sum(out["failure_modes"].values()) == 2
    assert main(["analyze", "footfall", "--terrain", "ramp:2"]) == 2
    assert "must be flat or tiles" in capsys.readouterr().err
