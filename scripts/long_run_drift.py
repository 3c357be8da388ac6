"""Plot long learning runs side by side: walking test runs' speed and CoT over hours.

Each argument is a run folder (``RESULTS/runs/RUN_ID``) with a label::

    python scripts/long_run_drift.py "bound 100=results/a/runs/speed-s100-8f799d8f27" \
        "bound 1000=results/b/runs/speed-s100-8f799d8f27" --out docs/figures/long_run_drift.png

The shaded band is the 45th-60th minute (a long run's "1 h" value in the
report's drift table); the horizontal segments are the means of the walking
test runs in that band and in the last quarter.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from metawalker.report.analysis import ONE_HOUR_WINDOW_MIN


def _curve(folder: Path) -> dict[str, np.ndarray]:
    with open(folder / "curve.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    walking = np.array([int(r["footsteps"]) >= 16 for r in rows])
    cot = np.array([float(r["cost_of_transport"]) if r["cost_of_transport"] else np.nan for r in rows])
    return {
        "t_h": np.array([float(r["learning_time_min"]) for r in rows])[walking] / 60.0,
        "speed": np.array([float(r["hip_speed_mps"]) for r in rows])[walking],
        "cot": cot[walking],
        "end_h": float(rows[-1]["learning_time_min"]) / 60.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=RUN_FOLDER")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 5.5), sharex=True)
    lo, hi = (m / 60.0 for m in ONE_HOUR_WINDOW_MIN)
    for k, spec in enumerate(args.runs):
        label, folder = spec.split("=", 1)
        c = _curve(Path(folder))
        color = f"C{k}"
        for ax, key in zip(axes, ("speed", "cot"), strict=True):
            tag = label if key == "speed" else None
            ax.plot(c["t_h"], c[key], ".", ms=3, color=color, alpha=0.6, label=tag)
            first = (c["t_h"] >= lo) & (c["t_h"] <= hi)
            last = c["t_h"] >= 0.75 * c["end_h"]
            for mask, (a, b) in ((first, (lo, hi)), (last, (0.75 * c["end_h"], c["end_h"]))):
                if mask.any():
                    ax.hlines(np.nanmean(c[key][mask]), a, b, color=color, lw=2.5)
    for ax in axes:
        ax.axvspan(lo, hi, color="0.85", zorder=0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("hip speed (m/s)")
    axes[1].set_ylabel("cost of transport")
    axes[1].set_xlabel("learning time (simulated hours); 16-footstep test runs only")
    axes[0].set_title("Long runs: the 1 h value (shaded) against the last quarter")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
