"""The report's figures (PNG, matplotlib's Agg backend)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from metawalker.report.analysis import DEFAULT_MAX_FOOTSTEPS, Run, mean_curve
from metawalker.report.paper import PROBLEM_TITLES

COLORS = {"walk": "#555555", "cot": "#2a7ab0", "speed": "#d9622b", "speed_cot": "#3c9a4a"}
DPI = 110


def _grid(runs: list[Run], points: int = 240) -> np.ndarray:
    end = max((r.curve[-1]["learning_time_min"] for r in runs if r.curve), default=1.0)
    return np.linspace(0.0, end, points)


def _save(fig: plt.Figure, path: Path, dpi: int = DPI) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _footstep_axis(ax: plt.Axes, runs: Iterable[Run], ticks: bool = False) -> None:
    """Footsteps from 0 to the largest footstep limit of ``runs`` (each run's own ``max_footsteps``)."""
    top = max((r.max_footsteps for r in runs), default=DEFAULT_MAX_FOOTSTEPS)
    ax.set_ylim(0, top + 0.5)
    if ticks:
        ax.set_yticks(range(0, top + 1, max(2, top // 8)))


def learning_curves(
    groups: dict[str, list[Run]],
    key: str,
    path: Path,
    *,
    walking_only: bool = False,
    ylabel: str,
    title: str,
    paper_lines: dict[str, float] | None = None,
) -> Path:
    """Mean (line) and 25-75 % band (shade) over seeds of a test-run measure, per problem."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for problem, runs in groups.items():
        if not runs:
            continue
        grid = _grid(runs)
        c = mean_curve(runs, grid, key, walking_only)
        color = COLORS.get(problem)
        label = f"{PROBLEM_TITLES.get(problem, problem)} ({len(runs)} seeds)"
        ax.plot(grid, c["mean"], color=color, lw=2, label=label)
        ax.fill_between(grid, c["q1"], c["q3"], color=color, alpha=0.18, lw=0)
        if paper_lines and problem in paper_lines:
            ax.axhline(paper_lines[problem], color=color, ls=":", lw=1.2)
    if key == "footsteps":
        _footstep_axis(ax, (r for runs in groups.values() for r in runs), ticks=True)
    ax.set_xlabel("learning time (simulated minutes)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right" if key == "footsteps" else "best", fontsize=8)
    return _save(fig, path)


def robustness_plot(rob: dict[str, Any], path: Path) -> Path:
    """Success rate against maximum tile height: learned walkers (mean, best) and Meta's PD."""
    rows = rob["rows"]
    h = [r["height_cm"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    mean = [np.nan if r["learned_mean"] is None else r["learned_mean"] for r in rows]
    best = [np.nan if r["learned_best"] is None else r["learned_best"] for r in rows]
    pd = [np.nan if r["pd"] is None else r["pd"] for r in rows]
    ax.plot(h, mean, "o-", color=COLORS["walk"], lw=2, label="learned (mean over seeds)")
    ax.plot(h, best, "^--", color=COLORS["walk"], alpha=0.6, label="learned (best seed)")
    for r in rows:
        if r["learned"]:
            ax.scatter(
                [r["height_cm"]] * len(r["learned"]), r["learned"], color=COLORS["walk"], s=10, alpha=0.35
            )
    ax.plot(h, pd, "s-", color=COLORS["speed"], lw=2, label="Meta's PD controller")
    checked = [r for r in rows if r.get("verdict_floors")]
    if checked:
        n = checked[0]["verdict_floors"]["floors"]
        for key, ci_key, color, marker, shift in (
            ("learned_mean", "learned_mean_ci", COLORS["walk"], "o", -0.03),
            ("pd", "pd_ci", COLORS["speed"], "s", 0.03),
        ):
            pts = [
                (r["height_cm"], r["verdict_floors"]) for r in checked if r["verdict_floors"][key] is not None
            ]
            if not pts:
                continue
            x = [hh + shift for hh, _ in pts]
            y = [v[key] for _, v in pts]
            err = [[v[key] - v[ci_key][0] for _, v in pts], [v[ci_key][1] - v[key] for _, v in pts]]
            ax.errorbar(
                x,
                y,
                yerr=err,
                fmt=marker,
                mfc="none",
                color=color,
                capsize=3,
                lw=1,
                label=f"{'learned' if key == 'learned_mean' else 'PD'} on {n} floors (95 %)",
            )
    ax.axhline(rob["threshold"], color="k", ls=":", lw=1)
    ax.axvline(1.0, color="#999999", ls="--", lw=1, label="paper: learning copes up to 1 cm")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("maximum tile height (cm)")
    ax.set_ylabel("success rate (16 footsteps)")
    ax.set_title("Robustness on random tile floors")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def heights_plot(
    rows: list[dict[str, Any]],
    lines: dict[str, str],
    path: Path,
    extra: dict[str, list[tuple[float, ...]]] | None = None,
    dpi: int = DPI,
) -> Path:
    """Success (16 footsteps) against tile height with 95 % intervals, a line per controller.

    :param rows: rows of :func:`metawalker.report.beyond.heights_rows` (one per height, cm).
    :param lines: the rows' keys to draw (``learned``, a PD's key), each with its legend label, in
        drawing order; the first is drawn solid, the rest dashed.
    :param extra: other controllers' measured success, label to points (height cm, est, low, high).
    """
    heights = [r["height_cm"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for i, (key, label) in enumerate(lines.items()):
        est = np.array([r[key][0] for r in rows])
        err = np.maximum(0.0, [[r[key][0] - r[key][1] for r in rows], [r[key][2] - r[key][0] for r in rows]])
        ax.errorbar(heights, est, yerr=err, fmt="-o" if i == 0 else "--s", capsize=3, label=label)
    for label, points in (extra or {}).items():
        h, est, low, high = (np.array(v) for v in zip(*points, strict=True))
        ax.errorbar(h, est, yerr=np.maximum(0.0, [est - low, high - est]), fmt=":^", capsize=3, label=label)
    ax.set_xlabel("tile height (cm): heights uniform in [0, h]")
    ax.set_ylabel(f"success: 16 footsteps on {rows[0]['floors']} floors")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Success against tile height (95 % intervals)")
    path.parent.mkdir(parents=True, exist_ok=True)
    return _save(fig, path, dpi)


def ramp_plot(groups: dict[float, list[Run]], change_min: float, path: Path) -> Path:
    """Test-run footsteps and return through the appearance of a ramp, per slope."""
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 6.0), sharex=True)
    cmap = plt.get_cmap("coolwarm")
    slopes = sorted(groups)
    for i, slope in enumerate(slopes):
        runs = groups[slope]
        grid = _grid(runs)
        color = cmap(0.0 if len(slopes) == 1 else i / (len(slopes) - 1))
        for ax, key in zip(axes, ("footsteps", "return"), strict=True):
            c = mean_curve(runs, grid, key)
            ax.plot(grid, c["mean"], color=color, lw=2, label=f"{slope:+g} degrees ({len(runs)} seeds)")
            ax.fill_between(grid, c["q1"], c["q3"], color=color, alpha=0.12, lw=0)
    for ax in axes:
        ax.axvline(change_min, color="k", ls="--", lw=1)
        ax.grid(alpha=0.3)
    _footstep_axis(axes[0], (r for runs in groups.values() for r in runs))
    axes[0].set_ylabel("test-run footsteps")
    axes[1].set_ylabel("test-run return")
    axes[1].set_xlabel("learning time (simulated minutes); dashed: the ramp appears")
    axes[0].set_title("Adaptivity: a ramp appears without notice")
    axes[0].legend(fontsize=8, loc="lower left")
    return _save(fig, path)


def convergence_plot(runs: list[Run], path: Path) -> Path:
    """Footsteps, speed and cost of transport of the long runs over hours of learning."""
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.0), sharex=True)
    seeds = {p: sum(r.problem == p for r in runs) for p in {r.problem for r in runs}}
    labelled: set[str] = set()
    for r in runs:
        t = np.array([row["learning_time_min"] for row in r.curve]) / 60.0
        color = COLORS.get(r.problem)
        label = None  # one legend entry a problem, however many seeds
        if r.problem not in labelled:
            labelled.add(r.problem)
            n = seeds[r.problem]
            label = PROBLEM_TITLES.get(r.problem, r.problem) + (f" ({n} seeds)" if n > 1 else "")
        fs = np.array([row["footsteps"] for row in r.curve], dtype=float)
        walking = fs >= r.max_footsteps
        speed = np.where(walking, [row["hip_speed_mps"] for row in r.curve], np.nan)
        cot = np.array(
            [np.nan if row["cost_of_transport"] is None else row["cost_of_transport"] for row in r.curve]
        )
        cot = np.where(walking, cot, np.nan)
        axes[0].plot(t, fs, ".", ms=2, color=color, alpha=0.5)
        axes[0].plot(t, _smooth(fs), color=color, lw=1.5, label=label)
        axes[1].plot(t, speed, ".", ms=2, color=color, alpha=0.6)
        axes[2].plot(t, cot, ".", ms=2, color=color, alpha=0.6)
    axes[0].set_ylabel("footsteps")
    _footstep_axis(axes[0], runs)
    axes[1].set_ylabel("hip speed (m/s)")
    axes[2].set_ylabel("cost of transport")
    axes[2].set_xlabel("learning time (simulated hours); speed and CoT of 16-footstep test runs")
    axes[0].set_title("Convergence: long learning runs")
    axes[0].legend(fontsize=8, loc="lower right")
    for ax in axes:
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _smooth(x: np.ndarray, k: int = 15) -> np.ndarray:
    if x.size < k:
        return x
    kernel = np.ones(k) / k
    padded = np.concatenate([np.full(k // 2, x[0]), x, np.full(k - 1 - k // 2, x[-1])])
    return np.convolve(padded, kernel, mode="valid")


def compare_plot(groups: dict[str, list[Run]], path: Path) -> Path:
    """Test-run footsteps against simulated learning time, one line per algorithm and problem."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    styles = {"qlambda": "-", "ppo": "--", "sac": ":"}
    for label, runs in sorted(groups.items()):
        algo, problem = label.split(": ")
        grid = _grid(runs)
        c = mean_curve(runs, grid, "footsteps")
        color = COLORS.get(problem)
        ax.plot(
            grid, c["mean"], styles.get(algo, "-"), color=color, lw=2, label=f"{label} ({len(runs)} seeds)"
        )
        ax.fill_between(grid, c["q1"], c["q3"], color=color, alpha=0.08, lw=0)
    _footstep_axis(ax, (r for runs in groups.values() for r in runs))
    ax.set_xlabel("learning time (simulated minutes)")
    ax.set_ylabel("test-run footsteps")
    ax.set_title("Q(lambda) (solid), PPO (dashed), SAC (dotted)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)
