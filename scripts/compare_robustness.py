"""Robustness ablations against their baseline, paired over seeds.

For every robustness experiment of a results folder (its manifest names the
runs), each learned walker's success rate on the fixed evaluation floors of
each tile height; for every experiment but the baseline, the change of the
mean success against the baseline's, paired over the seeds both have, with a
95 % bootstrap interval::

    python scripts/compare_robustness.py DIR --baseline robustness1cm

A change whose interval excludes 0 is one the seeds agree on; the report's own
intervals of each experiment's mean can overlap while the paired change does not.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

from metawalker.report.analysis import load_runs, manifest_experiments
from metawalker.report.stats import bootstrap_interval


def success_by_seed(out: Path, run_ids: list[str]) -> dict[float, dict[int, float]]:
    """Learned walkers' success rates: {tile height (cm): {seed: success rate}}."""
    rates: dict[float, dict[int, float]] = defaultdict(dict)
    for run in load_runs(out, run_ids):
        if run.evaluation is not None and run.kind != "pd_eval":
            rates[float(run.evaluation["height_cm"])][int(run.config["seed"])] = run.evaluation[
                "success_rate"
            ]
    return dict(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="a results folder (with manifest.json)")
    parser.add_argument("--baseline", required=True, help="the baseline experiment's name")
    args = parser.parse_args()
    try:
        manifest_experiments(args.results, "robustness", [args.baseline])
        experiments = {e["name"]: e["run_ids"] for e in manifest_experiments(args.results, "robustness")}
    except ValueError as exc:
        parser.error(str(exc))
    rates = {name: success_by_seed(args.results, ids) for name, ids in experiments.items()}
    base = rates[args.baseline]
    for name, by_height in rates.items():
        for height, seeds in sorted(by_height.items()):
            mean = bootstrap_interval(list(seeds.values()))
            line = (
                f"{name}, {height:g} cm: {len(seeds)} seeds, mean success {mean.estimate:.3f} "
                f"[{mean.low:.3f}, {mean.high:.3f}]"
            )
            paired = sorted(set(seeds) & set(base.get(height, {})))
            if name != args.baseline and paired:
                d = bootstrap_interval([seeds[s] - base[height][s] for s in paired])
                line += f"; against {args.baseline} on {len(paired)} seeds: "
                line += f"{d.estimate:+.3f} [{d.low:+.3f}, {d.high:+.3f}]"
            print(line)


if __name__ == "__main__":
    main()
