"""The ``metawalker`` commands export, import and onboard: the policy on the robot and back."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from metawalker.commands.common import (
    MAX_DELAY_MS,
    MAX_NOISE,
    UsageError,
    add_sensing,
    check_save_path,
    emit,
    fmt,
    non_negative_float,
    positive_float,
    seed_type,
    sensing_of,
)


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

    emit(result, args.json, human)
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

    emit(result, args.json, human)
    return 0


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
        check_save_path(name, Path(args.save), args.force)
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
    sensing = sensing_of(args, name)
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
            f"  cost of transport  {fmt(r['cost_of_transport'], 4)}",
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
                f"{r['compute_control_max_us']:.1f} us, other ticks "
                f"{r['compute_hardware_cpu_us'].get('max', 0.0):.1f} us), {r['compute_over_budget']} "
                "ticks over 10 % of a tick",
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

    emit(result, args.json, human)
    return 0


def _onboard_c(args: argparse.Namespace, policy: Any, link: Any, on_second: Any) -> tuple[Any, str | None]:
    """``onboard --runtime c``: export, compile and run the C controller in its own process."""
    import tempfile

    from metawalker.runtime.cloop import CControllerProcess, build_robot_program, controller_core, run_c_loop
    from metawalker.runtime.robotstate import import_robot_state

    name = "metawalker onboard"
    with tempfile.TemporaryDirectory(prefix="metawalker-c-") as tmp:
        try:
            program = build_robot_program(policy, Path(tmp), learning=args.keep_learning, seed=args.seed)
        except (RuntimeError, ValueError) as exc:
            raise UsageError(f"{name}: {exc}") from None
        state = Path(tmp) / "robot.state"
        fifo = args.realtime and args.sched_fifo
        core = controller_core() if fifo else None
        process = CControllerProcess(program, state, realtime_priority=fifo, cpu=core)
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


def register_export(sub: Any) -> None:
    """The options of ``metawalker export``."""
    from metawalker.runtime.cexport import DEFAULT_WEIGHTS, WEIGHT_TYPES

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
        type=seed_type("--seed"),
        default=None,
        help="with --learning: exploration seed (default: the policy's)",
    )
    ex.add_argument("--json", action="store_true", help="print one JSON object")
    ex.set_defaults(func=cmd_export)


def register_import(sub: Any) -> None:
    """The options of ``metawalker import``."""
    im = sub.add_parser("import", help="bring home what a learning C controller learned: a policy file")
    im.add_argument("robot_state", metavar="ROBOT_STATE", help="the file mw_save_state wrote on the robot")
    im.add_argument("--out", required=True, metavar="POLICY.npz", help="write the policy file here")
    im.add_argument("--json", action="store_true", help="print one JSON object")
    im.set_defaults(func=cmd_import)


def register_onboard(sub: Any) -> None:
    """The options of ``metawalker onboard``."""
    from metawalker.task.spec import MAX_EPISODE_S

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
        "--seed", type=seed_type("--seed"), default=None, help="exploration seed (default: the policy's)"
    )
    ob.add_argument(
        "--seconds", type=positive_float("--seconds", MAX_EPISODE_S), default=20.0, help="robot time (s)"
    )
    ob.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="pace the ticks to the wall clock and count missed deadlines (default on)",
    )
    ob.add_argument(
        "--delay-ms",
        type=non_negative_float("--delay-ms", MAX_DELAY_MS, "ms"),
        default=0.0,
        help="control delay, whole ticks (ms)",
    )
    ob.add_argument(
        "--noise",
        type=non_negative_float("--noise", MAX_NOISE, "rad and rad/s"),
        default=0.0,
        metavar="SIGMA",
        help="Gaussian noise on every encoder angle (rad) and rate (rad/s)",
    )
    ob.add_argument(
        "--noise-seed", type=seed_type("--noise-seed"), default=0, help="seed of the sensor noise"
    )
    add_sensing(ob)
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
