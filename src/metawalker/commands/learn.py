"""The ``metawalker`` commands learn: one learning session, or more learning from a policy file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from metawalker.commands.common import (
    UsageError,
    check_rates,
    emit,
    run_overrides,
    spec_options,
    spec_values,
    task_setting_names,
)
from metawalker.control.gains import RESIDUAL_DEFAULTS


def cmd_learn(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from metawalker.configtools import ConfigError
    from metawalker.io.policyfile import PolicyFileError, load_policy
    from metawalker.runs import Continuation, RunConfig, learn

    if args.out is not None and not args.out.strip():
        raise UsageError("metawalker learn: --out needs a folder, got an empty path")
    # The session's minutes are the option's or the declared default, never a continued policy's.
    fields: dict[str, Any] = {"minutes": RunConfig.minutes} | spec_values(args, SESSION_SETTINGS)
    fields |= spec_values(args, task_setting_names())
    if args.preset is not None:
        fields["preset"] = args.preset
    for key, value in run_overrides(args.set, "learn").items():
        if key in fields and not isinstance(value, dict):
            raise UsageError(f"metawalker learn: --set {key} and its own option are both given; give one")
        fields[key] = fields[key] | value if isinstance(fields.get(key), dict) else value
    continued = None
    try:
        if args.from_file:
            try:
                policy = load_policy(args.from_file)
            except PolicyFileError as exc:
                raise UsageError(f"metawalker learn: {exc}") from None
            check_rates(policy.walker_settings(), fields, args.force_rate, "learn")
            continued = Continuation.from_policy(policy, fields, str(args.from_file))
            config, name, start = continued.config, continued.name, continued.learning_time_s / 60.0
        else:
            config = RunConfig.from_dict(fields, "learn")
            name, start = f"{config.problem}-seed{config.seed}", 0.0
    except ConfigError as exc:
        raise UsageError(f"metawalker learn: {exc}") from None
    except ValueError as exc:
        raise UsageError(f"metawalker learn: cannot continue {args.from_file}: {exc}") from None
    out = Path(args.out) if args.out is not None else Path("runs") / name
    from metawalker.io.store import FolderBusyError, NotOurFolderError, check_replaceable, staged_folder

    refusals = (NotOurFolderError, FolderBusyError, PermissionError)
    try:
        check_replaceable(out, replace=args.force)
    except refusals as exc:
        raise UsageError(f"metawalker learn: {exc}") from None
    bar = tqdm(
        total=round(config.minutes, 3),
        unit="min",
        desc=f"{config.problem} seed {config.seed}",
        disable=args.json or args.quiet,
        bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim min [{elapsed}<{remaining}{postfix}]",
    )

    def progress(minutes: float, test: Any) -> None:
        if test is not None:
            cot = "-" if test.cost_of_transport is None else f"{test.cost_of_transport:.3f}"
            bar.set_postfix_str(
                f"test: {test.footsteps} steps, {test.hip_speed_mps:.2f} m/s, CoT {cot}", refresh=False
            )
        bar.update(min(round(minutes - start, 3), bar.total) - bar.n)

    try:
        with staged_folder(out, replace=args.force) as build:  # in place whole, or not at all
            if continued is not None:
                result = continued.learn(out_dir=build, progress=progress)
            else:
                result = learn(config, out_dir=build, progress=progress)
    except refusals as exc:
        raise UsageError(f"metawalker learn: {exc}") from None
    bar.close()
    summary = dict(result.summary, out=str(out))
    steps = config.max_footsteps

    def human(r: dict[str, Any]) -> str:
        f = r["final"]
        cot = "n/a" if f["cost_of_transport"] is None else f"{f['cost_of_transport']:.3f}"
        walk = "never" if r["first_walk_minutes"] is None else f"{r['first_walk_minutes']:.1f} min"
        return "\n".join(
            [
                f"{r['problem']} seed {r['seed']} on {r['terrain']}"
                + (f" (robots drawn from {r['randomize']})" if r.get("randomize") else "")
                + f": {r['learning_time_min']:.1f} simulated "
                f"minutes, {r['learning_runs']} learning runs, {r['test_runs']} test runs"
                + (" (interrupted)" if r["interrupted"] else ""),
                f"  {f'first {steps}-footstep test run':<28}{walk}",
                f"  final test run              {f['footsteps']} footsteps, {f['hip_speed_mps']:.3f} m/s, "
                f"CoT {cot}, ended by {f['ended_by']}",
                f"  speed                       {r['real_time_factor']:.0f}x real time "
                f"({r['wall_time_s']:.1f} s wall)",
                f"  written to                  {r['out']}/ "
                "(config.json, curve.csv, policy.npz, summary.json)",
            ]
        )

    emit(summary, args.json, human)
    return 130 if result.summary["interrupted"] else 0


SESSION_SETTINGS = ("seed", "minutes", "randomize", "test_every", "state_extras", *RESIDUAL_DEFAULTS)
"""The learning session's own settings (``RunConfig``'s, beyond the task's) with an option of ``learn``:
all but ``terrain_changes``, a list of tables (``--set`` or TOML), and the learner's and tile coder's
(``--set learner.KEY=...``)."""


def register_learn(sub: Any) -> None:
    """The options of ``metawalker learn``."""
    from metawalker.runs import PRESETS, RunConfig

    lp = sub.add_parser("learn", help="learn a controller with Watkins' Q(lambda)")
    spec_options(lp, ("seed",), "the --from policy's, else ", RunConfig)
    spec_options(lp, ("minutes",), "", RunConfig)
    lp.add_argument("--force-rate", action="store_true", help="continue a policy at another rate")
    spec_options(
        lp,
        ("randomize", "test_every", "state_extras", *RESIDUAL_DEFAULTS),
        "the --from policy's, else ",
        RunConfig,
    )
    lp.add_argument(
        "--preset",
        choices=list(PRESETS),
        default=None,
        help="a named bundle of settings beyond the paper's learner, expanded before the options "
        "given here (which win): " + "; ".join(f"{p.name}: {p.reason}" for p in PRESETS.values()),
    )
    spec_options(lp, task_setting_names(), "the --from policy's, else ")
    lp.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="any run setting, with a dotted key for the learner's and the tile coder's (TOML values), "
        "e.g. --set learner.alpha=0.1 --set tiles.n_tilings=8 --set residual_pd_kp=40; the settings and "
        "their ranges: docs/learner.md",
    )
    lp.add_argument(
        "--from",
        dest="from_file",
        metavar="FILE",
        default=None,
        help="continue learning from this policy file",
    )
    lp.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="output folder (default runs/PROBLEM-seedN; with --from runs/PROBLEM-seedN-Mmin, M the "
        "simulated minutes of learning behind the new policy)",
    )
    lp.add_argument(
        "--force", action="store_true", help="replace an existing --out folder (once the new run is done)"
    )
    lp.add_argument("--quiet", action="store_true", help="no progress bar")
    lp.add_argument("--json", action="store_true", help="print the summary as JSON")
    lp.set_defaults(func=cmd_learn)
