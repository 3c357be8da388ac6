"""Floors Meta can walk on: flat, a row of tiles of random height, a ramp.

A terrain is a small immutable description. The MJCF builder turns it into
geoms; the parts that experiments vary between runs (tile heights, ramp slope)
can be changed on a built model without rebuilding it (see
:meth:`metawalker.sim.Walker.set_tile_heights` and
:meth:`metawalker.sim.Walker.set_ramp_slope`).

On the command line a terrain is written as ``flat``, ``tiles:H_CM[:SEED]``
(maximum tile height in centimetres, optional seed) or ``ramp:DEG[:START_M]``
(slope in degrees, positive uphill, optional start position in metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FlatTerrain:
    """A rigid, flat, level floor at height 0."""

    def spec(self) -> str:
        """The command-line form of this terrain."""
        return "flat"

    def height_at(self, x_m: float) -> float:
        """Floor height (m) at forward position ``x_m`` (m)."""
        return 0.0

    @property
    def end_x_m(self) -> float:
        """Forward position where the floor ends (m): never."""
        return math.inf


@dataclass(frozen=True)
class TileTerrain:
    """A row of floor tiles whose top heights are drawn uniformly in [0, max_height_m].

    :param max_height_m: the largest tile height (m); 0 gives a flat tiled floor.
    :param seed: seed of the first set of heights (later sets come from the caller's
        random generator, see :meth:`draw_heights`).
    :param tile_length_m: length of one tile in the walking direction (m). *[choice]*
        0.3 m, a little less than Meta's step, so that nearly every step meets
        another height (the paper's "in worst case each step encounters another height").
    :param start_x_m: forward position of the first tile's rear edge (m).
    :param extent_m: total length covered by tiles (m); beyond it there is no floor.
    """

    max_height_m: float
    seed: int = 0
    tile_length_m: float = 0.3
    start_x_m: float = -1.0
    extent_m: float = 46.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.max_height_m <= 0.2):
            raise ValueError(f"tile height must be between 0 and 20 cm, got {self.max_height_m * 100:g} cm")
        if not self.tile_length_m > 0 or not self.extent_m > self.tile_length_m:
            raise ValueError("tile_length_m must be > 0 and extent_m longer than one tile")

    @property
    def n_tiles(self) -> int:
        """Number of tiles."""
        return math.ceil(self.extent_m / self.tile_length_m)

    @property
    def end_x_m(self) -> float:
        """Forward position of the last tile's front edge (m)."""
        return self.start_x_m + self.n_tiles * self.tile_length_m

    def spec(self) -> str:
        """The command-line form of this terrain."""
        return f"tiles:{self.max_height_m * 100:g}:{self.seed}"

    def draw_heights(self, rng: np.random.Generator) -> np.ndarray:
        """A new set of tile top heights (m), uniform in [0, max_height_m]."""
        return rng.uniform(0.0, self.max_height_m, size=self.n_tiles)

    def initial_heights(self) -> np.ndarray:
        """The heights the terrain is built with, drawn from its own seed (m)."""
        return self.draw_heights(np.random.default_rng(self.seed))

    def tile_index(self, x_m: float) -> int:
        """Index of the tile under forward position ``x_m``, clipped to the row."""
        i = math.floor((x_m - self.start_x_m) / self.tile_length_m)
        return min(max(i, 0), self.n_tiles - 1)


MAX_RAMP_START_M = 20.0
"""The farthest a ramp may start (m): the robot walks about 0.4 m a step."""
MAX_SEED = 2**63 - 1
"""The largest seed of a tiled floor."""


@dataclass(frozen=True)
class RampTerrain:
    """A level floor up to ``start_x_m``, then a straight ramp.

    :param slope_rad: slope of the ramp (rad), positive uphill, between -0.3 and 0.3.
    :param start_x_m: where the ramp starts (m). *[choice]* 2 m: about five steps
        of level walking first, so the ramp meets a settled gait, and most of a
        16-footstep run is on the ramp.
    :param extent_m: length of the ramp (m).
    """

    slope_rad: float
    start_x_m: float = 2.0
    extent_m: float = 60.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.start_x_m <= MAX_RAMP_START_M):
            raise ValueError(
                f"ramp start must be in [0, {MAX_RAMP_START_M:g}] m (ahead of the robot, on level floor), "
                f"got {self.start_x_m:g}"
            )
        if not (-0.3 <= self.slope_rad <= 0.3):
            raise ValueError(
                f"ramp slope must be within +-{math.degrees(0.3):.4f} degrees (0.3 rad), "
                f"got {math.degrees(self.slope_rad):g}"
            )

    def spec(self) -> str:
        """The command-line form of this terrain."""
        return f"ramp:{math.degrees(self.slope_rad):g}:{self.start_x_m:g}"

    def height_at(self, x_m: float) -> float:
        """Floor height (m) at forward position ``x_m`` (m)."""
        return max(0.0, x_m - self.start_x_m) * math.tan(self.slope_rad)

    @property
    def end_x_m(self) -> float:
        """Forward position where the ramp ends (m)."""
        return self.start_x_m + self.extent_m * math.cos(self.slope_rad)


Terrain = FlatTerrain | TileTerrain | RampTerrain
"""Any terrain the builder understands."""


def parse_terrain(spec: str) -> Terrain:
    """Parse ``flat``, ``tiles:H_CM[:SEED]`` or ``ramp:DEG[:START_M]``.

    Raises ``ValueError`` with a message naming the accepted forms.
    """
    text = spec.strip().lower()
    parts = text.split(":")
    usage = "terrain must be 'flat', 'tiles:H_CM[:SEED]' or 'ramp:DEG[:START_M]'"
    try:
        if parts == ["flat"]:
            return FlatTerrain()
        if parts[0] == "tiles" and len(parts) in (2, 3):
            height_cm = float(parts[1])
            seed = int(parts[2]) if len(parts) == 3 else 0
            if not math.isfinite(height_cm):
                raise ValueError("tile height must be finite")
            if not 0 <= seed <= MAX_SEED:
                raise ValueError(f"tile seed must be in [0, 2^63 - 1], got {seed}")
            return TileTerrain(max_height_m=height_cm / 100.0, seed=seed)
        if parts[0] == "ramp" and len(parts) in (2, 3):
            slope_deg = float(parts[1])
            if not math.isfinite(slope_deg):
                raise ValueError("ramp slope must be finite")
            start = float(parts[2]) if len(parts) == 3 else RampTerrain.start_x_m
            if not math.isfinite(start):
                raise ValueError(f"ramp start must be a finite distance in [0, {MAX_RAMP_START_M:g}] m")
            return RampTerrain(slope_rad=math.radians(slope_deg), start_x_m=start)
    except ValueError as exc:
        if str(exc).startswith(("could not convert", "invalid literal")):
            raise ValueError(f"{usage}; got {spec!r}") from None
        raise ValueError(f"{exc} (in terrain {spec!r})") from None
    raise ValueError(f"{usage}; got {spec!r}")
