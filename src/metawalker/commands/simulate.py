"""The ``metawalker`` commands simulate, model and bench: a walk, the model, the step rate."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from metawalker.commands.common import (
    CONTROLLERS_HELP,
    UsageError,
    check_rates,
    controller_from_name,
    emit,
    fmt,
    gait_setting_names,
    int_at_least,
    json_default,
    positive_float,
    spec_options,
    spec_values,
)


def simulate_settings() -> tuple[str, ...]:
    """The task settings ``simulate`` takes: the floor, the rates, the footstep limit, the robot logic,
    the actuator's lag."""
    return ("terrain", "control_hz", "physics_dt_s", "max_footsteps", *gait_setting_names(), "motor_lag_ms")


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from metawalker.io.gif import GifWriter
    from metawalker.report.stats import spread
    from metawalker.robot.logic import STATE_NAMES
    from metawalker.runs import make_episode
    from metawalker.sim.stickfigure import StickFigureRenderer, snapshot
    from metawalker.task.episode import Episode, run_episode
    from metawalker.task.spec import TaskSpec

    if args.animate and Path(args.animate).suffix.lower() != ".gif":
        raise UsageError(
            f"metawalker simulate: --animate writes a GIF: give a FILE.gif, got {args.animate!r}"
        )
    controller, settings = controller_from_name(args.controller)
    given = spec_values(args, simulate_settings())
    check_rates(settings, given, args.force_rate, "simulate")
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
        **{k: v for k, v in summary.to_dict().items() if k != "return"},  # no reward scheme, no return
        "step_length_spread_m": spread(summary.step_lengths_m) if summary.step_lengths_m else None,
        "step_frequency_hz": summary.footsteps / summary.time_s if summary.time_s else 0.0,
    }
    if coder is not None:
        names = (*STATE_NAMES, *getattr(controller, "state_extras", ()))
        result["state_outside_tile_ranges"] = coder.outside_ranges(np.array(states), names)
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
            f"{fmt(r['positive_work_cost_of_transport'])})",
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

    emit(result, args.json, human)
    return 0


def cmd_model(args: argparse.Namespace) -> int:
    from metawalker.robot.mjcf import SimOptions, build_mjcf
    from metawalker.robot.terrain import parse_terrain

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


def cmd_bench(args: argparse.Namespace) -> int:
    from metawalker import benchmarks

    if args.what == "learn":
        seconds = args.seconds if args.seconds is not None else 600.0
        result = benchmarks.bench_learn(seconds=seconds, pairs=args.pairs, **_hz(args))
        emit(result, args.json, benchmarks.describe_learn)
    else:
        seconds = args.seconds if args.seconds is not None else 20.0
        result = benchmarks.bench_sim(seconds=seconds, pairs=args.pairs, **_hz(args))
        emit(result, args.json, benchmarks.describe_sim)
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2, default=json_default) + "\n")
    return 0


def _hz(args: argparse.Namespace) -> dict[str, float]:
    return {"control_hz": args.control_hz} if args.control_hz else {}


def register_simulate(sub: Any) -> None:
    """The options of ``metawalker simulate``."""
    from metawalker.task.spec import MAX_EPISODE_S

    s = sub.add_parser("simulate", help="run a controller on the walker and summarise the walk")
    s.add_argument("--controller", default="pd", help=CONTROLLERS_HELP)
    s.add_argument(
        "--duration",
        type=positive_float("--duration", MAX_EPISODE_S),
        default=60.0,
        help="simulated seconds (default 60)",
    )
    spec_options(s, simulate_settings(), "the policy's, else ")
    s.add_argument("--animate", metavar="FILE.gif", default=None, help="write a GIF of the walk")
    s.add_argument("--fps", type=positive_float("--fps", 100.0, 1.0), default=25.0, help="GIF frame rate")
    s.add_argument(
        "--force-rate", action="store_true", help="run a policy at another rate than it learned at"
    )
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=cmd_simulate)


def register_model(sub: Any) -> None:
    """The options of ``metawalker model``."""
    m = sub.add_parser("model", help="write the MJCF model (opens in MuJoCo's viewer)")
    m.add_argument("--xml", required=True, metavar="FILE", help="output file, or - for stdout")
    spec_options(m, ("terrain", "physics_dt_s", "torque_limit_nm"), "")
    m.set_defaults(func=cmd_model)


def register_bench(sub: Any) -> None:
    """The options of ``metawalker bench``."""
    from metawalker.task.spec import MAX_EPISODE_S

    b = sub.add_parser("bench", help="throughput benchmarks, one core")
    b.add_argument(
        "what",
        choices=["sim", "learn"],
        help="sim: PD walk vs raw mj_step; learn: the learning loop vs raw mj_step",
    )
    b.add_argument(
        "--seconds",
        type=positive_float("--seconds", MAX_EPISODE_S, 1.0),
        default=None,
        help="simulated seconds measured (default: sim 20, learn 600)",
    )
    spec_options(b, ("control_hz",), "")
    b.add_argument(
        "--pairs",
        type=int_at_least("--pairs", 1, 1000),
        default=21,
        help="interleaved blocks of the PD walk (sim) or the learning loop (learn) and of raw mj_step "
        "on the same states (default 21)",
    )
    b.add_argument("--out", default=None, help="also write the JSON result to this file")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=cmd_bench)
