"""Experiments against a baseline, paired over seeds: the report's "Against the baseline" section.

An ablation changes one setting of a baseline experiment and runs the same
seeds; the report of a folder that holds both (``metawalker report DIR
--baseline NAME``) sets each other experiment against the baseline, seed by
seed, so that a change the seeds agree on shows even where the two
experiments' own intervals overlap:

- **learning speed** (learning experiments): the seeds that walked and the
  median over all seeds of the simulated minutes to the first walk (a test
  run of the run's footstep limit), a seed that never walked counting as its
  run's length (a lower bound of its time, so the median and a difference are
  conservative); each experiment's median minus the baseline's over the seeds
  both have, in how many of them it walked first and later. Runs of another
  length than the baseline's are not paired (their never-walked differ).
- **over learning time** (learning experiments, with ``windows``): the walking
  test runs' speed, CoT (motor work), metres per footstep and return in two
  windows of learning minutes; each experiment's relative change from the
  first window to the second, and that change minus the baseline's, over the
  seeds that walk in both windows of both.
- **robustness** (robustness experiments): the learned walkers' mean success
  per tile height, on the verdict floors where the folder keeps them (else on
  the runs' own evaluation floors), and its difference from the baseline's
  over the seeds both have, on the same floors.

Every interval is a 95 % bootstrap over the paired seeds (robustness on more
floors: over seeds and floors, :func:`~metawalker.report.stats.two_way_bootstrap_interval`).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.experiments.floors import floor_outcomes, kept_outcomes
from metawalker.report.analysis import Run, load_runs, window_performance
from metawalker.report.stats import bootstrap_interval, two_way_bootstrap_interval

WINDOW_MEASURES = (
    ("speed", "speed [m/s]"),
    ("cot", "CoT"),
    ("step_m", "m per footstep"),
    ("return", "walking test return"),
)
"""The walking test runs' measures compared between two windows of learning time (the keys of
:func:`metawalker.report.analysis.window_performance`)."""


@dataclass(frozen=True)
class AgainstSettings:
    """What the "Against the baseline" section compares.

    :param baseline: the experiment the others are paired with (its name in the folder's manifest).
    :param windows: two windows of simulated learning minutes ``((from, to), (from, to))`` for the
        learning experiments' change over learning time; ``None``: no such table.
    """

    baseline: str
    windows: tuple[tuple[float, float], tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        if not self.baseline:
            raise ValueError("--baseline needs an experiment's name")
        for lo, hi in self.windows or ():
            if not 0 <= lo < hi:
                raise ValueError(f"--windows {lo:g}-{hi:g}: needs 0 <= FROM < TO (minutes)")


def _triple(ci: Any) -> list[float] | None:
    return None if ci is None else [ci.estimate, ci.low, ci.high]


# --------------------------------------------------------------------------- learning speed


def first_walks(runs: list[Run]) -> dict[str, dict[int, tuple[float, bool]]]:
    """``{problem: {seed: (minutes to the first walk, else the run's length; walked)}}`` of the
    finished learning runs."""
    firsts: dict[str, dict[int, tuple[float, bool]]] = defaultdict(dict)
    for run in runs:
        if run.kind == "learn" and run.summary is not None:
            minutes = run.summary.get("first_walk_minutes")
            walked = minutes is not None
            length = float(run.summary.get("learning_time_min", run.config["minutes"]))
            firsts[run.problem][run.seed] = (float(minutes) if walked else length, walked)
    return dict(firsts)


def _median(x: np.ndarray) -> float:
    return float(np.median(x))


def paired_median_difference(a: list[float], b: list[float]) -> list[float] | None:
    """Median of ``a`` minus median of ``b`` (the same seeds, in order) ``[estimate, low, high]``,
    a 95 % bootstrap that resamples the seeds, the same for both."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)

    def diff(picks: np.ndarray) -> float:
        i = picks.astype(int)
        return float(np.median(x[i]) - np.median(y[i]))

    return _triple(bootstrap_interval(np.arange(x.size), diff))


def learning_speed_rows(experiments: dict[str, list[Run]], baseline: str) -> list[dict[str, Any]]:
    """One row per learning experiment and problem: seeds, walked, the median minutes to the first
    walk ``[estimate, low, high]``, and (not the baseline) ``against_baseline`` with
    ``paired_seeds``, ``walked_first``, ``walked_later``, or ``not_paired`` saying why not."""
    walks = {name: first_walks(runs) for name, runs in experiments.items()}
    lengths = {
        name: {r.problem: float(r.config["minutes"]) for r in runs if r.kind == "learn"}
        for name, runs in experiments.items()
    }
    base = walks.get(baseline, {})
    rows = []
    for name, by_problem in walks.items():
        for problem, seeds in sorted(by_problem.items()):
            minutes = [seeds[s][0] for s in sorted(seeds)]
            row: dict[str, Any] = {
                "experiment": name,
                "problem": problem,
                "seeds": len(minutes),
                "walked": sum(walked for _, walked in seeds.values()),
                "median": _triple(bootstrap_interval(minutes, _median)),
            }
            paired = sorted(set(seeds) & set(base.get(problem, {})))
            if name != baseline and paired:
                if lengths[name].get(problem) != lengths.get(baseline, {}).get(problem):
                    row["not_paired"] = (
                        "runs of another length than the baseline's: their never-walked differ"
                    )
                else:
                    a = [seeds[s] for s in paired]
                    b = [base[problem][s] for s in paired]
                    row["against_baseline"] = paired_median_difference([x for x, _ in a], [y for y, _ in b])
                    row["paired_seeds"] = len(paired)
                    pairs = list(zip(a, b, strict=True))
                    row["walked_first"] = sum(wa and (not wb or x < y) for (x, wa), (y, wb) in pairs)
                    row["walked_later"] = sum(wb and (not wa or y < x) for (x, wa), (y, wb) in pairs)
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- over learning time


def window_pairs(runs: list[Run], windows: tuple[tuple[float, float], ...]) -> dict[int, tuple[dict, dict]]:
    """``{seed: (first window, second window)}``: the walking test runs' performance
    (:func:`~metawalker.report.analysis.window_performance`) of the runs that walk in both."""
    out = {}
    for run in runs:
        walk = [r for r in run.curve if r["footsteps"] >= run.max_footsteps]
        a, b = (window_performance(walk, lo, hi, run.max_footsteps) for lo, hi in windows)
        if a["speed"] is not None and b["speed"] is not None:
            out[run.seed] = (a, b)
    return out


def window_changes(runs: list[Run], windows: tuple[tuple[float, float], ...]) -> dict[int, dict[str, float]]:
    """``{seed: {measure: relative change from the first window to the second}}`` of the runs that
    walk in both windows (a measure missing where either window has none, or the first is 0)."""
    return {
        seed: {key: b[key] / a[key] - 1.0 for key, _ in WINDOW_MEASURES if _comparable(a[key], b[key])}
        for seed, (a, b) in window_pairs(runs, windows).items()
    }


def _comparable(first: float | None, second: float | None) -> bool:
    """Whether a relative change from ``first`` to ``second`` exists (both measured, ``first`` not 0)."""
    return first is not None and second is not None and first != 0


def window_rows(
    experiments: dict[str, list[Run]], baseline: str, windows: tuple[tuple[float, float], ...]
) -> list[dict[str, Any]]:
    """One row per learning experiment, problem and measure: the seeds that walk in both windows,
    the mean in each, the relative change ``[estimate, low, high]`` and (not the baseline) the
    change minus the baseline's over the seeds that walk in both windows of both."""
    rows = []
    for name, runs in experiments.items():
        learned = [r for r in runs if r.kind == "learn"]
        for problem in sorted({r.problem for r in learned}):
            own = [r for r in learned if r.problem == problem]
            pairs = list(window_pairs(own, windows).values())
            change = window_changes(own, windows)
            base = window_changes(
                [r for r in experiments.get(baseline, []) if r.kind == "learn" and r.problem == problem],
                windows,
            )
            for key, label in WINDOW_MEASURES:
                both = [(a[key], b[key]) for a, b in pairs if _comparable(a[key], b[key])]
                row: dict[str, Any] = {
                    "experiment": name,
                    "problem": problem,
                    "measure": label,
                    "seeds": len(both),
                    "runs": len(own),
                    "first": float(np.mean([x for x, _ in both])) if both else None,
                    "second": float(np.mean([y for _, y in both])) if both else None,
                    "change": _triple(bootstrap_interval([y / x - 1.0 for x, y in both])),
                }
                if name != baseline:
                    seeds = [
                        s for s in sorted(set(change) & set(base)) if key in change[s] and key in base[s]
                    ]
                    diff = [change[s][key] - base[s][key] for s in seeds]
                    row["against_baseline"] = _triple(bootstrap_interval(diff))
                    row["paired_seeds"] = len(seeds)
                rows.append(row)
    return rows


# --------------------------------------------------------------------------- robustness


def robustness_rows(
    out: Path, experiments: dict[str, list[Run]], baseline: str, verdict_floors: dict[str, int]
) -> list[dict[str, Any]]:
    """Rows per robustness experiment and tile height: the learned walkers' mean success
    ``[estimate, low, high]`` on the runs' own evaluation floors (``judged_on`` ``"own"``), and
    on the experiment's verdict floors where the folder keeps every walker's outcomes there
    (``"verdict"``); and (not the baseline) the difference from the baseline's row of the same
    kind over the seeds both have and the floors both were tested on (the first
    ``paired_floors`` of the same evaluation seed), or ``not_paired``. On the runs' own floors the
    intervals resample seeds (each seed's success rate); on verdict floors, seeds and floors."""
    tested: dict[tuple[str, str], dict[float, tuple[int, dict[int, np.ndarray]]]] = {}
    for name, runs in experiments.items():
        own: dict[float, dict[int, np.ndarray]] = defaultdict(dict)
        more: dict[float, dict[int, np.ndarray]] = defaultdict(dict)
        seeds_of: dict[float, int] = {}
        for run in runs:
            if run.kind == "pd_eval" or run.evaluation is None:
                continue
            height = float(run.evaluation["height_cm"])
            seeds_of[height] = int(run.evaluation["eval_seed"])
            own[height][run.seed] = floor_outcomes(run.evaluation, run.max_footsteps)
            n = verdict_floors.get(name, 0)
            if n and (kept := kept_outcomes(out, run.run_id, n)) is not None:
                more[height][run.seed] = floor_outcomes(kept, run.max_footsteps)
        tested[name, "own"] = {h: (seeds_of[h], walkers) for h, walkers in own.items()}
        tested[name, "verdict"] = {
            h: (seeds_of[h], more[h])
            for h, walkers in own.items()
            if more[h] and set(more[h]) == set(walkers)
        }
    rows = []
    for (name, judged), by_height in tested.items():
        on_more = judged == "verdict"
        for height, (eval_seed, walkers) in sorted(by_height.items()):
            floors = min(hits.size for hits in walkers.values())
            mat = np.array([walkers[s][:floors] for s in sorted(walkers)], dtype=float)
            row: dict[str, Any] = {
                "experiment": name,
                "judged_on": judged,
                "height_cm": height,
                "seeds": len(walkers),
                "floors": floors,
                "eval_seed": eval_seed,
                "learned": _triple(_mean_interval(mat, on_more)),
            }
            base = tested.get((baseline, judged), {}).get(height)
            if name != baseline and base is not None:
                b_seed, b_walkers = base
                paired = sorted(set(walkers) & set(b_walkers))
                if b_seed != eval_seed:
                    row["not_paired"] = f"other floors (eval seed {eval_seed}, the baseline's {b_seed})"
                elif paired:
                    n = min(floors, *(hits.size for hits in b_walkers.values()))
                    diff = np.array([walkers[s][:n] - b_walkers[s][:n] for s in paired], dtype=float)
                    row["against_baseline"] = _triple(_mean_interval(diff, on_more))
                    row["paired_seeds"] = len(paired)
                    row["paired_floors"] = n
            rows.append(row)
    return rows


def _mean_interval(outcomes: np.ndarray, floors_too: bool) -> Any:
    """The mean of walkers x floors outcomes with a 95 % bootstrap over the walkers (their success
    rates), or over walkers and floors (``floors_too``)."""
    if floors_too:
        return two_way_bootstrap_interval(outcomes)
    return bootstrap_interval(list(outcomes.mean(axis=1)))


def check_baseline(out: Path, manifest: dict[str, Any], settings: AgainstSettings) -> str:
    """The kind of the baseline experiment; ``ValueError`` (what to do) when the folder has no such
    experiment, it is of a kind that is not paired, or ``windows`` are given for a robustness one."""
    kinds = {e["name"]: e["kind"] for e in manifest["experiments"]}
    if settings.baseline not in kinds:
        raise ValueError(
            f"--baseline {settings.baseline}: no such experiment in {out / 'manifest.json'} "
            f"(those: {', '.join(kinds)})"
        )
    kind = kinds[settings.baseline]
    if kind not in ("learning", "robustness"):
        raise ValueError(
            f"--baseline {settings.baseline}: a {kind} experiment; pair learning or robustness ones"
        )
    if settings.windows is not None and kind != "learning":
        raise ValueError(
            f"--windows: compare learning experiments; {settings.baseline} is a {kind} experiment"
        )
    return kind


def against_baseline(
    out: Path,
    manifest: dict[str, Any],
    settings: AgainstSettings,
    corrupt: dict[str, list[str]],
    verdict_floors: dict[str, int],
) -> dict[str, list[dict[str, Any]]]:
    """The section's tables for results folder ``out``: ``learning_speed``, ``windows`` (with
    ``settings.windows``) and ``robustness`` rows of the experiments of the baseline's kind
    (:func:`check_baseline`'s ``ValueError`` first)."""
    experiments = manifest["experiments"]
    kind = check_baseline(out, manifest, settings)
    runs = {
        e["name"]: load_runs(out, [r for r in e["run_ids"] if r not in corrupt])
        for e in experiments
        if e["kind"] == kind
    }
    if kind == "learning":
        tables = {"learning_speed": learning_speed_rows(runs, settings.baseline)}
        if settings.windows is not None:
            tables["windows"] = window_rows(runs, settings.baseline, settings.windows)
        return tables
    return {"robustness": robustness_rows(out, runs, settings.baseline, verdict_floors)}


__all__ = [
    "WINDOW_MEASURES",
    "AgainstSettings",
    "against_baseline",
    "check_baseline",
    "first_walks",
    "learning_speed_rows",
    "paired_median_difference",
    "robustness_rows",
    "window_changes",
    "window_pairs",
    "window_rows",
]
