"""The ``metawalker`` command line: thin wrappers around the package's rooms.

Every command prints a short human summary, or one JSON object with ``--json``.
Bad arguments give a one-line error on stderr and exit status 2; a failure
while running gives a one-line error and exit status 1. Never a traceback,
unless ``METAWALKER_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from metawalker import __version__


class UsageError(Exception):
    """A bad argument: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message} (see '{self.prog} --help')")


def _positive_float(name: str, maximum: float = math.inf, minimum: float = 0.0) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(value) and value > 0 and minimum <= value <= maximum):
            allowed = f"in [{minimum:g}, {maximum:g}]" if minimum > 0 else f"in (0, {maximum:g}]"
            raise argparse.ArgumentTypeError(
                f"{name} must be {allowed if math.isfinite(maximum) else '> 0'}, got {text}"
            )
        return value

    return parse


def _non_negative_float(name: str, maximum: float = math.inf, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite number in [0, maximum] (of ``unit``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(value) and 0 <= value <= maximum):
            allowed = ">= 0" if math.isinf(maximum) else f"in [0, {maximum:g}]{' ' + unit if unit else ''}"
            raise argparse.ArgumentTypeError(f"{name} must be {allowed}, got {text}")
        return value

    return parse


def _int_at_least(name: str, minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [minimum, maximum]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            allowed = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
            raise argparse.ArgumentTypeError(f"{name} must be {allowed}, got {text}")
        return value

    return parse


def _nonneg_int(name: str) -> Callable[[str], int]:
    return _int_at_least(name, 0)


MAX_DELAY_MS = 1000.0
"""The longest on-board control delay (ms): about two of Meta's steps; the transfer study's reach 20 ms."""
MAX_NOISE = 1.0
"""The largest on-board encoder noise (rad, rad/s): already wider than the leg angles' whole range."""
MAX_SEED = 2**63 - 1
"""The largest seed (NumPy's seeds and the run ids take 63 bits)."""


def _seed(name: str) -> Callable[[str], int]:
    """An argparse type: a seed, an integer in [0, 2^63 - 1]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = -1
            text = repr(text)
        if not 0 <= value <= MAX_SEED:
            raise argparse.ArgumentTypeError(f"{name} must be an integer in [0, 2^63 - 1], got {text}")
        return value

    return parse


def _positive_int(name: str) -> Callable[[str], int]:
    return _int_at_least(name, 1)


def _seed_count(text: str) -> int:
    from metawalker.experiments.config import MAX_SEEDS

    return _int_at_least("--seeds", 1, MAX_SEEDS)(text)


def _terrain(text: str):
    from metawalker.robot.terrain import parse_terrain

    try:
        return parse_terrain(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _fmt(x: Any, digits: int = 3) -> str:
    """A number with ``digits`` decimals, or ``-`` for none."""
    return "-" if x is None else f"{x:.{digits}f}"


def _emit(obj: dict[str, Any], as_json: bool, human: Callable[[dict[str, Any]], str]) -> None:
    if as_json:
        print(json.dumps(obj, indent=None, sort_keys=False, default=_json_default))
    else:
        print(human(obj))


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# --------------------------------------------------------------------------- settings
def _spec_options(parser: argparse.ArgumentParser, names: Sequence[str], default_from: str) -> None:
    """Options for task settings, derived from their declaration in :class:`metawalker.task.TaskSpec`.

    ``--control-hz`` for ``control_hz`` and so on; every default is ``None``
    (meaning: ``default_from``, else the declared default, shown in the help).
    """
    from metawalker.task.rewards import PROBLEMS, WORK_MEASURES
    from metawalker.task.spec import TaskSpec, setting_docs

    docs = setting_docs(TaskSpec)
    for name in names:
        d = docs[name]
        flags = ["--" + name.replace("_", "-"), *_FLAG_ALIASES.get(name, ())]
        unit = f" [{d['unit']}]" if d["unit"] and d["type"] != "str" else ""
        kind = {"float": _positive_float(flags[0]), "int": _positive_int(flags[0]), "str": str}[d["type"]]
        if name == "terrain":
            kind = _terrain
        elif d["type"] == "float" and d["default"] == 0:
            kind = _non_negative_float(flags[0])  # a setting whose default is 0 takes 0
        extra = {"problem": {"choices": PROBLEMS}, "work_measure": {"choices": WORK_MEASURES}}.get(name, {})
        parser.add_argument(
            *flags,
            dest=name,
            type=kind,
            default=None,
            help=f"{d['doc']}{unit} (default: {default_from}{d['default']})",
            **extra,
        )


_FLAG_ALIASES = {"physics_dt_s": ("--physics-dt",), "torque_limit_nm": ("--torque-limit",)}
"""Older spellings of setting options, still accepted."""


def _spec_values(args: argparse.Namespace, names: Sequence[str]) -> dict[str, Any]:
    """The settings the user gave (options left at ``None`` are omitted); terrains as strings."""
    out = {}
    for name in names:
        value = getattr(args, name, None)
        if value is not None:
            out[name] = value.spec() if hasattr(value, "spec") else value
    return out


GAIT = ("knee_release_delay_s", "min_step_length_m")
"""The robot-logic run settings (``metawalker.task.spec.GAIT_SETTINGS``; the CLI imports the
task layer lazily, a test checks the two agree)."""
SIMULATE_SETTINGS = ("terrain", "control_hz", "physics_dt_s", "max_footsteps", *GAIT)
LEARN_SETTINGS = (
    "problem",
    "terrain",
    "control_hz",
    "physics_dt_s",
    "max_footsteps",
    "episode_timeout_s",
    "torque_limit_nm",
    "walk_footstep_reward",
    "work_measure",
    *GAIT,
)


# --------------------------------------------------------------------------- simulate
CONTROLLERS_HELP = (
    "'pd' (Meta's own, at its own rate), 'pd:HZ' (at HZ), 'zero' (no torque), 'spring:K' (a passive "
    "hip spring of K N m/rad), a policy file (.npz) or your own, FILE.py:NAME or package.module:NAME "
    "(see examples/own_controller.py)"
)


def _load_controller(name: str) -> tuple[Any, dict[str, Any]]:
    """A controller by its command-line name, and the walker settings it brings (a policy's)."""
    from metawalker.control.pd import PDController, ZeroController, hip_spring

    kind, _, arg = name.partition(":")
    try:
        if name == "pd":
            return PDController(), {}
        if kind == "pd" and arg:
            return PDController(rate_hz=float(arg)), {}
        if name == "zero":
            return ZeroController(), {}
        if kind == "spring" and arg:
            return hip_spring(float(arg)), {}
    except ValueError as exc:
        raise UsageError(f"metawalker: controller {name!r}: {exc}") from None
    path = Path(name)
    if path.is_dir():
        raise UsageError(f"metawalker: controller {name!r} is a folder, not a policy file (.npz)")
    if path.suffix == ".npz" or path.exists():
        from metawalker.io.policyfile import PolicyFileError, load_policy

        try:
            policy = load_policy(path)
        except PolicyFileError as exc:
            raise UsageError(f"metawalker: {exc}") from None
        return policy.greedy_controller(), policy.walker_settings()
    if ":" in name and kind not in ("pd", "spring"):
        from metawalker.control.plugin import load_controller

        try:
            return load_controller(name), {}
        except ValueError as exc:
            raise UsageError(f"metawalker: controller {name!r}: {exc}") from None
    raise UsageError(f"metawalker: unknown controller {name!r}: use {CONTROLLERS_HELP}")


def _check_rates(policy: dict[str, Any], given: dict[str, Any], force: bool, command: str) -> None:
    """Refuse a control rate or physics step other than the policy's, unless ``force`` (then warn)."""
    for name in ("control_hz", "physics_dt_s"):
        if name in policy and name in given and given[name] != policy[name]:
            msg = (
                f"the policy was learned at {name} = {policy[name]:g}, not {given[name]:g}: its actions "
                "mean something else at another rate"
            )
            if not force:
                raise UsageError(f"metawalker {command}: {msg} (--force-rate to run it anyway)")
            print(f"warning: {msg}", file=sys.stderr)


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from metawalker.io.gif import GifWriter
    from metawalker.report.stats import spread
    from metawalker.runs import make_episode
    from metawalker.sim.stickfigure import StickFigureRenderer, snapshot
    from metawalker.task.episode import Episode, run_episode
    from metawalker.task.spec import TaskSpec

    if args.animate and Path(args.animate).suffix.lower() != ".gif":
        raise UsageError(
            f"metawalker simulate: --animate writes a GIF: give a FILE.gif, got {args.animate!r}"
        )
    controller, settings = _load_controller(args.controller)
    given = _spec_values(args, SIMULATE_SETTINGS)
    _check_rates(settings, given, args.force_rate, "simulate")
    values = {"max_footsteps": 10**9} | settings | given
    try:
        spec = TaskSpec(episode_timeout_s=args.duration, **values)
        episode = make_episode(spec, scheme=False)
        episode.record_steps = True
    except ValueError as exc:
        raise UsageError(f"metawalker simulate: {exc}") from None
    walker = episode.walker
    renderer = StickFigureRenderer() if args.animate else None
    every = max(1, round(walker.control_hz / args.fps)) if args.animate else 1
    gif = GifWriter(args.animate, walker.control_hz / every) if args.animate else None

    coder = getattr(controller, "coder", None)  # a learned policy's tile coder
    states: list[np.ndarray] = []

    def record(ep: Episode) -> None:
        w = ep.walker
        if coder is not None and ep.outcome is None:
            states.append(w.obs.copy())  # the state the next decision sees
        if renderer is not None and w.control_steps % every == 0:
            label = f"{controller.name}  t = {w.time_s:5.2f} s   footsteps {w.footsteps}"
            gif.add(renderer.draw(snapshot(w, renderer, label)))  # streamed to disk

    try:
        summary = run_episode(episode, controller, on_step=record if renderer or coder else None)
    except BaseException:
        if gif is not None:
            gif.abort()
        raise
    result = {
        "controller": controller.name,
        "terrain": walker.terrain.spec(),
        "control_hz": walker.control_hz,
        "pd_rate_hz": walker.pd_rate_hz,
        "duration_s": args.duration,
        "footsteps": summary.footsteps,
        "distance_m": summary.distance_m,
        "time_s": summary.time_s,
        "hip_speed_mps": summary.hip_speed_mps,
        "motor_work_j": summary.motor_work_j,
        "cost_of_transport": summary.cost_of_transport,
        "positive_work_j": summary.positive_work_j,
        "positive_work_cost_of_transport": summary.positive_work_cost_of_transport,
        "step_length_m": summary.mean_step_length_m,
        "step_length_spread_m": spread(summary.step_lengths_m) if summary.step_lengths_m else None,
        "step_frequency_hz": summary.footsteps / summary.time_s if summary.time_s else 0.0,
        "ended_by": summary.ended_by,
    }
    if coder is not None:
        result["state_outside_tile_ranges"] = coder.outside_ranges(np.array(states))
    if gif is not None:
        result["animation"] = str(gif.close())

    def human(r: dict[str, Any]) -> str:
        cot = "n/a" if r["cost_of_transport"] is None else f"{r['cost_of_transport']:.3f}"
        lines = [
            f"controller {r['controller']} on {r['terrain']} at "
            + (f"{r['pd_rate_hz']:g} Hz (the PD's rate)" if r["pd_rate_hz"] else f"{r['control_hz']:g} Hz"),
            f"  footsteps          {r['footsteps']}",
            f"  distance           {r['distance_m']:.2f} m in {r['time_s']:.2f} s",
            f"  average hip speed  {r['hip_speed_mps']:.3f} m/s",
            f"  steps              {r['step_frequency_hz']:.2f} Hz"
            + (
                f", {r['step_length_m']:.3f} m long (min {r['step_length_spread_m']['min']:.3f}, "
                f"max {r['step_length_spread_m']['max']:.3f})"
                if r["step_length_m"]
                else ""
            ),
            f"  cost of transport  {cot}  (motor work {r['motor_work_j']:.1f} J; positive work only: "
            f"{_fmt(r['positive_work_cost_of_transport'])})",
            f"  ended by           {r['ended_by']}",
        ]
        if "state_outside_tile_ranges" in r:
            shares = r["state_outside_tile_ranges"]
            worst = max((k for k in shares if k != "any"), key=shares.get)
            lines.append(
                f"  clipped states     {100 * shares['any']:.1f} % of the decisions outside the tile "
                f"ranges (most: {worst}, {100 * shares[worst]:.1f} %)"
            )
        if "animation" in r:
            lines.append(f"  animation          {r['animation']}")
        return "\n".join(lines)

    _emit(result, args.json, human)
    return 0


# --------------------------------------------------------------------------- analyze
ANALYZE_SETTINGS = ("terrain", "control_hz", "physics_dt_s", "torque_limit_nm", *GAIT)
FOOTFALL_SETTINGS = ("control_hz", "physics_dt_s", "torque_limit_nm", *GAIT)

GSN_AGREEMENT = 0.1
"""The gait sensitivity norm is reported as reliable when the values at the default floor
step and at half of it agree to this relative difference."""


def cmd_analyze(args: argparse.Namespace) -> int:
    from metawalker.analysis import find_limit_cycle, gait_sensitivity_norm
    from metawalker.control.pd import PDController
    from metawalker.runs import make_walker
    from metawalker.task.spec import TaskSpec

    controller, settings = _load_controller(args.controller)
    values = settings | _spec_values(args, ANALYZE_SETTINGS)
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

    _emit(_finite(result), args.json, human)
    return 0


MAX_KICKS = 1000
"""Most kicks ``analyze gait --kicks`` takes (each costs about five steps of walking)."""


def _kick_count(text: str) -> int:
    """``--kicks``: 0 (none) or from the fewest a map is fitted to up to :data:`MAX_KICKS`."""
    from metawalker.analysis.kicks import MIN_KICKS

    value = _int_at_least("--kicks", 0, MAX_KICKS)(text)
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

    controller, settings = _load_controller(args.controller)
    values = settings | _spec_values(args, FOOTFALL_SETTINGS)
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

    _emit(_finite(result), args.json, human)
    return 0


def _finite(obj: Any) -> Any:
    """``obj`` with non-finite floats as ``None`` (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


# --------------------------------------------------------------------------- transfer
def _names(text: str, option: str, command: str) -> list[str]:
    """A comma-separated list of names: at least one, none twice."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError(f"metawalker {command}: {option} needs at least one name, got {text!r}")
    if len(set(names)) != len(names):
        raise UsageError(f"metawalker {command}: {option} names one twice: {text!r}")
    return names


def _set_items(items: list[str] | None, command: str) -> list[tuple[str, str]]:
    """``--set KEY=VALUE`` items as (key, value text); each key at most once."""
    pairs: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"metawalker {command}: --set needs KEY=VALUE, got {item!r}")
        if key in pairs:
            raise UsageError(
                f"metawalker {command}: --set {key} is given twice ({key}={pairs[key]} and {item}); "
                "give it once"
            )
        pairs[key] = value
    return list(pairs.items())


def _perturbation_overrides(items: list[str] | None, command: str) -> dict[str, Any]:
    """``--set KEY=VALUE`` items as :class:`Perturbations` fields (TOML values; a number for a range)."""
    import tomllib

    from metawalker.task.perturbations import perturbation_fields

    known = perturbation_fields()
    ranges = {"delay_ms", "motor_lag_ms", "friction_scale"}
    out: dict[str, Any] = {}
    for key, value in _set_items(items, command):
        if key not in known:
            raise UsageError(
                f"metawalker {command}: --set {key}: unknown perturbation (known: {', '.join(known)})"
            )
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            raise UsageError(
                f"metawalker {command}: --set {key}: not a number or a list: {value!r}"
            ) from None
        if key in ranges and isinstance(parsed, int | float) and not isinstance(parsed, bool):
            parsed = [parsed, parsed]
        out[key] = parsed
    return out


def cmd_transfer(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from metawalker.configtools import ConfigError, from_dict, to_dict
    from metawalker.control.gains import PDGains
    from metawalker.control.pd import PDController
    from metawalker.experiments.transfer import (
        LINK_CONDITIONS,
        TransferSettings,
        check_link_conditions,
        evaluate,
        evaluate_on_link,
        pd_policy,
        policy_spec,
    )
    from metawalker.io.policyfile import Policy, PolicyFileError, load_policy
    from metawalker.report.stats import wilson_interval
    from metawalker.robot.sensing import Sensing
    from metawalker.task.perturbations import MIX, Perturbations, physics_steps
    from metawalker.task.spec import TaskSpec

    if not args.policies and not args.pd and not args.pd_gains:
        raise UsageError("metawalker transfer: give one or more policy files, or --pd for Meta's PD")
    controllers = []
    for name in args.policies:
        try:
            policy = load_policy(name)
        except PolicyFileError as exc:
            raise UsageError(f"metawalker transfer: {exc}") from None
        controllers.append((name, policy, policy_spec(policy)))
    sensing = _sensing(args, "metawalker transfer")
    # On the robot link Meta's PD runs in the on-board runtime (a residual with a zero table).
    for source, gains in ([("pd", PDGains())] if args.pd else []) + [
        (f"pd {g.kp_nm_per_rad:g},{g.kd_nms_per_rad:g},{g.reference_rad:g}", g) for g in args.pd_gains
    ]:
        pd = PDController(gains) if sensing.exact else pd_policy(gains)
        controllers.append((source, pd, TaskSpec()))
    overrides = _perturbation_overrides(args.set, "transfer")
    conditions = (
        tuple(_names(args.conditions, "--conditions", "transfer")) if args.conditions is not None else None
    )
    if not sensing.exact:
        if args.long_walk:
            raise UsageError(
                "metawalker transfer: --long-walk runs in the simulator's loop, not with sensing options"
            )
        conditions = conditions or LINK_CONDITIONS
    try:
        mix = from_dict(Perturbations, to_dict(MIX) | overrides, "perturbations")
        settings = TransferSettings(
            episodes=args.episodes,
            seed=args.seed,
            perturbations=mix,
            long_walk_s=args.long_walk,
            **({"conditions": conditions} if conditions else {}),
        )
    except (ConfigError, ValueError) as exc:
        raise UsageError(f"metawalker transfer: {exc}") from None
    for name, _, spec in controllers:
        try:
            physics_steps(mix.delay_ms, spec.physics_dt_s)
        except ValueError as exc:
            raise UsageError(f"metawalker transfer: {name}: {exc}") from None
    if not sensing.exact:
        try:
            check_link_conditions(settings)
        except ValueError as exc:
            raise UsageError(f"metawalker transfer: {exc}") from None
    bar = tqdm(
        total=len(controllers) * len(settings.conditions),
        unit="condition",
        desc="transfer",
        disable=args.json or args.quiet,
    )
    results = []
    for source, controller, spec in controllers:
        if isinstance(controller, Policy) and sensing.exact:
            controller = controller.greedy_controller()
        if isinstance(controller, Policy):  # as the robot runs it: the on-board runtime on the link
            name = "Meta's PD" if source.startswith("pd") else controller.greedy_controller().name
            bar.set_postfix_str(name, refresh=False)
            try:
                result = evaluate_on_link(controller, spec, settings, sensing, name)
            except ValueError as exc:
                raise UsageError(f"metawalker transfer: {exc}") from None
            bar.update(len(settings.conditions))
        else:
            bar.set_postfix_str(controller.name, refresh=False)
            result = evaluate(controller, spec, settings, progress=lambda _name: bar.update(1))
        for row in result["conditions"]:
            ci = wilson_interval(row["successes"], row["episodes"])
            row["success_ci"] = [ci.low, ci.high]
        results.append({"source": source} | result)
    bar.close()
    summary = {"episodes": settings.episodes, "seed": settings.seed, "controllers": results}

    def human(r: dict[str, Any]) -> str:
        lines = []
        for c in r["controllers"]:
            lines.append(
                f"{c['controller']} ({c['source']}), {r['episodes']} episodes per condition, seed {r['seed']}"
                + (
                    f"; on the robot link, sensing {Sensing(**c['sensing']).describe()}"
                    if "sensing" in c
                    else ""
                )
            )
            lines.append(
                f"  {'condition':<16} {'success':>8} {'rate':>5}  {'95 % interval':<13}  {'speed':>5}  "
                f"{'CoT':>5}  perturbation"
            )
            for row in c["conditions"]:
                lo, hi = row["success_ci"]
                what = (
                    "all of them at once, drawn per episode"
                    if row["condition"] == "mix"
                    else row["perturbation"]
                )
                lines.append(
                    f"  {row['condition']:<16} {row['successes']:>4}/{row['episodes']:<3} "
                    f"{row['success_rate']:>5.2f}  [{lo:.2f}, {hi:.2f}]   {_fmt(row['speed_mps']):>5}  "
                    f"{_fmt(row['cost_of_transport']):>5}  {what}"
                )
            walk = c.get("long_walk")
            if walk is not None:
                lines.append(
                    f"  long walk, {walk['seconds']:g} s on the nominal robot, no footstep limit: "
                    f"{walk['footsteps']} footsteps in {walk['time_s']:.1f} s, ended by {walk['ended_by']}, "
                    f"{_fmt(walk['speed_mps'])} m/s, CoT {_fmt(walk['cost_of_transport'])}: "
                    + ("walked all of it" if walk["walked_all"] else "did not walk all of it")
                )
        lines.append(
            "success: 16 footsteps (the nominal robot is deterministic: one episode); speed [m/s] and CoT: "
            "means over the successful episodes"
        )
        return "\n".join(lines)

    _emit(_finite(summary), args.json, human)
    return 0


# --------------------------------------------------------------------------- learn
def cmd_learn(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from metawalker.configtools import ConfigError
    from metawalker.io.policyfile import PolicyFileError, load_policy
    from metawalker.runs import Continuation, RunConfig, learn

    if args.out is not None and not args.out.strip():
        raise UsageError("metawalker learn: --out needs a folder, got an empty path")
    fields: dict[str, Any] = {"minutes": args.minutes} | _spec_values(args, LEARN_SETTINGS)
    if args.seed is not None:
        fields["seed"] = args.seed
    if args.randomize is not None:
        fields["randomize"] = args.randomize
    if args.preset is not None:
        fields["preset"] = args.preset
    continued = None
    try:
        if args.from_file:
            try:
                policy = load_policy(args.from_file)
            except PolicyFileError as exc:
                raise UsageError(f"metawalker learn: {exc}") from None
            _check_rates(policy.walker_settings(), fields, args.force_rate, "learn")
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

    _emit(summary, args.json, human)
    return 130 if result.summary["interrupted"] else 0


# --------------------------------------------------------------------------- sweep / reproduce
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
    for key, value in _set_items(args.set, args.command):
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
                    f"speed avg {_fmt(row['avg_speed'])} ({_fmt(p[0])}) max {_fmt(row['max_speed'])} "
                    f"({_fmt(p[1])})  CoT avg {_fmt(row['avg_cot'])} ({_fmt(p[2])}) "
                    f"min {_fmt(row['min_cot'])} ({_fmt(p[3])})"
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

    _emit(summary, args.json, human)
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


def cmd_report(args: argparse.Namespace) -> int:
    from metawalker.io.store import FolderBusyError, NotOurFolderError
    from metawalker.pipeline import write_report

    def notify(line: str) -> None:
        print(f"metawalker report: {line}", file=sys.stderr, flush=True)

    workers = args.workers or os.cpu_count() or 1
    try:
        path = write_report(args.results, workers=workers, progress=True, notify=notify)
    except (FileNotFoundError, NotOurFolderError, FolderBusyError) as exc:
        raise UsageError(f"metawalker report: {exc}") from None
    print(f"report: {path}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from metawalker.experiments.compare import ALGORITHMS
    from metawalker.pipeline import run_compare

    algos = _names(args.algos, "--algos", "compare")
    problems = _names(args.problems, "--problems", "compare")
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
        list(range(args.seeds)),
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
                f"{_fmt(row['first_walk_median_min'], 1):>10}  {row['final_walking']}/{row['seeds']:<12} "
                f"{_fmt(row['final_speed_mps'], 3):>5}  {_fmt(row['final_cot'], 3):>5}  "
                f"{_fmt(row['wall_s_mean'], 0):>6}"
            )
        lines.append(f"report: {r['report']}")
        return "\n".join(lines)

    _emit(result, args.json, human)
    return 0 if not outcome.failed else 1


# --------------------------------------------------------------------------- model
def cmd_model(args: argparse.Namespace) -> int:
    from metawalker.robot.mjcf import SimOptions, build_mjcf
    from metawalker.robot.terrain import parse_terrain
    from metawalker.task.spec import MAX_TORQUE_NM, require_range

    if args.torque_limit_nm is not None:
        try:
            require_range("--torque-limit-nm", args.torque_limit_nm, 0.0, MAX_TORQUE_NM, "N m", low_open=True)
        except ValueError as exc:
            raise UsageError(f"metawalker model: {exc}") from None

    xml = build_mjcf(
        terrain=args.terrain or parse_terrain("flat"),
        options=SimOptions(physics_dt_s=args.physics_dt_s) if args.physics_dt_s else SimOptions(),
        hip_torque_limit_nm=args.torque_limit_nm,
        tiles_at_top=False,
    )
    # Compile once so that a file we write is known to load.
    import mujoco

    model = mujoco.MjModel.from_xml_string(xml)
    if args.xml == "-":
        sys.stdout.write(xml)
        return 0
    path = Path(args.xml)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(xml)
    print(
        f"wrote {path} ({model.nbody - 1} bodies, {model.njnt} joints, {model.ngeom} geoms; "
        f"open it with: python -m mujoco.viewer --mjcf={path})"
    )
    return 0


# --------------------------------------------------------------------------- export
def cmd_export(args: argparse.Namespace) -> int:
    from metawalker.io.policyfile import PolicyFileError, load_policy
    from metawalker.runtime.cexport import BUILD, export_c

    try:
        policy = load_policy(args.policy)
    except PolicyFileError as exc:
        raise UsageError(f"metawalker export: {exc}") from None
    if not args.c_dir.strip():
        raise UsageError("metawalker export: --c needs a folder, got an empty path")
    out = Path(args.c_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"metawalker export: --c {out} is a file, not a folder")
    try:
        written = export_c(policy, out, weights=args.weights, learning=args.learning, seed=args.seed)
    except ValueError as exc:
        raise UsageError(f"metawalker export: {exc}") from None
    result = {
        "policy": str(args.policy),
        "out": str(out),
        "files": [p.name for p in written.files],
        "learning": args.learning,
        "weights": written.weights,
        "weight_bytes": written.weight_bytes,
        "data_bytes": written.data_bytes,
        "build": BUILD,
    }

    def human(r: dict[str, Any]) -> str:
        return "\n".join(
            [
                f"wrote a {'learning' if r['learning'] else 'greedy'} C99 controller for {r['policy']} "
                f"to {r['out']}/: {', '.join(r['files'])}",
                f"  weights            {r['weights']}, {r['weight_bytes'] / 2**20:.2f} MiB "
                f"(all constant data {r['data_bytes'] / 2**20:.2f} MiB)",
                f"  build and test     cd {r['out']} && {r['build']} -o metawalker_test",
                "                     ./metawalker_test states FILE  (see metawalker_test.c)",
            ]
        )

    _emit(result, args.json, human)
    return 0


# --------------------------------------------------------------------------- import
def cmd_import(args: argparse.Namespace) -> int:
    from metawalker.runtime.robotstate import RobotStateError, import_robot_state

    out = Path(args.out)
    if out.suffix != ".npz" or out.is_dir():
        raise UsageError(f"metawalker import: --out {out} must name a policy file ending in .npz")
    try:
        written, state = import_robot_state(args.robot_state, out)
    except RobotStateError as exc:
        raise UsageError(f"metawalker import: {exc}") from None
    start = state.policy
    result = {
        "robot_state": str(args.robot_state),
        "out": str(written),
        "start_checksum": start.get("checksum"),
        "learning_time_s": state.learning_time_s,
        "learning_runs": state.learning_runs,
        "learning_time_on_board_s": state.learning_time_s - float(start.get("learning_time_s", 0.0)),
        "runs_on_board": state.runs_on_board,
        "discarded": state.discarded,
        "table_bits": state.table_bits,
    }

    def human(r: dict[str, Any]) -> str:
        return "\n".join(
            [
                f"wrote {r['out']}: what the robot learned ({r['robot_state']})",
                f"  on board           {r['runs_on_board']} episodes ({r['discarded']} discarded), "
                f"{r['learning_time_on_board_s']:.1f} s of learning, a float{r['table_bits']} table",
                f"  in all             {r['learning_runs']} episodes, {r['learning_time_s'] / 60:.2f} min",
                f"  started from       the policy of checksum {str(r['start_checksum'])[:16]}",
            ]
        )

    _emit(result, args.json, human)
    return 0


# --------------------------------------------------------------------------- onboard
def _check_save_path(name: str, path: Path, force: bool) -> None:
    """Refuse a ``--save`` path before the run: a folder, a missing or unwritable folder, or
    an existing file without ``--force``."""
    if not str(path).strip():
        raise UsageError(f"{name}: --save needs a file name, got an empty path")
    if path.is_dir():
        raise UsageError(f"{name}: --save {path} is a folder; give a file name, e.g. {path / 'policy.npz'}")
    if not path.parent.is_dir():
        raise UsageError(f"{name}: --save {path}: the folder {path.parent} does not exist")
    if path.exists() and not force:
        raise UsageError(f"{name}: --save {path} exists; choose another file, or --force to replace it")
    if not os.access(path.parent, os.W_OK):
        raise UsageError(f"{name}: --save {path}: cannot write in {path.parent}")


def _pd_gains(text: str) -> Any:
    """An argparse type: Meta's PD gains as KP,KD,REF."""
    from metawalker.control.gains import RESIDUAL_RANGES, PDGains

    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"--pd-gains takes KP,KD,REF (three numbers), got {text!r}")
    for value, (low, high, unit) in zip(values, RESIDUAL_RANGES.values(), strict=True):
        if not (math.isfinite(value) and low <= value <= high):
            raise argparse.ArgumentTypeError(
                f"--pd-gains {text}: {value:g} is outside [{low:g}, {high:g}] {unit}"
            )
    return PDGains(*values)


def _add_sensing(p: argparse.ArgumentParser) -> None:
    """The robot's sensing options (``metawalker.robot.sensing.Sensing``)."""
    p.add_argument(
        "--encoder-cpr",
        type=_int_at_least("--encoder-cpr", 0, 2**24),
        default=0,
        metavar="N",
        help="joint angles as encoder counts, N per revolution, and rates as their differences per tick "
        "(default 0: exact angles and rates)",
    )
    p.add_argument(
        "--rate-filter-hz",
        type=_non_negative_float("--rate-filter-hz", 1e5, "Hz"),
        default=0.0,
        metavar="HZ",
        help="with --encoder-cpr: a first-order low-pass filter on the differenced counts (default 0: none)",
    )
    p.add_argument(
        "--body-from",
        choices=["inclinometer", "ankle"],
        default="inclinometer",
        help="the body's absolute angle from an inclinometer (default, exact) or from the stance ankle's "
        "encoder, the foot taken as flat",
    )


def _sensing(args: argparse.Namespace, name: str) -> Any:
    from metawalker.robot.sensing import Sensing

    try:
        return Sensing(args.encoder_cpr, args.rate_filter_hz, args.body_from)
    except ValueError as exc:
        raise UsageError(f"{name}: {exc}") from None


def cmd_onboard(args: argparse.Namespace) -> int:
    from metawalker.io.policyfile import PolicyFileError, load_policy
    from metawalker.robot.sensing import Sensing
    from metawalker.runs import RunConfig, make_episode
    from metawalker.runtime import OnboardController, run_loop
    from metawalker.sim.link import SimLink

    name = "metawalker onboard"
    if args.save is not None and not args.keep_learning:
        raise UsageError(f"{name}: --save needs --keep-learning (a greedy run learns nothing)")
    if args.save is not None:
        _check_save_path(name, Path(args.save), args.force)
    try:
        policy = load_policy(args.policy)
    except PolicyFileError as exc:
        raise UsageError(f"{name}: {exc}") from None
    ctl = None
    if args.runtime == "python":
        try:
            ctl = OnboardController(policy, keep_learning=args.keep_learning, seed=args.seed)
        except ValueError as exc:
            raise UsageError(f"{name}: {exc}") from None
    tick_ms = float(policy.task_spec().physics_dt_s) * 1e3
    delay_steps = round(args.delay_ms / tick_ms)
    if abs(delay_steps * tick_ms - args.delay_ms) > 1e-9 * max(1.0, args.delay_ms):
        raise UsageError(
            f"{name}: --delay-ms must be a whole number of {tick_ms:g} ms ticks, got {args.delay_ms:g}"
        )
    sensing = _sensing(args, name)
    episode = make_episode(RunConfig.from_dict(policy.config), "flat")
    link = SimLink(
        episode.walker, delay_steps=delay_steps, noise_sigma=args.noise, seed=args.noise_seed, sensing=sensing
    )
    live_tty = sys.stdout.isatty() and not args.json
    live = sys.stdout if not args.json else sys.stderr

    def on_second(r) -> None:
        line = (
            f"t {r.time_s:5.0f} s  footsteps {r.footsteps:4d}  speed {r.speed_mps:5.3f} m/s  "
            f"torque {r.last_torque_nm:+6.3f} N m  episodes {r.episodes}"
        )
        if r.realtime:
            line += f"  missed {r.missed_deadlines}" if ctl is not None else f"  late {r.late_commands}"
        if live_tty:
            print("\r" + line, end="", file=live, flush=True)
        else:
            print(line, file=live, flush=True)

    try:
        if ctl is None:
            report, saved = _onboard_c(args, policy, link, on_second)
        else:
            report = run_loop(link, ctl, args.seconds, realtime=args.realtime, on_second=on_second)
            saved = str(ctl.save(args.save)) if args.save else None
    except KeyboardInterrupt:  # as learn does: keep what was learned (on board in Python)
        if live_tty:
            print(file=live)
        if args.save is None or ctl is None:
            raise
        saved = str(ctl.save(args.save))
        print(
            f"{name}: interrupted after {ctl.learning_time_s_so_far:.1f} s of learning; saved {saved}",
            file=sys.stderr,
        )
        return 130
    finally:
        link.close()
    if live_tty:
        print(file=live)
    result = {
        "policy": str(args.policy),
        "link": args.link,
        "runtime": args.runtime,
        "keep_learning": args.keep_learning,
        "tick_ms": tick_ms,
        "delay_steps": delay_steps,
        "noise": args.noise,
        "sensing": sensing.to_dict(),
        **report.to_dict(),
    }
    if saved is not None:
        result["saved"] = saved

    def human(r: dict[str, Any]) -> str:
        lines = [
            f"onboard on the {r['link']} link ({'learning' if r['keep_learning'] else 'greedy'}, "
            f"tick {r['tick_ms']:g} ms, delay {r['delay_steps']} ticks, noise {r['noise']:g}, "
            f"sensing {Sensing(**r['sensing']).describe()}): "
            f"{r['time_s']:.1f} s in {r['wall_s']:.1f} s wall",
            f"  footsteps          {r['footsteps']}",
            f"  distance           {r['distance_m']:.3f} m",
            f"  speed              {r['speed_mps']:.3f} m/s",
            f"  cost of transport  {_fmt(r['cost_of_transport'], 4)}",
            f"  episodes           {r['episodes']} ({', '.join(r['outcomes']) or 'none ended'})",
            f"  outcome            {r['outcome']}",
        ]
        if r["realtime"] and r["runtime"] == "c":
            lat, comp = r["latency_us"], r["compute_us"]
            lines += [
                f"  latency            median {lat['p50']:.0f} us, 99.9 % {lat['p99.9']:.0f} us, "
                f"max {lat['max']:.0f} us (readings out to command in; controller {r['scheduling']}, "
                f"simulator {r['simulator_scheduling']})",
                f"  controller compute mean {comp['mean']:.1f} us, max {comp['max']:.1f} us wall; "
                f"CPU time max {r['compute_cpu_us']['max']:.1f} us (control tick "
                f"{r['compute_control_max_us']:.1f} us), {r['compute_over_budget']} ticks over 10 % "
                "of a tick",
                f"  late commands      {r['late_commands']} of {r['ticks']} ticks held: "
                f"{r['late_compute']} compute, {r['late_hardware']} simulator, "
                f"{r['late_preempted']} preemption or transport",
            ]
        elif r["realtime"]:
            lines.append(
                f"  missed deadlines   {r['missed_deadlines']} of {r['ticks']} ticks "
                f"(worst {r['worst_late_ms']:.2f} ms late)"
            )
            lines.append(
                f"  tick work          mean {r['mean_tick_us']:.0f} us, longest {r['max_tick_ms']:.2f} ms, "
                f"{r['overruns']} ticks longer than {r['tick_ms']:g} ms"
            )
        if "saved" in r:
            lines.append(f"  saved              {r['saved']}")
        return "\n".join(lines)

    _emit(result, args.json, human)
    return 0


def _onboard_c(args: argparse.Namespace, policy: Any, link: Any, on_second: Any) -> tuple[Any, str | None]:
    """``onboard --runtime c``: export, compile and run the C controller in its own process."""
    import tempfile

    from metawalker.runtime.cloop import CControllerProcess, build_robot_program, run_c_loop
    from metawalker.runtime.robotstate import import_robot_state

    name = "metawalker onboard"
    with tempfile.TemporaryDirectory(prefix="metawalker-c-") as tmp:
        try:
            program = build_robot_program(policy, Path(tmp), learning=args.keep_learning, seed=args.seed)
        except (RuntimeError, ValueError) as exc:
            raise UsageError(f"{name}: {exc}") from None
        state = Path(tmp) / "robot.state"
        fifo = args.realtime and args.sched_fifo
        cores = sorted(os.sched_getaffinity(0)) if fifo and hasattr(os, "sched_getaffinity") else []
        process = CControllerProcess(
            program, state, realtime_priority=fifo, cpu=cores[-1] if len(cores) > 1 else None
        )
        try:
            report = run_c_loop(
                link,
                process,
                args.seconds,
                realtime=args.realtime,
                restart_after_end=args.keep_learning,
                on_second=on_second,
                sched_fifo=fifo,
            )
            if args.keep_learning:
                process.save()
        finally:
            process.close()
        saved = str(import_robot_state(state, args.save)[0]) if args.save else None
    return report, saved


# --------------------------------------------------------------------------- bench
def cmd_bench(args: argparse.Namespace) -> int:
    from metawalker import benchmarks

    if args.what == "learn":
        seconds = args.seconds if args.seconds is not None else 600.0
        result = benchmarks.bench_learn(seconds=seconds, pairs=args.pairs, **_hz(args))
        _emit(result, args.json, benchmarks.describe_learn)
    else:
        seconds = args.seconds if args.seconds is not None else 20.0
        result = benchmarks.bench_sim(seconds=seconds, pairs=args.pairs, **_hz(args))
        _emit(result, args.json, benchmarks.describe_sim)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2, default=_json_default) + "\n")
    return 0


def _hz(args: argparse.Namespace) -> dict[str, float]:
    return {"control_hz": args.control_hz} if args.control_hz else {}


# --------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``metawalker`` command."""
    from metawalker.experiments.config import MAX_EVAL_FLOORS
    from metawalker.runs import MAX_MINUTES, PRESETS, RANDOMIZE
    from metawalker.runtime.cexport import DEFAULT_WEIGHTS, WEIGHT_TYPES
    from metawalker.task.spec import MAX_EPISODE_S, MIN_CONTROL_HZ

    p = _Parser(prog="metawalker", description="Learning to control the Meta passive dynamic walker.")
    p.add_argument("--version", action="version", version=f"metawalker {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")

    s = sub.add_parser("simulate", help="run a controller on the walker and summarise the walk")
    s.add_argument("--controller", default="pd", help=CONTROLLERS_HELP)
    s.add_argument(
        "--duration",
        type=_positive_float("--duration", MAX_EPISODE_S),
        default=60.0,
        help="simulated seconds (default 60)",
    )
    _spec_options(s, SIMULATE_SETTINGS, "the policy's, else ")
    s.add_argument("--animate", metavar="FILE.gif", default=None, help="write a GIF of the walk")
    s.add_argument("--fps", type=_positive_float("--fps", 100.0, 1.0), default=25.0, help="GIF frame rate")
    s.add_argument(
        "--force-rate", action="store_true", help="run a policy at another rate than it learned at"
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_simulate)

    lp = sub.add_parser("learn", help="learn a controller with Watkins' Q(lambda)")
    lp.add_argument(
        "--seed",
        type=_seed("--seed"),
        default=None,
        help="seed of the weights, exploration and floors (default: the --from policy's, else 0)",
    )
    lp.add_argument(
        "--minutes",
        type=_positive_float("--minutes", MAX_MINUTES),
        default=60.0,
        help="simulated minutes of learning (default 60)",
    )
    lp.add_argument("--force-rate", action="store_true", help="continue a policy at another rate")
    lp.add_argument(
        "--randomize",
        choices=RANDOMIZE,
        default=None,
        help="learn on robots drawn anew every learning run (domain randomisation): mix, or one "
        "perturbation of 'metawalker transfer' (default: the --from policy's, else none: the paper)",
    )
    lp.add_argument(
        "--preset",
        choices=list(PRESETS),
        default=None,
        help="a named bundle of settings beyond the paper's learner, expanded before the options "
        "given here (which win): " + "; ".join(f"{p.name}: {p.reason}" for p in PRESETS.values()),
    )
    _spec_options(lp, LEARN_SETTINGS, "the --from policy's, else ")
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

    def sweep_args(parser: argparse.ArgumentParser, overrides: bool = True) -> None:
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

    rp = sub.add_parser("reproduce", help="run the paper's experiments and write the report")
    group = rp.add_mutually_exclusive_group()
    group.add_argument(
        "--quick",
        action="store_true",
        help="few seeds, short runs: every table and plot in minutes (default)",
    )
    group.add_argument("--full", action="store_true", help="the paper's protocol (50 seeds per problem)")
    sweep_args(rp)
    rp.set_defaults(func=cmd_reproduce)

    sw = sub.add_parser("sweep", help="run experiment config files (TOML) and write their report")
    sw.add_argument("configs", nargs="+", metavar="CONFIG.toml", help="experiment files (see configs/)")
    group = sw.add_mutually_exclusive_group()
    group.add_argument("--quick", action="store_true", help="use the files' [quick] settings")
    group.add_argument("--full", action="store_true", help="use the files' [full] settings")
    sweep_args(sw)
    sw.set_defaults(func=cmd_sweep)

    cp = sub.add_parser("compare", help="Q(lambda) beside PPO and SAC on the same robot, rewards and budget")
    cp.add_argument("--problems", default="walk", help="comma-separated problems (default walk)")
    cp.add_argument("--seeds", type=_seed_count, default=3, help="seeds 0..N-1 (default 3)")
    cp.add_argument(
        "--minutes",
        type=_positive_float("--minutes", MAX_MINUTES),
        default=30.0,
        help="simulated minutes of learning per run (default 30)",
    )
    cp.add_argument("--algos", default="qlambda,ppo,sac", help="comma-separated: qlambda, ppo, sac")
    sweep_args(cp, overrides=False)
    cp.set_defaults(func=cmd_compare)

    rpt = sub.add_parser(
        "report",
        help="(re)write the report of a results folder (testing new download candidates and verdict "
        "floors first)",
    )
    rpt.add_argument("results", metavar="DIR", help="a folder written by reproduce or sweep")
    rpt.add_argument(
        "--workers",
        type=_positive_int("--workers"),
        default=None,
        help="processes for those tests (default: all CPUs)",
    )
    rpt.set_defaults(func=cmd_report)

    m = sub.add_parser("model", help="write the MJCF model (opens in MuJoCo's viewer)")
    m.add_argument("--xml", required=True, metavar="FILE", help="output file, or - for stdout")
    _spec_options(m, ("terrain", "physics_dt_s", "torque_limit_nm"), "")
    m.set_defaults(func=cmd_model)

    an = sub.add_parser("analyze", help="gait analysis: limit cycle, Floquet multipliers, gait sensitivity")
    an_sub = an.add_subparsers(dest="analysis", required=True, parser_class=_Parser, metavar="WHAT")
    g = an_sub.add_parser("gait", help="the controller's period-one gait on the step-to-step map")
    g.add_argument("--controller", default="pd", help=CONTROLLERS_HELP)
    _spec_options(g, ANALYZE_SETTINGS, "the policy's, else ")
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
        "--terrain", type=_terrain, default=_terrain("tiles:1"), help="flat or tiles:H_CM (default: tiles:1)"
    )
    ff.add_argument(
        "--floors",
        type=_int_at_least("--floors", 1, MAX_EVAL_FLOORS),
        default=20,
        help="evaluation floors (default: 20)",
    )
    ff.add_argument(
        "--eval-seed",
        type=_seed("--eval-seed"),
        default=1000,
        help="seed of the evaluation floors (default: 1000, the report's)",
    )
    _spec_options(ff, FOOTFALL_SETTINGS, "the policy's, else ")
    ff.add_argument("--json", action="store_true", help="print one JSON object")
    ff.set_defaults(func=cmd_footfall)

    ex = sub.add_parser("export", help="write a policy for the robot: a dependency-free C99 controller")
    ex.add_argument("policy", metavar="POLICY", help="a policy file (.npz), e.g. runs/walk-seed0/policy.npz")
    ex.add_argument("--c", dest="c_dir", metavar="DIR", required=True, help="write the C99 controller here")
    ex.add_argument(
        "--weights",
        choices=list(WEIGHT_TYPES),
        default=None,
        help=f"precision of the stored weights (default {DEFAULT_WEIGHTS}, with --learning float64; "
        "see docs/runtime.md)",
    )
    ex.add_argument(
        "--learning",
        action="store_true",
        help="the controller keeps learning on board (Watkins' Q(lambda); weights float64 by default)",
    )
    ex.add_argument(
        "--seed",
        type=_seed("--seed"),
        default=None,
        help="with --learning: exploration seed (default: the policy's)",
    )
    ex.add_argument("--json", action="store_true", help="print one JSON object")
    ex.set_defaults(func=cmd_export)

    im = sub.add_parser("import", help="bring home what a learning C controller learned: a policy file")
    im.add_argument("robot_state", metavar="ROBOT_STATE", help="the file mw_save_state wrote on the robot")
    im.add_argument("--out", required=True, metavar="POLICY.npz", help="write the policy file here")
    im.add_argument("--json", action="store_true", help="print one JSON object")
    im.set_defaults(func=cmd_import)

    ob = sub.add_parser("onboard", help="run the on-board controller on a robot link (the simulated robot)")
    ob.add_argument(
        "--link", choices=["sim"], required=True, help="the robot: sim, the MuJoCo model behind the link"
    )
    ob.add_argument("--policy", required=True, metavar="FILE", help="a policy file (.npz)")
    ob.add_argument(
        "--keep-learning", action="store_true", help="learn on board, restarting after every episode"
    )
    ob.add_argument(
        "--save", metavar="FILE", default=None, help="with --keep-learning: write the policy here"
    )
    ob.add_argument("--force", action="store_true", help="let --save replace an existing file")
    ob.add_argument(
        "--seed", type=_seed("--seed"), default=None, help="exploration seed (default: the policy's)"
    )
    ob.add_argument(
        "--seconds", type=_positive_float("--seconds", MAX_EPISODE_S), default=20.0, help="robot time (s)"
    )
    ob.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="pace the ticks to the wall clock and count missed deadlines (default on)",
    )
    ob.add_argument(
        "--delay-ms",
        type=_non_negative_float("--delay-ms", MAX_DELAY_MS, "ms"),
        default=0.0,
        help="control delay, whole ticks (ms)",
    )
    ob.add_argument(
        "--noise",
        type=_non_negative_float("--noise", MAX_NOISE, "rad and rad/s"),
        default=0.0,
        metavar="SIGMA",
        help="Gaussian noise on every encoder angle (rad) and rate (rad/s)",
    )
    ob.add_argument("--noise-seed", type=_seed("--noise-seed"), default=0, help="seed of the sensor noise")
    _add_sensing(ob)
    ob.add_argument(
        "--runtime",
        choices=["python", "c"],
        default="python",
        help="python: OnboardController in this process (default); c: the exported C controller, "
        "compiled with cc, in a process of its own over pipes (late commands held)",
    )
    ob.add_argument(
        "--sched-fifo",
        action="store_true",
        help="with --runtime c and --realtime: the simulator and the controller under SCHED_FIFO where "
        "permitted, the controller on a core of its own",
    )
    ob.add_argument("--json", action="store_true", help="print one JSON object (live lines go to stderr)")
    ob.set_defaults(func=cmd_onboard)

    tr = sub.add_parser(
        "transfer", help="success under what differs on the real robot: delay, noise, motor, masses, floor"
    )
    tr.add_argument("policies", nargs="*", metavar="POLICY", help="policy files (.npz)")
    tr.add_argument(
        "--pd", action="store_true", help="also evaluate Meta's PD (at 2 kHz in the physics loop)"
    )
    tr.add_argument(
        "--pd-gains",
        action="append",
        default=[],
        type=_pd_gains,
        metavar="KP,KD,REF",
        help="also Meta's PD with these gains (N m/rad, N m s/rad, rad; repeatable), e.g. 40,2,0.7 for "
        "the gain grid's most tile-robust",
    )
    tr.add_argument(
        "--episodes",
        type=_int_at_least("--episodes", 1, 100_000),
        default=100,
        help="episodes per perturbed condition (default 100; the nominal robot gets one)",
    )
    tr.add_argument("--seed", type=_seed("--seed"), default=0, help="seed of the drawn robots (default 0)")
    tr.add_argument(
        "--conditions",
        default=None,
        help="comma-separated conditions (default all): nominal, delay, sensor_noise, quantization, "
        "torque_ripple, motor_lag, masses, inertias, ankle_stiffness, friction, tiles, mix",
    )
    tr.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a magnitude of the mix (and of that perturbation alone), e.g. --set delay_ms=10 (a fixed "
        "10 ms), --set 'delay_ms=[0, 40]', --set encoder_bits=10, --set mass_scale=0.2",
    )
    tr.add_argument(
        "--long-walk",
        type=_non_negative_float("--long-walk"),
        default=0.0,
        metavar="S",
        help="then walk each controller S simulated seconds on the nominal robot with no footstep "
        "limit, as the download candidates do (60); default 0: none",
    )
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_sensing(tr)
    tr.add_argument("--json", action="store_true", help="print one JSON object")
    tr.set_defaults(func=cmd_transfer)

    b = sub.add_parser("bench", help="throughput benchmarks, one core")
    b.add_argument(
        "what",
        choices=["sim", "learn"],
        help="sim: PD walk vs raw mj_step; learn: the learning loop vs raw mj_step",
    )
    b.add_argument(
        "--seconds",
        type=_positive_float("--seconds", MAX_EPISODE_S, 1.0),
        default=None,
        help="simulated seconds measured (default: sim 20, learn 600)",
    )
    b.add_argument("--control-hz", type=_positive_float("--control-hz", 1000.0, MIN_CONTROL_HZ), default=None)
    b.add_argument(
        "--pairs",
        type=_int_at_least("--pairs", 1, 1000),
        default=21,
        help="interleaved blocks of the PD walk (sim) or the learning loop (learn) and of raw mj_step "
        "on the same states (default 21)",
    )
    b.add_argument("--out", default=None, help="also write the JSON result to this file")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``metawalker`` console script."""
    parser = build_parser()
    debug = os.environ.get("METAWALKER_DEBUG") == "1"
    try:
        args = parser.parse_args(argv)
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return status
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (| head): stop quietly, like other tools
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except Exception as exc:
        if debug:
            raise
        from metawalker.io.store import FolderBusyError, NotOurFolderError

        if isinstance(exc, FolderBusyError | NotOurFolderError | PermissionError):  # a refusal, not a bug
            print(f"error: {str(exc).splitlines()[0]}", file=sys.stderr)
            return 2
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"error: {msg} (set METAWALKER_DEBUG=1 for a traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
