"""Transfer robustness: the modelled motor, the drawn robots, the evaluation and its command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from metawalker.cli import main
from metawalker.configtools import ConfigError, FieldError, from_dict
from metawalker.control.pd import PDController
from metawalker.experiments.transfer import TransferSettings, evaluate, evaluate_condition
from metawalker.report.stats import kendall_tau
from metawalker.robot.params import META
from metawalker.runs import RunConfig, learn, make_episode
from metawalker.sim.walker import Walker
from metawalker.task.episode import run_episode
from metawalker.task.perturbations import (
    CONDITIONS,
    MIX,
    PERTURBATIONS,
    Perturbations,
    PerturbedEpisodes,
    condition,
)
from metawalker.task.spec import TaskSpec

ROOT = Path(__file__).resolve().parents[1]
SPEC = TaskSpec()
N_SUB = round(1 / (SPEC.control_hz * SPEC.physics_dt_s))


# --------------------------------------------------------------------------- the drawn robots
def test_the_nominal_condition_is_the_nominal_episode() -> None:
    robots = PerturbedEpisodes(SPEC, condition("nominal"))
    draw = robots.draw(np.random.default_rng(0))
    assert draw.actuation(True) is None and draw.actuation(False) is None
    a = robots.run(PDController(), draw, np.random.default_rng(1))
    b = run_episode(make_episode(SPEC, scheme=False), PDController())
    assert a == b


def test_delay_zero_and_every_magnitude_zero_give_the_nominal_episode() -> None:
    zero = Perturbations(delay_ms=(0.0, 0.0), torque_ripple=0.0, mass_scale=0.0)
    assert zero.nominal
    sampled = PDController(rate_hz=None, in_loop=False)
    robots = PerturbedEpisodes(SPEC, zero)
    a = robots.run(sampled, robots.draw(np.random.default_rng(0)), np.random.default_rng(0))
    assert a == run_episode(make_episode(SPEC, scheme=False), sampled)


@pytest.mark.parametrize("which", ["mass", "inertia"])
def test_the_mass_and_inertia_perturbations_change_the_model_by_the_drawn_factors(which: str) -> None:
    p = Perturbations(**{f"{which}_scale": 0.1})
    robots = PerturbedEpisodes(SPEC, p)
    draw = robots.draw(np.random.default_rng(42))
    model = robots.episode(draw).walker.model
    nominal = Walker().model
    field = {"mass": "body_mass", "inertia": "body_inertia"}[which]
    for link, body in (
        ("body", "body"),
        ("upper_leg", "thigh_L"),
        ("lower_leg", "shank_R"),
        ("foot", "foot_L"),
    ):
        f = draw.factors[f"{which}_{link}"]
        assert 0.9 <= f <= 1.1 and f != 1.0
        i = model.body(body).id
        np.testing.assert_allclose(getattr(model, field)[i], getattr(nominal, field)[i] * f, rtol=1e-8)
    other = {"mass": "body_inertia", "inertia": "body_mass"}[which]
    np.testing.assert_array_equal(getattr(model, other), getattr(nominal, other))
    assert robots.episode(draw).walker.params.total_mass_kg != META.total_mass_kg or which == "inertia"


def test_ankle_friction_and_tiles_are_drawn_into_the_model() -> None:
    robots = PerturbedEpisodes(SPEC, MIX)
    draw = robots.draw(np.random.default_rng(5))
    walker = robots.episode(draw).walker
    ankle = walker.model.joint("ankle_L").id
    assert walker.model.jnt_stiffness[ankle] == pytest.approx(
        META.ankle_stiffness_nm_per_rad * draw.factors["ankle_stiffness"], rel=1e-8
    )
    assert 0.5 <= draw.factors["friction"] <= 1.0
    assert walker.params.contact.friction == pytest.approx(draw.factors["friction"])
    assert walker.tile_heights_m is not None and walker.tile_heights_m.max() <= 0.005
    assert 0 <= draw.delay_steps <= 40 and 0.0 <= draw.lag_s <= 0.01


def test_every_perturbation_alone_sets_only_its_own_fields() -> None:
    for name, names in PERTURBATIONS.items():
        alone = condition(name)
        assert not alone.nominal
        for f in Perturbations.__dataclass_fields__:
            expected = getattr(MIX, f) if f in names else getattr(Perturbations(), f)
            assert getattr(alone, f) == expected, (name, f)
    assert condition("mix") == MIX and condition("nominal").nominal
    with pytest.raises(ValueError, match="unknown condition"):
        condition("gremlins")


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"delay_ms": [-5, 10]}, "delay_ms"),
        ({"delay_ms": [20, 10]}, "delay_ms"),
        ({"delay_ms": [0, 500]}, "delay_ms"),
        ({"angle_noise_rad": -0.1}, "angle_noise_rad"),
        ({"encoder_bits": 2}, "encoder_bits"),
        ({"mass_scale": 0.9}, "mass_scale"),
        ({"friction_scale": [0, 1]}, "friction_scale"),
        ({"tile_height_cm": 30}, "tile_height_cm"),
    ],
)
def test_impossible_perturbations_name_their_field(changes: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        from_dict(Perturbations, changes, "perturbations")


def test_a_delay_between_physics_steps_is_refused() -> None:
    with pytest.raises(ValueError, match="no whole physics step"):
        PerturbedEpisodes(SPEC, Perturbations(delay_ms=(0.2, 0.3)))


# --------------------------------------------------------------------------- the evaluation
def test_one_seed_gives_one_result_bit_for_bit() -> None:
    sampled = PDController(rate_hz=None, in_loop=False)
    settings = TransferSettings(episodes=3, seed=7, conditions=("sensor_noise", "mix"))
    a = evaluate(sampled, SPEC, settings)
    b = evaluate(PDController(rate_hz=None, in_loop=False), SPEC, settings)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    c = evaluate(sampled, SPEC, TransferSettings(episodes=3, seed=8, conditions=("sensor_noise", "mix")))
    assert a != c
    # A condition's episodes do not depend on which other conditions run.
    alone = evaluate_condition(sampled, SPEC, "mix", settings)
    assert alone == a["conditions"][1]


def test_the_evaluation_counts_successes_and_averages_only_them() -> None:
    settings = TransferSettings(episodes=2, seed=0, conditions=("nominal", "delay"))
    r = evaluate(PDController(), SPEC, settings)
    nominal, delay = r["conditions"]
    assert nominal["episodes"] == 1 and nominal["successes"] == 1
    assert nominal["speed_mps"] > 0.4 and nominal["ended_by"] == {"footsteps": 1}
    assert delay["episodes"] == 2 and sum(delay["ended_by"].values()) == 2
    assert delay["perturbation"] == "delay 0-20 ms"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"episodes": 0}, "episodes"),
        ({"conditions": ()}, "conditions"),
        ({"conditions": ("mix", "mix")}, "twice"),
        ({"conditions": ("earthquake",)}, "unknown condition"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_settings_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(FieldError, match=match):
        TransferSettings(**kwargs)


def test_kendall_tau() -> None:
    assert kendall_tau([1, 2, 3], [1, 2, 3]) == 1.0
    assert kendall_tau([1, 2, 3], [3, 2, 1]) == -1.0
    assert kendall_tau([1, 2, 3, 4], [1, 1, 2, 2]) == pytest.approx(4 / math.sqrt(6 * 4))
    assert kendall_tau([1, 1], [2, 3]) is None


# --------------------------------------------------------------------------- domain randomisation
def test_randomize_is_off_by_default_and_leaves_the_config_as_it_was() -> None:
    assert "randomize" not in RunConfig().to_dict()
    assert RunConfig.from_dict(RunConfig().to_dict()) == RunConfig()
    mix = RunConfig(randomize="mix")
    assert mix.to_dict()["randomize"] == "mix"
    assert RunConfig.from_dict(mix.to_dict()) == mix
    with pytest.raises(FieldError, match="randomize"):
        RunConfig(randomize="chaos")
    with pytest.raises(FieldError, match="level floor"):
        RunConfig(randomize="delay", terrain="tiles:1")


def test_a_randomized_session_learns_on_drawn_robots_and_is_seeded() -> None:
    base = RunConfig(seed=3, minutes=0.3)
    plain = learn(base)
    mixed = learn(RunConfig(seed=3, minutes=0.3, randomize="mix"))
    again = learn(RunConfig(seed=3, minutes=0.3, randomize="mix"))
    assert mixed.summary["randomize"] == "mix" and "randomize" not in plain.summary
    assert [r.row() for r in mixed.curve] == [r.row() for r in again.curve]
    assert np.array_equal(mixed.agent.weights, again.agent.weights)
    assert not np.array_equal(mixed.agent.weights, plain.agent.weights)


# --------------------------------------------------------------------------- the command
@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("policy")
    learn(RunConfig(seed=1, minutes=0.2), out_dir=out)
    return out / "policy.npz"


def test_transfer_prints_json_for_policies_and_the_pd(
    tiny_policy: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["transfer", str(tiny_policy), "--pd", "--episodes", "2", "--conditions", "nominal,delay,mix"]
    assert main([*argv, "--json", "--set", "delay_ms=10"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert [c["source"] for c in r["controllers"]] == [str(tiny_policy), "pd"]
    pd = r["controllers"][1]
    assert [row["condition"] for row in pd["conditions"]] == ["nominal", "delay", "mix"]
    assert pd["conditions"][1]["perturbation"] == "delay 10 ms"
    assert pd["settings"]["perturbations"]["delay_ms"] == [10.0, 10.0]
    for row in pd["conditions"]:
        lo, hi = row["success_ci"]
        assert 0 <= lo <= row["success_rate"] <= hi <= 1
    assert main([*argv, "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "95 % interval" in text and "mix" in text


def test_transfer_long_walk_walks_past_the_test_runs_end(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["transfer", "--pd", "--conditions", "nominal", "--long-walk", "15"]
    assert main([*argv, "--json"]) == 0
    walk = json.loads(capsys.readouterr().out)["controllers"][0]["long_walk"]
    # Meta's PD walks on at about 1.4 footsteps per second, far past 16 footsteps' limit.
    assert walk["seconds"] == 15 and walk["ended_by"] == "timeout" and walk["walked_all"]
    assert 18 <= walk["footsteps"] <= 24 and walk["time_s"] == pytest.approx(15.0)
    assert main([*argv, "--quiet"]) == 0
    assert "long walk, 15 s" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["transfer"], "policy files, or --pd"),
        (["transfer", "--pd", "--long-walk", "-1"], "--long-walk"),
        (["transfer", "--pd", "--long-walk", "1e9"], "long_walk_s"),
        (["transfer", "--pd", "--set", "delay_ms=-5"], "delay_ms"),
        (["transfer", "--pd", "--set", "delay_ms=[0, 400]"], "delay_ms"),
        (["transfer", "--pd", "--set", "delay_ms=0.3"], "no whole physics step"),
        (["transfer", "--pd", "--set", "lava=1"], "unknown perturbation"),
        (["transfer", "--pd", "--set", "delay_ms"], "KEY=VALUE"),
        (["transfer", "--pd", "--conditions", "mix,earthquake"], "unknown condition"),
        (["transfer", "--pd", "--episodes", "0"], "--episodes"),
        (["transfer", str(ROOT / "README.md")], "not a readable policy file"),
        (["transfer", str(ROOT / "src")], "is a folder"),
        (["transfer", str(ROOT / "missing.npz")], "does not exist"),
    ],
)
def test_transfer_bad_inputs_give_one_line(
    argv: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert match in err


def test_every_condition_is_named_in_the_help() -> None:
    from metawalker.cli import build_parser

    transfer = build_parser()._subparsers._group_actions[0].choices["transfer"]
    help_text = next(a.help for a in transfer._actions if a.dest == "conditions")
    for name in CONDITIONS:
        assert name in help_text


# --------------------------------------------------------------------------- download candidates
def _evaluation(successes: int, episodes: int = 10) -> dict:
    mix = {
        "condition": "mix",
        "episodes": episodes,
        "successes": successes,
        "success_rate": successes / episodes,
        "speed_mps": 0.5,
        "cost_of_transport": 0.1,
    }
    return {"conditions": [{"condition": "nominal", "episodes": 1, "successes": 1}, mix]}


def test_download_order_ranks_by_success_under_the_mix_and_compares_the_rankings() -> None:
    from metawalker.report.analysis import download_order

    ranked = [{"run_id": f"r{i}", "seed": i, "rank": i, "speed": 0.5, "cot": 0.1} for i in (1, 2, 3)]
    order = download_order(ranked, [_evaluation(3), _evaluation(9), _evaluation(3)])
    assert [r["run_id"] for r in order["rows"]] == ["r2", "r1", "r3"]  # ties keep the nominal order
    assert [r["download_rank"] for r in order["rows"]] == [1, 2, 3]
    assert order["nominal_first_is_best"] is False
    assert order["kendall_tau"] == pytest.approx(kendall_tau([-1, -2, -3], [0.3, 0.9, 0.3]))
    low, high, n = order["rows"][0]["mix_success_ci"]
    assert low < 0.9 < high and n == 10
    same = download_order(ranked, [_evaluation(9), _evaluation(5), _evaluation(1)])
    assert same["kendall_tau"] == 1.0 and same["nominal_first_is_best"] is True
    partial = download_order(ranked, [_evaluation(9), None, _evaluation(1)])
    assert not partial["complete"] and partial["kendall_tau"] is None
    assert [r["download_rank"] for r in partial["rows"]] == [None, None, None]


def test_a_candidate_that_falls_in_its_long_walk_is_downloaded_last() -> None:
    from metawalker.report.analysis import download_order

    ranked = [{"run_id": f"r{i}", "seed": i, "rank": i, "speed": 0.5, "cot": 0.1} for i in (1, 2, 3)]
    evs = [_evaluation(3), _evaluation(9), _evaluation(5)]
    evs[0]["long_walk"] = {"seconds": 60.0, "footsteps": 90, "time_s": 60.0, "ended_by": "timeout"}
    evs[1]["long_walk"] = {"seconds": 60.0, "footsteps": 21, "time_s": 16.6, "ended_by": "fall"}
    evs[2]["long_walk"] = {"seconds": 60.0, "footsteps": 85, "time_s": 60.0, "ended_by": "timeout"}
    order = download_order(ranked, evs)
    # r2 is the most likely to walk under the mix but falls in the long walk.
    assert [r["run_id"] for r in order["rows"]] == ["r3", "r1", "r2"]
    assert order["rows"][2]["long_walk_footsteps"] == 21 and order["rows"][2]["long_walk_all"] is False
    # The rankings' agreement is still that of the mix.
    assert order["nominal_first_is_best"] is False
    # Standing still to the end is not walking it; a candidate without a long walk has not shown it walks.
    evs[2]["long_walk"] = {"seconds": 60.0, "footsteps": 20, "time_s": 60.0, "ended_by": "timeout"}
    del evs[0]["long_walk"]
    order = download_order(ranked, evs)
    assert [r["long_walk_all"] for r in order["rows"] if "long_walk_all" in r] == [False, False]
    assert [r["run_id"] for r in order["rows"]] == ["r2", "r3", "r1"]  # none walked: the mix orders


def test_what_walking_the_long_walk_means() -> None:
    from metawalker.experiments.transfer import walked_all

    def walk(footsteps: int, time_s: float, ended_by: str) -> dict:
        return {"footsteps": footsteps, "time_s": time_s, "ended_by": ended_by}

    assert walked_all(walk(90, 60.0, "timeout")) and walked_all(walk(40, 30.0, "floor_ended"))
    assert not walked_all(walk(29, 60.0, "timeout"))  # fewer than one footstep in 2 s: stood still
    assert not walked_all(walk(90, 59.0, "fall")) and not walked_all(walk(90, 59.0, "blowup"))


def test_the_long_walk_has_no_footstep_limit() -> None:
    r = evaluate(
        PDController(), SPEC, TransferSettings(episodes=1, conditions=("nominal",), long_walk_s=15.0)
    )
    walk = r["long_walk"]
    assert walk["walked_all"] and walk["ended_by"] == "timeout" and walk["time_s"] == pytest.approx(15.0)
    assert walk["footsteps"] > SPEC.max_footsteps  # past the test runs' limit
    assert "long_walk" not in evaluate(
        PDController(), SPEC, TransferSettings(episodes=1, conditions=("nominal",))
    )
    with pytest.raises(FieldError, match="long_walk_s"):
        TransferSettings(long_walk_s=-1.0)


def test_the_candidates_text_gives_the_success_rates_precision_for_its_episodes() -> None:
    from metawalker.report.build import _half_width

    # Wilson at 1/2: about 0.98 / sqrt(n) for large n.
    assert _half_width(20) == pytest.approx(0.20, abs=0.005)
    assert _half_width(50) == pytest.approx(0.134, abs=0.005)
    assert _half_width(1000) == pytest.approx(0.98 / math.sqrt(1000), abs=0.001)
