"""The actuator as the paper gives it: a nominal motor lag (``motor_lag_ms``) in learning and evaluation.

The lag must reach every Walker a task builds (learning, the Gymnasium environment,
the perturbed robots, the evaluation floors), change the walk, leave the run ids of
runs without it as they were, and walk on the robot link as in the simulator.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from metawalker.cli import main
from metawalker.control.gains import PDGains
from metawalker.control.pd import PDController
from metawalker.envs.meta import MetaEnv
from metawalker.experiments.heights import heights_folder, parse_heights_folder
from metawalker.experiments.tasks import Task
from metawalker.experiments.transfer import (
    TransferSettings,
    evaluate,
    evaluate_on_link,
    pd_policy,
    policy_spec,
)
from metawalker.io.policyfile import load_policy
from metawalker.robot.sensing import Sensing
from metawalker.runs import RunConfig, make_episode
from metawalker.task.spec import SEA_LAG_MS, TaskSpec

ROOT = Path(__file__).resolve().parents[1]
RESIDUAL = ROOT / "docs" / "policies" / "residual_robust_tiles1p5cm.npz"


def test_the_lag_is_a_run_setting_omitted_at_its_default() -> None:
    ideal, sea = RunConfig(), RunConfig(motor_lag_ms=SEA_LAG_MS)
    assert "motor_lag_ms" not in ideal.to_dict()
    assert sea.to_dict()["motor_lag_ms"] == 8.0
    assert Task("learn", ideal).run_id != Task("learn", sea).run_id
    assert RunConfig.from_dict(sea.to_dict()) == sea
    assert make_episode(ideal).walker.actuation is None
    assert make_episode(sea).walker.actuation.lag_s == pytest.approx(0.008)
    assert MetaEnv(motor_lag_ms=8.0).walker.actuation.lag_s == pytest.approx(0.008)


def test_the_lag_changes_the_walk_and_a_drawn_lag_replaces_it() -> None:
    settings = TransferSettings(episodes=1, conditions=("nominal",))
    ideal = evaluate(PDController(), TaskSpec(), settings)["conditions"][0]
    sea = evaluate(PDController(), TaskSpec(motor_lag_ms=8.0), settings)["conditions"][0]
    assert sea["cost_of_transport"] != ideal["cost_of_transport"]
    drawn = TransferSettings(episodes=1, conditions=("motor_lag",))
    nominal_lag = TaskSpec(motor_lag_ms=3.0)
    assert (
        evaluate(PDController(), TaskSpec(), drawn)["conditions"]
        == evaluate(PDController(), nominal_lag, drawn)["conditions"]
    )


def _walks(result: dict) -> list[dict]:
    """An evaluation's walks without their motor work: on the link the robot books the work of the
    torque it commands, which a lag holds back from the hip."""
    return [{k: v for k, v in c.items() if k != "cost_of_transport"} for c in result["conditions"]]


def test_the_link_walks_with_the_lag_as_the_simulator() -> None:
    policy = load_policy(RESIDUAL)
    settings = TransferSettings(episodes=2, conditions=("nominal", "motor_lag", "tiles"))
    spec = replace(policy_spec(policy), motor_lag_ms=8.0)
    link = evaluate_on_link(policy, spec, settings, Sensing())
    sim = evaluate(policy.greedy_controller(), spec, settings)
    assert _walks(link) == _walks(sim)
    assert [c["successes"] for c in sim["conditions"]] == [1, 2, 2]
    pd_spec = TaskSpec(motor_lag_ms=8.0)
    pd_link = evaluate_on_link(pd_policy(PDGains()), pd_spec, settings, Sensing(), "Meta's PD")
    assert _walks(pd_link) == _walks(evaluate(PDController(), pd_spec, settings))


def test_a_heights_study_with_a_lag_keeps_its_own_folder() -> None:
    assert heights_folder(Path("out"), 200, 1000).name == "heights-floors200-seed1000"
    lagged = heights_folder(Path("out"), 200, 1000, 64, 8.0).name
    assert lagged == "heights-floors200-seed1000-cap64-lag8ms"
    assert parse_heights_folder(lagged) == (200, 1000, 64, 8.0)
    assert parse_heights_folder("heights-floors200-seed1000-lag8ms") == (200, 1000, 16, 8.0)
    assert parse_heights_folder("heights-floors200-seed1000-lag08ms") is None


def test_learn_takes_the_lag_and_refuses_one_out_of_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    assert main(["learn", "--minutes", "0.05", "--motor-lag-ms", "8", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["run"]["motor_lag_ms"] == 8.0
    assert load_policy(out / "policy.npz").config["motor_lag_ms"] == 8.0
    capsys.readouterr()
    walks = []
    for extra in ([], ["--motor-lag-ms", "0"]):  # the policy's own actuator, then an ideal torque
        args = ["simulate", "--controller", str(out / "policy.npz"), "--duration", "2", "--json"]
        assert main([*args, *extra]) == 0
        walks.append(json.loads(capsys.readouterr().out)["motor_work_j"])
    assert walks[0] != walks[1]
    assert main(["learn", "--minutes", "0.05", "--motor-lag-ms", "101", "--out", str(tmp_path / "x")]) == 2
    assert "--motor-lag-ms must be in [0, 100] ms" in capsys.readouterr().err


def test_transfer_walks_every_controller_with_the_lag(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["transfer", "--pd", "--conditions", "nominal", "--episodes", "1", "--json", "--quiet"]
    assert main([*args, "--motor-lag-ms", "8"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["controllers"]
    settings = TransferSettings(episodes=1, conditions=("nominal",))
    assert row["motor_lag_ms"] == 8.0
    (expected,) = evaluate(PDController(), TaskSpec(motor_lag_ms=8.0), settings)["conditions"]
    assert {k: row["conditions"][0][k] for k in expected} == expected
