"""What one hardware tick and one learning control tick of the C learner cost, in instructions.

Virtual machines hide the hardware's counters, so the cost is counted: the
learning controller (``export --learning``, built with ``-g``) runs as its own
process under Valgrind's callgrind, with its cache simulator, in closed loop
with the MuJoCo robot (unpaced, learning, restarting after every episode) for
``--seconds`` of robot time. From callgrind's counts per call site it reports,
per hardware tick (``mw_physics_tick``) and per control tick
(``mw_control_tick_end``, which the tick calls every 80th time): instructions,
data reads, first-level and last-level cache read misses, under the cache
sizes given (default: 32 KiB first level, 256 KiB last level, 64-byte lines,
a small processor's), and the estimate for a processor of ``--mhz`` at
``--cpi`` cycles per instruction with ``--miss-ns`` per last-level miss and
``--l1-miss-cycles`` per first-level miss that hits the last level::

    python benchmarks/c_learner_cost.py POLICY.npz [--seconds 30] [--mhz 400] [--cpi 1.5] [--json]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from metawalker.io.policyfile import load_policy
from metawalker.runs import RunConfig, make_episode
from metawalker.runtime.cexport import BUILD_ROBOT, TRACE_WINDOW_TICKS, export_c
from metawalker.runtime.cloop import CControllerProcess, run_c_loop
from metawalker.sim.link import SimLink

EVENTS = ("Ir", "Dr", "Dw", "I1mr", "D1mr", "D1mw", "ILmr", "DLmr", "DLmw")
CALL = re.compile(r"^(?P<counts>.*?)=>\s+\S*:(?P<fn>mw_\w+)\s+\((?P<calls>[\d,]+)x\)\s*$")
COUNT = re.compile(r"([\d,]+|\.)(?:\s+\(\s*[\d.]+%\))?")


def call_costs(annotated: str) -> dict[str, dict[str, int]]:
    """Inclusive counts and calls of each ``mw_*`` function, summed over its call sites."""
    out: dict[str, dict[str, int]] = {}
    for line in annotated.splitlines():
        m = CALL.match(line)
        if not m:
            continue
        values = [0 if v == "." else int(v.replace(",", "")) for v in COUNT.findall(m["counts"])]
        fn = out.setdefault(m["fn"], dict.fromkeys((*EVENTS, "calls"), 0))
        for name, v in zip(EVENTS, values, strict=False):
            fn[name] += v
        fn["calls"] += int(m["calls"].replace(",", ""))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="a policy file (.npz)")
    parser.add_argument("--seconds", type=float, default=30.0, help="robot time (s)")
    parser.add_argument("--l1", default="32768,8,64", help="first-level caches: size,ways,line (bytes)")
    parser.add_argument("--ll", default="262144,8,64", help="last-level cache: size,ways,line (bytes)")
    parser.add_argument("--mhz", type=float, default=400.0, help="the processor's clock (MHz)")
    parser.add_argument("--cpi", type=float, default=1.5, help="cycles per instruction assumed")
    parser.add_argument("--miss-ns", type=float, default=100.0, help="a last-level miss: memory latency (ns)")
    parser.add_argument(
        "--l1-miss-cycles", type=float, default=10.0, help="a first-level miss that hits (cycles)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if shutil.which("valgrind") is None or shutil.which("callgrind_annotate") is None:
        raise SystemExit("c_learner_cost: needs valgrind and callgrind_annotate (apt-get install valgrind)")
    policy = load_policy(args.policy)
    with tempfile.TemporaryDirectory(prefix="metawalker-cg-") as tmp:
        out = Path(tmp)
        export_c(policy, out, learning=True)
        # Valgrind 3.19 reads no symbols of a program whose data is on a 2 MiB boundary: the
        # table is placed as the compiler likes (its alignment matters to huge pages only).
        build = [*BUILD_ROBOT.split(), "-g", "-fno-inline", "-DMW_TABLE_ALIGN=", "-o", "metawalker_robot"]
        subprocess.run(build, cwd=out, check=True)
        wrapper = out / "under_callgrind.sh"
        wrapper.write_text(
            "#!/bin/sh\nexec valgrind -q --tool=callgrind --cache-sim=yes "
            f"--I1={args.l1} --D1={args.l1} --LL={args.ll} --callgrind-out-file={out}/callgrind.out "
            f'{out}/metawalker_robot "$@"\n'
        )
        wrapper.chmod(0o755)
        link = SimLink(make_episode(RunConfig.from_dict(policy.config), "flat").walker)
        process = CControllerProcess(wrapper, out / "robot.state")
        try:
            report = run_c_loop(link, process, args.seconds, realtime=False, restart_after_end=True)
        finally:
            process.close()
            link.close()
        annotated = subprocess.run(
            ["callgrind_annotate", "--inclusive=yes", str(out / "callgrind.out")],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    costs = call_costs(annotated)
    physics, control = costs["mw_physics_tick"], costs["mw_control_tick_end"]
    per = {}
    for name, c in (("hardware_tick", physics), ("control_tick", control)):
        n = c["calls"]
        per[name] = {e: c[e] / n for e in EVENTS} | {"calls": n}
    # The update's weight moves, made a slice a hardware tick after the control tick: per update,
    # and its share of the hardware tick that makes a slice of it.
    moves = costs.get("mw_move")
    if moves is not None:
        per["moves_per_update"] = {e: moves[e] / control["calls"] for e in EVENTS} | {
            "calls": control["calls"]
        }
    # A control tick's physics part is in mw_physics_tick (falls aside: they end the step there).
    mhz = args.mhz
    estimate = {}
    for name, c in per.items():
        cycles = c["Ir"] * args.cpi + (c["D1mr"] - c["DLmr"]) * args.l1_miss_cycles
        estimate[name + "_us"] = cycles / mhz + c["DLmr"] * args.miss_ns * 1e-3
    if "moves_per_update" in per:
        # A tick that moves a slice: the mean tick plus a 16th of an update's moves (less the mean
        # tick's own share of them, which is small).
        estimate["hardware_tick_with_slice_us"] = (
            estimate["hardware_tick_us"] + estimate["moves_per_update_us"] / TRACE_WINDOW_TICKS
        )
    budget = {"hardware_tick_us": 500.0, "control_tick_us": 40_000.0}
    result = {
        "policy": args.policy,
        "robot_seconds": report.time_s,
        "episodes": report.episodes,
        "caches": {"l1": args.l1, "ll": args.ll},
        "per_call": per,
        "assumed": {
            "mhz": mhz,
            "cpi": args.cpi,
            "miss_ns": args.miss_ns,
            "l1_miss_cycles": args.l1_miss_cycles,
        },
        "estimate": estimate,
        "budget": budget,
        "tick_with_control_us": estimate["hardware_tick_us"] + estimate["control_tick_us"],
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    for name, c in per.items():
        print(
            f"{name:14s} {c['calls']:8d} calls: {c['Ir']:9.0f} instructions, {c['Dr']:7.0f} reads, "
            f"{c['D1mr']:6.1f} L1 read misses, {c['DLmr']:6.1f} last-level read misses; "
            f"at {mhz:g} MHz, CPI {args.cpi:g}: {estimate[name + '_us']:.1f} us"
        )
    print(
        f"a hardware tick that runs a control tick: {result['tick_with_control_us']:.1f} us of the "
        f"{budget['hardware_tick_us']:.0f} us tick; the control step's budget "
        f"{budget['control_tick_us']:.0f} us"
    )


if __name__ == "__main__":
    main()
