"""Sensing as Meta senses: incremental encoders, differenced counts, the body's angle from the stance ankle.

The simulator hands the controller exact angles and rates, and an inclinometer
for the upper body's absolute angle. The paper's prototype has incremental
encoders on its five joints (two hips, here read as each thigh against the
body, two knees, and the ankles) and two foot switches, and no inclinometer.
:class:`Sensing` says which of the two it is, and :class:`Sensor` turns the
exact readings of a tick into what such a robot reads:

* **Counts** (``counts_per_rev`` > 0): every joint angle is an encoder's count,
  ``round(angle / q) * q`` with ``q = 2 pi / counts_per_rev`` (an incremental
  encoder started at its zero: the quantisation of the angle itself, no drift).
* **Rates from differenced counts**: every joint's rate is the difference of
  its quantised angle over one tick, ``(a_k - a_{k-1}) / tick_s``, through a
  first-order low-pass filter, ``y += alpha (x - y)``, ``alpha = 1 - exp(-2 pi
  f_c tick_s)`` (``rate_filter_hz`` = ``f_c``; 0: the raw difference). One count
  per tick is ``q / tick_s`` rad/s (1.5 rad/s at 4096 counts and 2 kHz), so
  the filter is what makes the rates usable; its group delay is about
  ``1 / (2 pi f_c)`` (1.6 ms at 100 Hz). The filter starts at the exact rates
  (as if it had run before the episode began).
* **The body's angle from the stance ankle** (``body_from="ankle"``): with no
  inclinometer, the body's absolute angle is what the chain from a flat foot
  says, ``-(hip + knee + ankle)`` of the reference leg (the foot's absolute
  angle taken as 0); its rate is the same sum of the joints' rates. The
  reference leg is the foot that last closed its switch and still has it
  closed (the stance leg after a heel strike; when no switch is closed, the
  last reference). The estimate is off by the reference foot's true angle:
  the floor's slope on a ramp, the foot's tilt when it rocks on its heel or
  toe, and a jump when the reference changes.

Without counts the angles and rates are exact (only ``body_from`` applies).
Plain Python (no NumPy), so the on-board runtime and the simulated link share it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from metawalker.robot.logic import Readings

BODY_SOURCES = ("inclinometer", "ankle")
"""Where the upper body's absolute angle comes from: an inclinometer (exact) or the stance ankle's encoder."""
MAX_COUNTS_PER_REV = 2**24
"""The most counts per revolution an encoder setting may give."""
MIN_COUNTS_PER_REV = 16
"""The fewest."""


@dataclass(frozen=True)
class Sensing:
    """How the robot senses its joints (the module's docs say how); the defaults: the simulator's exact ones.

    :param counts_per_rev: encoder counts per revolution of every joint (after quadrature
        decoding); 0: exact angles and rates.
    :param rate_filter_hz: cut-off of the first-order low-pass filter on the differenced counts (Hz);
        0: the raw one-tick difference. Only with counts.
    :param body_from: ``"inclinometer"`` (the body's absolute angle and rate exact) or ``"ankle"``
        (from the stance foot's ankle, knee and hip encoders, the foot taken as flat).
    """

    counts_per_rev: int = 0
    rate_filter_hz: float = 0.0
    body_from: str = "inclinometer"

    def __post_init__(self) -> None:
        n = self.counts_per_rev
        if (
            isinstance(n, bool)
            or not isinstance(n, int)
            or not (n == 0 or MIN_COUNTS_PER_REV <= n <= MAX_COUNTS_PER_REV)
        ):
            raise ValueError(
                f"encoder counts per revolution must be 0 (exact) or a whole number in "
                f"[{MIN_COUNTS_PER_REV}, 2^24], got {n!r}"
            )
        f = self.rate_filter_hz
        if isinstance(f, bool) or not isinstance(f, int | float) or not (math.isfinite(f) and f >= 0):
            raise ValueError(f"the rate filter's cut-off must be a frequency >= 0 Hz, got {f!r}")
        if f and not n:
            raise ValueError(
                "a rate filter needs encoder counts (counts_per_rev > 0): exact rates are not filtered"
            )
        if self.body_from not in BODY_SOURCES:
            raise ValueError(f"body_from must be one of {', '.join(BODY_SOURCES)}, got {self.body_from!r}")

    @property
    def exact(self) -> bool:
        """True for the simulator's exact sensors (nothing changes the readings)."""
        return self == Sensing()

    @property
    def quantum_rad(self) -> float:
        """One encoder count (rad); 0 when exact."""
        return 2 * math.pi / self.counts_per_rev if self.counts_per_rev else 0.0

    def describe(self) -> str:
        """The sensing in words (``exact`` for the simulator's own)."""
        if self.exact:
            return "exact"
        parts = []
        if self.counts_per_rev:
            rates = f"low-pass {self.rate_filter_hz:g} Hz" if self.rate_filter_hz else "unfiltered"
            parts.append(f"encoders {self.counts_per_rev} counts/rev, rates differenced ({rates})")
        if self.body_from == "ankle":
            parts.append("body angle from the stance ankle")
        return ", ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


@dataclass(frozen=True)
class JointTruth:
    """What the encoders read beyond :class:`Readings`: the ankles (rad, rad/s; left, right)."""

    ankle_l_rad: float
    ankle_r_rad: float
    ankle_rate_l_rps: float
    ankle_rate_r_rps: float


# The joints an encoder reads, in this order: hip L, hip R, knee L, knee R, ankle L, ankle R.
_ANGLES = ("hip_l_rad", "hip_r_rad", "knee_l_rad", "knee_r_rad")
_RATES = ("hip_rate_l_rps", "hip_rate_r_rps", "knee_rate_l_rps", "knee_rate_r_rps")


class Sensor:
    """One robot's readings through :class:`Sensing`, tick by tick (it keeps the filters, the reference leg).

    :param sensing: how it senses.
    :param tick_s: the hardware period (s): the difference's time step.
    """

    def __init__(self, sensing: Sensing, tick_s: float) -> None:
        if not (math.isfinite(tick_s) and tick_s > 0):
            raise ValueError(f"the tick must be > 0 s, got {tick_s!r}")
        self.sensing = sensing
        self.tick_s = float(tick_s)
        self._q = sensing.quantum_rad
        f = sensing.rate_filter_hz
        self._alpha = 1.0 - math.exp(-2 * math.pi * f * self.tick_s) if f else 1.0
        self._ankle = sensing.body_from == "ankle"
        self._prev = [0.0] * 6
        self._rate = [0.0] * 6
        self._ref = 0
        self._switches = (False, False)

    def _count(self, a: float) -> float:
        q = self._q
        return math.floor(a / q + 0.5) * q if q else a

    def reset(self, exact: Readings, ankles: JointTruth, stance: int) -> Readings:
        """Start an episode: the filters at the exact rates, reference leg ``stance`` (0 left, 1 right)."""
        angles, rates = self._truth(exact, ankles)
        self._prev = [self._count(a) for a in angles]
        self._rate = list(rates)
        self._ref = int(stance)
        self._switches = (exact.foot_switch_l, exact.foot_switch_r)
        return self._readings(exact, self._prev, self._rate)

    def read(self, exact: Readings, ankles: JointTruth) -> Readings:
        """The readings of the tick that ended, as the robot senses them."""
        angles, rates = self._truth(exact, ankles)
        if self._q:
            a, dt = self._alpha, self.tick_s
            counted = [self._count(x) for x in angles]
            for i, (now, before) in enumerate(zip(counted, self._prev, strict=True)):
                self._rate[i] += a * ((now - before) / dt - self._rate[i])
            self._prev = counted
        else:
            self._prev, self._rate = list(angles), list(rates)
        switches = (exact.foot_switch_l, exact.foot_switch_r)
        for side in (0, 1):
            if switches[side] and not self._switches[side]:
                self._ref = side  # the foot that just closed its switch
        if not switches[self._ref] and switches[1 - self._ref]:
            self._ref = 1 - self._ref
        self._switches = switches
        return self._readings(exact, self._prev, self._rate)

    @property
    def reference_leg(self) -> int:
        """The leg whose ankle gives the body's angle (0 left, 1 right)."""
        return self._ref

    @staticmethod
    def _truth(r: Readings, t: JointTruth) -> tuple[list[float], list[float]]:
        angles = [getattr(r, n) for n in _ANGLES] + [t.ankle_l_rad, t.ankle_r_rad]
        rates = [getattr(r, n) for n in _RATES] + [t.ankle_rate_l_rps, t.ankle_rate_r_rps]
        return angles, rates

    def _readings(self, exact: Readings, angles: list[float], rates: list[float]) -> Readings:
        values: dict[str, Any] = dict(zip(_ANGLES, angles[:4], strict=True)) | dict(
            zip(_RATES, rates[:4], strict=True)
        )
        if self._ankle:
            s = self._ref
            values["body_rad"] = -(angles[s] + angles[2 + s] + angles[4 + s])
            values["body_rate_rps"] = -(rates[s] + rates[2 + s] + rates[4 + s])
        return exact._replace(**values)


__all__ = ["BODY_SOURCES", "JointTruth", "Sensing", "Sensor"]
