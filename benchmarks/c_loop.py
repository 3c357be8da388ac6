"""The learning C controller in closed loop, in real time: latency, compute and late commands.

Exports POLICY with ``--learning``, compiles ``metawalker_robot`` and runs it in a
process of its own against the MuJoCo robot (``SimLink``) over pipes, paced at the
policy's hardware tick (0.5 ms), learning and restarting after every episode, for
``--seconds`` of robot time (default 600: ten minutes). Writes the loop's report
(``metawalker.runtime.cloop.CLoopReport``) as JSON, with the machine it ran on::

    python benchmarks/c_loop.py POLICY.npz [--seconds 600] [--sched-fifo] [--out FILE]

The same run from the command line: ``metawalker onboard --link sim --runtime c
--policy POLICY.npz --seconds 600 --keep-learning [--sched-fifo] --json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
from pathlib import Path

from metawalker.io.policyfile import load_policy
from metawalker.runs import RunConfig, make_episode
from metawalker.runtime.cloop import CControllerProcess, build_robot_program, controller_core, run_c_loop
from metawalker.sim.link import SimLink


def cpu_times_s() -> dict[str, float]:
    """The machine's CPU time since boot by kind (s, all cores; ``/proc/stat``), empty where absent:
    ``steal`` is time a virtual machine's cores waited for the host."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return {}
    names = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    tick = os.sysconf("SC_CLK_TCK")
    return {name: int(value) / tick for name, value in zip(names, fields, strict=False)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="a policy file (.npz)")
    parser.add_argument("--seconds", type=float, default=600.0, help="robot time (s)")
    parser.add_argument("--sched-fifo", action="store_true", help="SCHED_FIFO where permitted")
    parser.add_argument("--out", default=None, help="write the JSON report here")
    args = parser.parse_args()
    policy = load_policy(args.policy)
    link = SimLink(make_episode(RunConfig.from_dict(policy.config), "flat").walker)
    with tempfile.TemporaryDirectory(prefix="metawalker-c-") as tmp:
        program = build_robot_program(policy, Path(tmp), learning=True)
        cpu = controller_core() if args.sched_fifo else None
        process = CControllerProcess(
            program, Path(tmp) / "robot.state", realtime_priority=args.sched_fifo, cpu=cpu
        )
        before = cpu_times_s()
        try:
            report = run_c_loop(
                link, process, args.seconds, realtime=True, restart_after_end=True, sched_fifo=args.sched_fifo
            )
            huge_kib = process.huge_pages_kib()
            after = cpu_times_s()
        finally:
            process.close()
            link.close()
    result = {
        "policy": args.policy,
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "load_average": os.getloadavg(),
            "cpu_s_during_run": {k: round(after[k] - before[k], 2) for k in after if k in before},
        },
        "table_bytes": policy.coder.config.table_size * 8,
        "huge_pages_kib": huge_kib,
        **report.to_dict(),
    }
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
