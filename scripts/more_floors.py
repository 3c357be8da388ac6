"""Robustness runs tested again on more evaluation floors, without learning again.

A robustness experiment tests each learned walker and Meta's PD on
``eval_floors`` fixed random floors (20 in the paper's protocol: the PD's
success rate then has an interval of about +-0.17). This script takes the
finished runs of a results folder and tests the same controllers on the first
``--floors`` floors of the same evaluation seed (the experiment's own floors
come first: their outcomes must repeat ``evaluation.json``), then reports per
experiment and tile height::

    python scripts/more_floors.py DIR --floors 200 [--workers 2] [--baseline NAME]
        [--experiments NAME ...] [--heights CM ...] [--json]

* the learned walkers' mean success, with a 95 % bootstrap interval that
  resamples seeds and floors independently (both are samples;
  :func:`metawalker.report.stats.two_way_bootstrap_interval`);
* the PD's success rate with its Wilson interval;
* learned minus PD on the same floors (the same two-way bootstrap, paired on
  the floors);
* with ``--baseline``: each experiment's change of mean success against the
  baseline's, paired over the seeds both have and the floors (when both were
  evaluated on the same floors);
* with ``--pd KP,KD,REF`` (repeatable): Meta's PD with those gains (N m/rad, N m s/rad,
  reference rad) on the same floors, and learned minus it, paired on the floors: e.g.
  ``--pd 40,2,0.7`` for the gain grid's most tile-robust PD, ``--pd 15,3,0.6`` for its
  cheapest. Its outcomes are kept beside the others (``pd-KP-KD-REF-H.json``).

Outcomes are kept in ``DIR/floors<N>-seed<S>/<run_id>.json`` with the policy
file's SHA-256, so a second call tests only what is new or changed
(:mod:`metawalker.experiments.floors`, which a robustness experiment's
``verdict_floors`` runs for the report).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import astuple
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.control.gains import parse_pd_gains
from metawalker.control.pd import PDController, PDGains
from metawalker.experiments.config import MAX_EVAL_FLOORS
from metawalker.experiments.floors import FloorsMismatchError, floor_outcomes, kept_outcomes, retest_and_keep
from metawalker.experiments.tasks import evaluate_on_floors
from metawalker.io.files import read_json, write_json_atomic
from metawalker.report.analysis import Run, load_runs, manifest_experiments
from metawalker.report.stats import Interval, two_way_bootstrap_interval, wilson_interval
from metawalker.runs import RunConfig

FEW_SEEDS = 5
"""Below this many seeds a bootstrap over seeds says little; the script warns."""


def _triple(ci: Interval) -> list[float]:
    return [ci.estimate, ci.low, ci.high]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="a results folder (with manifest.json)")
    parser.add_argument("--floors", type=int, default=200, help="evaluation floors (default 200)")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument("--baseline", help="an experiment to pair the others with")
    parser.add_argument(
        "--experiments", nargs="+", metavar="NAME", help="only these experiments (default: all)"
    )
    parser.add_argument(
        "--heights", nargs="+", type=float, metavar="CM", help="only these tile heights (cm; default: all)"
    )
    parser.add_argument(
        "--pd",
        action="append",
        default=[],
        metavar="KP,KD,REF",
        help="also Meta's PD with these gains on the same floors (repeatable)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object per experiment and height")
    args = parser.parse_args()
    try:
        variants = [parse_pd_gains(text) for text in args.pd]
    except ValueError as exc:
        parser.error(f"--pd {exc}")
    if not 1 <= args.floors <= MAX_EVAL_FLOORS:
        parser.error(f"--floors must be in [1, {MAX_EVAL_FLOORS}], got {args.floors}")
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    wanted = [*(args.experiments or ()), *([args.baseline] if args.baseline else [])]
    try:
        named = manifest_experiments(args.results, "robustness", wanted)
        experiments = named if args.experiments else manifest_experiments(args.results, "robustness")
    except ValueError as exc:
        parser.error(str(exc))

    # Every finished evaluated run at the chosen heights, once even if two experiments share it.
    runs_of: dict[str, list[Run]] = {}
    chosen: dict[str, Run] = {}
    for e in experiments:
        runs = [
            r
            for r in load_runs(args.results, e["run_ids"])
            if r.evaluation is not None
            and (
                args.heights is None
                or any(abs(r.task["params"]["height_cm"] - h) < 1e-9 for h in args.heights)
            )
        ]
        for r in runs:
            if r.task["params"]["eval_floors"] > args.floors:
                parser.error(
                    f"--floors {args.floors} is fewer than the {r.task['params']['eval_floors']} floors "
                    f"{r.run_id} was evaluated on; give at least that many"
                )
            chosen[r.run_id] = r
        runs_of[e["name"]] = runs
    if not chosen:
        parser.error(f"no finished robustness runs to test in {args.results} (experiments or heights)")

    outcomes: dict[str, dict[str, Any]] = {}
    missing = []
    for rid in chosen:
        kept = kept_outcomes(args.results, rid, args.floors)
        if kept is not None:
            outcomes[rid] = kept
        else:
            missing.append(rid)
    if missing:
        print(f"testing {len(missing)} controllers on {args.floors} floors each", file=sys.stderr)
        with ProcessPoolExecutor(args.workers) as pool:
            futures = {pool.submit(retest_and_keep, args.results, rid, args.floors): rid for rid in missing}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for fut in done:
                    try:
                        outcomes[futures[fut]] = fut.result()
                    except FloorsMismatchError as exc:
                        pool.shutdown(wait=False, cancel_futures=True)
                        parser.exit(2, f"{parser.prog}: error: {exc}\n")

    pd_configs: dict[float, dict[str, Any]] = {}
    for run in chosen.values():
        if run.kind == "pd_eval":
            pd_configs.setdefault(float(run.task["params"]["height_cm"]), run.config)

    # {experiment: {height: (eval seed, learned {seed: outcomes}, PD outcomes or None)}}
    table: dict[str, dict[float, tuple[int, dict[int, np.ndarray], np.ndarray | None]]] = {}
    for name, runs in runs_of.items():
        learned: dict[float, dict[int, np.ndarray]] = defaultdict(dict)
        pd: dict[float, np.ndarray] = {}
        seeds: dict[float, int] = {}
        for run in runs:
            ev = outcomes[run.run_id]
            height = float(ev["height_cm"])
            seeds[height] = int(ev["eval_seed"])
            hits = floor_outcomes(ev, int(run.config["max_footsteps"]))
            if run.kind == "pd_eval":
                pd[height] = hits
            else:
                learned[height][int(run.config["seed"])] = hits
        table[name] = {h: (seeds[h], learned[h], pd.get(h)) for h in sorted(learned)}

    for name, by_height in table.items():
        for height, (eval_seed, walkers, pd) in by_height.items():
            mat = np.array([walkers[s] for s in sorted(walkers)])
            if len(walkers) < FEW_SEEDS:
                print(
                    f"warning: {name}, {height:g} cm: {len(walkers)} seed(s), the interval is rough",
                    file=sys.stderr,
                )
            row: dict[str, Any] = {
                "experiment": name,
                "height_cm": height,
                "seeds": len(walkers),
                "floors": args.floors,
                "eval_seed": eval_seed,
                "learned": _triple(two_way_bootstrap_interval(mat)),
                "learned_per_seed": [float(x) for x in mat.mean(axis=1)],
            }
            if pd is not None:
                row["pd"] = _triple(wilson_interval(int(pd.sum()), pd.size))
                row["learned_minus_pd"] = _triple(two_way_bootstrap_interval(mat, pd))
            for gains in variants:
                config = pd_configs.get(height)
                if config is None:
                    parser.error(f"{name}, {height:g} cm: no PD run to take the task settings from")
                hits = _pd_variant(args.results, gains, config, height, args.floors, eval_seed)
                key = f"pd_{gains.kp_nm_per_rad:g}_{gains.kd_nms_per_rad:g}_{gains.reference_rad:g}"
                row[key] = _triple(wilson_interval(int(hits.sum()), hits.size))
                row[f"learned_minus_{key}"] = _triple(two_way_bootstrap_interval(mat, hits))
            base = table.get(args.baseline or "", {}).get(height)
            if base is not None and name != args.baseline:
                paired = sorted(set(walkers) & set(base[1]))
                if base[0] != eval_seed:
                    row["against_baseline"] = None
                    row["not_paired"] = (
                        f"evaluated on other floors (eval seed {eval_seed}, baseline {base[0]})"
                    )
                elif paired:
                    diff = np.array([walkers[s] - base[1][s] for s in paired])
                    row["against_baseline"] = _triple(two_way_bootstrap_interval(diff))
                    row["paired_seeds"] = len(paired)
            if args.json:
                print(json.dumps(row))
                continue

            def f(t: list[float], sign: str = "") -> str:
                return f"{t[0]:{sign}.3f} [{t[1]:{sign}.3f}, {t[2]:{sign}.3f}]"

            line = f"{name}, {height:g} cm, {len(walkers)} seeds x {args.floors} floors: "
            line += f"learned {f(row['learned'])}"
            if "pd" in row:
                line += f"; PD {f(row['pd'])}; learned - PD {f(row['learned_minus_pd'], '+')}"
            for key in [k for k in row if k.startswith("pd_")]:
                line += f"; {key} {f(row[key])}; learned - {key} {f(row['learned_minus_' + key], '+')}"
            if row.get("against_baseline"):
                line += f"; against {args.baseline} ({row['paired_seeds']} seeds) "
                line += f"{f(row['against_baseline'], '+')}"
            elif "not_paired" in row:
                line += f"; not paired with {args.baseline}: {row['not_paired']}"
            print(line)


def _pd_variant(
    results: Path, gains: PDGains, config: dict[str, Any], height_cm: float, floors: int, seed: int
) -> np.ndarray:
    """Successes (0/1 per floor) of Meta's PD with ``gains`` on the first ``floors`` floors, kept
    in the results folder and tested only once."""
    name = f"pd-{gains.kp_nm_per_rad:g}-{gains.kd_nms_per_rad:g}-{gains.reference_rad:g}-{height_cm:g}.json"
    path = results / f"floors{floors}-seed{seed}" / name
    run = RunConfig.from_dict(config)
    if path.is_file():
        ev = read_json(path)
    else:
        ev = evaluate_on_floors(PDController(gains), run, height_cm / 100.0, floors, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, ev | {"controller": "pd", "gains": list(astuple(gains))})
    return floor_outcomes(ev, run.max_footsteps)


if __name__ == "__main__":
    main()
