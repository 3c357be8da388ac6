"""Hip controllers: Meta's own PD controller, a passive spring, no torque.

The names below are imported on first use, so that :mod:`metawalker.control.gains`
(Meta's PD law as numbers, and the residual on it) imports without MuJoCo: policy
files and the on-board runtime use it on the robot.
"""

from __future__ import annotations

from metawalker.configtools import lazy_exports

_HOME = {
    "Controller": "base",
    "FixedController": "base",
    "PD_RATE_HZ": "gains",
    "PDGains": "gains",
    "residual_inner_pd": "gains",
    "PDController": "pd",
    "ZeroController": "pd",
    "hip_spring": "pd",
}


__getattr__, __dir__ = lazy_exports(__name__, _HOME, globals())


__all__ = [  # imported on first use (__getattr__)
    "PD_RATE_HZ",
    "Controller",
    "FixedController",
    "PDController",
    "PDGains",
    "ZeroController",
    "hip_spring",
    "residual_inner_pd",
]
