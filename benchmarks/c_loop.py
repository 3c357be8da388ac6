"""The learning C controller in closed loop, in real time: latency, compute and late commands.

Exports POLICY with ``--learning``, compiles ``metawalker_robot`` and runs it in a
process of its own against the MuJoCo robot (``SimLink``) over pipes, paced at the
policy's hardware tick (0.5 ms), learning and restarting after every episode, for
``--seconds`` of robot time (default 600: ten minutes). Writes the loop's report
(``metawalker.runtime.cloop.CLoopReport``) as JSON, with the machine it ran on, its CPU
time by kind during the run and, with ``--sched-fifo``, how many over-budget and
late-for-compute ticks fell in seconds in which the host of a virtual machine took
time from the controller's core (``host``: such a guest books that time to the
process's CPU time)::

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


def cpu_times_s(core: int | None = None) -> dict[str, float]:
    """CPU time since boot by kind (s; ``/proc/stat``) of all cores, or of ``core``; empty where
    absent. ``steal`` is time a virtual machine's core waited for the host."""
    try:
        lines = Path("/proc/stat").read_text().splitlines()
    except OSError:
        return {}
    label = "cpu" if core is None else f"cpu{core}"
    fields = next((line.split()[1:] for line in lines if line.split()[:1] == [label]), [])
    names = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")
    tick = os.sysconf("SC_CLK_TCK")
    return {name: int(value) / tick for name, value in zip(names, fields, strict=False)}


def host_attribution(
    steal: list[tuple[int, float]], over_budget: list[int], late_compute: list[int]
) -> dict[str, float | int]:
    """Which of the over-budget and late-for-compute ticks fell in a second in which the host took
    time from the controller's core (its steal grew), from the per-second samples ``steal``
    (tick, steal so far in s): a virtual machine books the host's time to the process's CPU."""
    ticks = [t for t, _ in steal]
    grew = {i for i in range(1, len(steal)) if steal[i][1] > steal[i - 1][1]}

    def in_stolen_second(tick: int) -> bool:
        i = next((i for i, t in enumerate(ticks) if t > tick), len(ticks) - 1)
        return i in grew

    return {
        "seconds": len(steal) - 1,
        "seconds_with_steal": len(grew),
        "controller_core_steal_s": round(steal[-1][1] - steal[0][1], 2),
        "over_budget_listed": len(over_budget),
        "over_budget_in_stolen_seconds": sum(map(in_stolen_second, over_budget)),
        "late_compute_listed": len(late_compute),
        "late_compute_in_stolen_seconds": sum(map(in_stolen_second, late_compute)),
    }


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
        state = Path(tmp) / "robot.state"
        process = CControllerProcess(program, state, realtime_priority=args.sched_fifo, cpu=cpu)
        before = cpu_times_s()
        steal: list[tuple[int, float]] = []  # (tick, the controller core's steal so far, s)

        def on_second(r) -> None:
            steal.append((r.ticks, cpu_times_s(cpu).get("steal", 0.0)))

        try:
            report = run_c_loop(
                link,
                process,
                args.seconds,
                realtime=True,
                restart_after_end=True,
                sched_fifo=args.sched_fifo,
                on_second=on_second if cpu is not None else None,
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
    if steal:
        result["host"] = host_attribution(steal, report.over_budget_ticks, report.late_compute_ticks)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
