"""Robustness runs tested again on more evaluation floors, without learning again.

A robustness experiment tests each learned walker and Meta's PD on
``eval_floors`` fixed random floors (20 in the paper's protocol: the PD's
success rate then has an interval of about +-0.17). This script takes the
finished runs of a results folder and tests the same controllers on the first
``--floors`` floors of the same evaluation seed (the experiment's own floors
come first: their outcomes are checked against ``evaluation.json``), then
reports per experiment and tile height::

    python scripts/more_floors.py DIR --floors 200 [--workers 2] [--baseline NAME] [--experiments NAME ...]
        [--heights CM ...]

* the learned walkers' mean success, with a 95 % bootstrap interval that
  resamples seeds and floors independently (both are samples);
* the PD's success rate with its Wilson interval;
* learned minus PD on the same floors (the same two-way bootstrap);
* with ``--baseline``: each experiment's change of mean success against the
  baseline's, paired over seeds and floors.

Outcomes are kept in ``DIR/floors<N>-seed<S>/<run_id>.json``, so a second call
only tests what is new.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.io.files import write_json_atomic

RESAMPLES = 10_000


def evaluate(folder: Path, floors: int, seed: int) -> dict[str, Any]:
    """Test one finished ``learn_eval`` or ``pd_eval`` run's controller on ``floors`` floors."""
    from metawalker.control.pd import PDController
    from metawalker.experiments.tasks import Task, evaluate_on_floors
    from metawalker.io.policyfile import load_policy

    task = Task.from_dict(json.loads((folder / "task.json").read_text()))
    if task.kind == "learn_eval":
        controller = load_policy(folder / "policy.npz").greedy_controller()
    else:
        controller = PDController()
    ev = evaluate_on_floors(controller, task.config, task.params["height_cm"] / 100.0, floors, seed)
    return {"run_id": task.run_id, "kind": task.kind, "seed": task.config.seed} | ev


def _check_nested(run_id: str, new: dict[str, Any], old: dict[str, Any]) -> None:
    """The experiment's own floors are the first ones: their outcomes must be the same."""
    n = min(len(old["runs"]), len(new["runs"]))
    if [r["footsteps"] for r in old["runs"][:n]] != [r["footsteps"] for r in new["runs"][:n]]:
        raise SystemExit(
            f"{run_id}: the first {n} floors do not repeat the run's evaluation.json: the results "
            "folder was made by another model or version; evaluate it with that version"
        )


def two_way_interval(
    learned: np.ndarray, pd: np.ndarray | None = None, *, seed: int = 0
) -> tuple[float, float, float]:
    """Mean of ``learned`` (seeds x floors, 0/1), minus the mean of ``pd`` (floors) if given,
    with a 95 % percentile bootstrap that resamples seeds and floors independently."""
    rng = np.random.default_rng(seed)
    s, f = learned.shape
    est = learned.mean() - (0.0 if pd is None else pd.mean())
    stats = np.empty(RESAMPLES)
    for b in range(RESAMPLES):
        rows = rng.integers(0, s, s)
        cols = rng.integers(0, f, f)
        stats[b] = learned[np.ix_(rows, cols)].mean() - (0.0 if pd is None else pd[cols].mean())
    low, high = np.quantile(stats, [0.025, 0.975])
    return float(est), float(low), float(high)


def _outcomes(ev: dict[str, Any], max_footsteps: int) -> np.ndarray:
    return np.array([r["footsteps"] >= max_footsteps for r in ev["runs"]], dtype=float)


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
    parser.add_argument("--json", action="store_true", help="print one JSON object per experiment and height")
    args = parser.parse_args()
    if args.floors < 1 or args.workers < 1:
        parser.error("--floors and --workers must be at least 1")
    manifest_path = args.results / "manifest.json"
    if not manifest_path.is_file():
        parser.error(f"{manifest_path}: no such file (a folder written by metawalker sweep)")
    experiments = [
        e for e in json.loads(manifest_path.read_text())["experiments"] if e["kind"] == "robustness"
    ]
    if not experiments:
        parser.error(f"{manifest_path}: no robustness experiment")
    names = [e["name"] for e in experiments]
    unknown = sorted(set(args.experiments or ()) - set(names))
    if unknown:
        parser.error(f"no robustness experiment {unknown[0]!r} in {manifest_path}: {sorted(names)}")
    if args.experiments:
        experiments = [e for e in experiments if e["name"] in args.experiments or e["name"] == args.baseline]
    if args.baseline is not None and args.baseline not in names:
        parser.error(f"no robustness experiment {args.baseline!r} in {manifest_path}: {sorted(names)}")

    todo: dict[tuple[str, int], Path] = {}
    for e in experiments:
        seed = int(e["experiment"]["eval_seed"])
        for rid in e["run_ids"]:
            folder = args.results / "runs" / rid
            if not (folder / "evaluation.json").is_file():
                continue
            height = json.loads((folder / "task.json").read_text())["params"]["height_cm"]
            if args.heights is None or any(abs(height - h) < 1e-9 for h in args.heights):
                todo[(rid, seed)] = folder
    if not todo:
        parser.error(f"no finished robustness runs to test in {args.results} (experiments or heights)")
    cache: dict[tuple[str, int], dict[str, Any]] = {}
    missing = []
    for (rid, seed), folder in todo.items():
        path = args.results / f"floors{args.floors}-seed{seed}" / f"{rid}.json"
        if path.is_file():
            cache[(rid, seed)] = json.loads(path.read_text())
        else:
            missing.append((rid, seed, folder, path))
    if missing:
        print(f"testing {len(missing)} controllers on {args.floors} floors each", file=sys.stderr)
        with ProcessPoolExecutor(args.workers) as pool:
            futures = [
                (rid, seed, path, pool.submit(evaluate, folder, args.floors, seed))
                for rid, seed, folder, path in missing
            ]
            for rid, seed, path, fut in futures:
                ev = fut.result()
                _check_nested(
                    rid, ev, json.loads((args.results / "runs" / rid / "evaluation.json").read_text())
                )
                write_json_atomic(path, ev)
                cache[(rid, seed)] = ev

    # {experiment: {height: (learned {seed: outcomes}, pd outcomes)}}
    table: dict[str, dict[float, tuple[dict[int, np.ndarray], np.ndarray | None]]] = {}
    for e in experiments:
        seed = int(e["experiment"]["eval_seed"])
        learned: dict[float, dict[int, np.ndarray]] = defaultdict(dict)
        pd: dict[float, np.ndarray] = {}
        for rid in e["run_ids"]:
            ev = cache.get((rid, seed))
            if ev is None:
                continue
            steps = json.loads((args.results / "runs" / rid / "task.json").read_text())["config"][
                "max_footsteps"
            ]
            if ev["kind"] == "pd_eval":
                pd[float(ev["height_cm"])] = _outcomes(ev, steps)
            else:
                learned[float(ev["height_cm"])][int(ev["seed"])] = _outcomes(ev, steps)
        table[e["name"]] = {h: (learned[h], pd.get(h)) for h in sorted(learned)}

    from metawalker.report.stats import wilson_interval

    for name, by_height in table.items():
        for height, (seeds, pd) in by_height.items():
            mat = np.array([seeds[s] for s in sorted(seeds)])
            row: dict[str, Any] = {
                "experiment": name,
                "height_cm": height,
                "seeds": len(seeds),
                "floors": args.floors,
                "learned": two_way_interval(mat),
                "learned_per_seed": [float(x) for x in mat.mean(axis=1)],
            }
            if pd is not None:
                w = wilson_interval(int(pd.sum()), pd.size)
                row["pd"] = (w.estimate, w.low, w.high)
                row["learned_minus_pd"] = two_way_interval(mat, pd)
            base = table.get(args.baseline or "", {}).get(height)
            if base is not None and name != args.baseline:
                paired = sorted(set(seeds) & set(base[0]))
                if paired:
                    diff = np.array([seeds[s] - base[0][s] for s in paired])
                    row["against_baseline"] = two_way_interval(diff)
                    row["paired_seeds"] = len(paired)
            if args.json:
                print(json.dumps(row))
                continue

            def f(t: tuple[float, float, float], sign: str = "") -> str:
                return f"{t[0]:{sign}.3f} [{t[1]:{sign}.3f}, {t[2]:{sign}.3f}]"

            line = f"{name}, {height:g} cm, {len(seeds)} seeds x {args.floors} floors: "
            line += f"learned {f(row['learned'])}"
            if "pd" in row:
                line += f"; PD {f(row['pd'])}; learned - PD {f(row['learned_minus_pd'], '+')}"
            if "against_baseline" in row:
                line += f"; against {args.baseline} ({row['paired_seeds']} seeds) "
                line += f"{f(row['against_baseline'], '+')}"
            print(line)


if __name__ == "__main__":
    main()
