"""The physical robot: Table I parameters, the MJCF builder and the floors."""

from metawalker.robot.mjcf import SimOptions, build_mjcf
from metawalker.robot.params import META, ContactParams, FootParams, LinkParams, RobotParams
from metawalker.robot.terrain import (
    FlatTerrain,
    RampTerrain,
    Terrain,
    TileTerrain,
    parse_terrain,
)

__all__ = [
    "META",
    "ContactParams",
    "FlatTerrain",
    "FootParams",
    "LinkParams",
    "RampTerrain",
    "RobotParams",
    "SimOptions",
    "Terrain",
    "TileTerrain",
    "build_mjcf",
    "parse_terrain",
]
