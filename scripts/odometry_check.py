"""How well leg odometry stands in for a hip position sensor in the trainer's backward penalty.

The on-board runtime pays "hip moves backward" (-333/s) from ``Readings.hip_x_m``
when the robot measures it, else from leg odometry (``OnboardController.hip_x_m``).
This script records greedy walks of the given policies (the paper's start, the
mirrored start and a perturbed one) as the hardware reads them and runs two
runtimes side by side, with and without the hip's position, counting the
control steps in which the penalty would be paid differently.

    python scripts/odometry_check.py POLICY... [--fresh N]

``--fresh N`` adds N freshly initialised walk-problem policies (seeds 100..),
which fall, often backwards.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from metawalker.io.policyfile import Policy, load_policy, save_policy
from metawalker.learning.qlambda import QLambdaAgent
from metawalker.robot.logic import Readings
from metawalker.runs import RunConfig, make_coder, make_episode
from metawalker.runtime import OnboardController
from metawalker.sim.walker import InitialCondition, Walker
from metawalker.task.spec import Outcome

STARTS = (InitialCondition(), InitialCondition(stance="R"), InitialCondition(0.2, -0.45, 0.6))


def recorded_walk(
    policy: Policy, initial: InitialCondition
) -> tuple[Readings, list[list[Readings]], Outcome]:
    """The readings at the start and of every physics step, grouped by control step, and the outcome."""
    episode = make_episode(RunConfig.from_dict(policy.config), scheme=False)
    walker = episode.walker
    steps: list[list[Readings]] = []

    def step(tau: float):
        steps.append([])
        return Walker.step_traced(walker, tau, lambda w: steps[-1].append(w.readings()))

    walker.step = step
    controller = policy.greedy_controller()
    obs = episode.reset(initial)
    start = walker.readings()
    controller.reset(obs)
    while (outcome := episode.step(controller.torque(obs))[1]) is None:
        pass
    return start, steps, outcome


def displacements(policy: Policy, initial: InitialCondition) -> tuple[np.ndarray, np.ndarray]:
    """The hip's displacement in every control step: measured, and by odometry (m)."""
    start, steps, outcome = recorded_walk(policy, initial)
    measured, odometry = OnboardController(policy), OnboardController(policy)
    measured.start(start, stance=initial.stance)
    odometry.start(start._replace(hip_x_m=None), stance=initial.stance)
    true_dx, odo_dx = [], []
    for k, ticks in enumerate(steps):
        if outcome is Outcome.BLEW_UP and k == len(steps) - 1:
            break  # the numbers failed, not the robot
        for r in ticks:
            measured.on_physics_tick(r)
            odometry.on_physics_tick(r._replace(hip_x_m=None))
        if measured.outcome is None:
            measured.on_control_tick(ticks[-1])
            odometry.on_control_tick(ticks[-1]._replace(hip_x_m=None))
        true_dx.append(measured.last_measures.hip_dx_m)
        odo_dx.append(odometry.last_measures.hip_dx_m)
    return np.array(true_dx), np.array(odo_dx)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="*", help="policy files")
    parser.add_argument("--fresh", type=int, default=0, help="add N fresh walk policies (seeds 100..)")
    args = parser.parse_args(argv)
    policies = [load_policy(p) for p in args.policies]
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.fresh):
            run = RunConfig(problem="walk", seed=100 + i)
            agent = QLambdaAgent(make_coder(run), run.learner, run.seed)
            path = save_policy(
                Path(tmp) / f"fresh{i}.npz", agent, run.to_dict(), learning_time_s=0, learning_runs=0
            )
            policies.append(load_policy(path))
    true_dx, odo_dx = [], []
    for policy in policies:
        for initial in STARTS:
            t, o = displacements(policy, initial)
            true_dx.append(t)
            odo_dx.append(o)
    t, o = np.concatenate(true_dx), np.concatenate(odo_dx)
    back, flagged = t < 0, o < 0
    err = np.abs(t - o) * 1e3
    alike, caught, false = (
        100 * np.mean(back == flagged),
        100 * np.mean(flagged[back]),
        int((flagged & ~back).sum()),
    )
    print(f"{len(true_dx)} walks, {len(t)} control steps; the penalty is paid alike in {alike:.1f} %;")
    print(
        f"of {int(back.sum())} steps with the hip going back odometry flags {caught:.1f} %, and {false} more;"
    )
    print(
        f"displacement error median {np.median(err):.2f} mm, 99th percentile {np.percentile(err, 99):.0f} mm"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
