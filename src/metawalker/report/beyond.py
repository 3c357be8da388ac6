"""The report's "Beyond the paper": the presets' walkers at other tile heights, beside Meta's PDs.

An experiment is *beyond the paper* when it is a robustness experiment whose
file's ``[run]`` table names a preset (``preset = "residual_robust"``,
:data:`metawalker.runs.PRESETS`): the paper's learner never sets one. Its
heights study (:mod:`metawalker.experiments.heights`) walks each finished
learned walker on the first N evaluation floors of a seed at several tile
heights, beside Meta's PD and other gains on the same floors. This module
turns the kept outcomes into rows: per height the walkers' mean success with a
95 % bootstrap interval over seeds and floors, each PD's success (Wilson),
walkers minus PD paired on the floors
(:func:`metawalker.report.stats.two_way_bootstrap_interval`) and, with a cap
past 16 footsteps, the mean first-passage time (footsteps to a fall).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.experiments.heights import (
    META_PD,
    SUCCESS_AT,
    HeightsSettings,
    height_walks,
    kept_names,
    kept_walk,
    parse_heights_folder,
    pd_key,
    walk_ends,
)
from metawalker.report.analysis import MIN_VERDICT_N, intervals_order, load_runs
from metawalker.report.stats import Interval, two_way_bootstrap_interval, wilson_interval


def is_beyond(experiment: dict[str, Any]) -> bool:
    """Whether a manifest entry is a robustness experiment learning with a preset (its ``[run]``
    table's ``preset``)."""
    run = experiment.get("run")
    return experiment.get("kind") == "robustness" and isinstance(run, dict) and bool(run.get("preset"))


def beyond_experiments(experiments: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The manifest entries of :func:`is_beyond`, in manifest order."""
    return [e for e in experiments if isinstance(e, dict) and is_beyond(e)]


def learned_walkers(out: Path, experiment: dict[str, Any], skip: Iterable[str] = ()) -> dict[int, str]:
    """The finished learned runs (``learn_eval``) of a manifest entry: run id by learning seed
    (``skip``: run ids left out, e.g. the corrupt ones)."""
    skipped = set(skip)
    ids = [r for r in experiment["run_ids"] if r not in skipped]
    return {int(r.config["seed"]): r.run_id for r in load_runs(Path(out), ids) if r.kind == "learn_eval"}


def first_passage(footsteps: np.ndarray, fell: np.ndarray, draws: int = 2000) -> list[float]:
    """Mean footsteps to a fall (est, 95 % low, high): footsteps walked over falls, every walk counted
    (a capped walk is censored: its footsteps count, no fall), as the MLE of a constant fall rate per
    footstep; the interval a bootstrap over the rows (seeds) and columns (floors) together. ``inf``
    when nothing fell."""
    footsteps, fell = np.atleast_2d(footsteps).astype(float), np.atleast_2d(fell).astype(float)

    def ratio(f: np.ndarray, d: np.ndarray) -> float:
        return float(f.sum() / d.sum()) if d.sum() > 0 else math.inf

    rng = np.random.default_rng(0)
    n_rows, n_cols = footsteps.shape
    boot = []
    for _ in range(draws):
        r, c = rng.integers(0, n_rows, n_rows), rng.integers(0, n_cols, n_cols)
        boot.append(ratio(footsteps[np.ix_(r, c)], fell[np.ix_(r, c)]))
    low, high = np.percentile(boot, [2.5, 97.5], method="nearest")
    return [ratio(footsteps, fell), float(low), float(high)]


def _triple(ci: Interval | None) -> list[float]:
    assert ci is not None  # every row has floors
    return [ci.estimate, ci.low, ci.high]


def heights_rows(
    experiment: str,
    walked: dict[tuple[str, float], dict[str, Any]],
    seeds: Iterable[int],
    settings: HeightsSettings,
) -> list[dict[str, Any]]:
    """One row per height of ``settings``: ``walked`` holds every walk's record by (key, height cm)
    (:func:`metawalker.experiments.heights.walk`), ``seeds`` the learned walkers' seeds.

    A row: ``learned`` (mean success, low, high: bootstrap over seeds and floors),
    ``learned_per_seed``, ``<pd key>`` (success, Wilson low, high) and
    ``learned_minus_<pd key>`` (paired on the floors) for each PD; with a cap past 16 footsteps
    also ``max_footsteps``, ``learned_mfpt`` and ``<pd key>_mfpt`` (footsteps to a fall,
    :func:`first_passage`). Success is 16 footsteps whatever the cap."""
    order = sorted(seeds)
    ends = {key: tuple(np.array(x) for x in walk_ends(ev)) for key, ev in walked.items()}
    outcomes = {key: (f >= SUCCESS_AT).astype(float) for key, (f, _) in ends.items()}
    pds = settings.all_pds
    rows = []
    for h in settings.heights_cm:
        mat = np.array([outcomes[(f"seed{s}", h)] for s in order])
        row: dict[str, Any] = {
            "experiment": experiment,
            "height_cm": h,
            "seeds": len(order),
            "floors": settings.floors,
            "eval_seed": settings.eval_seed,
            "learned": _triple(two_way_bootstrap_interval(mat)),
            "learned_per_seed": [float(x) for x in mat.mean(axis=1)],
        }
        for g in pds:
            hits = outcomes[(pd_key(g), h)]
            row[pd_key(g)] = _triple(wilson_interval(int(hits.sum()), hits.size))
            row[f"learned_minus_{pd_key(g)}"] = _triple(two_way_bootstrap_interval(mat, hits))
        if settings.cap > SUCCESS_AT:
            row["max_footsteps"] = settings.cap
            steps = np.array([ends[(f"seed{s}", h)][0] for s in order])
            falls = np.array([ends[(f"seed{s}", h)][1] for s in order])
            row["learned_mfpt"] = first_passage(steps, falls)
            for g in pds:
                row[f"{pd_key(g)}_mfpt"] = first_passage(*ends[(pd_key(g), h)])
        rows.append(row)
    return rows


@dataclass(frozen=True)
class Study:
    """A heights study of one experiment as a results folder keeps it.

    :param settings: its floors, seed, cap, PDs and the heights found.
    :param rows: :func:`heights_rows` of the heights every controller has outcomes at.
    :param missing: the heights (cm) some controller has no outcomes at yet.
    """

    settings: HeightsSettings
    rows: list[dict[str, Any]]
    missing: list[float]


def kept_study(out: Path, experiment: str, walkers: dict[int, str], settings: HeightsSettings) -> Study:
    """The rows of ``settings``' study of ``walkers`` (run id by seed) that ``out`` keeps, reading
    only: a height is left out, as missing, unless every walker and every PD has its outcomes."""
    by_height: dict[float, dict[tuple[str, float], dict[str, Any]]] = {}
    missing = []
    for h in settings.heights_cm:
        jobs = height_walks(out, walkers, dataclasses.replace(settings, heights_cm=(h,)))
        kept = {(job.key, job.height_cm): kept_walk(job) for job in jobs}
        if any(v is None for v in kept.values()):
            missing.append(h)
        else:
            by_height[h] = kept  # type: ignore[assignment]
    rows = []
    if by_height:
        complete = dataclasses.replace(settings, heights_cm=tuple(by_height))
        walked = {key: ev for kept in by_height.values() for key, ev in kept.items()}
        rows = heights_rows(experiment, walked, walkers, complete)
    return Study(settings, rows, missing)


def kept_studies(out: Path, experiment: str, walkers: dict[int, str]) -> list[Study]:
    """Every heights study of ``walkers`` that results folder ``out`` holds: each
    ``heights-floors<N>-seed<S>[-cap<C>][-lag<L>ms]/`` folder with a file of one of them, its heights
    and PDs read from the file names (Meta's PD always), the ideal motor's and 16-footstep studies
    first."""
    found = []
    for folder in Path(out).glob("heights-floors*-seed*"):
        parsed = parse_heights_folder(folder.name)
        if parsed is None or not folder.is_dir():
            continue
        walker_heights, pds, pd_heights = kept_names(folder, list(walkers.values()))
        if not walker_heights:
            continue
        floors, seed, cap, lag = parsed
        others = tuple(g for _, g in sorted(pds.items()) if g != META_PD)
        heights = tuple(sorted(walker_heights | pd_heights))
        try:
            settings = HeightsSettings(heights, floors, seed, others, cap, motor_lag_ms=lag)
        except ValueError:
            continue
        found.append(settings)
    found.sort(key=lambda s: (s.motor_lag_ms, s.cap, s.floors, s.eval_seed))
    return [kept_study(out, experiment, walkers, s) for s in found]


def paired_verdict(diff: list[float], seeds: int) -> str:
    """A paired difference (est, low, high) of success: ``better`` (its interval above 0),
    ``worse`` (below 0), ``level`` (it holds 0), or ``undecided`` (fewer than
    :data:`metawalker.report.analysis.MIN_VERDICT_N` seeds)."""
    if seeds < MIN_VERDICT_N:
        return "undecided"
    if diff[1] > 0:
        return "better"
    if diff[2] < 0:
        return "worse"
    return "level"


def intervals_verdict(learned: list[float], other: list[float], seeds: int) -> str:
    """The learned walkers' (est, low, high) against another controller's, unpaired: ``better`` or
    ``worse`` when the intervals do not overlap, ``overlap``, or ``undecided`` (fewer than
    :data:`metawalker.report.analysis.MIN_VERDICT_N` seeds)."""
    if seeds < MIN_VERDICT_N:
        return "undecided"
    return intervals_order((learned[1], learned[2]), (other[1], other[2]))


__all__ = [
    "Study",
    "beyond_experiments",
    "first_passage",
    "heights_rows",
    "intervals_verdict",
    "is_beyond",
    "kept_studies",
    "kept_study",
    "learned_walkers",
    "paired_verdict",
]
