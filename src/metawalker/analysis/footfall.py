"""Where the feet go: swing-foot clearance and what ends a failed walk.

A walk is recorded at the physics rate (:func:`record_walk`, through
:meth:`metawalker.sim.Walker.step_traced`, the same trajectory as an
untraced run). From the record:

- :func:`swing_clearances`: for every complete swing (from one stance change
  to the next), the swing foot's **mid-swing clearance**, the height of its
  lowest point (the lower of its heel and toe spheres) above the floor
  beneath that point at the moment the swing ankle passes the stance ankle,
  and its **minimum clearance** over the middle half of the swing's duration
  (the first and last quarters are lift-off and touchdown). Metres.
- :func:`failure_mode`: what ended a walk that fell: ``backward`` (the hip
  was behind the stance ankle), ``toe_stub`` (in the last swing the swing
  foot's switch closed again, after lift-off, while it was less than the
  minimum step length ahead of the stance ankle, so no footstep could count:
  it met the floor or a tile edge in mid-swing), ``early_heel_strike`` (one of the last two footsteps
  was shorter than :data:`SHORT_STEP_FRACTION` of the walk's median step) or
  ``forward`` (any other fall: over the stance leg, with the last step
  normal).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from metawalker.experiments.tasks import evaluation_floors
from metawalker.robot.mjcf import FOOT_GEOMS
from metawalker.robot.terrain import TileTerrain
from metawalker.runs import make_episode
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, Walker
from metawalker.task.episode import Controller, Episode, EpisodeSummary, run_episode
from metawalker.task.spec import Outcome, TaskSpec

SHORT_STEP_FRACTION = 0.6
"""A footstep shorter than this fraction of the walk's median step counts as an early heel strike."""

FAILURE_MODES = ("backward", "toe_stub", "early_heel_strike", "forward")
"""The ways a walk can fall, in the order :func:`failure_mode` tests them."""


@dataclass(frozen=True)
class FootRecord:
    """A walk sampled after every physics step (all arrays of one length; m unless noted).

    :param time_s: simulated time (s).
    :param stance: the stance leg, 0 left or 1 right.
    :param hip_x: forward position of the hip.
    :param stance_ankle_x: forward position of the stance ankle.
    :param swing_ankle_x: forward position of the swing ankle.
    :param swing_clearance: height of the swing foot's lowest point above the floor beneath it.
    :param swing_switch: whether the swing foot's switch is closed.
    :param footsteps: counted footsteps so far.
    :param step_lengths: the length of every counted footstep, in order.
    :param min_step_m: the shortest touchdown that counts as a footstep.
    """

    time_s: np.ndarray
    stance: np.ndarray
    hip_x: np.ndarray
    stance_ankle_x: np.ndarray
    swing_ankle_x: np.ndarray
    swing_clearance: np.ndarray
    swing_switch: np.ndarray
    footsteps: np.ndarray
    step_lengths: np.ndarray
    min_step_m: float


class _Recorder:
    """Collects a :class:`FootRecord` from physics-step callbacks."""

    def __init__(self, walker: Walker) -> None:
        m = walker.model
        self.spheres = [
            (m.geom(name).id, float(m.geom(name).size[0]))
            for side in "LR"
            for name in FOOT_GEOMS
            if name.endswith(side)
        ]
        self.rows: list[tuple[float, ...]] = []

    def __call__(self, w: Walker) -> None:
        stance = 0 if w.stance == "L" else 1
        swing = 1 - stance
        left, right = w.foot_positions()
        ankles = (left[0], right[0])
        gx = w.data.geom_xpos
        clearance = np.inf
        for gid, radius in self.spheres[2 * swing : 2 * swing + 2]:
            x, z = gx[gid, 0], gx[gid, 2]
            clearance = min(clearance, z - radius - w.floor_height_at(x))
        self.rows.append(
            (
                float(w.data.time),
                stance,
                w.hip_x_m,
                ankles[stance],
                ankles[swing],
                clearance,
                float(w.foot_switches()[swing]),
                w.footsteps,
            )
        )

    def record(self, step_lengths: tuple[float, ...], min_step_m: float) -> FootRecord:
        a = np.array(self.rows, dtype=float).reshape(-1, 8)
        return FootRecord(
            time_s=a[:, 0],
            stance=a[:, 1].astype(int),
            hip_x=a[:, 2],
            stance_ankle_x=a[:, 3],
            swing_ankle_x=a[:, 4],
            swing_clearance=a[:, 5],
            swing_switch=a[:, 6] > 0,
            footsteps=a[:, 7].astype(int),
            step_lengths=np.array(step_lengths, dtype=float),
            min_step_m=min_step_m,
        )


def record_walk(
    episode: Episode, controller: Controller, initial: InitialCondition = PAPER_INITIAL
) -> tuple[EpisodeSummary, FootRecord]:
    """Run ``controller`` through one episode, sampling the feet after every physics step."""
    recorder = _Recorder(episode.walker)
    traced = Episode(
        episode.walker, episode.spec, episode.scheme, record_steps=True, on_physics_step=recorder
    )
    summary = run_episode(traced, controller, initial=initial)
    return summary, recorder.record(summary.step_lengths_m, episode.walker.gait.min_step_length_m)


def _swing_phases(stance: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` sample ranges of the complete swings (bounded by stance changes on both sides)."""
    changes = np.flatnonzero(np.diff(stance) != 0) + 1
    return [(int(a), int(b)) for a, b in pairwise(changes)]


def swing_clearances(
    stance: np.ndarray,
    time_s: np.ndarray,
    swing_ankle_x: np.ndarray,
    stance_ankle_x: np.ndarray,
    swing_clearance: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(mid-swing clearance, minimum mid-swing clearance) of every complete swing (m).

    The mid-swing clearance is interpolated linearly at the first moment the swing
    ankle passes the stance ankle (``nan`` for a swing in which it never does); the
    minimum is over the samples in the middle half of the swing's duration.
    """
    mid, low = [], []
    for a, b in _swing_phases(np.asarray(stance)):
        t = time_s[a:b]
        ahead = swing_ankle_x[a:b] - stance_ankle_x[a:b]
        c = swing_clearance[a:b]
        passing = np.flatnonzero((ahead[:-1] < 0.0) & (ahead[1:] >= 0.0))
        if passing.size:
            i = int(passing[0])
            f = -ahead[i] / (ahead[i + 1] - ahead[i])
            mid.append(float(c[i] + f * (c[i + 1] - c[i])))
        else:
            mid.append(float("nan"))
        t0, t1 = t[0], t[-1]
        inner = (t >= t0 + 0.25 * (t1 - t0)) & (t <= t0 + 0.75 * (t1 - t0))
        low.append(float(c[inner].min()) if inner.any() else float("nan"))
    return np.array(mid), np.array(low)


def record_clearances(record: FootRecord) -> tuple[np.ndarray, np.ndarray]:
    """:func:`swing_clearances` of a :class:`FootRecord`."""
    return swing_clearances(
        record.stance, record.time_s, record.swing_ankle_x, record.stance_ankle_x, record.swing_clearance
    )


def failure_mode(record: FootRecord, outcome: Outcome) -> str | None:
    """How a walk that fell ended (one of :data:`FAILURE_MODES`); ``None`` if it did not fall."""
    if outcome is not Outcome.FELL or record.time_s.size == 0:
        return None
    if record.hip_x[-1] < record.stance_ankle_x[-1]:
        return "backward"
    changes = np.flatnonzero(np.diff(record.stance) != 0) + 1
    last = int(changes[-1]) if changes.size else 0
    ahead = record.swing_ankle_x[last:] - record.stance_ankle_x[last:]
    switch = record.swing_switch[last:]
    # The swing foot leaves the floor some time after the stance change (double support).
    lifted = np.flatnonzero(~switch)
    if lifted.size and np.any(switch[lifted[0] :] & (ahead[lifted[0] :] < record.min_step_m)):
        return "toe_stub"
    steps = record.step_lengths
    if steps.size >= 2 and steps[-2:].min() < SHORT_STEP_FRACTION * float(np.median(steps)):
        return "early_heel_strike"
    return "forward"


def _quantiles(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "min": None, "p5": None, "median": None}
    return {
        "n": int(x.size),
        "min": float(x.min()),
        "p5": float(np.percentile(x, 5)),
        "median": float(np.median(x)),
    }


def footfall_on_floors(
    controller: Controller, config: TaskSpec, height_m: float, n_floors: int, seed: int
) -> dict[str, Any]:
    """Clearances and failure modes of ``controller`` on the robustness evaluation's floors.

    The floors are those of :func:`metawalker.experiments.tasks.evaluation_floors`
    (``height_m`` 0 gives one walk on the flat floor). Returns the number of
    walks and of 16-footstep successes, the distributions over all complete
    swings of the mid-swing and minimum clearances (m: n, min, 5th percentile,
    median) and the count of each failure mode.
    """
    if height_m > 0.0:
        floors = evaluation_floors(height_m, n_floors, seed)
        episode = make_episode(config, TileTerrain(height_m).spec(), scheme=False)
    else:
        floors = [None]
        episode = make_episode(config, "flat", scheme=False)
    mids, lows = [], []
    modes = dict.fromkeys(FAILURE_MODES, 0)
    successes = 0
    for heights in floors:
        if heights is not None:
            episode.walker.set_tile_heights(heights)
        summary, record = record_walk(episode, controller)
        successes += summary.outcome is Outcome.FOOTSTEPS
        mid, low = record_clearances(record)
        mids.append(mid)
        lows.append(low)
        mode = failure_mode(record, summary.outcome)
        if mode is not None:
            modes[mode] += 1
    return {
        "height_cm": height_m * 100,
        "walks": len(floors),
        "successes": successes,
        "mid_swing_clearance_m": _quantiles(np.concatenate(mids)),
        "min_swing_clearance_m": _quantiles(np.concatenate(lows)),
        "failure_modes": modes,
    }
