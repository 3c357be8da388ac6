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
  was behind the stance ankle); a **swing contact**: in the last swing the
  swing foot, after it had lifted off (its switch open and its lowest point
  more than :data:`LIFT_CLEARANCE_M` above the floor), met the floor or a tile
  edge again without a heel strike, either ``toe_stub`` (less than the minimum
  step length ahead of the stance ankle, so no footstep could count) or
  ``bent_knee_touchdown`` (further ahead, but with the knee not yet straight,
  which a heel strike needs); ``early_heel_strike`` (one of the last two
  footsteps was shorter than :data:`SHORT_STEP_FRACTION` of the walk's median
  step) or ``forward`` (any other fall: over the stance leg, with the last
  step normal).
- :func:`swing_contact_location`: where that swing contact happened: how far
  the swing ankle was ahead of the stance ankle, how long after lift-off, and,
  on tiles, where the swing foot's lowest point was against the nearest tile
  edge and how much that edge rose.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from metawalker.experiments.tasks import evaluation_floors
from metawalker.report.stats import spread
from metawalker.robot.mjcf import FOOT_GEOMS
from metawalker.robot.terrain import TileTerrain
from metawalker.runs import make_episode
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition, Walker
from metawalker.task.episode import Controller, Episode, EpisodeSummary, run_episode
from metawalker.task.spec import Outcome, TaskSpec

SHORT_STEP_FRACTION = 0.6
"""A footstep shorter than this fraction of the walk's median step counts as an early heel strike."""

FAILURE_MODES = ("backward", "toe_stub", "bent_knee_touchdown", "early_heel_strike", "forward")
"""The ways a walk can fall, in the order :func:`failure_mode` tests them."""

SWING_CONTACT_MODES = ("toe_stub", "bent_knee_touchdown")
"""The failure modes that end with the swing foot meeting the floor (:func:`swing_contact_location`)."""

LIFT_CLEARANCE_M = 0.005
"""The swing foot has lifted off once its lowest point is this high above the floor (m).
The switch alone does not say so: it opens for a physics step at toe-off and closes
again for a few milliseconds in every swing, on the flat floor too."""


@dataclass(frozen=True)
class FootRecord:
    """A walk sampled after every physics step (all arrays of one length; m unless noted).

    :param time_s: simulated time (s).
    :param stance: the stance leg, 0 left or 1 right.
    :param hip_x: forward position of the hip.
    :param stance_ankle_x: forward position of the stance ankle.
    :param swing_ankle_x: forward position of the swing ankle.
    :param swing_clearance: height of the swing foot's lowest point above the floor beneath it.
    :param swing_low_x: forward position of the swing foot's lowest point.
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
    swing_low_x: np.ndarray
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
        clearance, low_x = np.inf, np.nan
        for gid, radius in self.spheres[2 * swing : 2 * swing + 2]:
            x, z = gx[gid, 0], gx[gid, 2]
            c = z - radius - w.floor_height_at(x)
            if c < clearance:
                clearance, low_x = c, x
        self.rows.append(
            (
                float(w.data.time),
                stance,
                w.hip_x_m,
                ankles[stance],
                ankles[swing],
                clearance,
                low_x,
                float(w.foot_switches()[swing]),
                w.footsteps,
            )
        )

    def record(self, step_lengths: tuple[float, ...], min_step_m: float) -> FootRecord:
        a = np.array(self.rows, dtype=float).reshape(-1, 9)
        return FootRecord(
            time_s=a[:, 0],
            stance=a[:, 1].astype(int),
            hip_x=a[:, 2],
            stance_ankle_x=a[:, 3],
            swing_ankle_x=a[:, 4],
            swing_clearance=a[:, 5],
            swing_low_x=a[:, 6],
            swing_switch=a[:, 7] > 0,
            footsteps=a[:, 8].astype(int),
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
    found = _swing_contact(record)
    if found is not None:
        hit = found[1]
        short = record.swing_ankle_x[hit] - record.stance_ankle_x[hit] < record.min_step_m
        return "toe_stub" if short else "bent_knee_touchdown"
    steps = record.step_lengths
    if steps.size >= 2 and steps[-2:].min() < SHORT_STEP_FRACTION * float(np.median(steps)):
        return "early_heel_strike"
    return "forward"


def _swing_contact(record: FootRecord) -> tuple[int, int] | None:
    """(lift-off sample, first contact sample after it) of the last swing, or ``None``."""
    changes = np.flatnonzero(np.diff(record.stance) != 0) + 1
    last = int(changes[-1]) if changes.size else 0
    switch = record.swing_switch[last:]
    lifted = np.flatnonzero(~switch & (record.swing_clearance[last:] > LIFT_CLEARANCE_M))
    if not lifted.size:
        return None
    hits = np.flatnonzero(switch[lifted[0] :])
    if not hits.size:
        return None
    return last + int(lifted[0]), last + int(lifted[0] + hits[0])


def swing_contact_location(
    record: FootRecord, terrain: TileTerrain | None = None, tile_heights_m: np.ndarray | None = None
) -> dict[str, float] | None:
    """Where the last swing's foot met the floor after lift-off, or ``None`` if it did not.

    Returns ``ahead_m``, the swing ankle's position ahead of the stance ankle at the
    contact (negative: still behind it), ``after_liftoff_s``, the time since the
    foot lifted off (:data:`LIFT_CLEARANCE_M`), and on tiles (``terrain`` and the floor's
    ``tile_heights_m`` given) ``edge_m``, the swing foot's lowest point relative to
    the nearest tile edge (negative: before it), and ``edge_rise_m``, how much the
    floor rises across that edge (negative: it drops).
    """
    found = _swing_contact(record)
    if found is None:
        return None
    lift, hit = found
    where = {
        "ahead_m": float(record.swing_ankle_x[hit] - record.stance_ankle_x[hit]),
        "after_liftoff_s": float(record.time_s[hit] - record.time_s[lift]),
    }
    if terrain is not None and tile_heights_m is not None:
        x = float(record.swing_low_x[hit])
        k = round((x - terrain.start_x_m) / terrain.tile_length_m)
        k = min(max(k, 1), terrain.n_tiles - 1)
        where["edge_m"] = x - (terrain.start_x_m + k * terrain.tile_length_m)
        where["edge_rise_m"] = float(tile_heights_m[k] - tile_heights_m[k - 1])
    return where


def footfall_on_floors(
    controller: Controller, config: TaskSpec, height_m: float, n_floors: int, seed: int
) -> dict[str, Any]:
    """Clearances and failure modes of ``controller`` on the robustness evaluation's floors.

    The floors are those of :func:`metawalker.experiments.tasks.evaluation_floors`
    (``height_m`` 0 gives one walk on the flat floor). Returns the number of
    walks and of 16-footstep successes, the distributions over all complete
    swings of the mid-swing and minimum clearances (m: n, min, 5th percentile,
    median), the count of each failure mode, and where the swing contacts of
    :data:`SWING_CONTACT_MODES` happened (:func:`swing_contact_location` of each:
    the distribution of each measure, ``min``/``median``/``max``, the number behind
    the stance ankle, and the number at a rising tile edge: the foot's lowest point
    within :data:`EDGE_WINDOW_M` before a tile edge that rises).
    """
    terrain = TileTerrain(height_m) if height_m > 0.0 else None
    if terrain is not None:
        floors = evaluation_floors(height_m, n_floors, seed)
        episode = make_episode(config, terrain.spec(), scheme=False)
    else:
        floors = [None]
        episode = make_episode(config, "flat", scheme=False)
    mids, lows = [], []
    modes = dict.fromkeys(FAILURE_MODES, 0)
    stubs: list[dict[str, float]] = []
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
        if mode in SWING_CONTACT_MODES:
            stubs.append(swing_contact_location(record, terrain, heights))  # type: ignore[arg-type]
    return {
        "height_cm": height_m * 100,
        "walks": len(floors),
        "successes": successes,
        "mid_swing_clearance_m": spread(np.concatenate(mids)),
        "min_swing_clearance_m": spread(np.concatenate(lows)),
        "failure_modes": modes,
        "swing_contacts": _contact_summary(stubs),
    }


EDGE_WINDOW_M = 0.03
"""A swing contact whose foot's lowest point lies this close before a rising tile edge (m) is at that edge."""


def _contact_summary(stubs: list[dict[str, float]]) -> dict[str, Any]:
    """Distributions of the swing contacts' locations (m, s) and the counts behind the
    stance ankle and at a rising edge."""
    out: dict[str, Any] = {"n": len(stubs)}
    for key in ("ahead_m", "after_liftoff_s", "edge_m", "edge_rise_m"):
        x = np.array([s[key] for s in stubs if key in s])
        out[key] = (
            {"min": float(x.min()), "median": float(np.median(x)), "max": float(x.max())} if x.size else None
        )
    out["behind_stance_ankle"] = sum(s["ahead_m"] < 0.0 for s in stubs)
    out["at_rising_edge"] = sum(
        -EDGE_WINDOW_M <= s.get("edge_m", np.nan) <= 0.0 and s.get("edge_rise_m", 0.0) > 0.0 for s in stubs
    )
    return out
