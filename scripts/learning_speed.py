"""Minutes to the first walk, per learning experiment, and against a baseline paired over seeds.

For every learning experiment of a results folder and each of its problems:
the seeds that walked (a 16-footstep test run; the run's footstep limit),
and the median over **all** seeds of the simulated learning minutes to the
first such test run, where a seed that never walked counts as its run's full
length (a lower bound of its time: the median and a difference are then
conservative, and the median itself a lower bound when half or more never
walked), with a 95 % bootstrap interval over the seeds::

    python scripts/learning_speed.py DIR [--baseline NAME] [--json]

With ``--baseline``, each other experiment's median minus the baseline's,
paired over the seeds both have (a bootstrap that resamples seeds, the same
ones for both), and in how many of those seeds it walked first (or walked
where the baseline never did) and later; experiments whose runs are not as
long as the baseline's are not paired.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.report.analysis import load_runs, manifest_experiments
from metawalker.report.stats import bootstrap_interval


def first_walks(out: Path, run_ids: list[str]) -> dict[str, dict[int, tuple[float, bool]]]:
    """``{problem: {seed: (minutes to the first walk or the run's length, walked)}}`` of the
    finished learning runs."""
    firsts: dict[str, dict[int, tuple[float, bool]]] = defaultdict(dict)
    for run in load_runs(out, run_ids):
        if run.kind == "learn" and run.summary is not None:
            minutes = run.summary.get("first_walk_minutes")
            walked = minutes is not None
            length = float(run.summary.get("learning_time_min", run.config["minutes"]))
            firsts[run.problem][run.seed] = (float(minutes) if walked else length, walked)
    return dict(firsts)


def _median(x: np.ndarray) -> float:
    return float(np.median(x))


def median_interval(minutes: list[float]) -> tuple[float, float, float]:
    """The median over seeds and its 95 % bootstrap interval."""
    ci = bootstrap_interval(minutes, _median)
    return ci.estimate, ci.low, ci.high


def paired_difference(a: list[float], b: list[float]) -> tuple[float, float, float]:
    """Median of ``a`` minus median of ``b`` (the same seeds, in order), with a 95 % bootstrap
    interval that resamples the seeds, the same for both."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)

    def diff(picks: np.ndarray) -> float:
        i = picks.astype(int)
        return float(np.median(x[i]) - np.median(y[i]))

    ci = bootstrap_interval(np.arange(x.size), diff)
    return ci.estimate, ci.low, ci.high


def _fmt(t: tuple[float, float, float], sign: str = "") -> str:
    return f"{t[0]:{sign}.1f} [{t[1]:{sign}.1f}, {t[2]:{sign}.1f}]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="a results folder (with manifest.json)")
    parser.add_argument("--baseline", help="the learning experiment to pair the others with")
    parser.add_argument("--json", action="store_true", help="one JSON object per experiment and problem")
    args = parser.parse_args()
    try:
        experiments = manifest_experiments(args.results, "learning")
        if args.baseline:
            manifest_experiments(args.results, "learning", [args.baseline])
    except ValueError as exc:
        parser.error(str(exc))
    walks = {e["name"]: first_walks(args.results, e["run_ids"]) for e in experiments}
    lengths_of = {
        e["name"]: {p: float(e["experiment"]["minutes"]) for p in e["experiment"]["problems"]}
        for e in experiments
    }
    if not any(walks.values()):
        parser.error(f"no finished learning runs in {args.results}")
    base = walks.get(args.baseline or "", {})
    for name, by_problem in walks.items():
        for problem, seeds in sorted(by_problem.items()):
            minutes = [seeds[s][0] for s in sorted(seeds)]
            row: dict[str, Any] = {
                "experiment": name,
                "problem": problem,
                "seeds": len(minutes),
                "walked": sum(seeds[s][1] for s in seeds),
                "median": median_interval(minutes),
            }
            paired = sorted(set(seeds) & set(base.get(problem, {})))
            lengths = {lengths_of[name][problem], lengths_of.get(args.baseline or "", {}).get(problem)}
            if name != args.baseline and paired and len(lengths) > 1:
                row["not_paired"] = "runs of other lengths than the baseline's: their never-walked differ"
            elif name != args.baseline and paired:
                a = [seeds[s] for s in paired]
                b = [base[problem][s] for s in paired]
                row["against_baseline"] = paired_difference([x for x, _ in a], [y for y, _ in b])
                row["paired_seeds"] = len(paired)
                row["walked_first"] = sum(
                    wa and (not wb or x < y) for (x, wa), (y, wb) in zip(a, b, strict=True)
                )
                row["walked_later"] = sum(
                    wb and (not wa or y < x) for (x, wa), (y, wb) in zip(a, b, strict=True)
                )
            if args.json:
                print(json.dumps(row))
                continue
            line = (
                f"{name}, {problem}: walked {row['walked']}/{row['seeds']}, "
                f"median minutes to the first walk {_fmt(row['median'])}"
            )
            if "not_paired" in row:
                line += f"; not paired with {args.baseline}: {row['not_paired']}"
            elif "against_baseline" in row:
                line += (
                    f"; against {args.baseline} ({row['paired_seeds']} seeds) "
                    f"{_fmt(row['against_baseline'], '+')}, first in {row['walked_first']}, "
                    f"later in {row['walked_later']}"
                )
            print(line)


if __name__ == "__main__":
    main()
