"""Tile coding: the CMAC of the paper."""

from __future__ import annotations

import numpy as np
import pytest

from metawalker.configtools import FieldError
from metawalker.learning.qlambda import LearnerParams
from metawalker.learning.tilecoding import DEFAULT_STATE_RANGES, TileCoder, TileCodingConfig

ACTIONS = LearnerParams().actions(8.0)


@pytest.fixture(scope="module")
def coder() -> TileCoder:
    return TileCoder(TileCodingConfig(), ACTIONS, seed=7)


def _random_states(n: int, seed: int = 0, margin: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.array([r[0] for r in DEFAULT_STATE_RANGES])
    hi = np.array([r[1] for r in DEFAULT_STATE_RANGES])
    span = hi - lo
    return lo + margin * span + rng.random((n, 6)) * span * (1 - 2 * margin)


def test_defaults_match_the_paper(coder: TileCoder) -> None:
    c = coder.config
    assert c.n_tilings == 10
    assert 80_000 <= c.cells_per_tiling <= 120_000  # "about 100,000 discrete states"
    assert 0.8e6 <= c.n_tilings * c.cells_per_tiling <= 1.2e6  # "about 1,000,000 Q-values"
    assert c.table_size == 2**20
    assert len(ACTIONS) == 60 and ACTIONS[0] == -8 and ACTIONS[-1] == 8


def test_every_input_activates_n_weights_inside_the_table(coder: TileCoder) -> None:
    for s in _random_states(200, margin=-0.3):  # also outside the ranges
        feats = coder.all_features(s)
        assert feats.shape == (60, 10)
        assert feats.min() >= 0 and feats.max() < coder.config.table_size
        for a in (0, 17, 59):
            assert len(coder.features(s, a)) == 10


def test_a_tiny_move_shares_most_tiles(coder: TileCoder) -> None:
    widths = 1.0 / coder.inv_widths[:6]
    shared = []
    for s in _random_states(300, seed=1):
        a = coder.features(s, 30)
        b = coder.features(s + 0.01 * widths, 30)
        shared.append(np.sum(a == b))
    assert np.mean(shared) >= 9.0
    assert min(shared) >= 7


def test_a_move_of_several_tile_widths_shares_none(coder: TileCoder) -> None:
    widths = 1.0 / coder.inv_widths[:6]
    for dim in range(6):
        for s in _random_states(50, seed=2 + dim, margin=0.3):
            s = s.copy()
            s[dim] = DEFAULT_STATE_RANGES[dim][0] + 0.5 * widths[dim]
            moved = s.copy()
            moved[dim] += 3.0 * widths[dim]
            assert not set(coder.features(s, 5)) & set(coder.features(moved, 5))


def test_actions_far_apart_share_no_tiles_and_neighbours_share_most(coder: TileCoder) -> None:
    s = _random_states(1, seed=3)[0]
    assert not set(coder.features(s, 0)) & set(coder.features(s, 59))
    assert np.sum(coder.features(s, 30) == coder.features(s, 31)) >= 8


def test_q_is_the_average_of_the_active_weights(coder: TileCoder) -> None:
    w = np.random.default_rng(4).random(coder.config.table_size)
    s = _random_states(1, seed=5)[0]
    q = coder.q_values(w, s)
    for a in (0, 13, 42, 59):
        assert q[a] == pytest.approx(w[coder.features(s, a)].mean(), rel=1e-15)


def test_displacements_are_asymmetric_and_seeded() -> None:
    a = TileCoder(TileCodingConfig(), ACTIONS, seed=1)
    b = TileCoder(TileCodingConfig(), ACTIONS, seed=1)
    c = TileCoder(TileCodingConfig(), ACTIONS, seed=2)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    assert not np.array_equal(a.offsets, c.offsets)
    assert a.offsets.min() >= 0 and a.offsets.max() < 1
    # Every dimension gets 10 distinct displacements (its factor is coprime with 10).
    for dim in range(7):
        assert len(set(np.floor(a.offsets[:, dim] * 10).astype(int))) == 10


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_tilings": 0}, "n_tilings"),
        ({"state_tiles": (5, 5, 5)}, "state_tiles"),
        ({"state_ranges": ((1, 0),) * 6}, "state_ranges[0]"),
        ({"table_size": 10}, "table_size"),
    ],
)
def test_bad_shapes_are_refused(kwargs: dict, field: str) -> None:
    with pytest.raises(FieldError) as info:
        TileCodingConfig(**kwargs)
    assert info.value.field == field


def test_share_of_states_outside_the_ranges(coder: TileCoder) -> None:
    inside = _random_states(6, margin=0.01)
    beyond = inside.copy()
    beyond[:3, 2] = -0.7  # swing thigh below its range's -0.6 in half the states
    beyond[0, 5] = 9.5  # and one swing shank rate above its 8.0
    shares = coder.outside_ranges(beyond)
    assert shares["swing_thigh_angle"] == 0.5 and shares["swing_shank_rate"] == pytest.approx(1 / 6)
    assert shares["stance_thigh_angle"] == 0.0 and shares["any"] == 0.5
    assert coder.outside_ranges(inside)["any"] == 0.0
    # A range's edge itself is inside (the coder's last tile still tells it apart).
    assert coder.outside_ranges(np.array([[r[1] for r in DEFAULT_STATE_RANGES]]))["any"] == 0.0
    with pytest.raises(ValueError, match="no states"):
        coder.outside_ranges(np.empty((0, 6)))
