"""The ``metawalker`` commands transfer: success under what differs on the real robot."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from metawalker.commands.common import (
    UsageError,
    add_sensing,
    emit,
    finite,
    fmt,
    int_at_least,
    non_negative_float,
    pd_gains_type,
    perturbation_overrides,
    seed_type,
    sensing_of,
    spec_options,
    split_names,
)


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
    sensing = sensing_of(args, "metawalker transfer")
    # On the robot link Meta's PD runs in the on-board runtime (a residual with a zero table).
    for source, gains in ([("pd", PDGains())] if args.pd else []) + [
        (f"pd {g.kp_nm_per_rad:g},{g.kd_nms_per_rad:g},{g.reference_rad:g}", g) for g in args.pd_gains
    ]:
        pd = PDController(gains) if sensing.exact else pd_policy(gains)
        controllers.append((source, pd, TaskSpec()))
    if args.motor_lag_ms is not None:  # the nominal robot's actuator, for every controller
        controllers = [
            (name, c, replace(spec, motor_lag_ms=args.motor_lag_ms)) for name, c, spec in controllers
        ]
    overrides = perturbation_overrides(args.set, "transfer")
    conditions = (
        tuple(split_names(args.conditions, "--conditions", "transfer"))
        if args.conditions is not None
        else None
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
                    f"{row['success_rate']:>5.2f}  [{lo:.2f}, {hi:.2f}]   {fmt(row['speed_mps']):>5}  "
                    f"{fmt(row['cost_of_transport']):>5}  {what}"
                )
            walk = c.get("long_walk")
            if walk is not None:
                lines.append(
                    f"  long walk, {walk['seconds']:g} s on the nominal robot, no footstep limit: "
                    f"{walk['footsteps']} footsteps in {walk['time_s']:.1f} s, ended by {walk['ended_by']}, "
                    f"{fmt(walk['speed_mps'])} m/s, CoT {fmt(walk['cost_of_transport'])}: "
                    + ("walked all of it" if walk["walked_all"] else "did not walk all of it")
                )
        lines.append(
            "success: 16 footsteps (the nominal robot is deterministic: one episode); speed [m/s] and CoT: "
            "means over the successful episodes"
        )
        return "\n".join(lines)

    emit(finite(summary), args.json, human)
    return 0


def register_transfer(sub: Any) -> None:
    """The options of ``metawalker transfer``."""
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
        type=pd_gains_type,
        metavar="KP,KD,REF",
        help="also Meta's PD with these gains (N m/rad, N m s/rad, rad; repeatable), e.g. 40,2,0.7 for "
        "the gain grid's most tile-robust",
    )
    tr.add_argument(
        "--episodes",
        type=int_at_least("--episodes", 1, 100_000),
        default=100,
        help="episodes per perturbed condition (default 100; the nominal robot gets one)",
    )
    tr.add_argument(
        "--seed", type=seed_type("--seed"), default=0, help="seed of the drawn robots (default 0)"
    )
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
        type=non_negative_float("--long-walk"),
        default=0.0,
        metavar="S",
        help="then walk each controller S simulated seconds on the nominal robot with no footstep "
        "limit, as the download candidates do (60); default 0: none",
    )
    # Every controller's robot with this actuator lag (8 ms: the paper's series-elastic actuator).
    spec_options(tr, ["motor_lag_ms"], "a policy's own, for Meta's PD ")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    add_sensing(tr)
    tr.add_argument("--json", action="store_true", help="print one JSON object")
    tr.set_defaults(func=cmd_transfer)
