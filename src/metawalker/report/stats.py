"""Intervals for numbers compared with the paper: a bootstrap for means and medians, Wilson for rates.

Every number that the report sets beside one of the paper's carries its sample
size ``n`` and a 95 % interval. Means and medians over seeds get a percentile
bootstrap (seeded, so the report is reproducible); success rates (runs that
converged, floors coped with) get the Wilson score interval, which stays
inside [0, 1] and is sound for small ``n`` and for rates of 0 or 1. Two
rankings of the same walkers are compared with Kendall's tau-b.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

Z_95 = 1.959963984540054
"""The two-sided 95 % quantile of the standard normal distribution."""


@dataclass(frozen=True)
class Interval:
    """An estimate with its 95 % interval and sample size."""

    estimate: float
    low: float
    high: float
    n: int

    def overlaps(self, other: Interval) -> bool:
        """Whether the two intervals share any value."""
        return self.low <= other.high and other.low <= self.high

    def fmt(self, digits: int = 3) -> str:
        """``est [low, high] (n)`` with ``digits`` decimals."""
        return f"{self.estimate:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}] (n={self.n})"


def bootstrap_interval(
    values: Sequence[float],
    statistic: Callable[[np.ndarray], float] = np.mean,
    *,
    resamples: int = 10_000,
    seed: int = 0,
    level: float = 0.95,
) -> Interval | None:
    """Percentile bootstrap interval of ``statistic`` over ``values``; ``None`` without values."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return None
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, x.size, size=(resamples, x.size))
    stats = np.apply_along_axis(statistic, 1, x[picks])
    tail = (1 - level) / 2
    low, high = np.quantile(stats, [tail, 1 - tail])
    return Interval(float(statistic(x)), float(low), float(high), int(x.size))


def two_way_bootstrap_interval(
    outcomes: np.ndarray,
    minus: np.ndarray | None = None,
    *,
    resamples: int = 10_000,
    seed: int = 0,
    level: float = 0.95,
) -> Interval | None:
    """Percentile bootstrap interval of the mean of ``outcomes`` (walkers x floors), minus the mean
    of ``minus`` (one controller on the same floors) if given, resampling walkers and floors
    independently: both are samples, the walkers of learning seeds and the floors of a floor
    generator. The floors a resample draws are the same for ``outcomes`` and ``minus`` (a paired
    difference). ``None`` without outcomes; ``n`` is the number of walkers.

    Like every percentile bootstrap over few walkers, the interval tends to be narrower than its
    level says; all-0 or all-1 outcomes give a zero-width interval.
    """
    x = np.asarray(outcomes, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"outcomes must be walkers x floors, got shape {x.shape}")
    if x.size == 0:
        return None
    if minus is not None and np.shape(minus) != (x.shape[1],):
        raise ValueError(f"minus must have one value per floor ({x.shape[1]}), got shape {np.shape(minus)}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    other = np.zeros(x.shape[1]) if minus is None else np.asarray(minus, dtype=float)
    rng = np.random.default_rng(seed)
    walkers, floors = x.shape
    stats = np.empty(resamples)
    for b in range(resamples):
        rows = rng.integers(0, walkers, walkers)
        cols = rng.integers(0, floors, floors)
        stats[b] = x[np.ix_(rows, cols)].mean() - other[cols].mean()
    tail = (1 - level) / 2
    low, high = np.quantile(stats, [tail, 1 - tail])
    return Interval(float(x.mean() - other.mean()), float(low), float(high), walkers)


def spread(values: Sequence[float] | np.ndarray) -> dict[str, float | int | None]:
    """``{"n", "min", "p5", "median", "max"}`` of the finite ``values`` (in their unit; the 5th
    percentile by NumPy's linear interpolation); ``n`` 0 and the rest ``None`` when there are none."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "min": None, "p5": None, "median": None, "max": None}
    return {
        "n": int(x.size),
        "min": float(x.min()),
        "p5": float(np.percentile(x, 5)),
        "median": float(np.median(x)),
        "max": float(x.max()),
    }


def wilson_interval(successes: int, n: int) -> Interval | None:
    """Wilson score 95 % interval of a success rate; ``None`` for ``n == 0``."""
    if n <= 0:
        return None
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    z2 = Z_95**2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z_95 * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return Interval(p, max(0.0, centre - half), min(1.0, centre + half), n)


def kendall_tau(a: list[float], b: list[float]) -> float | None:
    """Kendall's tau-b of two scorings of the same items (ties allowed); ``None`` if undefined."""
    if len(a) != len(b):
        raise ValueError("the two scorings must score the same items")
    concordant = discordant = ties_a = ties_b = 0
    for i in range(len(a)):
        for j in range(i + 1, len(a)):
            da, db = a[i] - a[j], b[i] - b[j]
            if da == 0 and db == 0:
                continue
            if da == 0:
                ties_a += 1
            elif db == 0:
                ties_b += 1
            elif (da > 0) == (db > 0):
                concordant += 1
            else:
                discordant += 1
    n_a = concordant + discordant + ties_b  # pairs that a orders
    n_b = concordant + discordant + ties_a
    if n_a == 0 or n_b == 0:
        return None
    return (concordant - discordant) / math.sqrt(n_a * n_b)
