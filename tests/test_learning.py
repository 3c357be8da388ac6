"""Learning runs on the real walker: end to end, determinism, symmetry, interruption, resuming."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import episode_of
from metawalker.configtools import ConfigError
from metawalker.control.pd import PDController
from metawalker.io.policyfile import load_policy
from metawalker.runs import RunConfig, learn
from metawalker.sim.kernel import SimStatus
from metawalker.sim.walker import InitialCondition, Walker
from metawalker.task.episode import run_episode

FAST_SEED = 31  # walks after about 1 simulated minute at the default settings


def test_a_short_learning_run_reaches_a_16_footstep_test_run(tmp_path: Path) -> None:
    result = learn(RunConfig(problem="walk", seed=FAST_SEED, minutes=2.0), out_dir=tmp_path)
    s = result.summary
    assert s["first_walk_minutes"] is not None and s["first_walk_minutes"] <= 2.1
    assert max(r.footsteps for r in result.curve) == 16
    for name in ("config.json", "curve.csv", "policy.npz", "summary.json"):
        assert (tmp_path / name).is_file()
    assert (
        json.loads((tmp_path / "summary.json").read_text())["first_walk_minutes"] == s["first_walk_minutes"]
    )
    # Test runs every 20 learning runs; learning time only counts learning runs.
    runs = [r.learning_runs for r in result.curve]
    assert runs[:-1] == list(range(20, 20 * len(runs[:-1]) + 1, 20))
    times = [r.learning_time_min for r in result.curve]
    assert times == sorted(times) and times[-1] == pytest.approx(result.learning_time_s / 60)


def test_the_learned_policy_walks_when_loaded(tmp_path: Path) -> None:
    result = learn(RunConfig(problem="walk", seed=FAST_SEED, minutes=2.0), out_dir=tmp_path)
    policy = load_policy(tmp_path / "policy.npz")
    np.testing.assert_array_equal(policy.weights, result.agent.weights)
    walker = Walker()
    summary = run_episode(episode_of(walker, 20.0, max_footsteps=16), policy.greedy_controller())
    assert summary.footsteps == result.curve[-1].footsteps
    # The loaded controller chooses exactly the learner's greedy actions.
    obs = walker.reset()
    controller = policy.greedy_controller()
    for _ in range(50):
        assert controller.torque(obs) == result.agent.torques[result.agent.greedy(obs)]
        if walker.step_symmetric(controller.torque(obs)).status != SimStatus.RUNNING:
            break


def test_same_seed_gives_a_bit_identical_curve_and_policy(tmp_path: Path) -> None:
    config = RunConfig(problem="cot", seed=3, minutes=1.5)
    learn(config, out_dir=tmp_path / "a")
    learn(config, out_dir=tmp_path / "b")
    assert (tmp_path / "a/curve.csv").read_bytes() == (tmp_path / "b/curve.csv").read_bytes()
    assert (tmp_path / "a/policy.npz").read_bytes() == (tmp_path / "b/policy.npz").read_bytes()
    other = learn(RunConfig(problem="cot", seed=4, minutes=1.5))
    assert not np.array_equal(other.agent.weights, load_policy(tmp_path / "a/policy.npz").weights)


def test_mirrored_state_gives_the_negated_motor_torque() -> None:
    """With the right leg standing, the same stance/swing state and torque drive the motor negated."""
    left = Walker()
    right = Walker()
    obs_l = left.reset(InitialCondition(stance="L")).copy()
    obs_r = right.reset(InitialCondition(stance="R")).copy()
    np.testing.assert_allclose(obs_l, obs_r, atol=1e-12)
    assert not left.mirrored and right.mirrored
    left.step_symmetric(5.0)
    right.step_symmetric(5.0)
    assert left.data.ctrl[0] == 5.0 and right.data.ctrl[0] == -5.0
    # And the two walks are mirror images: same hip path, legs swapped.
    a = run_episode(episode_of(Walker(), 10.0), PDController(), initial=InitialCondition(stance="L"))
    b = run_episode(episode_of(Walker(), 10.0), PDController(), initial=InitialCondition(stance="R"))
    assert a.footsteps == b.footsteps
    assert a.distance_m == pytest.approx(b.distance_m, rel=1e-6)


def test_every_problem_pays_its_own_rewards_and_tests_the_final_policy_greedily() -> None:
    """The closing test run is the final weights run greedily: a replay gives the same steps and return."""
    from metawalker.runs import make_episode

    returns = {}
    for problem in ("walk", "cot", "speed", "speed_cot"):
        config = RunConfig(problem=problem, seed=1, minutes=0.5)
        result = learn(config)
        assert result.summary["problem"] == problem
        last = result.curve[-1]
        assert last.learning_runs == result.learning_runs
        replay = run_episode(make_episode(config), result.agent.greedy_controller())
        assert (replay.footsteps, replay.ret, replay.ended_by) == (last.footsteps, last.ret, last.ended_by)
        returns[problem] = last.ret
    # Four reward schemes, four different returns for the same seed's walking.
    assert len(set(returns.values())) == 4


def test_ctrl_c_stops_cleanly_and_keeps_what_was_learned(tmp_path: Path) -> None:
    calls = []

    def progress(minutes: float, test: object) -> None:
        calls.append(minutes)
        if len(calls) == 30:
            raise KeyboardInterrupt

    result = learn(RunConfig(seed=2, minutes=30.0), out_dir=tmp_path, progress=progress)
    assert result.summary["interrupted"] is True
    assert result.learning_runs == 30
    assert load_policy(tmp_path / "policy.npz").metadata["learning_runs"] == 30
    assert json.loads((tmp_path / "summary.json").read_text())["interrupted"] is True


def test_learning_continues_from_a_policy_file(tmp_path: Path) -> None:
    first = learn(RunConfig(seed=5, minutes=1.0), out_dir=tmp_path / "first")
    policy = load_policy(tmp_path / "first/policy.npz")
    config = RunConfig.from_dict(policy.config | {"minutes": 1.0, "seed": 6})
    second = learn(
        config,
        initial_weights=policy.weights,
        weights_init=policy.init,
        initial_learning_time_s=policy.metadata["learning_time_s"],
        initial_learning_runs=policy.metadata["learning_runs"],
        out_dir=tmp_path / "second",
    )
    # The new file stores what differs from the first session's initial table, seed 5's.
    again = load_policy(tmp_path / "second/policy.npz")
    assert again.init.seed == 5 and again.config["seed"] == 6
    assert np.array_equal(again.weights, second.agent.weights)
    assert policy.metadata["changed_weights"] <= again.metadata["changed_weights"] < 2**20 // 10
    assert second.learning_time_s == pytest.approx(first.learning_time_s + 60.0, abs=25.0)
    # Run counts and the clock continue from the policy's.
    assert second.curve[-1].learning_runs == second.learning_runs > first.learning_runs
    assert second.curve[0].learning_time_min * 60.0 > first.learning_time_s
    # Exploration carried on decaying from where the first session stopped.
    assert second.curve[0].epsilon == pytest.approx(
        config.learner.epsilon_at(second.curve[0].learning_time_min * 60.0)
    )
    assert second.curve[0].epsilon < first.curve[-1].epsilon


def test_terrain_changes_take_effect_without_telling_the_learner() -> None:
    config = RunConfig.from_dict(
        {
            "seed": 1,
            "minutes": 1.0,
            "test_every": 5,
            "terrain_changes": [{"at_minutes": 0.5, "terrain": "ramp:2"}],
        }
    )
    result = learn(config)
    terrains = [r.terrain for r in result.curve]
    assert terrains[0] == "flat" and terrains[-1] == "ramp:2"


@pytest.mark.parametrize(
    ("data", "path"),
    [
        ({"alpha": 0.3}, "run.alpha"),
        ({"learner": {"alpha": 2.0}}, "run.learner.alpha"),
        ({"learner": {"lambda": 0.9}}, "run.learner.lambda"),
        ({"minutes": "ten"}, "run.minutes"),
        ({"control_hz": 30}, "run.control_hz"),
        ({"tiles": {"state_tiles": [5, 5]}}, "run.tiles.state_tiles"),
        ({"terrain_changes": [{"at_minutes": 1, "terrain": "lava"}]}, "run.terrain_changes[0].terrain"),
        ({"problem": "dance"}, "run.problem"),
    ],
)
def test_config_errors_name_the_key_path(data: dict, path: str) -> None:
    with pytest.raises(ConfigError) as info:
        RunConfig.from_dict(data)
    assert str(info.value).startswith(path + ":"), str(info.value)


def test_the_learning_curve_is_written_and_read_by_one_declaration(tmp_path: Path) -> None:
    """curve.csv's writer and reader are runs.CURVE: a row written reads back as its values (rounded as
    declared), an empty optional cell as None, and a file without the newer columns still reads."""
    from metawalker.report.analysis import read_curve
    from metawalker.runs import CURVE_FIELDS, TestResult, curve_csv

    rows = [
        TestResult(
            0, 20, 3.4241234567, 16, 0.55446123, None, 938.85, 10.24, "footsteps", 0.048983231, "flat", 0.04
        ),
        TestResult(1, 40, 6.8, 3, -0.2, 0.1234567, -12.5, 1.5, "fall", 0.047, "tiles:1:0", None),
    ]
    path = tmp_path / "curve.csv"
    path.write_text(curve_csv(rows))
    assert path.read_text().splitlines()[0] == ",".join(CURVE_FIELDS)
    back = read_curve(path)
    assert back[0]["learning_time_min"] == 3.424123 and back[0]["cost_of_transport"] is None
    assert back[0]["epsilon"] == 0.04898323 and back[1]["positive_work_cot"] is None
    assert back[1]["return"] == -12.5 and back[1]["terrain"] == "tiles:1:0" and back[1]["footsteps"] == 3
    old = tmp_path / "old.csv"  # before test_time_s, terrain and positive_work_cot were written
    old.write_text(
        "test,learning_runs,learning_time_min,footsteps,hip_speed_mps,cost_of_transport,return,ended_by\n"
        "0,20,3.4,16,0.55,0.1,900.0,footsteps\n"
    )
    (r,) = read_curve(old)
    assert (r["test_time_s"], r["terrain"], r["positive_work_cot"], r["epsilon"]) == (None, "", None, None)
