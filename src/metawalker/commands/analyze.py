"""The ``metawalker analyze`` commands: the limit cycle, its multipliers, what ends the walks on tiles."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from metawalker.commands.common import (
    CONTROLLERS_HELP,
    Parser,
    UsageError,
    controller_from_name,
    emit,
    finite,
    gait_setting_names,
    int_at_least,
    seed_type,
    spec_options,
    spec_values,
    terrain_type,
)


def analyze_settings() -> tuple[str, ...]:
    """The task settings ``analyze gait`` takes: the floor, the rates, the torque limit, the robot logic."""
    return ("terrain", *footfall_settings())


def footfall_settings() -> tuple[str, ...]:
    """The task settings ``analyze footfall`` takes (its floors are its own ``--terrain``)."""
    return ("control_hz", "physics_dt_s", "torque_limit_nm", *gait_setting_names())


GSN_AGREEMENT = 0.1
"""The gait sensitivity norm is reported as reliable when the values at the default floor
step and at half of it agree to this relative difference."""


def cmd_analyze(args: argparse.Namespace) -> int:
    from metawalker.analysis import find_limit_cycle, gait_sensitivity_norm
    from metawalker.control.pd import PDController
    from metawalker.runs import make_walker
    from metawalker.task.spec import TaskSpec

    controller, settings = controller_from_name(args.controller)
    values = settings | spec_values(args, analyze_settings())
    rate = getattr(controller, "rate_hz", None) if getattr(controller, "inner_pd", None) else None
    physics_dt = values.get("physics_dt_s", TaskSpec.physics_dt_s)
    if isinstance(controller, PDController) and rate is not None and round(1 / (rate * physics_dt)) < 1:
        raise UsageError(
            f"metawalker analyze gait: {args.controller} is faster than the physics "
            f"({1 / physics_dt:g} Hz at a {physics_dt * 1e3:g} ms step): give pd:HZ with HZ up to "
            f"{1 / physics_dt:g}, or pd for Meta's own rate"
        )
    walked = controller
    slower = isinstance(controller, PDController) and rate is not None and round(1 / (rate * physics_dt)) > 1
    if slower and rate * TaskSpec.physics_dt_s >= 1 - 1e-9:
        # An in-loop PD at least as fast as the model's physics (Meta's 2 kHz) on a finer step: its
        # clock is no section coordinate, so the heel-strike map runs the law at every physics step
        # (its continuous-time limit); a kicked walk runs it at its own rate.
        from metawalker.robot.logic import steps_per_control

        try:
            steps_per_control(1.0 / rate, physics_dt)
        except ValueError as exc:
            raise UsageError(f"metawalker analyze gait: {args.controller}: {exc}") from None
        controller = PDController(controller.gains, rate_hz=None)
    elif slower:
        # A slower in-loop PD: the same law on the same clock, sampled per control step.
        if "control_hz" in values and abs(values["control_hz"] - rate) > 1e-9 * rate:
            raise UsageError(
                f"metawalker analyze gait: {args.controller} runs at {rate:g} Hz: drop --control-hz"
            )
        controller = walked = PDController(controller.gains, rate_hz=rate, in_loop=False)
        values["control_hz"] = rate
    try:
        spec = TaskSpec(**values)
    except ValueError as exc:
        raise UsageError(f"metawalker analyze gait: {exc}") from None
    walker = make_walker(spec)
    cycle = find_limit_cycle(walker, controller)
    pd_rate_hz = walker.pd_rate_hz
    if not cycle.found:
        print(
            f"error: metawalker analyze gait: no limit cycle found for {controller.name} on "
            f"{walker.terrain.spec()}: {cycle.message or f'residual {cycle.residual:.2e}'}",
            file=sys.stderr,
        )
        return 1
    gsn = gait_sensitivity_norm(walker, controller, cycle)
    half = gait_sensitivity_norm(walker, controller, cycle, floor_step_m=gsn.floor_step_m / 2)
    agree = abs(half.value - gsn.value) <= GSN_AGREEMENT * gsn.value
    kicked = _kicked_floquet(walker, walked, args.kicks) if args.kicks else None
    summary = cycle.summary()
    result = {
        "controller": controller.name,
        "terrain": walker.terrain.spec(),
        "control_hz": walker.control_hz,
        "pd_rate_hz": pd_rate_hz,
        "walked_pd_rate_hz": getattr(walked, "rate_hz", None) if walked is not controller else None,
        "section": cycle.kind,
        "converged": cycle.converged,
        "residual": cycle.residual,
        "fixed_point": dict(zip(cycle.coords, map(float, cycle.x), strict=True)),
        "step_length_m": cycle.step_length_m,
        "step_period_s": cycle.step_period_s,
        "speed_mps": cycle.speed_mps,
        "cost_of_transport": cycle.cost_of_transport,
        "multipliers": summary["multipliers"],
        "max_multiplier": cycle.max_multiplier,
        "stable": cycle.stable,
        "gsn": gsn.value if agree else None,
        "gsn_per_output": gsn.per_output if agree else None,
        "gsn_values": {
            f"{gsn.floor_step_m * 1e3:g} mm": gsn.value,
            f"{half.floor_step_m * 1e3:g} mm": half.value,
        },
        "iterations": cycle.iterations,
        "evaluations": cycle.evaluations,
        "wall_s": cycle.wall_s,
        "physics_dt_s": walker.physics.physics_dt_s,
        "kicks": kicked,
    }

    def human(r: dict[str, Any]) -> str:
        mult = ", ".join(
            f"{re:.3f}" if abs(im) < 5e-4 else f"{re:.3f}{im:+.3f}i" for re, im in r["multipliers"][:6]
        )
        items = [f"{k} {v:+.4f}" for k, v in r["fixed_point"].items()]
        fp = "\n                     ".join("  ".join(items[i : i + 4]) for i in range(0, len(items), 4))
        gsn_line = (
            f"{r['gsn']:.3f} (step time {r['gsn_per_output']['step_time_s']:.3f} s/m, "
            f"step length {r['gsn_per_output']['step_length_m']:.3f})"
            if r["gsn"] is not None
            else "not computable: "
            + ", ".join(f"{v:.2f} at {k}" for k, v in r["gsn_values"].items())
            + " disagree (the sampled map's jumps)"
        )
        status = "converged" if r["converged"] else "to within the sampled map's jumps"
        pd_clock = (
            [
                f"  PD                 at every {r['physics_dt_s'] * 1e3:g} ms physics step on the section "
                f"(its {r['walked_pd_rate_hz']:g} Hz clock is no section coordinate; "
                f"the kicked walk runs it at {r['walked_pd_rate_hz']:g} Hz)"
            ]
            if r["walked_pd_rate_hz"]
            else []
        )
        return "\n".join(
            [
                f"limit cycle of {r['controller']} on {r['terrain']} ({r['section']} section, "
                f"{status}, residual {r['residual']:.1e}, {r['iterations']} Newton iterations)",
                *pd_clock,
                f"  fixed point        {fp}",
                f"  step               {r['step_length_m']:.4f} m every {r['step_period_s']:.4f} s, "
                f"{r['speed_mps']:.3f} m/s",
                f"  cost of transport  {r['cost_of_transport']:.4f}",
                f"  Floquet            {mult}",
                f"  max |multiplier|   {r['max_multiplier']:.3f}: {'stable' if r['stable'] else 'UNSTABLE'}",
                f"  gait sensitivity   {gsn_line}",
                *_kicks_lines(r["kicks"], r["max_multiplier"], r["physics_dt_s"]),
            ]
        )

    emit(finite(result), args.json, human)
    return 0


MAX_KICKS = 1000
"""Most kicks ``analyze gait --kicks`` takes (each costs about five steps of walking)."""


def _kick_count(text: str) -> int:
    """``--kicks``: 0 (none) or from the fewest a map is fitted to up to :data:`MAX_KICKS`."""
    from metawalker.analysis.kicks import MIN_KICKS

    value = int_at_least("--kicks", 0, MAX_KICKS)(text)
    if 0 < value < MIN_KICKS:
        raise argparse.ArgumentTypeError(f"--kicks must be 0 or at least {MIN_KICKS}, got {value}")
    return value


def _kicked_floquet(walker: Any, controller: Any, kicks: int) -> dict[str, Any]:
    """The multipliers fitted to a kicked walk on the mid-swing section, as a JSON dict."""
    from metawalker.analysis import StepFailedError
    from metawalker.analysis.kicks import floquet_by_kicks

    try:
        return floquet_by_kicks(walker, controller, kicks=kicks).summary()
    except StepFailedError as exc:
        return {"failed": f"the kicked walk ended by {exc.reason} after {exc.time_s:.1f} s"}


def _kicks_lines(kicked: dict[str, Any] | None, strike_max: float, physics_dt_s: float) -> list[str]:
    """The human lines of the kicked walk's multipliers and of the analysis step."""
    from metawalker.analysis import ANALYSIS_PHYSICS_DT_S

    lines = []
    if kicked is not None and "failed" in kicked:
        lines.append(f"  mid-swing, kicked  not measured: {kicked['failed']}")
    elif kicked is not None:
        mult = ", ".join(f"{math.hypot(re, im):.3f}" for re, im in kicked["multipliers"][:3])
        lines.append(
            f"  mid-swing, kicked  max |multiplier| {kicked['max_multiplier']:.3f} "
            f"+- {kicked['max_multiplier_sd']:.3f} (|leading| {mult}; {kicked['kicks']} kicks, "
            f"{kicked['pairs']} steps fitted); heel strike - kicked: "
            f"{strike_max - kicked['max_multiplier']:+.3f}"
        )
    if physics_dt_s > ANALYSIS_PHYSICS_DT_S * (1 + 1e-9):
        lines.append(
            f"  note               at {physics_dt_s * 1e3:g} ms physics the multipliers are biased by "
            f"contact-timing jumps; analyse at --physics-dt-s {ANALYSIS_PHYSICS_DT_S:g} "
            "(docs/gait_analysis.md)"
        )
    return lines


def cmd_footfall(args: argparse.Namespace) -> int:
    from metawalker.analysis.footfall import footfall_on_floors
    from metawalker.robot.terrain import FlatTerrain, TileTerrain
    from metawalker.task.spec import TaskSpec

    controller, settings = controller_from_name(args.controller)
    values = settings | spec_values(args, footfall_settings())
    floor = args.terrain
    if not isinstance(floor, TileTerrain | FlatTerrain):
        raise UsageError(
            f"metawalker analyze footfall: --terrain must be flat or tiles:H_CM, got {floor.spec()}"
        )
    try:
        spec = TaskSpec(**values)
    except ValueError as exc:
        raise UsageError(f"metawalker analyze footfall: {exc}") from None
    height = floor.max_height_m if isinstance(floor, TileTerrain) else 0.0
    result = {"controller": getattr(controller, "name", args.controller)} | footfall_on_floors(
        controller, spec, height, args.floors, args.eval_seed
    )

    def human(r: dict[str, Any]) -> str:
        def q(d: dict[str, Any]) -> str:
            if not d["n"]:
                return "no complete swing"
            return (
                f"median {d['median'] * 1e3:.1f} mm, 5th percentile {d['p5'] * 1e3:.1f} mm, "
                f"least {d['min'] * 1e3:.1f} mm ({d['n']} swings)"
            )

        modes = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in r["failure_modes"].items())
        lines = [
            f"{r['controller']} on {r['walks']} floor(s) of {r['height_cm']:g} cm tiles: "
            f"{r['successes']}/{r['walks']} walked 16 footsteps",
            f"  mid-swing clearance       {q(r['mid_swing_clearance_m'])}",
            f"  least clearance mid-swing {q(r['min_swing_clearance_m'])}",
            f"  falls                     {modes}",
        ]
        stubs = r["swing_contacts"]
        if stubs["n"]:
            ahead, after = stubs["ahead_m"], stubs["after_liftoff_s"]
            where = (
                f"  swing contacts            swing ankle {ahead['median'] * 100:+.1f} cm from the stance "
                f"ankle (median; {ahead['min'] * 100:+.1f} to {ahead['max'] * 100:+.1f}), "
                f"{after['median'] * 1e3:.0f} ms after lift-off; {stubs['behind_stance_ankle']} of "
                f"{stubs['n']} behind the stance ankle"
            )
            if stubs["edge_m"] is not None:
                where += f", {stubs['at_rising_edge']} just before a rising tile edge"
            lines.append(where)
        return "\n".join(lines)

    emit(finite(result), args.json, human)
    return 0


def register_analyze(sub: Any) -> None:
    """The options of ``metawalker analyze``."""
    from metawalker.experiments.config import MAX_EVAL_FLOORS

    an = sub.add_parser("analyze", help="gait analysis: limit cycle, Floquet multipliers, gait sensitivity")
    an_sub = an.add_subparsers(dest="analysis", required=True, parser_class=Parser, metavar="WHAT")
    g = an_sub.add_parser("gait", help="the controller's period-one gait on the step-to-step map")
    g.add_argument("--controller", default="pd", help=CONTROLLERS_HELP)
    spec_options(g, analyze_settings(), "the policy's, else ")
    g.add_argument(
        "--kicks",
        type=_kick_count,
        default=0,
        help="also fit the multipliers to a walk given this many random kicks at mid-swing, a "
        "second, independent method (0 or 12 to 1000; default: 0, none; 34 is the documented analysis)",
    )
    g.add_argument("--json", action="store_true", help="print one JSON object")
    g.set_defaults(func=cmd_analyze)
    ff = an_sub.add_parser(
        "footfall", help="swing-foot clearance and what ends the falls, on the robustness evaluation's floors"
    )
    ff.add_argument("--controller", default="pd", help=CONTROLLERS_HELP)
    ff.add_argument(
        "--terrain",
        type=terrain_type,
        default=terrain_type("tiles:1"),
        help="flat or tiles:H_CM (default: tiles:1)",
    )
    ff.add_argument(
        "--floors",
        type=int_at_least("--floors", 1, MAX_EVAL_FLOORS),
        default=20,
        help="evaluation floors (default: 20)",
    )
    ff.add_argument(
        "--eval-seed",
        type=seed_type("--eval-seed"),
        default=1000,
        help="seed of the evaluation floors (default: 1000, the report's)",
    )
    spec_options(ff, footfall_settings(), "the policy's, else ")
    ff.add_argument("--json", action="store_true", help="print one JSON object")
    ff.set_defaults(func=cmd_footfall)
