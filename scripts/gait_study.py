"""Gait analysis study: the PD gait's limit cycles and the passive-walking grid.

Writes ``docs/data/pd_cycles.csv``, ``docs/data/passive_grid.csv``,
``docs/data/swing_stiffness.csv`` and ``docs/data/gait_convergence.csv`` (the PD
gait's multipliers against the physics step, two methods), and prints the numbers
quoted in ``docs/gait_analysis.md``. Run from the repository root::

    PYTHONPATH=src python scripts/gait_study.py [--quick] [--only pd|passive|stiffness|convergence]
"""

from __future__ import annotations

import argparse
import csv
import itertools
import math
import time
from pathlib import Path

import numpy as np

from metawalker.analysis import (
    SECTION_COORDS,
    StepFailedError,
    find_limit_cycle,
    gait_sensitivity_norm,
    set_slope,
    walk_section_states,
)
from metawalker.analysis.kicks import floquet_by_kicks
from metawalker.control import PDController, hip_spring
from metawalker.robot.mjcf import SimOptions
from metawalker.robot.params import GRAVITY_MPS2, META
from metawalker.sim import GaitLogic, InitialCondition, Walker

OUT = Path("docs/data")


def pd_cycles() -> None:
    rows = []
    # Meta's PD in the physics loop at 2 kHz (every physics step, the default), and sampled at 25 Hz.
    for label, hz, c in (
        ("in loop, 2 kHz", 25.0, PDController()),
        ("sampled, 25 Hz", 25.0, PDController(in_loop=False)),
    ):
        w = Walker(control_hz=hz)
        lc = find_limit_cycle(w, c)
        half = find_limit_cycle(w, c, guess=lc.section, fd_step=lc.fd_step / 2, max_iter=0)
        gsn = gsn_half = None
        gsn_failed = ""
        try:
            gsn = gait_sensitivity_norm(w, c, lc) if lc.found else None
            gsn_half = gait_sensitivity_norm(w, c, lc, floor_step_m=gsn.floor_step_m / 2) if gsn else None
        except StepFailedError as exc:  # a disturbed step fell: no GSN
            gsn = gsn_half = None
            gsn_failed = exc.reason
        recs, _ = walk_section_states(w, c, duration_s=60.0)
        idx = [SECTION_COORDS.index(n) for n in lc.coords]
        dev = [float(np.max(np.abs(r.section[idx] - lc.x))) for r in recs]
        row = {
            "pd": label,
            "control_hz": hz,
            "section": lc.kind,
            "converged": lc.converged,
            "residual": lc.residual,
            "step_length_m": lc.step_length_m,
            "step_period_s": lc.step_period_s,
            "speed_mps": lc.speed_mps,
            "cot": lc.cost_of_transport,
            "max_multiplier": lc.max_multiplier,
            "max_multiplier_half_fd": half.max_multiplier,
            "multipliers": " ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in lc.multipliers[:5]),
            "gsn": gsn.value if gsn else math.nan,
            "gsn_half_floor_step": gsn_half.value if gsn_half else math.nan,
            "gsn_step_time": gsn.per_output["step_time_s"] if gsn else math.nan,
            "gsn_step_length": gsn.per_output["step_length_m"] if gsn else math.nan,
            "gsn_failed": gsn_failed,
            "walk_dev_first": dev[0] if dev else math.nan,
            "walk_dev_last10_max": max(dev[-10:]) if dev else math.nan,
            "walk_steps": len(recs),
            "wall_s": lc.wall_s,
        }
        print(row)
        rows.append(row)
    _write(OUT / "pd_cycles.csv", rows)


CONVERGENCE_STEPS_S = (5e-4, 2.5e-4, 1e-4, 5e-5)
"""Physics steps of the convergence table (s); 0.5 ms is the model's default."""

CONVERGENCE_FD_STEPS = (1e-3, 2e-3, 4e-3)
"""Difference steps of the heel-strike Jacobian in the convergence table (``fd_step``)."""


def convergence() -> None:
    """The PD gait's multipliers against the physics step: on the heel-strike section by
    least-squares differences (three difference steps) and on the mid-swing section fitted
    to 34 kicks of an uninterrupted walk. The PD runs at every physics step (its
    continuous-time limit as the step shrinks); at 0.1 ms the kicks are also given with
    Meta's 2 kHz PD, to separate the PD's rate from the physics step."""
    rows = []
    cases = [(dt, None) for dt in CONVERGENCE_STEPS_S] + [(1e-4, 2000.0)]
    for dt, rate in cases:
        w = Walker(physics=SimOptions(physics_dt_s=dt))
        c = PDController(rate_hz=rate)
        row: dict = {"physics_dt_s": dt, "pd_rate_hz": rate or 1.0 / dt}
        t0 = time.perf_counter()
        lc = None
        if rate is None:
            lc = find_limit_cycle(w, c)
            row |= {"converged": lc.converged, "residual": lc.residual}
            for fd in CONVERGENCE_FD_STEPS:
                at = (
                    lc
                    if fd == lc.fd_step
                    else find_limit_cycle(w, c, guess=lc.section, fd_step=fd, max_iter=0)
                )
                row[f"strike_max_multiplier_fd{fd:g}"] = at.max_multiplier
            row["strike_multipliers"] = " ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in lc.multipliers[:4])
            row["step_period_s"] = lc.step_period_s
            row["gsn"] = gait_sensitivity_norm(w, c, lc).value if lc.stable else math.nan
        row["strike_wall_s"] = time.perf_counter() - t0
        k = floquet_by_kicks(w, c)
        row |= {
            "kicks_max_multiplier": k.max_multiplier,
            "kicks_max_multiplier_sd": k.max_multiplier_sd,
            "kicks_multipliers": " ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in k.multipliers[:4]),
            "kicks_rank": k.rank,
            "kicks_fit_rms": k.fit_rms,
            "kicks_wall_s": k.wall_s,
        }
        print(row, flush=True)
        rows.append(row)
    _write(OUT / "gait_convergence.csv", rows)


def passive_grid(quick: bool) -> None:
    slopes = (0.0, 0.02, 0.04, 0.06, 0.08, 0.1)
    springs = (0.0, 5.0, 10.0, 20.0, 30.0)
    delays = (0.0, 0.05) if not quick else (0.0,)
    starts = (
        InitialCondition(0.17, -0.5, 0.55),
        InitialCondition(0.15, -0.2, 0.8),
        InitialCondition(0.1, -0.3, 1.2),
    )
    rows = []
    for delay in delays:
        gait = GaitLogic(knee_release_delay_s=delay)
        w = Walker(gait=gait)
        for slope, k, ic in itertools.product(slopes, springs, starts):
            set_slope(w, slope)
            c = hip_spring(k)  # in the physics loop at every physics step; 0: no torque at all
            recs, ended = walk_section_states(w, c, initial=ic, duration_s=20.0, max_steps=30)
            row = {
                "slope_rad": slope,
                "spring_nm_per_rad": k,
                "knee_release_delay_s": delay,
                "stance0_rad": ic.stance_thigh_rad,
                "swing0_rad": ic.swing_thigh_rad,
                "omega0_rps": ic.angular_velocity_rps,
                "steps": len(recs),
                "ended_by": ended,
                "cycle_converged": "",
                "max_multiplier": "",
            }
            if len(recs) >= 3:
                lc = find_limit_cycle(w, c, guess=recs[-1].section)
                row["cycle_converged"] = lc.converged
                row["max_multiplier"] = lc.max_multiplier
            rows.append(row)
    _write(OUT / "passive_grid.csv", rows)
    steps = [r["steps"] for r in rows]
    ended = {e: sum(r["ended_by"] == e for r in rows) for e in {r["ended_by"] for r in rows}}
    print(f"passive grid: {len(rows)} runs, most steps {max(steps)}, ended by {ended}")


def swing_stiffness() -> None:
    """Gravity stiffness of the swing leg about the hip, with the stance thigh vertical and the
    hip fixed: its own pendulum stiffness against the upper body's, through the bisecting hip."""
    p = META
    g = GRAVITY_MPS2
    ul, ll, ft = p.upper_leg, p.lower_leg, p.foot
    leg_moment = ul.mass_kg * ul.com_along_m + ll.mass_kg * (ul.length_m + ll.com_along_m)
    leg_moment += ft.mass_kg * (ul.length_m + ll.length_m)
    k_leg = g * leg_moment
    # Body angle = swing angle / 2: V = m g c cos(theta/2) -> d2V/dtheta2 = -m g c / 4.
    k_body = -p.body.mass_kg * g * p.body.com_along_m / 4
    bias = p.body.mass_kg * g * p.body.com_forward_m / 2
    inertia = (
        ul.inertia_kgm2
        + ul.mass_kg * ul.com_along_m**2
        + ll.inertia_kgm2
        + ll.mass_kg * (ul.length_m + ll.com_along_m) ** 2
        + ft.inertia_kgm2
        + ft.mass_kg * (ul.length_m + ll.length_m) ** 2
    )
    body_inertia = (p.body.inertia_kgm2 + p.body.mass_kg * p.body.com_along_m**2) / 4
    rows = []
    for label, k, j in (
        ("leg alone", k_leg, inertia),
        ("leg with upper body", k_leg + k_body, inertia + body_inertia),
    ):
        period = 2 * math.pi * math.sqrt(j / k) if k > 0 else math.inf
        rows.append({"case": label, "stiffness_nm_per_rad": k, "inertia_kgm2": j, "period_s": period})
    rows.append(
        {
            "case": "upper body alone (negative)",
            "stiffness_nm_per_rad": k_body,
            "inertia_kgm2": body_inertia,
            "period_s": math.inf,
        }
    )
    rows.append(
        {
            "case": "static torque of the body's forward CoM offset (N m)",
            "stiffness_nm_per_rad": bias,
            "inertia_kgm2": math.nan,
            "period_s": math.nan,
        }
    )
    _write(OUT / "swing_stiffness.csv", rows)
    for r in rows:
        print(r)


def _write(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0]))
        wr.writeheader()
        wr.writerows(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="one knee-release delay only")
    ap.add_argument("--only", choices=("pd", "passive", "stiffness", "convergence"), default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    if args.only in (None, "stiffness"):
        swing_stiffness()
    if args.only in (None, "pd"):
        pd_cycles()
    if args.only in (None, "passive"):
        passive_grid(args.quick)
    if args.only in (None, "convergence"):
        convergence()
    print(f"done in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
