"""Does the gait sensitivity norm predict robustness? GSN against success on random tile floors.

For Meta's PD at several gains and for learned policies (sampled at their 25 Hz
control rate), compute the limit cycle and its gait sensitivity norm at the
analysis physics step (``--physics-dt-s``, default 0.1 ms, where the heel-strike
multipliers are converged; the PD then runs at every physics step), and the share
of random tile floors on which the controller takes 16 footsteps from the paper's
initial condition on the model itself (0.5 ms physics, Meta's PD at 2 kHz; the
robustness evaluation of ``metawalker.experiments.tasks``, the same floors for
every controller). Writes ``docs/data/gsn_validation.csv`` (with each floor's
outcome, 1 for 16 footsteps) and ``docs/figures/gsn_vs_success.png`` and prints
the rank and linear correlations, with a bootstrap over the floors and a
permutation test of the rank correlation. Run from the repository root::

    PYTHONPATH=src python scripts/gsn_validation.py [--policies DIR ...] [--floors 60] [--physics-dt-s 1e-4]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.analysis import find_limit_cycle, gait_sensitivity_norm, walk_section_states
from metawalker.control import PDController, PDGains
from metawalker.experiments.tasks import evaluate_on_floors
from metawalker.io.policyfile import load_policy
from metawalker.runs import RunConfig, make_walker

PD_SETTINGS = (
    (20.0, 3.0, 0.6),  # Meta's default
    (10.0, 0.5, 0.4),
    (10.0, 1.0, 0.6),
    (15.0, 0.5, 0.6),
    (15.0, 2.0, 0.6),
    (20.0, 2.0, 0.5),
    (20.0, 3.0, 0.5),
    (30.0, 3.0, 0.6),
    (40.0, 2.0, 0.7),
)
"""PD gains (Kp N m/rad, Kd N m s/rad, reference rad) that walk steadily in ``docs/data/pd_grid.csv``."""

HEIGHTS_CM = (0.5, 1.0, 1.5)
"""Tile height ranges of the floors (cm)."""

EVAL_SEED = 2005
"""Seed of the evaluation floors (the same floors for every controller)."""

GSN_AGREEMENT = 0.1
"""A GSN counts as computable when the cycle is stable and its values at the default floor
step and half of it agree to this relative difference."""

RESAMPLES = 2000
"""Bootstrap resamples of the floors and random permutations of the correlation tests."""


def analyse(
    name: str, analysed: Any, config: RunConfig, evaluated: Any, eval_config: RunConfig, floors: int
) -> dict[str, Any]:
    """Limit cycle and GSN of ``analysed`` on ``config``, and tile-floor success of ``evaluated``
    on ``eval_config`` (the same law on the model's own physics)."""
    t0 = time.perf_counter()
    walker = make_walker(config)
    cycle = find_limit_cycle(walker, analysed)
    row: dict[str, Any] = {
        "controller": name,
        "control_hz": config.control_hz,
        "analysis_physics_dt_s": config.physics_dt_s,
        "section": cycle.kind,
        "found": cycle.found,
        "residual": cycle.residual,
        "max_multiplier": cycle.max_multiplier if cycle.found else math.nan,
        "step_length_m": cycle.step_length_m,
        "step_period_s": cycle.step_period_s,
        "speed_mps": cycle.speed_mps,
        "gsn": math.nan,
        "gsn_half_step": math.nan,
        "gsn_computable": False,
        "walk_step_time_sd_s": math.nan,
    }
    # How regular the gait is on flat ground: the spread of the last 20 step times of a 30 s walk.
    recs, _ = walk_section_states(walker, analysed, duration_s=30.0)
    if len(recs) >= 25:
        row["walk_step_time_sd_s"] = float(np.std([r.step_time_s for r in recs[-20:]]))
    if cycle.found:
        g = gait_sensitivity_norm(walker, analysed, cycle)
        h = gait_sensitivity_norm(walker, analysed, cycle, floor_step_m=g.floor_step_m / 2)
        row["gsn"], row["gsn_half_step"] = g.value, h.value
        # An unstable cycle's impulse response grows: its sum is no norm of the gait.
        row["gsn_computable"] = cycle.stable and abs(h.value - g.value) <= GSN_AGREEMENT * g.value
    rates = []
    for cm in HEIGHTS_CM:
        ev = evaluate_on_floors(evaluated, eval_config, cm / 100.0, floors, EVAL_SEED)
        row[f"success_{cm:g}cm"] = ev["success_rate"]
        rates.append(ev["success_rate"])
        row[f"floors_{cm:g}cm"] = "".join(
            "1" if r["footsteps"] >= eval_config.max_footsteps else "0" for r in ev["runs"]
        )
    row["success_mean"] = float(np.mean(rates))
    row["wall_s"] = time.perf_counter() - t0
    print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    return row


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks from 1, ties sharing their mean rank."""
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        r[tie] = r[tie].mean()
    return r


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's correlation coefficient."""
    return float(np.corrcoef(x, y)[0, 1])


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation coefficient (Pearson's on the ranks)."""
    return pearson(ranks(x), ranks(y))


def plot(rows: list[dict[str, Any]], path: Path, stats: dict[str, float]) -> None:
    """Scatter of tile-floor success against the GSN, PD gains and learned policies apart."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    for kind, marker, color in (("pd", "o", "tab:blue"), ("learned", "s", "tab:orange")):
        pts = [r for r in rows if r["controller"].startswith(kind) and r["gsn_computable"]]
        if pts:
            ax.scatter(
                [r["gsn"] for r in pts],
                [100 * r["success_mean"] for r in pts],
                marker=marker,
                color=color,
                label="Meta's PD" if kind == "pd" else "learned policy (25 Hz)",
            )
            for r in pts:
                ax.annotate(
                    r["controller"].split(" ", 1)[-1],
                    (r["gsn"], 100 * r["success_mean"]),
                    fontsize=7,
                    xytext=(4, 3),
                    textcoords="offset points",
                )
    ax.set_xlabel("gait sensitivity norm (floor height -> step time, step length)")
    ax.set_ylabel(f"16 footsteps on random tiles [%] (mean of {', '.join(f'{h:g}' for h in HEIGHTS_CM)} cm)")
    ax.set_title(
        f"GSN vs robustness: Spearman {stats['spearman']:+.2f}, Pearson {stats['pearson']:+.2f} "
        f"(n = {int(stats['n'])})",
        fontsize=10,
    )
    ax.set_ylim(-5, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def correlation_tests(gsn: np.ndarray, floors: np.ndarray, seed: int = 0) -> dict[str, float]:
    """How far the rank correlation of GSN and mean success is from noise.

    :param gsn: the GSN of each gait.
    :param floors: each gait's outcomes (rows: gaits; columns: floors of every height,
        1 for 16 footsteps), the same floors for every gait.
    :returns: Spearman and Pearson of the GSN against the mean success; the 5-95 %
        interval of Spearman and the share of it above 0 over bootstrap resamples of the
        floors (drawn together for all gaits); the two-sided permutation p-value of
        Spearman (the GSNs shuffled among the gaits).
    """
    rng = np.random.default_rng(seed)
    success = floors.mean(axis=1)
    rho = spearman(gsn, success)
    boot = []
    for _ in range(RESAMPLES):
        s = floors[:, rng.integers(0, floors.shape[1], floors.shape[1])].mean(axis=1)
        if np.ptp(s) > 0:
            boot.append(spearman(gsn, s))
    perm = [spearman(rng.permutation(gsn), success) for _ in range(RESAMPLES)]
    return {
        "n": len(gsn),
        "spearman": rho,
        "pearson": pearson(gsn, success),
        "spearman_boot_5": float(np.percentile(boot, 5)),
        "spearman_boot_95": float(np.percentile(boot, 95)),
        "spearman_boot_above_0": float(np.mean(np.array(boot) > 0)),
        "spearman_permutation_p": float(np.mean(np.abs(perm) >= abs(rho) - 1e-12)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policies", nargs="*", default=[], metavar="DIR", help="folders with a policy.npz")
    ap.add_argument("--floors", type=int, default=60, help="random floors per tile height (default 60)")
    ap.add_argument(
        "--physics-dt-s",
        type=float,
        default=1e-4,
        help="physics step of the limit-cycle analysis (s; default 1e-4, the converged step)",
    )
    ap.add_argument("--out", default="docs/data/gsn_validation.csv")
    ap.add_argument("--figure", default="docs/figures/gsn_vs_success.png")
    args = ap.parse_args()
    t0 = time.perf_counter()
    rows = []
    model = RunConfig()
    analysis = RunConfig(physics_dt_s=args.physics_dt_s)
    fine = args.physics_dt_s < model.physics_dt_s
    for kp, kd, ref in PD_SETTINGS:
        gains = PDGains(kp, kd, ref)
        # Meta's PD at 2 kHz on the model; at a finer analysis step, at every physics step.
        analysed = PDController(gains, rate_hz=None) if fine else PDController(gains)
        rows.append(
            analyse(f"pd {kp:g}/{kd:g}/{ref:g}", analysed, analysis, PDController(gains), model, args.floors)
        )
    for folder in args.policies:
        policy = load_policy(Path(folder) / "policy.npz")
        config = RunConfig(**policy.walker_settings())
        seed = policy.config.get("seed", Path(folder).name)
        fine_config = dataclasses.replace(config, physics_dt_s=args.physics_dt_s)
        controller = policy.greedy_controller()
        rows.append(analyse(f"learned seed{seed}", controller, fine_config, controller, config, args.floors))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)
    ok = [r for r in rows if r["gsn_computable"]]
    outcomes = np.array([[int(c) for h in HEIGHTS_CM for c in r[f"floors_{h:g}cm"]] for r in ok])
    stats = correlation_tests(np.array([r["gsn"] for r in ok]), outcomes)
    print(stats)
    print(f"not computable: {[r['controller'] for r in rows if not r['gsn_computable']]}")
    plot(rows, Path(args.figure), stats)
    print(f"done in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
