"""The report of ``metawalker compare``: Q(lambda) beside PPO and SAC, a table and a plot."""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

from metawalker.experiments.compare import ALGORITHMS
from metawalker.io.files import write_json_atomic, write_text_atomic
from metawalker.report import analysis, plots


def _algo(run: analysis.Run) -> str:
    return run.task.get("params", {}).get("algo", "qlambda")


def compare_table(runs: list[analysis.Run]) -> list[dict[str, Any]]:
    """One row per (algorithm, problem): learning speed, final gait, wall time."""
    groups: dict[tuple[str, str], list[analysis.Run]] = {}
    for r in runs:
        groups.setdefault((_algo(r), r.problem), []).append(r)
    rows = []
    for (algo, problem), group in sorted(
        groups.items(), key=lambda kv: (kv[0][1], ALGORITHMS.index(kv[0][0]))
    ):
        firsts = [
            r.summary["first_walk_minutes"] for r in group if r.summary["first_walk_minutes"] is not None
        ]
        finals = [r.summary["final"] for r in group]
        walking = [r.summary["final"] for r in group if r.summary["final"]["footsteps"] >= r.max_footsteps]
        cots = [f["cost_of_transport"] for f in walking if f["cost_of_transport"] is not None]
        walls = [r.task.get("wall_time_s") or r.summary.get("wall_time_s") or 0.0 for r in group]
        rows.append(
            {
                "algorithm": algo,
                "problem": problem,
                "seeds": len(group),
                "walked": len(firsts),
                "first_walk_median_min": statistics.median(firsts) if firsts else None,
                "first_walk_min_min": min(firsts) if firsts else None,
                "final_walking": len(walking),
                "final_footsteps_mean": statistics.fmean(f["footsteps"] for f in finals),
                "final_speed_mps": statistics.fmean(f["hip_speed_mps"] for f in walking) if walking else None,
                "final_cot": statistics.fmean(cots) if cots else None,
                "wall_s_mean": statistics.fmean(walls),
                "sim_min": group[0].config["minutes"],
            }
        )
    return rows


def _f(x: Any, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def write_compare_report(out: Path, run_ids: list[str]) -> Path:
    """``compare.md``, ``compare.csv``, ``compare.json`` and ``compare.png`` in ``out``."""
    runs = analysis.load_runs(out, run_ids)
    rows = compare_table(runs)
    header = [
        "algorithm",
        "problem",
        "walked",
        "median min to walk",
        "final: walking",
        "final speed [m/s]",
        "final CoT",
        "wall time per run [s]",
    ]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append(
            "| "
            + " | ".join(
                [
                    r["algorithm"],
                    r["problem"],
                    f"{r['walked']}/{r['seeds']}",
                    _f(r["first_walk_median_min"], ".1f"),
                    f"{r['final_walking']}/{r['seeds']}",
                    _f(r["final_speed_mps"], ".3f"),
                    _f(r["final_cot"], ".3f"),
                    _f(r["wall_s_mean"], ".0f"),
                ]
            )
            + " |"
        )
    budget = rows[0]["sim_min"] if rows else 0
    text = (
        f"# Q(lambda) beside deep RL on Meta\n\nSame robot, rewards, initial condition, episode ends and "
        f"budget: {budget:g} simulated minutes of learning per run; a greedy test run every 20 learning "
        "episodes. Q(lambda) runs through its own learning loop (the paper's protocol), PPO and SAC "
        "(Stable-Baselines3, default hyperparameters, CPU) through `metawalker/Meta-v1` with the symmetric "
        "observation and the swing-leg torque scaled to [-1, 1].\n\n" + "\n".join(lines) + "\n\n"
        '"walked": runs with at least one 16-footstep test run; "median min to walk": simulated minutes '
        'to the first one; "final": the last test run.\n\n![learning curves](compare.png)\n'
    )
    write_text_atomic(out / "compare.md", text)
    write_json_atomic(out / "compare.json", rows)
    csv_lines = [",".join(rows[0].keys())] if rows else []
    csv_lines += [",".join("" if v is None else str(v) for v in r.values()) for r in rows]
    write_text_atomic(out / "compare.csv", "\n".join(csv_lines) + "\n")
    groups: dict[str, list[analysis.Run]] = {}
    for r in runs:
        groups.setdefault(f"{_algo(r)}: {r.problem}", []).append(r)
    plots.compare_plot(groups, out / "compare.png")
    return out / "compare.md"
