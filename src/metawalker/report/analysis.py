"""Turn finished runs into the paper's tables: Table II, learning speed, ranking,
robustness, adaptivity and convergence. Pure functions of loaded run data.

Definitions *[choice]* (documented in ``docs/experiments.md``):

* A test run **walks** when it reaches its run's own footstep limit
  (``max_footsteps`` of the run's config: the paper's 16 unless the run set
  another, e.g. 64), whatever ended it; :attr:`Run.max_footsteps`.
* A run has **converged** when its final test run walks.
* A converged run's **speed** and **cost of transport** are the means over its
  walking test runs in the last quarter of its learning time (the learned gait,
  not one lucky test run).
* **Learning speed** is ``first_walk_minutes``: learning time at the first test
  run that walks; a run that never walks is a failure.
* A controller **copes** with a floor height when it walks 16 footsteps on at
  least half of the evaluation floors.
* The **download candidates** of a problem are its best ``transfer_top``
  converged walkers on the nominal ranking, reordered by their success under
  the transfer mix (ties keep the nominal order).
"""

from __future__ import annotations

import csv
import statistics
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.experiments.floors import floor_outcomes
from metawalker.experiments.transfer import walked_all
from metawalker.io.files import read_json
from metawalker.report.stats import (
    Interval,
    bootstrap_interval,
    kendall_tau,
    two_way_bootstrap_interval,
    wilson_interval,
)
from metawalker.runs import read_curve_row
from metawalker.task.spec import EpisodeSpec

DEFAULT_MAX_FOOTSTEPS = EpisodeSpec.max_footsteps
"""The footstep limit of a run whose config does not name one (the paper's 16)."""
STEADY_FRACTION = 0.25
COPES_RATE = 0.5


@dataclass
class Run:
    """A finished run as the report sees it."""

    run_id: str
    task: dict[str, Any]
    summary: dict[str, Any] | None
    curve: list[dict[str, Any]] = field(default_factory=list)
    evaluation: dict[str, Any] | None = None
    folder: Path | None = None

    @property
    def kind(self) -> str:
        """Task kind."""
        return self.task["kind"]

    @property
    def config(self) -> dict[str, Any]:
        """The run config (a dict)."""
        return self.task["config"]

    @property
    def problem(self) -> str:
        """Optimization problem."""
        return self.config["problem"]

    @property
    def seed(self) -> int:
        """Seed."""
        return int(self.config["seed"])

    @property
    def max_footsteps(self) -> int:
        """The run's own footstep limit: a test run that reaches it walks."""
        return int(self.config.get("max_footsteps", DEFAULT_MAX_FOOTSTEPS))


def read_curve(path: Path) -> list[dict[str, Any]]:
    """``curve.csv`` as a list of typed rows."""
    rows = []
    try:
        with open(path, newline="") as fh:
            for r in csv.DictReader(fh):
                rows.append(read_curve_row(r))
    except (OSError, UnicodeDecodeError, KeyError, TypeError, ValueError, csv.Error) as exc:
        raise ValueError(f"{path}: not a readable learning curve ({type(exc).__name__}: {exc})") from None
    return rows


def load_run(folder: Path) -> Run:
    """Load a finished run folder."""

    def optional_json(name: str) -> Any:
        path = folder / name
        return read_json(path) if path.is_file() else None

    curve = read_curve(folder / "curve.csv") if (folder / "curve.csv").is_file() else []
    return Run(
        folder.name,
        optional_json("task.json"),
        optional_json("summary.json"),
        curve,
        optional_json("evaluation.json"),
        folder,
    )


def load_runs(root: Path, run_ids: Iterable[str]) -> list[Run]:
    """The finished runs among ``run_ids`` (missing ones are skipped)."""
    out = []
    for rid in run_ids:
        folder = root / "runs" / rid
        if (folder / "task.json").is_file():
            out.append(load_run(folder))
    return out


def manifest_experiments(
    out: Path, kind: str | None = None, names: Iterable[str] = ()
) -> list[dict[str, Any]]:
    """The experiments a results folder's ``manifest.json`` lists (of ``kind`` if given; those named
    in ``names`` if any); ``ValueError`` with what to do when there is no such folder, manifest or
    experiment."""
    path = Path(out) / "manifest.json"
    what = f"{kind} experiment" if kind else "experiment"
    if not path.is_file():
        raise ValueError(f"{path}: no such file (a folder written by metawalker sweep or reproduce)")
    try:
        listed = read_json(path)["experiments"]
        experiments = [e for e in listed if kind is None or e["kind"] == kind]
        have = [e["name"] for e in experiments]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a sweep's manifest ({exc}); sweep into the folder again") from None
    if not experiments:
        raise ValueError(f"{path}: no {what}")
    for name in names:
        if name not in have:
            raise ValueError(f"no {what} {name!r} in {path}: {sorted(have)}")
    wanted = set(names)
    return [e for e in experiments if not wanted or e["name"] in wanted]


def _ci(interval: Interval | None) -> list[float] | None:
    """An interval as ``[low, high, n]`` for results.json (``None`` without data)."""
    return None if interval is None else [interval.low, interval.high, interval.n]


# --------------------------------------------------------------------------- per run
def converged(run: Run) -> bool:
    """The final test run walked: it reached the run's footstep limit."""
    return bool(run.curve) and run.curve[-1]["footsteps"] >= run.max_footsteps


def steady_tests(run: Run) -> list[dict[str, Any]]:
    """Walking test runs in the last quarter of the run's learning time."""
    if not run.curve:
        return []
    end = run.curve[-1]["learning_time_min"]
    start = run.curve[0]["learning_time_min"]
    cut = end - STEADY_FRACTION * (end - start)
    full = run.max_footsteps
    return [r for r in run.curve if r["learning_time_min"] >= cut and r["footsteps"] >= full]


def gait_measures(run: Run) -> dict[str, float | None]:
    """Speed, cost of transport and return of a run's learned gait (means of its steady tests)."""
    tests = steady_tests(run)
    if not tests:
        return {"speed": None, "cot": None, "cot_positive": None, "return": None, "tests": 0}
    cots = [r["cost_of_transport"] for r in tests if r["cost_of_transport"] is not None]
    positive = [r["positive_work_cot"] for r in tests if r.get("positive_work_cot") is not None]
    return {
        "speed": statistics.fmean(r["hip_speed_mps"] for r in tests),
        "cot": statistics.fmean(cots) if cots else None,
        "cot_positive": statistics.fmean(positive) if positive else None,
        "return": statistics.fmean(r["return"] for r in tests),
        "tests": len(tests),
    }


# --------------------------------------------------------------------------- Table II
def table2_row(runs: list[Run]) -> dict[str, Any]:
    """Average and best speed and CoT over the converged runs of one problem."""
    conv = [r for r in runs if converged(r)]
    measures = [gait_measures(r) for r in conv]
    speeds = [m["speed"] for m in measures if m["speed"] is not None]
    cots = [m["cot"] for m in measures if m["cot"] is not None]
    positive = [m["cot_positive"] for m in measures if m["cot_positive"] is not None]
    return {
        "converged_ci": _ci(wilson_interval(len(conv), len(runs))),
        "avg_speed_ci": _ci(bootstrap_interval(speeds)),
        "avg_cot_ci": _ci(bootstrap_interval(cots)),
        "seeds": len(runs),
        "converged": len(conv),
        "failures": len(runs) - len(conv),
        "avg_speed": statistics.fmean(speeds) if speeds else None,
        "max_speed": max(speeds) if speeds else None,
        "avg_cot": statistics.fmean(cots) if cots else None,
        "min_cot": min(cots) if cots else None,
        "avg_cot_positive": statistics.fmean(positive) if positive else None,
        "min_cot_positive": min(positive) if positive else None,
    }


# --------------------------------------------------------------------------- learning speed
def learning_speed(runs: list[Run]) -> dict[str, Any]:
    """Minutes to the first 16-footstep test run: median, quartiles, range, failures."""
    firsts = sorted(
        r.summary["first_walk_minutes"]
        for r in runs
        if r.summary and r.summary.get("first_walk_minutes") is not None
    )
    out: dict[str, Any] = {"runs": len(runs), "walked": len(firsts), "failures": len(runs) - len(firsts)}
    if firsts:
        q = np.percentile(firsts, [25, 50, 75])
        out |= {
            "median": float(q[1]),
            "q1": float(q[0]),
            "q3": float(q[2]),
            "min": firsts[0],
            "max": firsts[-1],
            "under_3": sum(f < 3 for f in firsts),
            "under_30": sum(f < 30 for f in firsts),
        }
    return out


# --------------------------------------------------------------------------- ranking
OBJECTIVES = {
    "speed": ("speed", True),
    "cot": ("cot", False),
    "speed_cot": ("return", True),
    "walk": ("return", True),
}
"""What each problem's walkers are ranked on: (measure, higher is better)."""


def ranking(runs: list[Run]) -> list[dict[str, Any]]:
    """Converged runs of one problem, best first, on the problem's objective."""
    if not runs:
        return []
    key, higher = OBJECTIVES[runs[0].problem]
    rows = []
    for r in runs:
        if not converged(r):
            continue
        m = gait_measures(r)
        if m[key] is None:
            continue
        rows.append(
            {
                "run_id": r.run_id,
                "seed": r.seed,
                "problem": r.problem,
                **m,
                "first_walk_minutes": r.summary.get("first_walk_minutes") if r.summary else None,
            }
        )
    rows.sort(key=lambda row: row[key], reverse=higher)
    for i, row in enumerate(rows, 1):
        row["rank"] = i
        row["objective"] = key
    return rows


def candidates(runs: list[Run], top: int) -> dict[str, list[dict[str, Any]]]:
    """The best ``top`` converged walkers of each problem on the nominal ranking."""
    groups: dict[str, list[Run]] = {}
    for r in runs:
        groups.setdefault(r.problem, []).append(r)
    return {p: ranking(group)[:top] for p, group in groups.items() if top > 0}


def download_order(ranked: list[dict[str, Any]], evaluations: list[dict[str, Any] | None]) -> dict[str, Any]:
    """Candidates (nominal ranking rows) reordered by success under the mix (``evaluations``, same order).

    A candidate whose evaluation has a long walk (:func:`metawalker.experiments.transfer.long_walk`)
    that ended before its time comes after every one that walked all of it, whatever its
    success under the mix: on the robot a walker must keep walking past the test runs' 16
    footsteps. Returns the rows (``download_rank``, ``nominal_rank``, the mix's successes,
    rate and Wilson interval, speed and CoT of the successes, the long walk's footsteps and
    seconds), Kendall's tau-b between the nominal order and the mix success, and whether the
    nominal first is also first (``None`` when a candidate has no evaluation).
    """
    rows = []
    for r, ev in zip(ranked, evaluations, strict=True):
        mix = None if ev is None else next((c for c in ev["conditions"] if c["condition"] == "mix"), None)
        row = {
            "run_id": r["run_id"],
            "seed": r["seed"],
            "nominal_rank": r["rank"],
            "speed": r["speed"],
            "cot": r["cot"],
        }
        if mix is not None:
            ci = wilson_interval(mix["successes"], mix["episodes"])
            row |= {
                "mix_successes": mix["successes"],
                "mix_episodes": mix["episodes"],
                "mix_success": mix["success_rate"],
                "mix_success_ci": _ci(ci),
                "mix_speed": mix["speed_mps"],
                "mix_cot": mix["cost_of_transport"],
            }
        walk = None if ev is None else ev.get("long_walk")
        if walk is not None:
            row |= {
                "long_walk_footsteps": walk["footsteps"],
                "long_walk_time_s": walk["time_s"],
                "long_walk_seconds": walk["seconds"],
                "long_walk_all": walked_all(walk),
                "long_walk_ended_by": walk["ended_by"],
            }
        rows.append(row)
    complete = all("mix_success" in row for row in rows)
    # Without any long walk the mix alone orders; with some, a missing one has not shown it walks.
    walked_unknown = not any("long_walk_all" in row for row in rows)
    if complete:
        rows.sort(
            key=lambda row: (
                not row.get("long_walk_all", walked_unknown),
                -row["mix_success"],
                row["nominal_rank"],
            )
        )
    for i, row in enumerate(rows, 1):
        row["download_rank"] = i if complete else None
    tau = first_agrees = None
    if complete and len(rows) >= 2:
        tau = kendall_tau([-row["nominal_rank"] for row in rows], [row["mix_success"] for row in rows])
        best = max(row["mix_success"] for row in rows)
        first = next(row for row in rows if row["nominal_rank"] == 1)
        first_agrees = first["mix_success"] == best
    return {"rows": rows, "complete": complete, "kendall_tau": tau, "nominal_first_is_best": first_agrees}


# --------------------------------------------------------------------------- curves
def resample(run: Run, grid: np.ndarray, key: str, walking_only: bool = False) -> np.ndarray:
    """A run's test-run measure on a time grid (min), holding the latest test's value."""
    out = np.full(grid.shape, np.nan)
    if not run.curve:
        return out
    times = np.array([r["learning_time_min"] for r in run.curve])
    vals = []
    for r in run.curve:
        v = r[key]
        if v is None or (walking_only and r["footsteps"] < run.max_footsteps):
            v = np.nan
        vals.append(float(v))
    idx = np.searchsorted(times, grid, side="right") - 1
    ok = idx >= 0
    out[ok] = np.array(vals)[idx[ok]]
    return out


def mean_curve(
    runs: list[Run],
    grid: np.ndarray,
    key: str,
    walking_only: bool = False,
) -> dict[str, np.ndarray]:
    """Mean, 25th and 75th percentile over runs of a resampled test measure."""
    if not runs:
        nan = np.full(grid.shape, np.nan)
        return {"mean": nan, "q1": nan, "q3": nan, "n": np.zeros(grid.shape)}
    m = np.vstack([resample(r, grid, key, walking_only) for r in runs])
    n = np.sum(np.isfinite(m), axis=0)
    mean = np.full(grid.shape, np.nan)
    q1 = np.full(grid.shape, np.nan)
    q3 = np.full(grid.shape, np.nan)
    for j in range(grid.size):
        col = m[:, j][np.isfinite(m[:, j])]
        if col.size:
            mean[j] = col.mean()
            q1[j], q3[j] = np.percentile(col, [25, 75])
    return {"mean": mean, "q1": q1, "q3": q3, "n": n}


# --------------------------------------------------------------------------- robustness
def versus_pd(row: dict[str, Any]) -> str:
    """The learned walkers' mean success at one height against the PD's, by their 95 % intervals.

    ``better`` (the learned interval lies wholly above the PD's), ``worse``
    (wholly below), ``overlap``, or ``undecided`` (no PD evaluation, or fewer
    than :data:`MIN_VERDICT_N` learned seeds). ``row`` is a row of :func:`robustness`:
    judged on its ``verdict_floors`` when it has them, else on the runs' own floors.
    """
    judged = row.get("verdict_floors") or row
    ci, pd_ci = judged.get("learned_mean_ci"), judged.get("pd_ci")
    if ci is None or pd_ci is None or ci[2] < MIN_VERDICT_N:
        return "undecided"
    return intervals_order((ci[0], ci[1]), (pd_ci[0], pd_ci[1]))


def intervals_order(ours: tuple[float, float], theirs: tuple[float, float]) -> str:
    """Two intervals (low, high): ``better`` when ours lies wholly above theirs, ``worse`` when
    wholly below, else ``overlap``."""
    if ours[0] > theirs[1]:
        return "better"
    if ours[1] < theirs[0]:
        return "worse"
    return "overlap"


def _on_verdict_floors(runs: list[Run], retests: dict[str, dict[str, Any]]) -> dict[str, Any] | None:
    """One height's learned walkers and PD on their verdict floors (``retests``: outcomes per run id),
    or ``None`` unless every run of the height has them, on the same floors, and some are learned.

    Learned: the mean success with a bootstrap that resamples seeds and floors independently;
    PD: Wilson over its floors; learned - PD: the same bootstrap, paired on the floors."""
    kept = [retests.get(r.run_id) for r in runs]
    if not runs or any(k is None for k in kept) or len({(k["floors"], k["eval_seed"]) for k in kept}) != 1:
        return None
    hits = [
        (r.kind, floor_outcomes(k, int(r.config["max_footsteps"]))) for r, k in zip(runs, kept, strict=True)
    ]
    learned = [h for kind, h in hits if kind != "pd_eval"]
    pd = [h for kind, h in hits if kind == "pd_eval"]
    if not learned:
        return None
    mat = np.array(learned)
    both = two_way_bootstrap_interval(mat)
    out: dict[str, Any] = {
        "floors": int(kept[0]["floors"]),
        "eval_seed": int(kept[0]["eval_seed"]),
        "learned_mean": both.estimate,
        "learned_mean_ci": _ci(both),
        "pd": None,
        "pd_ci": None,
        "learned_minus_pd": None,
        "learned_minus_pd_ci": None,
    }
    if pd:
        wins = int(pd[0].sum())
        diff = two_way_bootstrap_interval(mat, pd[0])
        out |= {
            "pd": wins / pd[0].size,
            "pd_counts": (wins, int(pd[0].size)),
            "pd_ci": _ci(wilson_interval(wins, int(pd[0].size))),
            "learned_minus_pd": diff.estimate,
            "learned_minus_pd_ci": _ci(diff),
        }
    return out


def robustness(runs: list[Run], retests: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Success rates of learned walkers and of the PD controller per tile height.

    ``retests``: the runs' outcomes on their experiment's verdict floors, by run id
    (:func:`metawalker.experiments.floors.kept_outcomes`); a height whose runs all have them
    gets ``verdict_floors`` (:func:`_on_verdict_floors`), and its verdict is judged on them."""
    by_height: dict[float, dict[str, Any]] = {}
    runs_at: dict[float, list[Run]] = {}
    for r in runs:
        if r.evaluation is None:
            continue
        h = float(r.evaluation["height_cm"])
        runs_at.setdefault(h, []).append(r)
        row = by_height.setdefault(
            h, {"height_cm": h, "learned": [], "pd": None, "learned_walked": 0, "learned_runs": 0}
        )
        if r.kind == "pd_eval":
            row["pd"] = r.evaluation["success_rate"]
            row["pd_counts"] = (int(r.evaluation["successes"]), int(r.evaluation["floors"]))
        else:
            row["learned"].append(r.evaluation["success_rate"])
            row["learned_runs"] += 1
            row["learned_walked"] += int(bool(r.summary and r.summary.get("first_walk_minutes") is not None))
    rows = []
    for h in sorted(by_height):
        row = by_height[h]
        rates = row["learned"]
        row["floors"] = max(len(r.evaluation["runs"]) for r in runs_at[h])
        row["learned_mean"] = statistics.fmean(rates) if rates else None
        row["learned_mean_ci"] = _ci(bootstrap_interval(rates))
        row["learned_best"] = max(rates) if rates else None
        row["pd_ci"] = _ci(wilson_interval(*row["pd_counts"])) if row.get("pd_counts") else None
        row["verdict_floors"] = _on_verdict_floors(runs_at[h], retests) if retests else None
        row["versus_pd"] = versus_pd(row)
        rows.append(row)

    def largest(key: str) -> float | None:
        judged = [(row["height_cm"], (row["verdict_floors"] or row)[key]) for row in rows]
        ok = [h for h, value in judged if value is not None and value >= COPES_RATE]
        return max(ok) if ok else None

    return {
        "rows": rows,
        "learned_copes_cm": largest("learned_mean"),
        "pd_copes_cm": largest("pd"),
        "threshold": COPES_RATE,
    }


# --------------------------------------------------------------------------- adaptivity
def adaptivity(run: Run, change_min: float, window_min: float = 5.0) -> dict[str, Any]:
    """Level before the ramp, the drop after it, and the time to recover (min after the change)."""
    before = [r for r in run.curve if change_min - window_min <= r["learning_time_min"] < change_min]
    after = [r for r in run.curve if r["learning_time_min"] >= change_min]
    out: dict[str, Any] = {
        "run_id": run.run_id,
        "seed": run.seed,
        "before_footsteps": None,
        "before_return": None,
        "after_min_footsteps": None,
        "after_min_return": None,
        "recovery_min": None,
        "walked_before": False,
    }
    if not before or not after:
        return out
    level = statistics.fmean(r["footsteps"] for r in before)
    level_ret = statistics.fmean(r["return"] for r in before)
    early = [r for r in after if r["learning_time_min"] < change_min + window_min] or after[:1]
    out |= {
        "before_footsteps": level,
        "before_return": level_ret,
        "after_min_footsteps": min(r["footsteps"] for r in early),
        "after_min_return": min(r["return"] for r in early),
        "walked_before": level >= run.max_footsteps - 1e-9,
    }
    if out["after_min_footsteps"] >= level - 1e-9:
        out["recovery_min"] = 0.0  # no drop
        return out
    first_drop = next(k for k, r in enumerate(after) if r["footsteps"] < level - 1e-9)
    for r in after[first_drop:]:
        if r["footsteps"] >= level - 1e-9:
            out["recovery_min"] = r["learning_time_min"] - change_min
            break
    return out


# --------------------------------------------------------------------------- convergence
ONE_HOUR_WINDOW_MIN = (45.0, 60.0)
"""The tests that give a long run's "1 h" performance: those of its 45th to 60th minute."""
DRIFT_TOLERANCE = 0.02
"""A long run shows no drift when its last quarter is within 2 % of its 1 h speed and CoT."""


def window_performance(
    curve: list[dict], lo: float, hi: float, max_footsteps: int = DEFAULT_MAX_FOOTSTEPS
) -> dict[str, Any]:
    """Test-run performance between ``lo`` and ``hi`` minutes of learning (inclusive); a test
    run walks when it reaches ``max_footsteps`` (its run's :attr:`Run.max_footsteps`)."""
    rows = [r for r in curve if lo <= r["learning_time_min"] <= hi]
    walk = [r for r in rows if r["footsteps"] >= max_footsteps]
    cots = [r["cost_of_transport"] for r in walk if r["cost_of_transport"] is not None]
    timed = [r for r in walk if r.get("test_time_s") is not None]
    steps = [r["hip_speed_mps"] * r["test_time_s"] / r["footsteps"] for r in timed]
    return {
        "from_min": lo,
        "to_min": hi,
        "tests": len(rows),
        "walking_fraction": len(walk) / len(rows) if rows else None,
        "speed": statistics.fmean(r["hip_speed_mps"] for r in walk) if walk else None,
        "cot": statistics.fmean(cots) if cots else None,
        "step_m": statistics.fmean(steps) if steps else None,
        "return": statistics.fmean(r["return"] for r in rows) if rows else None,
    }


def _change(new: float | None, old: float | None) -> float | None:
    return None if new is None or old is None or old == 0 else new / old - 1.0


def convergence(run: Run) -> dict[str, Any]:
    """Performance in successive quarters of a long run, and its drift from the 1 h value.

    ``drift`` compares the last quarter's walking test runs with those of the
    45th-60th minute (the end of a Table II run): relative change of mean speed
    and CoT, and whether both are within :data:`DRIFT_TOLERANCE`; and the
    relative change of the distance per footstep (hip distance of a walking test
    over its footsteps, m), which says whether the gait itself changed.
    """
    if not run.curve:
        return {"run_id": run.run_id, "quarters": []}
    end = run.curve[-1]["learning_time_min"]
    full = run.max_footsteps
    quarters = [window_performance(run.curve, end * k / 4, end * (k + 1) / 4, full) for k in range(4)]
    out: dict[str, Any] = {
        "run_id": run.run_id,
        "problem": run.problem,
        "hours": end / 60.0,
        "quarters": quarters,
    }
    if end >= 4 * ONE_HOUR_WINDOW_MIN[1]:
        hour = window_performance(run.curve, *ONE_HOUR_WINDOW_MIN, full)
        last = quarters[-1]
        speed, cot = _change(last["speed"], hour["speed"]), _change(last["cot"], hour["cot"])
        out["one_hour"] = hour
        out["drift"] = {
            "speed": speed,
            "cot": cot,
            "within_tolerance": None
            if speed is None or cot is None
            else abs(speed) <= DRIFT_TOLERANCE and abs(cot) <= DRIFT_TOLERANCE,
            "tolerance": DRIFT_TOLERANCE,
            "step": _change(last["step_m"], hour["step_m"]),
        }
    return out


def drift_summary(convergences: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per problem, the drift of :func:`convergence` over its seeds: n, and the mean
    relative change of speed and of CoT with a bootstrap 95 % interval (``step``: the
    same for the distance per footstep, None when a run's curve has no test times).

    ``verdict``: *no drift* when both intervals lie within :data:`DRIFT_TOLERANCE`,
    *drifts* when either lies wholly outside it, otherwise (and below
    :data:`MIN_VERDICT_N` seeds) *undecided*.
    """
    by_problem: dict[str, list[dict[str, Any]]] = {}
    for c in convergences:
        d = c.get("drift")
        if d and d["speed"] is not None and d["cot"] is not None:
            by_problem.setdefault(c["problem"], []).append(d)
    out = {}
    for problem, drifts in by_problem.items():
        speed = bootstrap_interval([d["speed"] for d in drifts])
        cot = bootstrap_interval([d["cot"] for d in drifts])
        steps = [d["step"] for d in drifts]
        step = None if None in steps else bootstrap_interval(steps)
        tol = DRIFT_TOLERANCE
        if len(drifts) < MIN_VERDICT_N:
            verdict = "undecided"
        elif all(-tol <= ci.low and ci.high <= tol for ci in (speed, cot)):
            verdict = "no drift"
        elif any(ci.high < -tol or ci.low > tol for ci in (speed, cot)):
            verdict = "drifts"
        else:
            verdict = "undecided"
        out[problem] = {"n": len(drifts), "speed": speed, "cot": cot, "step": step, "verdict": verdict}
    return out


# --------------------------------------------------------------------------- the paper's claims
MIN_VERDICT_N = 5
"""Fewer runs than this give no verdict on a claim (an interval over 1-4 seeds says little)."""


def claims(
    results: dict[str, Any], paper_table: dict[str, tuple[float, ...]], robust_cm: float
) -> list[dict]:
    """Which of the paper's claims hold, fail or are undecided on these results.

    A Table II average *holds* when the paper's value lies in our 95 % interval
    and *fails* when it lies outside; the converged share likewise (Wilson
    interval against the paper's 50/50 or 49/50). Robustness: learning *copes*
    with a height when the interval of its mean success lies above 0.5, and
    beats the PD there when the two intervals do not overlap (undecided when
    they do). Every claim is undecided on fewer than :data:`MIN_VERDICT_N` runs.
    """
    out: list[dict[str, Any]] = []

    def verdict(ci: list[float] | None, value: float) -> str:
        if ci is None or ci[2] < MIN_VERDICT_N:
            return "undecided"
        return "holds" if ci[0] <= value <= ci[1] else "fails"

    paper_converged = {"speed": 1.0, "cot": 0.98, "speed_cot": 1.0}
    for problem, row in results.get("table2", {}).items():
        p = paper_table.get(problem)
        if p is None:
            continue
        for key, value, what in (("avg_speed", p[0], "average speed"), ("avg_cot", p[2], "average CoT")):
            ci = row.get(f"{key}_ci")
            out.append(
                {
                    "claim": f"Table II, {problem}: {what} {value:g}",
                    "ours": row.get(key),
                    "ci": ci,
                    "verdict": verdict(ci, value),
                }
            )
        share = paper_converged[problem]
        ci = row.get("converged_ci")
        out.append(
            {
                "claim": f"{problem}: {share:.0%} of the runs converge",
                "ours": row["converged"] / max(row["seeds"], 1),
                "ci": ci,
                "verdict": verdict(ci, share),
            }
        )
    rob = results.get("robustness")
    if rob and rob.get("rows"):
        at = [r for r in rob["rows"] if abs(r["height_cm"] - robust_cm) < 1e-9]
        if at:
            r = at[0]
            judged = r.get("verdict_floors") or r
            ci, pd_ci = judged.get("learned_mean_ci"), judged.get("pd_ci")
            if ci is None or ci[2] < MIN_VERDICT_N:
                copes = "undecided"
            else:
                copes = "holds" if ci[0] >= COPES_RATE else ("fails" if ci[1] < COPES_RATE else "undecided")
            out.append(
                {
                    "claim": f"learning copes with {robust_cm:g} cm tiles",
                    "ours": judged["learned_mean"],
                    "ci": ci,
                    "verdict": copes,
                }
            )
            better = {"better": "holds", "worse": "fails"}.get(versus_pd(r), "undecided")
            out.append(
                {
                    "claim": f"learning copes better than Meta's PD at {robust_cm:g} cm",
                    "ours": judged["learned_mean"],
                    "ci": ci,
                    "verdict": better,
                    "pd": judged["pd"],
                    "pd_ci": pd_ci,
                }
            )
    return out
