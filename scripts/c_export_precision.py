"""How many greedy actions change when a policy's weights are rounded to float32 or float16.

The C export (``metawalker export POLICY --c DIR``) stores the weights in a
smaller precision; this script records the states that greedy walks of each
given policy visit (greedy, from the paper's initial condition and perturbed
ones, on the flat floor, until ``--states`` states are recorded) and counts
the states whose greedy action differs from the float64 policy's.

    python scripts/c_export_precision.py runs/walk-seed0/policy.npz [...] --states 10000 [--json]

A policy file is also accepted as ``fresh:PROBLEM:SEED`` (freshly initialised
weights, as a learning session starts). ``--write DIR`` also writes the first
policy's states (``DIR/states.txt``) and the hardware readings of its greedy
walk from the paper's initial condition (``DIR/ticks.txt``, one physics step a
line), the input files of the exported test program (``metawalker_test bench``
and ``bench-ticks``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from metawalker.io.policyfile import Policy, load_policy
from metawalker.learning.qlambda import QLambdaAgent, kernels
from metawalker.runs import RunConfig, make_coder, make_episode
from metawalker.runtime.cexport import WEIGHT_TYPES, rounded_weights
from metawalker.sim.walker import InitialCondition, Walker
from metawalker.task.episode import Episode, run_episode


def policy_of(spec: str) -> tuple[str, Policy]:
    """A policy file, or ``fresh:PROBLEM:SEED``."""
    if spec.startswith("fresh:"):
        _, problem, seed = spec.split(":")
        run = RunConfig(problem=problem, seed=int(seed))
        agent = QLambdaAgent(make_coder(run), run.learner, run.seed)
        return spec, Policy(agent.weights, agent.coder, {"config": run.to_dict(), "learning_time_s": 0.0})
    return spec, load_policy(spec)


def visited_states(policy: Policy, n: int, seed: int = 0) -> tuple[np.ndarray, list[str]]:
    """At least ``n`` states of greedy walks: the paper's start, then perturbed starts."""
    config = RunConfig.from_dict(policy.config | {"max_footsteps": 10**9, "episode_timeout_s": 120.0})
    episode = make_episode(config, scheme=False)
    controller = policy.greedy_controller()
    rng = np.random.default_rng(seed)
    states: list[np.ndarray] = []
    ends: list[str] = []

    def keep(ep: Episode) -> None:
        states.append(ep.walker.obs.copy())

    initial = InitialCondition()
    while len(states) < n:
        summary = run_episode(episode, controller, initial=initial, on_step=keep)
        states.pop()  # the state after the last step was not acted on
        ends.append(summary.ended_by)
        initial = InitialCondition(
            0.17 + rng.uniform(-0.03, 0.03), -0.5 + rng.uniform(-0.05, 0.05), 0.55 + rng.uniform(-0.1, 0.1)
        )
    return np.array(states[:n]), ends


def agreement(policy: Policy, states: np.ndarray) -> dict[str, object]:
    """Greedy actions under each precision against float64, and the Q values' rounding error."""
    greedy = kernels().greedy_action
    args = policy.coder.kernel_args()
    feats = np.zeros((len(policy.coder.actions), policy.coder.n_tilings), dtype=np.int64)

    def actions(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.zeros(len(policy.coder.actions))
        acts, qs = np.empty(len(states), dtype=np.int64), np.empty((len(states), len(q)))
        for i, s in enumerate(states):
            acts[i] = greedy(weights, s, *args, feats, q)
            qs[i] = q
        return acts, qs

    exact, q64 = actions(policy.weights)
    top2 = np.sort(q64, axis=1)[:, -2:]
    out: dict[str, object] = {"states": len(states)}
    for precision in WEIGHT_TYPES:
        if precision == "float64":
            continue
        acts, q = actions(rounded_weights(policy.weights, precision))
        changed = acts != exact
        out[precision] = {
            "changed": int(changed.sum()),
            "changed_share": float(changed.mean()),
            "max_q_error": float(np.abs(q - q64).max()),
            "torque_change_nm_max": float(
                np.abs(policy.coder.actions[acts] - policy.coder.actions[exact]).max(initial=0.0)
            ),
        }
    out["distinct_top_two_gap_median"] = float(np.median(top2[:, 1] - top2[:, 0]))
    return out


def walk_readings(policy: Policy) -> np.ndarray:
    """The hardware readings of a greedy walk (the start, then every physics step), 13 columns."""
    config = RunConfig.from_dict(policy.config)
    episode = make_episode(config, scheme=False)
    walker = episode.walker
    rows: list[tuple] = []

    def step(tau: float):
        return Walker.step_traced(walker, tau, lambda w: rows.append(w.readings()[:13]))

    walker.step = step
    controller = policy.greedy_controller()
    obs = episode.reset()
    rows.append(walker.readings()[:13])
    controller.reset(obs)
    while episode.step(controller.torque(obs))[1] is None:
        pass
    return np.array(rows, dtype=float)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", help="policy files, or fresh:PROBLEM:SEED")
    parser.add_argument("--states", type=int, default=10_000, help="states per policy (default 10000)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--write", metavar="DIR", help="write the first policy's input files here")
    args = parser.parse_args(argv)
    rows = []
    for i, spec in enumerate(args.policies):
        name, policy = policy_of(spec)
        states, ends = visited_states(policy, args.states)
        if args.write and i == 0:
            out = Path(args.write)
            out.mkdir(parents=True, exist_ok=True)
            np.savetxt(out / "states.txt", states, fmt="%.17g")
            np.savetxt(out / "ticks.txt", walk_readings(policy), fmt="%.17g")
        row = {"policy": name, "episodes": len(ends), "ended_by": sorted(set(ends))}
        row |= agreement(policy, states)
        rows.append(row)
        if not args.json:
            f16, f32 = row["float16"], row["float32"]
            print(
                f"{Path(name).parent.name or name}: {row['states']} states from {row['episodes']} walks; "
                f"float32 changes {f32['changed']} ({100 * f32['changed_share']:.3f} %), "
                f"float16 changes {f16['changed']} ({100 * f16['changed_share']:.3f} %); "
                f"max |Q error| float32 {f32['max_q_error']:.2e}, float16 {f16['max_q_error']:.2e}; "
                f"median gap between the two best Q {row['distinct_top_two_gap_median']:.2e}"
            )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
