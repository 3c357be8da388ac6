"""How the learned gait changes between two windows of learning time, paired over seeds.

For every run of each experiment in a results folder (its manifest names the
runs), the walking test runs (16 footsteps) in each window give a mean hip
speed (m/s), cost of transport (motor work), distance per footstep (m) and test
return; the script prints both windows' means over the seeds that walk in both,
and the paired change with a 95 % bootstrap interval::

    python scripts/gait_over_time.py results/full --experiments fig5 --windows 20-30 50-60
    python scripts/gait_over_time.py DIR --windows 45-60 180-240   # the drift ablations
    python scripts/gait_over_time.py DIR --windows 20-30 135-180 --baseline drift_baseline

A change whose interval excludes 0 is a drift that the seeds agree on, where one
long run cannot tell it from noise. With ``--baseline NAME``, each other
experiment's change is also set against the baseline's, paired over the seeds
that walk in both windows in both experiments (the difference of the two
relative changes, in percentage points, with a 95 % bootstrap interval over
those seeds): whether one setting changes the drift.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from metawalker.report.analysis import load_runs, manifest_experiments, window_performance
from metawalker.report.stats import bootstrap_interval

MEASURES = (
    ("speed", "speed [m/s]"),
    ("cot", "CoT"),
    ("step_m", "m per footstep"),
    ("return", "walking test return"),
)


def _window(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a window is FROM-TO in minutes, e.g. 20-30") from None
    if not 0 <= lo < hi:
        raise argparse.ArgumentTypeError(f"{text!r}: needs 0 <= FROM < TO")
    return lo, hi


def window_pairs(runs: list, windows: list[tuple[float, float]]) -> dict[int, tuple[dict, dict]]:
    """``{seed: (first window, second window)}``: the walking test runs' performance
    (``window_performance``) of the runs that walk in both windows."""
    out = {}
    for run in runs:
        walk = [r for r in run.curve if r["footsteps"] >= run.max_footsteps]
        a, b = (window_performance(walk, lo, hi, run.max_footsteps) for lo, hi in windows)
        if a["speed"] is not None and b["speed"] is not None:
            out[run.seed] = (a, b)
    return out


def changes(runs: list, windows: list[tuple[float, float]]) -> dict[int, dict[str, float]]:
    """``{seed: {measure: relative change from the first window to the second}}`` of the runs
    that walk in both windows (a measure missing where either window has none)."""
    return {
        seed: {key: b[key] / a[key] - 1.0 for key, _ in MEASURES if a[key] is not None and b[key] is not None}
        for seed, (a, b) in window_pairs(runs, windows).items()
    }


def _against_baseline(own: dict[int, dict[str, float]], base: dict[int, dict[str, float]]) -> None:
    seeds = sorted(set(own) & set(base))
    print(f"  against the baseline, paired over {len(seeds)} seeds (percentage points):")
    for key, name in MEASURES:
        both = [(own[s][key], base[s][key]) for s in seeds if key in own[s] and key in base[s]]
        ci = bootstrap_interval([x - y for x, y in both])
        if ci is None:
            print(f"    {name}: no seeds walk in both")
            continue
        low, high = 100 * ci.low, 100 * ci.high
        print(f"    {name}: {100 * ci.estimate:+.1f} [{low:+.1f}, {high:+.1f}] (n = {len(both)})")


def _report(label: str, runs: list, windows: list[tuple[float, float]]) -> None:
    (a_lo, a_hi), (b_lo, b_hi) = windows
    pairs = list(window_pairs(runs, windows).values())
    windows_text = f"minutes {a_lo:g}-{a_hi:g} and {b_lo:g}-{b_hi:g}"
    print(f"{label}: {len(pairs)} of {len(runs)} seeds walk in {windows_text}")
    for key, name in MEASURES:
        both = [(a[key], b[key]) for a, b in pairs if a[key] is not None and b[key] is not None]
        ci = bootstrap_interval([y / x - 1.0 for x, y in both])
        if ci is None:
            print(f"  {name}: no walking tests")
            continue
        before = sum(x for x, _ in both) / len(both)
        after = sum(y for _, y in both) / len(both)
        print(
            f"  {name}: {before:.4g} -> {after:.4g}, change {100 * ci.estimate:+.1f} % "
            f"[{100 * ci.low:+.1f}, {100 * ci.high:+.1f}] (n = {len(both)})"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="a folder written by reproduce or sweep")
    parser.add_argument("--experiments", nargs="+", help="experiment names (default: all in the folder)")
    parser.add_argument("--windows", nargs=2, type=_window, default=[(20.0, 30.0), (50.0, 60.0)])
    parser.add_argument(
        "--baseline", help="the experiment to set the others' changes against, paired over seeds"
    )
    args = parser.parse_args()
    names = args.experiments or ()
    if args.baseline and names and args.baseline not in names:
        names = (*names, args.baseline)
    try:
        experiments = manifest_experiments(args.results, names=names)
    except ValueError as exc:
        parser.error(str(exc))
    learned = {
        exp["name"]: [r for r in load_runs(args.results, exp["run_ids"]) if r.kind == "learn"]
        for exp in experiments
    }
    if args.baseline and args.baseline not in learned:
        parser.error(f"--baseline {args.baseline!r}: no such experiment in {args.results}")
    for name, runs in learned.items():
        for problem in sorted({r.problem for r in runs}):
            of_problem = [r for r in runs if r.problem == problem]
            _report(f"{name}, {problem}", of_problem, args.windows)
            if args.baseline and name != args.baseline:
                base = [r for r in learned[args.baseline] if r.problem == problem]
                _against_baseline(changes(of_problem, args.windows), changes(base, args.windows))


if __name__ == "__main__":
    main()
