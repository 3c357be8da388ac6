"""The ``metawalker`` commands reproduce, sweep, report and compare: the experiments and their report."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from metawalker.commands.common import (
    UsageError,
    emit,
    fmt,
    int_at_least,
    positive_float,
    positive_int,
    seed_selection,
    seed_type,
    set_items,
    setting_type,
    spec_options,
    split_names,
)


def _backend(args: argparse.Namespace):
    from metawalker.experiments.backends import make_backend

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"metawalker {args.command}: --workers must be >= 1")
    try:
        return make_backend(args.backend, args.workers, args.address)
    except (ValueError, RuntimeError) as exc:
        raise UsageError(f"metawalker {args.command}: {exc}") from None


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    import tomllib

    out: dict[str, Any] = {}
    for key, value in set_items(args.set, args.command):
        try:
            out[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = value
    return out


def _run_experiments(args: argparse.Namespace, paths: list[Path], mode: str, out: Path) -> int:
    from metawalker.configtools import ConfigError
    from metawalker.pipeline import run_experiments

    backend = _backend(args)
    overrides = _overrides(args)
    try:
        outcome, report = run_experiments(
            paths,
            mode,
            out,
            backend,
            progress=not args.json,
            overrides=overrides,
            force=args.force,
            other_physics=args.allow_other_physics,
        )
    except ConfigError as exc:
        raise UsageError(f"metawalker {args.command}: {exc}") from None
    results = json.loads((report.parent / "results.json").read_text())
    summary = {
        "report": str(report),
        "out": str(out),
        "finished": len(outcome.finished),
        "skipped": len(outcome.skipped),
        "failed": outcome.failed,
        "wall_s": outcome.wall_s,
        "results": results,
    }

    def human(r: dict[str, Any]) -> str:
        lines = [
            f"{r['finished']} runs done, {r['skipped']} already finished, {len(r['failed'])} failed "
            f"({r['wall_s'] / 60:.1f} min wall)"
        ]
        t2 = r["results"].get("table2", {})
        if t2:
            lines.append("Table II (ours; paper in parentheses):")
            from metawalker.report.paper import TABLE_II

            for problem, row in t2.items():
                p = TABLE_II.get(problem, (None,) * 4)

                lines.append(
                    f"  {problem:<10} converged {row['converged']}/{row['seeds']}  "
                    f"speed avg {fmt(row['avg_speed'])} ({fmt(p[0])}) max {fmt(row['max_speed'])} "
                    f"({fmt(p[1])})  CoT avg {fmt(row['avg_cot'])} ({fmt(p[2])}) "
                    f"min {fmt(row['min_cot'])} ({fmt(p[3])})"
                )
        ls = r["results"].get("learning_speed", {})
        for problem, row in ls.items():
            med = "-" if row.get("median") is None else f"{row['median']:.1f}"
            lines.append(f"  first walk {problem:<10} median {med} min, {row['walked']}/{row['runs']} walked")
        rob = r["results"].get("robustness")
        if rob and rob.get("rows"):
            lines.append(
                f"  robustness: learned copes up to {rob['learned_copes_cm']} cm, "
                f"PD up to {rob['pd_copes_cm']} cm (paper: learning up to 1 cm)"
            )
        lines.append(f"report: {r['report']}")
        return "\n".join(lines)

    emit(summary, args.json, human)
    return 0 if not outcome.failed else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    paths = [Path(p) for p in args.configs]
    for p in paths:
        if not p.is_file():
            raise UsageError(f"metawalker sweep: no such experiment file {p}")
    mode = "quick" if args.quick else "full" if args.full else "default"
    out = Path(args.out) if args.out else Path("results") / "-".join(p.stem for p in paths)
    return _run_experiments(args, paths, mode, out)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from metawalker.pipeline import paper_paths

    mode = "full" if args.full else "quick"
    out = Path(args.out) if args.out else Path("results") / mode
    return _run_experiments(args, paper_paths(), mode, out)


def _heights_settings(args: argparse.Namespace) -> Any:
    """The heights study ``metawalker report`` is asked to walk, or ``None`` without ``--heights``."""
    from metawalker.experiments.heights import SUCCESS_AT, HeightsSettings

    study_options = {
        "--floors": args.floors is not None,
        "--eval-seed": args.eval_seed is not None,
        "--pd": bool(args.pd),
        "--max-footsteps": args.max_footsteps is not None,
        "--motor-lag-ms": args.motor_lag_ms is not None,
        "--experiment": bool(args.experiment),
    }
    if args.heights is None:
        given = [name for name, on in study_options.items() if on]
        if given:
            raise UsageError(
                f"metawalker report: {', '.join(given)} need --heights (the tile heights to walk)"
            )
        return None
    try:
        return HeightsSettings(
            tuple(args.heights),
            floors=200 if args.floors is None else args.floors,
            eval_seed=1000 if args.eval_seed is None else args.eval_seed,
            pds=tuple(args.pd),
            cap=SUCCESS_AT if args.max_footsteps is None else args.max_footsteps,
            experiments=tuple(args.experiment),
            motor_lag_ms=0.0 if args.motor_lag_ms is None else args.motor_lag_ms,
        )
    except ValueError as exc:
        raise UsageError(f"metawalker report: {exc}") from None


def _pd_option(text: str) -> Any:
    from metawalker.control.gains import parse_pd_gains

    try:
        return parse_pd_gains(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--pd {exc}") from None


def _window(text: str) -> tuple[float, float]:
    """A window of learning minutes ``FROM-TO`` (its order checked by ``AgainstSettings``)."""
    try:
        lo, hi = (float(x) for x in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a window is FROM-TO in minutes, e.g. 20-30") from None
    return lo, hi


def _against_settings(args: argparse.Namespace) -> Any:
    """The "Against the baseline" section ``metawalker report`` is asked for, or ``None``."""
    from metawalker.report.against import AgainstSettings

    if args.baseline is None:
        if args.windows is not None:
            raise UsageError("metawalker report: --windows needs --baseline (the experiment to pair with)")
        return None
    try:
        return AgainstSettings(args.baseline, tuple(args.windows) if args.windows else None)
    except ValueError as exc:
        raise UsageError(f"metawalker report: {exc}") from None


def cmd_report(args: argparse.Namespace) -> int:
    from metawalker.io.store import FolderBusyError, NotOurFolderError
    from metawalker.pipeline import write_report

    def notify(line: str) -> None:
        print(f"metawalker report: {line}", file=sys.stderr, flush=True)

    workers = args.workers or os.cpu_count() or 1
    heights = _heights_settings(args)
    against = _against_settings(args)
    try:
        path = write_report(
            args.results,
            workers=workers,
            progress=True,
            notify=notify,
            heights=heights,
            verdict_floors=args.verdict_floors or 0,
            against=against,
        )
    except (FileNotFoundError, NotOurFolderError, FolderBusyError, ValueError) as exc:
        raise UsageError(f"metawalker report: {exc}") from None
    print(f"report: {path}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from metawalker.experiments.compare import ALGORITHMS
    from metawalker.pipeline import run_compare

    algos = split_names(args.algos, "--algos", "compare")
    problems = split_names(args.problems, "--problems", "compare")
    for a in algos:
        if a not in ALGORITHMS:
            raise UsageError(f"metawalker compare: unknown algorithm {a!r}: use {', '.join(ALGORITHMS)}")
    for p in problems:
        if p not in ("walk", "cot", "speed", "speed_cot"):
            raise UsageError(f"metawalker compare: unknown problem {p!r}")
    if any(a != "qlambda" for a in algos):
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            raise UsageError(
                "metawalker compare: PPO and SAC need the deeprl extra: "
                "pip install 'metawalker[deeprl]' (or use --algos qlambda)"
            ) from None
    out = Path(args.out) if args.out else Path("results") / "compare"
    outcome, report = run_compare(
        problems,
        args.seeds,
        args.minutes,
        algos,
        out,
        _backend(args),
        progress=not args.json,
        force=args.force,
        other_physics=args.allow_other_physics,
    )
    rows = json.loads((out / "compare.json").read_text())
    result = {"report": str(report), "rows": rows, "failed": outcome.failed, "wall_s": outcome.wall_s}

    def human(r: dict[str, Any]) -> str:
        lines = [f"{'algorithm':<9} {'problem':<10} walked  median-min  final-walking  speed  CoT    wall-s"]
        for row in r["rows"]:
            lines.append(
                f"{row['algorithm']:<9} {row['problem']:<10} {row['walked']}/{row['seeds']:<5} "
                f"{fmt(row['first_walk_median_min'], 1):>10}  {row['final_walking']}/{row['seeds']:<12} "
                f"{fmt(row['final_speed_mps'], 3):>5}  {fmt(row['final_cot'], 3):>5}  "
                f"{fmt(row['wall_s_mean'], 0):>6}"
            )
        lines.append(f"report: {r['report']}")
        return "\n".join(lines)

    emit(result, args.json, human)
    return 0 if not outcome.failed else 1


def _sweep_args(parser: argparse.ArgumentParser, overrides: bool = True) -> None:
    """The options that sweep, reproduce and compare share."""
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="parallel runs (default: all CPUs; with --backend ray: local Ray CPUs)",
    )
    parser.add_argument(
        "--backend", choices=["local", "ray"], default="local", help="local processes (default) or Ray"
    )
    parser.add_argument("--address", default=None, help="Ray cluster address (with --backend ray)")
    parser.add_argument("--out", metavar="DIR", default=None, help="results folder")
    if overrides:
        parser.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="override an [experiment] key in every file, e.g. --set seeds=2 "
            "(TOML values: --set 'seeds=[0, 5]')",
        )
    parser.add_argument(
        "--force", action="store_true", help="adopt a non-empty --out folder not made by metawalker"
    )
    parser.add_argument(
        "--allow-other-physics",
        action="store_true",
        help="adopt finished runs of another MuJoCo version in --out (refused by default)",
    )
    parser.add_argument("--json", action="store_true", help="print the outcome as JSON, no progress bar")


def register_reproduce(sub: Any) -> None:
    """The options of ``metawalker reproduce``."""
    rp = sub.add_parser("reproduce", help="run the paper's experiments and write the report")
    group = rp.add_mutually_exclusive_group()
    group.add_argument(
        "--quick",
        action="store_true",
        help="few seeds, short runs: every table and plot in minutes (default)",
    )
    group.add_argument("--full", action="store_true", help="the paper's protocol (50 seeds per problem)")
    _sweep_args(rp)
    rp.set_defaults(func=cmd_reproduce)


def register_sweep(sub: Any) -> None:
    """The options of ``metawalker sweep``."""
    sw = sub.add_parser("sweep", help="run experiment config files (TOML) and write their report")
    sw.add_argument("configs", nargs="+", metavar="CONFIG.toml", help="experiment files (see configs/)")
    group = sw.add_mutually_exclusive_group()
    group.add_argument("--quick", action="store_true", help="use the files' [quick] settings")
    group.add_argument("--full", action="store_true", help="use the files' [full] settings")
    _sweep_args(sw)
    sw.set_defaults(func=cmd_sweep)


def register_compare(sub: Any) -> None:
    """The options of ``metawalker compare``."""
    from metawalker.runs import RunConfig
    from metawalker.task.spec import setting_docs

    minutes = setting_docs(RunConfig)["minutes"]
    cp = sub.add_parser("compare", help="Q(lambda) beside PPO and SAC on the same robot, rewards and budget")
    cp.add_argument("--problems", default="walk", help="comma-separated problems (default walk)")
    cp.add_argument(
        "--seeds",
        type=seed_selection,
        default=[0, 1, 2],
        help="N: seeds 0..N-1 (default 3); A-B: seeds A to B; A,B,...: those seeds (runs finished in "
        "--out are kept: batches of seeds run into one folder, then --seeds over all of them learns only "
        "what is missing and reports every seed)",
    )
    cp.add_argument(
        "--minutes",
        type=setting_type("--minutes", minutes["range"], minutes["unit"], integer=False),
        default=30.0,
        help="simulated minutes of learning per run (default 30, this command's own, not a learning "
        f"session's; range {minutes['range'].text()})",
    )
    cp.add_argument("--algos", default="qlambda,ppo,sac", help="comma-separated: qlambda, ppo, sac")
    _sweep_args(cp, overrides=False)
    cp.set_defaults(func=cmd_compare)


def register_report(sub: Any) -> None:
    """The options of ``metawalker report``."""
    from metawalker.experiments.config import MAX_EVAL_FLOORS

    rpt = sub.add_parser(
        "report",
        help="(re)write the report of a results folder (testing new download candidates and verdict "
        "floors first)",
    )
    rpt.add_argument("results", metavar="DIR", help="a folder written by reproduce or sweep")
    rpt.add_argument(
        "--workers",
        type=positive_int("--workers"),
        default=None,
        help="processes for those tests (default: all CPUs)",
    )
    pair = rpt.add_argument_group(
        "against a baseline",
        "set every other experiment of the folder against one, paired over their seeds (the report's "
        "'Against the baseline' section): minutes to the first walk, the change over learning time, "
        "success on tile floors",
    )
    pair.add_argument("--baseline", metavar="NAME", help="the experiment the others are paired with")
    pair.add_argument(
        "--windows",
        nargs=2,
        type=_window,
        metavar="FROM-TO",
        help="two windows of simulated learning minutes, e.g. 20-30 50-60: the walking test runs' change "
        "between them (learning experiments; needs --baseline)",
    )
    pair.add_argument(
        "--verdict-floors",
        type=int_at_least("--verdict-floors", 1, MAX_EVAL_FLOORS),
        metavar="N",
        help="test every robustness experiment's walkers and PD on the first N floors of its evaluation "
        "seed (more than its eval_floors, which come first) and judge on them, as an experiment's "
        "verdict_floors does",
    )
    study = rpt.add_argument_group(
        "heights study",
        "walk the learned walkers of the robustness experiments with a preset ([run] preset) on the "
        "evaluation floors of these tile heights, beside Meta's PD, before the report (its 'Beyond the "
        "paper' section shows every study the folder keeps); --max-footsteps past 16: the mean "
        "first-passage time, footsteps to a fall",
    )
    study.add_argument(
        "--heights",
        nargs="+",
        type=positive_float("--heights", 5.0),
        metavar="CM",
        help="tile heights (cm; floors of heights uniform in [0, h]), e.g. 1 1.5 2 3",
    )
    study.add_argument(
        "--floors", type=positive_int("--floors"), help="evaluation floors per height (default 200)"
    )
    study.add_argument(
        "--eval-seed", type=seed_type("--eval-seed"), metavar="S", help="seed of the floors (default 1000)"
    )
    study.add_argument(
        "--pd",
        action="append",
        default=[],
        type=_pd_option,
        metavar="KP,KD,REF",
        help="Meta's PD with these gains too (N m/rad, N m s/rad, rad; repeatable)",
    )
    # The study's walks end at this footstep limit (16 to 1000, checked with the other settings), and
    # every controller walks with this motor lag (the actuator as the paper gives it: 8 ms).
    spec_options(study, ["max_footsteps", "motor_lag_ms"], default_from="")
    study.add_argument(
        "--experiment",
        action="append",
        default=[],
        metavar="NAME",
        help="only this experiment's walkers (repeatable; default: every robustness experiment "
        "with a preset)",
    )
    rpt.set_defaults(func=cmd_report)
