"""What a learned Q function expects against what its greedy walk then earns.

Each policy walks greedily from the paper's initial condition on the flat floor
(the Gymnasium environment with the policy's own task settings, as a test run)
until the run ends; at every decision the script takes Q(s, a) of the chosen
action and the return that followed it in this walk (gamma = 1: the sum of the
rewards to the end). It prints, per policy, Q at the first decision, the walk's
return, and the mean overestimation Q - return by the footsteps made so far;
then the medians over the policies::

    python scripts/value_vs_return.py results/full/runs/speed-s*/policy.npz
    python scripts/value_vs_return.py --bins 4 DIR/runs/*/        # a run folder stands for its policy

The state has no footstep count, so a learner that ends its runs at the 16th
footstep cannot tell the 15th from the 1st; the overestimation by footstep
shows how much of the run's end its values have learned.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import statistics
from pathlib import Path

import numpy as np

from metawalker.envs.meta import MetaEnv
from metawalker.io.policyfile import PolicyFileError, load_policy


def walk(path: Path) -> dict:
    """One greedy walk of the policy at ``path``: Q of each decision, its reward, footsteps so far."""
    pol = load_policy(path)
    greedy = pol.greedy_controller()  # the test runs' own choice of action, ties included
    spec = pol.task_spec()
    env = MetaEnv(**(dataclasses.asdict(spec) | {"terrain": "flat"}), observation="symmetric")
    obs, info = env.reset(seed=0)
    q, rewards, footsteps = [], [], []
    done = False
    while not done:
        a = greedy.action(obs)
        q.append(float(pol.coder.q_values(pol.weights, obs)[a]))
        footsteps.append(info["footsteps"])
        obs, r, terminated, truncated, info = env.step(np.array([pol.coder.actions[a]]))
        rewards.append(float(r))
        done = terminated or truncated
    env.close()
    after = np.cumsum(rewards[::-1])[::-1]
    return {
        "q": np.array(q),
        "return_after": after,
        "footsteps_before": np.array(footsteps),
        "footsteps": info["footsteps"],
        "outcome": str(info["outcome"]),
        "max_footsteps": spec.max_footsteps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", type=Path, help="policy files (.npz) or run folders")
    parser.add_argument("--bins", type=int, default=4, help="footstep bins of the overestimation (default 4)")
    parser.add_argument("--json", action="store_true", help="one JSON object per policy")
    args = parser.parse_args()
    if args.bins < 1:
        parser.error("--bins must be at least 1")
    rows = []
    for p in args.policies:
        path = p / "policy.npz" if p.is_dir() else p
        if not path.is_file():
            parser.error(f"{path}: no such policy file")
        try:
            w = walk(path)
        except PolicyFileError as exc:
            parser.error(str(exc))
        edges = np.linspace(0, w["max_footsteps"], args.bins + 1)
        over = w["q"] - w["return_after"]
        by_bin = []
        bins = list(itertools.pairwise(edges))
        for lo, hi in bins:
            sel = (w["footsteps_before"] >= lo) & (w["footsteps_before"] < hi)
            by_bin.append(float(over[sel].mean()) if sel.any() else None)
        row = {
            "policy": str(path),
            "footsteps": w["footsteps"],
            "ended_by": w["outcome"],
            "q_first": float(w["q"][0]),
            "return": float(w["return_after"][0]),
            "overestimation_mean": float(over.mean()),
            "overestimation_by_footsteps": by_bin,
            "footstep_bins": [f"{lo:g}-{hi:g}" for lo, hi in bins],
        }
        rows.append(row)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            over_text = ", ".join("-" if b is None else f"{b:.0f}" for b in by_bin)
            print(
                f"{path}: {row['footsteps']} footsteps ({row['ended_by']}), Q first {row['q_first']:.0f}, "
                f"return {row['return']:.0f}; Q - return by footsteps "
                f"{', '.join(row['footstep_bins'])}: {over_text}",
                flush=True,
            )
    if not args.json and len(rows) > 1:
        med = statistics.median
        by_bins = [r["overestimation_by_footsteps"] for r in rows]
        first = med(r["q_first"] / r["return"] - 1 for r in rows if r["return"] > 0)
        print(
            f"median over {len(rows)} policies: Q first / return - 1 = {100 * first:+.0f} %, "
            f"Q - return over the walk {med(r['overestimation_mean'] for r in rows):.0f}, by footsteps: "
            + ", ".join(f"{med(b[k] for b in by_bins if b[k] is not None):.0f}" for k in range(args.bins))
        )


if __name__ == "__main__":
    main()
