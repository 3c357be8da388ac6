"""Draw Meta as a stick figure: frames for GIFs and for ``render_mode="rgb_array"``.

Drawing uses Pillow on a fixed palette, so a frame costs well under a
millisecond and a GIF of a minute's walk stays small. The camera follows the
hip; the floor is drawn from the Walker's own terrain description.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from metawalker.sim.walker import Walker, WalkerState

_PALETTE = [
    (255, 255, 255),  # 0 background
    (30, 30, 30),  # 1 body, text
    (51, 115, 204),  # 2 left leg
    (217, 115, 51),  # 3 right leg
    (150, 150, 145),  # 4 floor fill
    (90, 90, 85),  # 5 floor line
    (200, 40, 40),  # 6 event marker
    (225, 225, 220),  # 7 grid
]
_FLAT_PALETTE = [c for rgb in _PALETTE for c in rgb] + [0] * (768 - 3 * len(_PALETTE))


@dataclass(frozen=True)
class Frame:
    """What one picture shows: a walker snapshot and the floor under the view.

    :param state: the walker's snapshot.
    :param floor: floor polyline ``[(x, z), ...]`` in m covering the view.
    :param label: text drawn in the top-left corner.
    """

    state: WalkerState
    floor: Sequence[tuple[float, float]]
    label: str


class StickFigureRenderer:
    """Turns :class:`Frame` objects into palette images.

    :param width: image width (px).
    :param height: image height (px).
    :param pixels_per_m: scale (px/m).
    """

    def __init__(self, width: int = 480, height: int = 320, pixels_per_m: float = 220.0) -> None:
        self.width, self.height, self.scale = width, height, pixels_per_m
        try:
            self._font = ImageFont.load_default(size=14)
        except TypeError:  # Pillow < 10.1
            self._font = ImageFont.load_default()

    def view_x_range(self, hip_x_m: float) -> tuple[float, float]:
        """Forward positions (m) at the left and right image edges for a given hip x."""
        half = self.width / 2 / self.scale
        return hip_x_m - half, hip_x_m + half

    def draw(self, frame: Frame) -> Image.Image:
        """Draw one frame; returns a "P"-mode Pillow image."""
        img = Image.new("P", (self.width, self.height), 0)
        img.putpalette(_FLAT_PALETTE)
        draw = ImageDraw.Draw(img)
        s = frame.state
        cx = s.hip_xz[0]
        ground_px = self.height * 0.82

        def px(x: float, z: float) -> tuple[float, float]:
            return (self.width / 2 + (x - cx) * self.scale, ground_px - z * self.scale)

        # Distance marks every 0.5 m so that forward motion is visible.
        x0, x1 = self.view_x_range(cx)
        mark = np.floor(x0 / 0.5) * 0.5
        while mark <= x1:
            u, _ = px(mark, 0.0)
            draw.line([(u, 0), (u, self.height)], fill=7, width=1)
            mark += 0.5
        floor = [px(x, z) for x, z in frame.floor]
        if len(floor) >= 2:
            poly = [*floor, (floor[-1][0], self.height), (floor[0][0], self.height)]
            draw.polygon(poly, fill=4)
            draw.line(floor, fill=5, width=2)
        p = s.points
        r_foot = 0.02 * self.scale
        # Far leg first (the one not in stance), so the stance leg is drawn on top.
        order = ("R", "L") if s.stance == "L" else ("L", "R")
        for side in order:
            color = 2 if side == "L" else 3
            chain = [p["hip"], p[f"knee_{side}"], p[f"ankle_{side}"]]
            draw.line([px(*q) for q in chain], fill=color, width=5)
            heel, toe = px(*p[f"heel_{side}"]), px(*p[f"toe_{side}"])
            draw.line([px(*p[f"ankle_{side}"]), heel], fill=color, width=3)
            draw.line([heel, toe], fill=color, width=3)
            for u, v in (heel, toe):
                draw.ellipse([u - r_foot, v - r_foot, u + r_foot, v + r_foot], outline=color, width=2)
            k = px(*p[f"knee_{side}"])
            latched = s.knee_latched[0 if side == "L" else 1]
            draw.ellipse(
                [k[0] - 4, k[1] - 4, k[0] + 4, k[1] + 4], fill=color if latched else 0, outline=color, width=2
            )
        hip, head = px(*p["hip"]), px(*p["head"])
        draw.line([hip, head], fill=1, width=7)
        draw.ellipse([head[0] - 8, head[1] - 8, head[0] + 8, head[1] + 8], fill=1)
        draw.ellipse([hip[0] - 5, hip[1] - 5, hip[0] + 5, hip[1] + 5], fill=1)
        draw.text((8, 6), frame.label, fill=1, font=self._font)
        return img

    def rgb(self, frame: Frame) -> np.ndarray:
        """Draw one frame as an ``(height, width, 3)`` uint8 array."""
        return np.asarray(self.draw(frame).convert("RGB"))


def floor_profile(walker: Walker, x0: float, x1: float) -> list[tuple[float, float]]:
    """The floor's surface between ``x0`` and ``x1`` (m) as a polyline of (x, z)."""
    from metawalker.robot.terrain import RampTerrain, TileTerrain

    t = walker.terrain
    if isinstance(t, TileTerrain):
        pts: list[tuple[float, float]] = []
        first, last = t.tile_index(x0), t.tile_index(x1)
        heights = walker.tile_heights_m
        assert heights is not None
        for i in range(first, last + 1):
            a = max(x0, t.start_x_m + i * t.tile_length_m)
            b = min(x1, t.start_x_m + (i + 1) * t.tile_length_m)
            pts += [(a, float(heights[i])), (b, float(heights[i]))]
        return pts
    if isinstance(t, RampTerrain) and x0 < t.start_x_m < x1:
        return [(x0, t.height_at(x0)), (t.start_x_m, 0.0), (x1, t.height_at(x1))]
    return [(x0, walker.floor_height_at(x0)), (x1, walker.floor_height_at(x1))]


def snapshot(walker: Walker, renderer: StickFigureRenderer, label: str) -> Frame:
    """The current walker as a :class:`Frame` for ``renderer``."""
    state = walker.state()
    x0, x1 = renderer.view_x_range(state.hip_xz[0])
    return Frame(state, floor_profile(walker, x0, x1), label)
