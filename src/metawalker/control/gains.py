"""Meta's PD law as numbers, and the residual on it: importable without MuJoCo.

:class:`PDGains` and :data:`PD_RATE_HZ` describe Meta's own hip controller
(run by :class:`metawalker.control.pd.PDController`); :func:`residual_inner_pd`
reads a run configuration's residual settings (``residual_pd_*``) into the
``inner_pd`` a learned controller hands the Walker: Meta's PD in the physics
loop, the learned action an offset added to its torque. Policy files and the
on-board runtime use these without the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

PD_RATE_HZ = 2000.0
"""Rate of Meta's PD controller (Hz). *[choice]*: a 2005 embedded motor controller
ran its loop at 1-2 kHz; 2 kHz is every physics step of the default 0.5 ms step, so
the PD acts at every step of the simulated physics (and the limit-cycle analysis,
which places its section between physics steps, applies to it directly)."""


@dataclass(frozen=True)
class PDGains:
    """Gains of Meta's PD hip controller.

    :param kp_nm_per_rad: proportional gain on the inter-thigh angle (N m/rad).
    :param kd_nms_per_rad: derivative gain on its rate (N m s/rad).
    :param reference_rad: reference angle of the swing thigh ahead of the stance
        thigh (rad).
    """

    kp_nm_per_rad: float = 20.0
    kd_nms_per_rad: float = 3.0
    reference_rad: float = 0.6

    def torque(self, lead_rad: float, lead_rate_rps: float, limit_nm: float, offset_nm: float = 0.0) -> float:
        """The law's swing-leg torque (N m) for the swing thigh's lead over the stance thigh (rad)
        and its rate (rad/s), plus a residual ``offset_nm``, clipped to +-``limit_nm``: the
        arithmetic of the physics loop's in-loop PD (``sim.kernel._pd_law``), in the same order."""
        tau = self.kp_nm_per_rad * (self.reference_rad - lead_rad) - self.kd_nms_per_rad * lead_rate_rps
        if offset_nm != 0.0:
            tau += offset_nm
        return limit_nm if tau > limit_nm else (-limit_nm if tau < -limit_nm else tau)


RESIDUAL_DEFAULTS: dict[str, float] = {
    "residual_pd_nm": 0.0,
    "residual_pd_kp": PDGains.kp_nm_per_rad,
    "residual_pd_kd": PDGains.kd_nms_per_rad,
    "residual_pd_reference_rad": PDGains.reference_rad,
}
"""The residual settings of a run and their defaults (0 N m: no residual, the paper's learner)."""


MAX_PD_GAIN = 1000.0
"""The largest gain of a residual's PD (N m/rad, N m s/rad): past it the 2 kHz loop rings."""

RESIDUAL_RANGES: dict[str, tuple[float, float, str]] = {
    "residual_pd_kp": (0.0, MAX_PD_GAIN, "N m/rad"),
    "residual_pd_kd": (0.0, MAX_PD_GAIN, "N m s/rad"),
    "residual_pd_reference_rad": (-1.2, 1.2, "rad"),
}
"""The allowed ranges of the residual's PD settings (low, high, unit); ``residual_pd_nm`` is
in [0, the torque limit]."""


def parse_pd_gains(text: str) -> PDGains:
    """Meta's PD gains from ``"KP,KD,REF"`` (N m/rad, N m s/rad, rad), each within :data:`RESIDUAL_RANGES`;
    ``ValueError`` naming what is wrong."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise ValueError(f"takes KP,KD,REF (three numbers), got {text!r}")
    for value, (low, high, unit) in zip(values, RESIDUAL_RANGES.values(), strict=True):
        if not (math.isfinite(value) and low <= value <= high):
            raise ValueError(f"{text}: {value:g} is outside [{low:g}, {high:g}] {unit}")
    return PDGains(*values)


def residual_offsets(n_actions: int, range_nm: float) -> np.ndarray:
    """The residual's ``n_actions`` offsets (N m, ``n_actions`` odd): evenly spaced over
    [-range_nm, range_nm], ordered 0 first, then -d, +d, -2d, +2d, ..., so that a table of equal
    weights (whose greedy choice is the first action) starts at Meta's PD's own walk."""
    k = (n_actions - 1) // 2
    steps = np.array([0] + [s * j for j in range(1, k + 1) for s in (-1, 1)], dtype=np.float64)
    return steps * (range_nm / k)


def residual_inner_pd(config: Mapping[str, Any]) -> tuple[PDGains, float, bool] | None:
    """The ``inner_pd`` of a learned controller under run configuration ``config`` (a dict):
    ``(gains, PD_RATE_HZ, True)`` when its ``residual_pd_nm`` is above 0, else ``None``."""
    values = {k: float(config.get(k, v)) for k, v in RESIDUAL_DEFAULTS.items()}
    if values["residual_pd_nm"] <= 0.0:
        return None
    gains = PDGains(values["residual_pd_kp"], values["residual_pd_kd"], values["residual_pd_reference_rad"])
    return gains, PD_RATE_HZ, True
