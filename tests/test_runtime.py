"""The on-board runtime against the simulator's own controller, from the readings of simulated walks.

Each walk is run by the simulator's loop (``run_episode`` with the greedy
policy or the learning controller) and recorded as the hardware saw it; the
runtime, given those readings, must give the same motor torques, knee-latch
commands, footsteps, motor work and rewards, bit for bit, and when learning
the same weights.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from metawalker.io.policyfile import load_policy
from metawalker.learning.qlambda import LearnerParams, LearningController, QLambdaAgent
from metawalker.robot.logic import Readings
from metawalker.runs import RunConfig, make_episode
from metawalker.runtime import OnboardController
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition
from metawalker.task.spec import Outcome
from recorded_walks import Walk, fresh_policy, policy_with, record, replay

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Case:
    """A walk: which policy, on which floor, from which start."""

    policy: str  # "learned" or a fresh policy's RunConfig overrides, as JSON
    terrain: str = "flat"
    initial: InitialCondition = PAPER_INITIAL

    def __str__(self) -> str:
        s = self.initial
        return f"{self.policy}-{self.terrain}-{s.stance}{s.stance_thigh_rad:g},{s.angular_velocity_rps:g}"


FRESH_COT = json.dumps({"problem": "cot", "seed": 7})
FRESH_SPEED = json.dumps({"problem": "speed", "seed": 8, "episode_timeout_s": 3.0})
FRESH_SPEED_COT = json.dumps({"problem": "speed_cot", "seed": 9})
FRESH_50HZ = json.dumps({"problem": "walk", "seed": 10, "control_hz": 50.0, "torque_limit_nm": 5.0})

GREEDY_CASES = [
    Case("learned"),
    Case(FRESH_COT, initial=InitialCondition(stance="R")),
    Case(FRESH_50HZ, "tiles:1:3"),
]
GREEDY_SLOW = [
    Case("learned", initial=InitialCondition(stance="R")),
    Case("learned", "tiles:1:3"),
    Case("learned", "ramp:2:0.5"),
    Case("learned", "ramp:-2:1"),
    Case("learned", initial=InitialCondition(0.2, -0.45, 0.6)),
    Case(FRESH_SPEED, initial=InitialCondition(angular_velocity_rps=0.7)),
    Case(FRESH_SPEED_COT, "tiles:0.5:4", InitialCondition(stance="R")),
]


def _policy(case: Case, learned: Path, tmp_path: Path) -> Path:
    if case.policy == "learned":
        return learned
    return fresh_policy(tmp_path / "fresh.npz", **json.loads(case.policy))


def _record_greedy(policy_file: Path, case: Case) -> Walk:
    policy = load_policy(policy_file)
    episode = make_episode(RunConfig.from_dict(policy.config), case.terrain)
    return record(episode, policy.greedy_controller(), case.initial)


def _check_greedy(case: Case, learned: Path, tmp_path: Path) -> Walk:
    path = _policy(case, learned, tmp_path)
    walk = _record_greedy(path, case)
    replay(walk, OnboardController.from_file(path))
    return walk


@pytest.mark.parametrize("case", GREEDY_CASES, ids=str)
def test_the_greedy_runtime_gives_the_simulators_torques_latches_and_footsteps(
    case: Case, learned_policy_file: Path, tmp_path: Path
) -> None:
    walk = _check_greedy(case, learned_policy_file, tmp_path)
    assert len(walk.step_ends) >= 10
    if case.policy == "learned" and case.terrain == "flat":
        assert walk.outcome is Outcome.FOOTSTEPS and walk.footsteps[-1] == 16  # a real walk
        released = [j for j, (left, right) in enumerate(walk.latches) if not (left and right)]
        assert len(released) > 1000  # knees released and re-latched at every step


@pytest.mark.slow
@pytest.mark.parametrize("case", GREEDY_SLOW, ids=str)
def test_the_greedy_runtime_matches_on_more_walks(
    case: Case, learned_policy_file: Path, tmp_path: Path
) -> None:
    _check_greedy(case, learned_policy_file, tmp_path)


def _spy(agent: QLambdaAgent) -> list[tuple]:
    """Record every call into the agent: what it learns from (rewards, states, epsilons, ends)."""
    calls: list[tuple] = []
    for name in ("begin", "step", "end", "abort"):
        method = getattr(agent, name)

        def spied(*args, _name=name, _method=method, **kwargs):
            values = [*args, *sorted(kwargs.items())]
            calls.append((_name, *(a.tobytes() if isinstance(a, np.ndarray) else a for a in values)))
            return _method(*args, **kwargs)

        setattr(agent, name, spied)
    return calls


def _learning_walks(
    policy_file: Path, starts: list[tuple[str, InitialCondition]]
) -> tuple[list[Walk], QLambdaAgent, LearningController, list[tuple]]:
    """The simulator's learning controller through several episodes, recorded."""
    policy = load_policy(policy_file)
    config = RunConfig.from_dict(policy.config)
    params = config.learner
    agent = QLambdaAgent(policy.coder, params, config.seed, weights=policy.weights)
    calls = _spy(agent)
    learner = LearningController(agent, 1.0 / config.control_hz, policy.metadata["learning_time_s"])
    walks = [record(make_episode(config, terrain), learner, initial) for terrain, initial in starts]
    return walks, agent, learner, calls


def _check_learning(
    policy_file: Path, starts: list[tuple[str, InitialCondition]], tmp_path: Path
) -> list[Walk]:
    walks, agent, learner, calls = _learning_walks(policy_file, starts)
    ctl = OnboardController.from_file(policy_file, keep_learning=True)
    onboard_calls = _spy(ctl.agent)
    for walk in walks:
        replay(walk, ctl)
    assert onboard_calls == calls  # the same rewards, states, exploration rates and ends, bit for bit
    assert ctl.weights.tobytes() == agent.weights.tobytes()
    assert ctl.weights.tobytes() != load_policy(policy_file).weights.tobytes()  # it did learn
    assert ctl.learning_time_s == learner.learning_time_s
    assert ctl.discarded == learner.blowups
    saved = load_policy(ctl.save(tmp_path / "onboard.npz"))
    assert saved.weights.tobytes() == agent.weights.tobytes()
    assert saved.metadata["learning_time_s"] == learner.learning_time_s
    assert saved.metadata["learning_runs"] == load_policy(policy_file).metadata["learning_runs"] + len(walks)
    return walks


FLAT = InitialCondition()


def test_learning_on_board_updates_the_weights_as_the_simulators_learner_does(
    learned_policy_file: Path, tmp_path: Path
) -> None:
    """Two episodes of continued learning: exploration, trace cuts, a footstep-limit end."""
    walks = _check_learning(
        learned_policy_file, [("flat", FLAT), ("flat", InitialCondition(stance="R"))], tmp_path
    )
    assert {w.outcome for w in walks} <= {Outcome.FOOTSTEPS, Outcome.FELL, Outcome.BLEW_UP}


@pytest.mark.parametrize("work_measure", ["motor", "positive"])
def test_learning_from_fresh_weights_with_falls_and_timeouts(tmp_path: Path, work_measure: str) -> None:
    """A fresh cost-of-transport learner (per-metre and per-joule rewards) whose episodes time out."""
    path = fresh_policy(
        tmp_path / "cot.npz", problem="cot", seed=12, episode_timeout_s=1.2, work_measure=work_measure
    )  # 30 steps
    starts = [
        ("flat", FLAT),
        ("flat", InitialCondition(stance="R")),
        ("flat", InitialCondition(0.2, -0.4, 0.7)),
    ]
    walks = _check_learning(path, starts, tmp_path)
    assert walks[0].outcome is Outcome.TIMED_OUT
    assert len(walks[0].step_ends) == 30  # the limit is met exactly: 30 x 40 ms


@pytest.mark.slow
def test_learning_on_board_matches_over_ten_episodes(learned_policy_file: Path, tmp_path: Path) -> None:
    """Ten episodes in a row, every problem's rewards, timeouts, falls, footstep limits."""
    starts = [
        ("flat", FLAT),
        ("tiles:1:3", FLAT),
        ("flat", InitialCondition(stance="R")),
        ("flat", InitialCondition(0.2, -0.45, 0.6)),
    ]
    walks = _check_learning(learned_policy_file, starts, tmp_path / "walk")
    # Learning without exploration keeps walking to the footstep limit.
    calm = policy_with(learned_policy_file, tmp_path / "calm.npz", learner={"epsilon": 0.0})
    (tmp_path / "calm").mkdir()
    walks += _check_learning(calm, [("flat", FLAT)], tmp_path / "calm")
    for problem, seed in (("speed", 21), ("speed_cot", 22)):
        path = fresh_policy(tmp_path / f"{problem}.npz", problem=problem, seed=seed, episode_timeout_s=2.0)
        (tmp_path / problem).mkdir()
        walks += _check_learning(
            path, [("flat", FLAT), ("flat", InitialCondition(stance="R"))], tmp_path / problem
        )
    path = fresh_policy(tmp_path / "timeout.npz", problem="walk", seed=23, episode_timeout_s=0.6)
    (tmp_path / "timeout").mkdir()
    walks += _check_learning(path, [("flat", FLAT)], tmp_path / "timeout")
    assert len(walks) == 10
    assert {Outcome.FOOTSTEPS, Outcome.FELL, Outcome.TIMED_OUT} <= {w.outcome for w in walks}, [
        w.outcome for w in walks
    ]


# --------------------------------------------------------------------------- NumPy only
READING_FIELDS = Readings._fields


def _ticks_array(walk: Walk) -> np.ndarray:
    rows = [walk.start, *walk.ticks]
    return np.array([[np.nan if v is None else float(v) for v in r] for r in rows])


CHILD = r"""
import importlib.abc, sys

class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top in ("mujoco", "numba", "llvmlite", "gymnasium"):
            raise ModuleNotFoundError(f"No module named {top!r} (not installed on the robot)", name=top)
        return None

sys.meta_path.insert(0, Refuse())
import numpy as np
from metawalker.runtime import OnboardController, Readings

policy, ticks_file, out_file, learn = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "1"
rows = np.load(ticks_file)
def readings(row):
    values = [bool(v) if f in ("foot_switch_l", "foot_switch_r", "fallen") else float(v)
              for f, v in zip(Readings._fields, row)]
    return Readings(*values)
ctl = OnboardController.from_file(policy, keep_learning=learn)
out = [list(ctl.start(readings(rows[0])))]
for row in rows[1:]:
    out.append(list(ctl.tick(readings(row))))
np.save(out_file, np.array(out, dtype=float))
print(sorted(m for m in sys.modules if m.split(".")[0] in ("mujoco", "numba", "gymnasium")))
"""


@pytest.mark.parametrize("learn", [False, True], ids=["greedy", "learning"])
def test_the_runtime_runs_where_only_numpy_is_installed(
    learn: bool, learned_policy_file: Path, tmp_path: Path
) -> None:
    """Where MuJoCo, Numba and Gymnasium cannot be imported, tick() gives the simulator's commands."""
    if learn:
        walks, _, _, _ = _learning_walks(learned_policy_file, [("flat", FLAT)])
        walk = walks[0]
    else:
        walk = _record_greedy(learned_policy_file, Case("learned"))
    np.save(tmp_path / "ticks.npy", _ticks_array(walk))
    env = {"PYTHONPATH": str(ROOT / "src"), "PATH": "/usr/bin:/bin"}
    args = [
        str(learned_policy_file),
        str(tmp_path / "ticks.npy"),
        str(tmp_path / "out"),
        "1" if learn else "0",
    ]
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
    out = np.load(tmp_path / "out.npy")
    expected_torque = np.repeat(walk.torques, np.diff([0, *walk.step_ends]))
    n = walk.step_ends[-1]
    # After the start the first control step's torque; after tick j the torque for the next tick.
    np.testing.assert_array_equal(out[0, 0], walk.torques[0])
    np.testing.assert_array_equal(out[1:n, 0], expected_torque[1:n])
    np.testing.assert_array_equal(out[1 : n + 1, 1:], np.array(walk.latches, dtype=float))
    if learn:  # a fall or the footstep limit ended the learning episode: no torque
        assert walk.outcome.terminal and out[n, 0] == 0.0


def test_importing_the_runtime_imports_neither_mujoco_nor_numba() -> None:
    code = (
        "import sys, metawalker.runtime, metawalker.runtime.cexport\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'numba', 'llvmlite')))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert done.stdout.strip() == "[]"


# --------------------------------------------------------------------------- on-board rules
def test_a_control_tick_at_the_wrong_time_is_refused(learned_policy_file: Path) -> None:
    walk = _record_greedy(learned_policy_file, Case("learned"))
    ctl = OnboardController.from_file(learned_policy_file)
    with pytest.raises(RuntimeError, match="start"):
        ctl.on_physics_tick(walk.ticks[0])
    ctl.start(walk.start)
    assert ctl.ticks_per_control == 80 and ctl.physics_dt_s == 0.0005
    ctl.on_physics_tick(walk.ticks[0])
    with pytest.raises(RuntimeError, match="80 ticks"):
        ctl.on_control_tick(walk.ticks[0])
    bad = walk.ticks[1]._replace(body_rate_rps=float("nan"))
    for r in walk.ticks[1:80]:
        ctl.on_physics_tick(r)
    with pytest.raises(ValueError, match="non-finite"):
        ctl.on_control_tick(bad)


def test_a_fall_detector_stops_the_motor_and_ends_the_episode(learned_policy_file: Path) -> None:
    walk = _record_greedy(learned_policy_file, Case("learned"))
    ctl = OnboardController.from_file(learned_policy_file, keep_learning=True)
    ctl.start(walk.start)
    for r in walk.ticks[:100]:
        ctl.tick(r)
    cmd = ctl.tick(walk.ticks[100]._replace(fallen=True))
    assert ctl.outcome is Outcome.FELL and cmd.hip_torque_nm == 0.0
    assert ctl.learning_runs == load_policy(learned_policy_file).metadata["learning_runs"] + 1
    assert ctl.tick(walk.ticks[101]) == cmd  # nothing more until the next start
    ctl.start(walk.start)
    assert ctl.outcome is None and ctl.command.hip_torque_nm == walk.torques[0]


def test_leg_odometry_estimates_the_hip_displacement(learned_policy_file: Path) -> None:
    """Without a hip position sensor: the hip's travel over each control step from the stance leg."""
    walk = _record_greedy(learned_policy_file, Case("learned"))
    with_x = OnboardController.from_file(learned_policy_file)
    without = OnboardController.from_file(learned_policy_file)
    with_x.start(walk.start)
    without.start(walk.start._replace(hip_x_m=None))
    true_dx, odo_dx = [], []
    for r in walk.ticks[: walk.step_ends[-2]]:
        with_x.tick(r)
        without.tick(r._replace(hip_x_m=None))
        if with_x.last_measures is not None and with_x.control_steps > len(true_dx):
            true_dx.append(with_x.last_measures.hip_dx_m)
            odo_dx.append(without.last_measures.hip_dx_m)
    true_dx, odo_dx = np.array(true_dx), np.array(odo_dx)
    assert without.footsteps == with_x.footsteps >= 15
    assert np.mean(np.sign(true_dx) == np.sign(odo_dx)) >= 0.95
    assert abs(odo_dx.sum() - true_dx.sum()) < 0.05 * true_dx.sum()


def test_a_greedy_runtime_has_nothing_to_save(learned_policy_file: Path, tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="keep_learning"):
        OnboardController.from_file(learned_policy_file).save(tmp_path / "x.npz")


def test_learner_parameters_come_from_the_policy(tmp_path: Path) -> None:
    path = fresh_policy(tmp_path / "p.npz", problem="speed", seed=3, learner=LearnerParams(alpha=0.1))
    ctl = OnboardController.from_file(path, keep_learning=True)
    assert ctl.params.alpha == 0.1 and ctl.scheme.name == "speed" and ctl.episode_limits
    assert not OnboardController.from_file(path).episode_limits
