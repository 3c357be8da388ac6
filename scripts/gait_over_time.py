"""How the learned gait changes between two windows of learning time, paired over seeds.

For every run of a problem in a results folder, the walking test runs (16
footsteps) in each window give a mean hip speed (m/s), distance per footstep
(m) and test return; the script prints both windows' means over the seeds that
walk in both, and the paired change with a 95 % bootstrap interval::

    python scripts/gait_over_time.py results/full --problems speed cot speed_cot \
        --windows 20-30 50-60

A change whose interval excludes 0 is a drift that 50 seeds see, where one long
run cannot tell it from noise.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from metawalker.report.analysis import load_run, test_window
from metawalker.report.stats import bootstrap_interval

MEASURES = (("speed", "speed [m/s]"), ("step_m", "m per footstep"), ("return", "walking test return"))


def _window(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a window is FROM-TO in minutes, e.g. 20-30") from None
    if not 0 <= lo < hi:
        raise argparse.ArgumentTypeError(f"{text!r}: needs 0 <= FROM < TO")
    return lo, hi


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="a folder written by reproduce or sweep")
    parser.add_argument("--problems", nargs="+", default=["speed", "cot", "speed_cot"])
    parser.add_argument("--windows", nargs=2, type=_window, default=[(20.0, 30.0), (50.0, 60.0)])
    parser.add_argument("--max-minutes", type=float, default=60.0, help="only runs of this length")
    args = parser.parse_args()
    runs_dir = args.results / "runs"
    if not runs_dir.is_dir():
        parser.error(f"{runs_dir}: no runs folder; pass a folder written by reproduce or sweep")
    (a_lo, a_hi), (b_lo, b_hi) = args.windows
    for problem in args.problems:
        pairs = []
        for folder in sorted(runs_dir.glob(f"{problem}-s*")):
            if not (folder / "task.json").is_file():
                continue
            run = load_run(folder)
            if run.problem != problem or run.config.get("minutes") != args.max_minutes:
                continue
            walk = [r for r in run.curve if r["footsteps"] >= 16]
            a, b = (test_window(walk, lo, hi) for lo, hi in args.windows)
            if a["speed"] is not None and b["speed"] is not None:
                pairs.append((a, b))
        print(f"{problem}: {len(pairs)} seeds walk in minutes {a_lo:g}-{a_hi:g} and {b_lo:g}-{b_hi:g}")
        for key, label in MEASURES:
            both = [(a[key], b[key]) for a, b in pairs if a[key] is not None and b[key] is not None]
            before, after = [x for x, _ in both], [y for _, y in both]
            ci = bootstrap_interval([y / x - 1.0 for x, y in both])
            if ci is None:
                print(f"  {label}: no walking tests")
                continue
            print(
                f"  {label}: {sum(before) / len(before):.4g} -> {sum(after) / len(after):.4g}, "
                f"change {100 * ci.estimate:+.1f} % [{100 * ci.low:+.1f}, {100 * ci.high:+.1f}] "
                f"(n = {len(before)})"
            )


if __name__ == "__main__":
    main()
