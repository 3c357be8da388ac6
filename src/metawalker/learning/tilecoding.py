"""CMAC tile coding over the joint (state, action) space, hashed into a fixed table.

The approximator of the paper (section III-C): ``n`` tilings, each a grid over
the 6-D stance/swing state and the hip torque, displaced from one another;
Q(s, a) is the **average** of the ``n`` weights that (s, a) falls into.

* Tile widths: each dimension's *range of occurrence* split into a number of
  tiles; an input outside its range is clipped to the range, so extreme
  states share the edge tiles.
* Displacement: tiling ``t`` is shifted in dimension ``i`` by
  ``((t * k_i) mod n + u_ti) / n`` tile widths, with ``k_i`` coprime with ``n``
  (Sutton's asymmetric displacement, with odd factors 1, 3, 7, 9, ... so that
  every dimension gets ``n`` distinct shifts) and ``u_ti`` uniform in [0, 1)
  from the seed (the random component).
* Hashing: the integer tile coordinates and the tiling index are mixed
  (SplitMix64) into an index of a fixed-size weight table.

Evaluating Q for all actions of a state is one compiled call that also returns
the weight indices of every action, so the learner never hashes twice.

The hashing (:func:`all_features`) is plain Python over NumPy arrays and
NumPy unsigned integers: :mod:`metawalker.learning.compiled` compiles it with
Numba for learning in simulation, and the on-board runtime runs it as is (under
``np.errstate(over="ignore")``: the hash multiplies modulo 2^64 on purpose), so
both hash every state to the same weights. Importing this module needs no Numba.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from metawalker.configtools import FieldError, check_settings, setting
from metawalker.robot.logic import EXTRA_STATE_NAMES, STATE_NAMES  # the state's layout (robot.logic)

DEFAULT_STATE_RANGES = (
    (-0.4, 0.4),
    (0.0, 2.0),
    (-0.6, 0.5),
    (-6.0, 2.5),
    (-0.6, 1.2),
    (-9.0, 8.0),
)
"""Range of occurrence of each state dimension during walking (rad, rad/s).

Measured on Meta's PD gaits (Kp 10-20, reference 0.5-0.6 rad) after the first
5 s: stance thigh -0.35..0.32 rad, 0.41..1.54 rad/s; swing thigh -0.49..0.36
rad, -5.55..1.84 rad/s; swing shank -0.45..1.11 rad, -8.6..7.5 rad/s; padded
by about 10 % and widened to include slow and standing states.
"""


MAX_TABLE_SIZE = 2**28
"""The largest weight table (weights): 2 GiB of float64."""
MAX_TILINGS = 64
"""The most tilings (the paper: 10)."""
MAX_TILES = 1000
"""The most tiles per input range (the paper: 5 per state dimension, 6 over the torque): beyond it a
tile is narrower than the sensors resolve, and the tile coordinates stay far inside 32 bits."""


@dataclass(frozen=True)
class TileCodingConfig:
    """Shape of the tile coder: each field a run setting (``tiles.NAME``) declared with its range."""

    n_tilings: int = setting(10, "", "number of tilings (the paper: 10)", low=1, high=MAX_TILINGS)
    state_ranges: tuple[tuple[float, float], ...] = setting(
        DEFAULT_STATE_RANGES,
        "rad, rad/s",
        "(low, high) per state dimension, in the order of the state's layout (high > low)",
    )
    state_tiles: tuple[int, ...] = setting(
        (5, 5, 5, 5, 5, 5), "", "tiles per state dimension over its range", low=1, high=MAX_TILES
    )
    action_tiles: int = setting(6, "", "tiles over the torque range", low=1, high=MAX_TILES)
    table_size: int = setting(
        2**20, "weights", "number of weights (hash table size)", low=1024, high=MAX_TABLE_SIZE
    )

    def __post_init__(self) -> None:
        n, most = len(STATE_NAMES), len(STATE_NAMES) + len(EXTRA_STATE_NAMES)
        if not n <= len(self.state_ranges) <= most:
            raise FieldError(
                "state_ranges",
                f"needs {n} (low, high) pairs, one per state dimension (up to {most} with state_extras), "
                f"got {len(self.state_ranges)}",
            )
        if len(self.state_tiles) != len(self.state_ranges):
            raise FieldError(
                "state_tiles",
                f"needs a tile count per state dimension, as state_ranges has: {len(self.state_ranges)}, "
                f"got {len(self.state_tiles)}",
            )
        check_settings(self)
        for i, (lo, hi) in enumerate(self.state_ranges):
            if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
                name = STATE_NAMES[i] if i < n else f"extra state dimension {i - n + 1}"
                raise FieldError(f"state_ranges[{i}]", f"({name}) needs high > low, got {(lo, hi)}")

    @property
    def n_state(self) -> int:
        """Number of state dimensions: the six of the stance/swing state and the run's extras."""
        return len(self.state_ranges)

    @property
    def cells_per_tiling(self) -> int:
        """Number of cells of one tiling over the state and action ranges."""
        return int(np.prod(self.state_tiles)) * self.action_tiles

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        d = asdict(self)
        d["state_ranges"] = [list(r) for r in self.state_ranges]
        d["state_tiles"] = list(self.state_tiles)
        return d


@dataclass
class TileCoder:
    """A seeded tile coder for (stance/swing state, one of ``actions``).

    :param config: the shape.
    :param actions: the discrete hip torques (N m), evenly spaced.
    :param seed: seed of the random part of the displacements.
    """

    config: TileCodingConfig
    actions: np.ndarray
    seed: int
    lows: np.ndarray = field(init=False)
    inv_widths: np.ndarray = field(init=False)
    offsets: np.ndarray = field(init=False)
    tiles: np.ndarray = field(init=False)
    action_coords: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = self.config
        self.actions = np.ascontiguousarray(self.actions, dtype=np.float64)
        lo = np.array([r[0] for r in c.state_ranges] + [self.actions.min()], dtype=np.float64)
        hi = np.array([r[1] for r in c.state_ranges] + [self.actions.max()], dtype=np.float64)
        tiles = np.array([*c.state_tiles, c.action_tiles], dtype=np.int64)
        span = np.where(hi > lo, hi - lo, 1.0)
        self.lows = lo
        self.tiles = tiles
        self.inv_widths = tiles / span
        n, dims = c.n_tilings, len(tiles)
        rng = np.random.default_rng(np.random.SeedSequence([int(self.seed), 0x7C0DE]))
        jitter = rng.random((n, dims))
        k = np.array([f for f in range(1, 4 * dims * n, 2) if np.gcd(f, n) == 1][:dims])
        t = np.arange(n)[:, None]
        self.offsets = ((t * k[None, :]) % n + jitter) / n  # in tile widths, in [0, 1)
        self.action_coords = action_tile_coords(
            self.actions, lo[-1], self.inv_widths[-1], self.offsets[:, -1], int(tiles[-1])
        )

    @property
    def n_tilings(self) -> int:
        """Number of tilings."""
        return self.config.n_tilings

    def outside_ranges(self, states: np.ndarray, names: tuple[str, ...] = STATE_NAMES) -> dict[str, float]:
        """Share of ``states`` (rows of states, dimensions ``names``) that lie outside the coder's
        input ranges: per dimension (keys ``names``) and in any of them (``any``).

        Such a state is clipped to the range's edge, so the coder cannot tell it from others
        beyond that edge; the share says how much of a gait the ranges miss.
        """
        if len(names) != self.config.n_state:
            raise ValueError(
                f"outside_ranges: the coder has {self.config.n_state} state dimensions, not {len(names)}"
            )
        x = np.asarray(states, dtype=np.float64).reshape(-1, len(names))
        if len(x) == 0:
            raise ValueError("outside_ranges: no states given")
        lo, hi = np.array(self.config.state_ranges, dtype=np.float64).T
        out = (x < lo) | (x > hi)
        return {name: float(share) for name, share in zip(names, out.mean(axis=0), strict=True)} | {
            "any": float(out.any(axis=1).mean())
        }

    def features(self, state: np.ndarray, action: int) -> np.ndarray:
        """Weight indices of (state, action index), one per tiling."""
        return self.all_features(state)[action].copy()

    def kernel_args(self) -> tuple:
        """The arrays and table size the compiled feature function takes, in its order."""
        return (
            self.lows,
            self.inv_widths,
            self.offsets,
            self.tiles,
            self.action_coords,
            self.config.table_size,
        )

    def all_features(self, state: np.ndarray) -> np.ndarray:
        """Weight indices for every action of ``state``: shape (n_actions, n_tilings).

        Plain Python (for inspection and tests; the learner calls the compiled form).
        """
        out = np.empty((len(self.actions), self.n_tilings), dtype=np.int64)
        with np.errstate(over="ignore"):
            all_features(np.ascontiguousarray(state, dtype=np.float64), *self.kernel_args(), out)
        return out

    def q_values(self, weights: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Q(state, a) for every action: the average of each action's tile weights."""
        feats = self.all_features(state)
        return weights[feats].mean(axis=1)


def action_tile_coords(
    actions: np.ndarray, low: float, inv_width: float, offsets: np.ndarray, n_tiles: int
) -> np.ndarray:
    """Tile coordinate of every action in every tiling: shape (n_tilings, n_actions)."""
    u = (actions[None, :] - low) * inv_width
    u = np.clip(u, 0.0, n_tiles - 1e-9)
    return np.floor(u + offsets[:, None]).astype(np.int64)


_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def mix(h):
    """SplitMix64's finaliser of the uint64 ``h`` (wrapping multiplication modulo 2^64)."""
    h = (h ^ (h >> np.uint64(30))) * _M1
    h = (h ^ (h >> np.uint64(27))) * _M2
    return h ^ (h >> np.uint64(31))


def all_features(state, lows, inv_widths, offsets, tiles, action_coords, table_size, out):
    """Fill ``out[a, t]`` with the weight index of (state, action a) in tiling t.

    The arguments after ``state`` are :meth:`TileCoder.kernel_args`; ``out`` is
    (n_actions, n_tilings) int64. Each input is clipped to its range; tiling t's
    integer coordinates and its index are mixed into an index of the table.
    """
    n_tilings = offsets.shape[0]
    n_state = state.shape[0]
    n_actions = action_coords.shape[1]
    size = np.uint64(table_size)
    for t in range(n_tilings):
        h = np.uint64(t + 1) * _GOLDEN
        for i in range(n_state):
            u = (state[i] - lows[i]) * inv_widths[i]
            top = tiles[i] - 1e-9
            if u < 0.0:
                u = 0.0
            elif u > top:
                u = top
            c = np.int64(np.floor(u + offsets[t, i]))
            h = mix(h ^ (np.uint64(c + 1) + _GOLDEN * np.uint64(i + 1)))
        last = np.int64(-1)
        idx = np.int64(0)
        for a in range(n_actions):
            c = action_coords[t, a]
            if c != last:
                idx = np.int64(mix(h ^ (np.uint64(c + 7) * _GOLDEN)) % size)
                last = c
            out[a, t] = idx
