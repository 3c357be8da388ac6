"""Success against tile height: learned walkers and Meta's PDs on the same floors at every height.

A robustness experiment tests its walkers at the height they learned on. This
study takes the finished learned runs of one experiment in a results folder
and walks each of them, greedily, on the first ``--floors`` evaluation floors
(``--eval-seed``) of every height in ``--heights``, beside Meta's PD with its
default gains and the gains given with ``--pd``, on the very same floors::

    python scripts/beyond_heights.py DIR --experiment NAME [--heights 1 1.5 2 3] [--floors 200]
        [--pd 40,2,0.7 --pd 15,3,0.6] [--motor-lag-ms L] [--workers 2] [--out FILE.jsonl] [--plot FILE.png]

Per height: the walkers' mean success with a 95 % bootstrap interval over seeds
and floors, each PD's success rate (Wilson), and walkers minus PD paired on the
floors (:func:`metawalker.report.stats.two_way_bootstrap_interval`). Outcomes
are kept in ``DIR/heights-floors<N>-seed<S>/`` (a learned walker's with its
policy file's SHA-256, tested again when that changes), so a second call walks
only what is new. ``--out`` writes one JSON object per height; ``--plot`` draws
success against height, one line per controller, with the intervals.

The walking, the kept files and the rows are the package's
(:mod:`metawalker.experiments.heights`, :mod:`metawalker.report.beyond`); ``metawalker
report DIR --heights ...`` walks the same study for the experiments with a preset and
shows it in the report's "Beyond the paper". This script adds what the report does not:
any robustness experiment, the JSONL, and measured lines drawn beside (``--line``).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from metawalker.control.gains import parse_pd_gains
from metawalker.experiments.heights import META_PD, SUCCESS_AT, HeightsSettings, height_walks, pd_key, walk
from metawalker.report.analysis import manifest_experiments
from metawalker.report.beyond import first_passage, heights_rows, learned_walkers
from metawalker.report.plots import heights_plot

__all__ = ["first_passage", "main"]


def _walked(job: Any) -> tuple[tuple[str, float], dict[str, Any]]:
    return (job.key, job.height_cm), walk(job)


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
    parser.add_argument(
        "--motor-lag-ms",
        type=float,
        default=0.0,
        metavar="L",
        help="every controller walks with this motor lag (ms; 8: the paper's series-elastic actuator)",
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
    try:
        settings = HeightsSettings(
            tuple(args.heights),
            args.floors,
            args.eval_seed,
            tuple(variants),
            args.max_footsteps,
            motor_lag_ms=args.motor_lag_ms,
        )
        (experiment,) = manifest_experiments(args.results, "robustness", [args.experiment])
    except ValueError as exc:
        parser.error(str(exc))
    walkers = learned_walkers(args.results, experiment)
    if not walkers:
        parser.error(f"{args.experiment}: no finished learned runs in {args.results}")
    try:
        extra = {
            label: [tuple(float(x) for x in point.split(":")) for point in points.split(",")]
            for label, points in (text.split("=", 1) for text in args.line)
        }
    except ValueError:
        parser.error(f"--line takes LABEL=H:EST:LOW:HIGH,..., got {args.line}")
    jobs = height_walks(args.results, walkers, settings)
    print(f"{len(jobs)} controllers x heights, {args.floors} floors each", file=sys.stderr)
    with ProcessPoolExecutor(args.workers) as pool:
        walked = dict(pool.map(_walked, jobs))
    rows = heights_rows(args.experiment, walked, walkers, settings)
    pds, capped = settings.all_pds, settings.cap > SUCCESS_AT
    for row in rows:
        cells = [f"learned {row['learned'][0]:.3f} [{row['learned'][1]:.3f}, {row['learned'][2]:.3f}]"]
        for g in pds:
            k, d = pd_key(g), row[f"learned_minus_{pd_key(g)}"]
            cells.append(f"{k} {row[k][0]:.3f}; learned - it {d[0]:+.3f} [{d[1]:+.3f}, {d[2]:+.3f}]")
        if capped:
            cells += [
                f"{k.removesuffix('_mfpt')} to a fall {v[0]:.1f} [{v[1]:.1f}, {v[2]:.1f}] footsteps"
                for k, v in row.items()
                if k.endswith("_mfpt")
            ]
        print(f"{row['height_cm']:g} cm: " + "; ".join(cells))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("".join(json.dumps(r) + "\n" for r in rows))
    if args.plot:
        lines = {"learned": f"{args.label or args.experiment} ({rows[0]['seeds']} seeds)"}
        lines |= {
            pd_key(g): ("Meta's" if g == META_PD else "the grid's")
            + f" PD Kp {g.kp_nm_per_rad:g}, Kd {g.kd_nms_per_rad:g}, ref {g.reference_rad:g}"
            for g in pds
        }
        heights_plot(rows, lines, args.plot, extra, dpi=120)


if __name__ == "__main__":
    main()
