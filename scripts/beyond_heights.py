"""Success against tile height: learned walkers and Meta's PDs on the same floors at every height.

A robustness experiment tests its walkers at the height they learned on. This
study takes the finished learned runs of one experiment in a results folder
and walks each of them, greedily, on the first ``--floors`` evaluation floors
(``--eval-seed``) of every height in ``--heights``, beside Meta's PD with its
default gains and the gains given with ``--pd``, on the very same floors::

    python scripts/beyond_heights.py DIR --experiment NAME [--heights 1 1.5 2 3] [--floors 200]
        [--pd 40,2,0.7 --pd 15,3,0.6] [--workers 2] [--out FILE.jsonl] [--plot FILE.png]

Per height: the walkers' mean success with a 95 % bootstrap interval over seeds
and floors, each PD's success rate (Wilson), and walkers minus PD paired on the
floors (:func:`metawalker.report.stats.two_way_bootstrap_interval`). Outcomes
are kept in ``DIR/heights-floors<N>-seed<S>/`` (a learned walker's with its
policy file's SHA-256, tested again when that changes), so a second call walks
only what is new. ``--out`` writes one JSON object per height; ``--plot`` draws
success against height, one line per controller, with the intervals.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import astuple
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.control.gains import parse_pd_gains
from metawalker.control.pd import PDController, PDGains
from metawalker.experiments.config import MAX_EVAL_FLOORS
from metawalker.experiments.tasks import evaluate_on_floors
from metawalker.experiments.transfer import file_sha256
from metawalker.io.files import read_json, write_json_atomic
from metawalker.io.policyfile import load_policy
from metawalker.report.analysis import load_runs, manifest_experiments
from metawalker.report.stats import two_way_bootstrap_interval, wilson_interval
from metawalker.runs import RunConfig
from metawalker.task.spec import Outcome

META_PD = PDGains()
SUCCESS_AT = 16
"""Footsteps of a successful walk (the paper's test runs)."""
SECONDS_PER_FOOTSTEP = 1.2
"""A capped walk's time limit per footstep of its cap (s): Meta's gaits take 0.55-0.9 s a footstep."""


def _pd_key(g: PDGains) -> str:
    return f"pd_{g.kp_nm_per_rad:g}_{g.kd_nms_per_rad:g}_{g.reference_rad:g}"


def _walk(
    job: tuple[str, Path | None, PDGains | None, float, int, int, int, Path, Path],
) -> tuple[str, float, list[int], list[bool]]:
    """One controller on ``floors`` floors at ``height_cm`` with a cap of ``cap`` footsteps, kept in
    ``path`` (the worker's job): the footsteps of every walk, and whether it ended by a fall."""
    key, policy_file, gains, height_cm, floors, seed, cap, path, also = job
    digest = file_sha256(policy_file) if policy_file is not None else None
    for kept_path in (path, also):
        if not kept_path.is_file():
            continue
        kept = read_json(kept_path)
        same = abs(float(kept["height_cm"]) - height_cm) < 1e-9 and int(kept["eval_seed"]) == seed
        capped = int(kept.get("max_footsteps", SUCCESS_AT)) == cap
        if same and capped and len(kept["runs"]) == floors and kept.get("policy_sha256") == digest:
            return key, height_cm, *_ends(kept)
    if policy_file is not None:
        policy = load_policy(policy_file)
        controller, config = policy.greedy_controller(), RunConfig.from_dict(policy.config)
    else:
        controller, config = PDController(gains), RunConfig()
    timeout = max(config.episode_timeout_s, SECONDS_PER_FOOTSTEP * cap)
    config = RunConfig.from_dict(config.to_dict() | {"max_footsteps": cap, "episode_timeout_s": timeout})
    ev = evaluate_on_floors(controller, config, height_cm / 100.0, floors, seed)
    ev |= {"controller": key, "policy_sha256": digest, "max_footsteps": cap}
    if gains is not None:
        ev["gains"] = list(astuple(gains))
    write_json_atomic(path, ev)
    return key, height_cm, *_ends(ev)


def _ends(ev: dict[str, Any]) -> tuple[list[int], list[bool]]:
    return [int(r["footsteps"]) for r in ev["runs"]], [
        r["ended_by"] == Outcome.FELL.value for r in ev["runs"]
    ]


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


def _triple(ci: Any) -> list[float]:
    return [ci.estimate, ci.low, ci.high]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="a results folder (with manifest.json)")
    parser.add_argument("--experiment", required=True, help="the robustness experiment whose walkers to walk")
    parser.add_argument("--heights", nargs="+", type=float, default=[1.0, 1.5, 2.0, 3.0], metavar="CM")
    parser.add_argument("--floors", type=int, default=200, help="evaluation floors per height (default 200)")
    parser.add_argument("--eval-seed", type=int, default=1000, help="seed of the floors (default 1000)")
    parser.add_argument(
        "--pd", action="append", default=[], metavar="KP,KD,REF", help="Meta's PD with these gains too"
    )
    parser.add_argument(
        "--max-footsteps",
        type=int,
        default=SUCCESS_AT,
        metavar="N",
        help="walk up to N footsteps (default 16; more: the mean first-passage time, footsteps to a fall)",
    )
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    parser.add_argument("--out", type=Path, help="write one JSON object per height here")
    parser.add_argument("--plot", type=Path, help="draw success against height here (.png)")
    parser.add_argument("--label", help="the learned walkers' name in the plot (default: the experiment's)")
    parser.add_argument(
        "--line",
        action="append",
        default=[],
        metavar="LABEL=H:EST:LOW:HIGH,...",
        help="another controller's measured success to draw beside (e.g. the paper's learner, learned at "
        "each height: results.md), a point per height",
    )
    args = parser.parse_args()
    try:
        variants = [parse_pd_gains(text) for text in args.pd]
    except ValueError as exc:
        parser.error(f"--pd {exc}")
    if not 1 <= args.floors <= MAX_EVAL_FLOORS:
        parser.error(f"--floors must be in [1, {MAX_EVAL_FLOORS}], got {args.floors}")
    if any(not 0 < h <= 5 for h in args.heights):
        parser.error(f"--heights must be in (0, 5] cm, got {args.heights}")
    try:
        (experiment,) = manifest_experiments(args.results, "robustness", [args.experiment])
    except ValueError as exc:
        parser.error(str(exc))
    walkers = {
        int(r.config["seed"]): r
        for r in load_runs(args.results, experiment["run_ids"])
        if r.kind == "learn_eval"
    }
    if not walkers:
        parser.error(f"{args.experiment}: no finished learned runs in {args.results}")
    if not SUCCESS_AT <= args.max_footsteps <= 1000:
        parser.error(f"--max-footsteps must be in [{SUCCESS_AT}, 1000], got {args.max_footsteps}")
    cap = args.max_footsteps
    suffix = "" if cap == SUCCESS_AT else f"-cap{cap}"
    keep = args.results / f"heights-floors{args.floors}-seed{args.eval_seed}{suffix}"
    pds = [META_PD, *variants]
    other = args.results / f"floors{args.floors}-seed{args.eval_seed}"
    jobs = []
    for h in args.heights:
        for seed, run in sorted(walkers.items()):
            policy = args.results / "runs" / run.run_id / "policy.npz"
            path, also = keep / f"{run.run_id}-{h:g}cm.json", other / f"{run.run_id}.json"
            jobs.append((f"seed{seed}", policy, None, h, args.floors, args.eval_seed, cap, path, also))
        for g in pds:
            also = other / f"pd-{g.kp_nm_per_rad:g}-{g.kd_nms_per_rad:g}-{g.reference_rad:g}-{h:g}.json"
            path = keep / f"{_pd_key(g)}-{h:g}cm.json"
            jobs.append((_pd_key(g), None, g, h, args.floors, args.eval_seed, cap, path, also))
    print(f"{len(jobs)} controllers x heights, {args.floors} floors each", file=sys.stderr)
    with ProcessPoolExecutor(args.workers) as pool:
        walked = {(k, h): (np.array(f), np.array(d)) for k, h, f, d in pool.map(_walk, jobs)}
    outcomes = {key: (f >= SUCCESS_AT).astype(float) for key, (f, _) in walked.items()}

    rows = []
    for h in args.heights:
        mat = np.array([outcomes[(f"seed{s}", h)] for s in sorted(walkers)])
        row: dict[str, Any] = {
            "experiment": args.experiment,
            "height_cm": h,
            "seeds": len(walkers),
            "floors": args.floors,
            "eval_seed": args.eval_seed,
            "learned": _triple(two_way_bootstrap_interval(mat)),
            "learned_per_seed": [float(x) for x in mat.mean(axis=1)],
        }
        for g in pds:
            hits = outcomes[(_pd_key(g), h)]
            row[_pd_key(g)] = _triple(wilson_interval(int(hits.sum()), hits.size))
            row[f"learned_minus_{_pd_key(g)}"] = _triple(two_way_bootstrap_interval(mat, hits))
        if cap > SUCCESS_AT:
            row["max_footsteps"] = cap
            steps = np.array([walked[(f"seed{s}", h)][0] for s in sorted(walkers)])
            falls = np.array([walked[(f"seed{s}", h)][1] for s in sorted(walkers)])
            row["learned_mfpt"] = first_passage(steps, falls)
            for g in pds:
                row[f"{_pd_key(g)}_mfpt"] = first_passage(*walked[(_pd_key(g), h)])
        rows.append(row)
        cells = [f"learned {row['learned'][0]:.3f} [{row['learned'][1]:.3f}, {row['learned'][2]:.3f}]"]
        for g in pds:
            k, d = _pd_key(g), row[f"learned_minus_{_pd_key(g)}"]
            cells.append(f"{k} {row[k][0]:.3f}; learned - it {d[0]:+.3f} [{d[1]:+.3f}, {d[2]:+.3f}]")
        if cap > SUCCESS_AT:
            cells += [
                f"{k.removesuffix('_mfpt')} to a fall {v[0]:.1f} [{v[1]:.1f}, {v[2]:.1f}] footsteps"
                for k, v in row.items()
                if k.endswith("_mfpt")
            ]
        print(f"{h:g} cm: " + "; ".join(cells))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    if args.plot:
        try:
            extra = {
                label: [tuple(float(x) for x in point.split(":")) for point in points.split(",")]
                for label, points in (text.split("=", 1) for text in args.line)
            }
        except ValueError:
            parser.error(f"--line takes LABEL=H:EST:LOW:HIGH,..., got {args.line}")
        _plot(rows, pds, args.label or args.experiment, args.plot, extra)


def _plot(
    rows: list[dict[str, Any]],
    pds: list[PDGains],
    name: str,
    path: Path,
    extra: dict[str, list[tuple[float, ...]]],
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heights = [r["height_cm"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    lines = [(f"{name} ({rows[0]['seeds']} seeds)", "learned", "-o")]
    lines += [
        (
            ("Meta's" if g == META_PD else "the grid's")
            + f" PD Kp {g.kp_nm_per_rad:g}, Kd {g.kd_nms_per_rad:g}, "
            f"ref {g.reference_rad:g}",
            _pd_key(g),
            "--s",
        )
        for g in pds
    ]
    for label, key, style in lines:
        est = np.array([r[key][0] for r in rows])
        err = np.maximum(0.0, [[r[key][0] - r[key][1] for r in rows], [r[key][2] - r[key][0] for r in rows]])
        ax.errorbar(heights, est, yerr=err, fmt=style, capsize=3, label=label)
    for label, points in extra.items():
        h, est, low, high = (np.array(v) for v in zip(*points, strict=True))
        ax.errorbar(h, est, yerr=np.maximum(0.0, [est - low, high - est]), fmt=":^", capsize=3, label=label)
    ax.set_xlabel("tile height (cm): heights uniform in [0, h]")
    ax.set_ylabel(f"success: 16 footsteps on {rows[0]['floors']} floors")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Success against tile height (95 % intervals)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
