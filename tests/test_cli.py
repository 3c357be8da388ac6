"""The command line: JSON output, one-line errors, written files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from metawalker.cli import main
from metawalker.io.policyfile import load_policy
from metawalker.learning.tilecoding import STATE_NAMES
from metawalker.runs import RunConfig, make_coder

SIMULATE_KEYS = {"footsteps", "distance_m", "hip_speed_mps", "cost_of_transport", "ended_by"}


def test_simulate_json_parses_and_has_the_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--controller", "pd", "--duration", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= SIMULATE_KEYS
    assert out["ended_by"] == "timeout"
    assert out["footsteps"] >= 3
    spread = out["step_length_spread_m"]  # Meta's PD: steady 0.38 m steps after the first
    assert 0.3 < spread["min"] <= spread["p5"] <= spread["median"] <= spread["max"] < 0.45
    assert spread["min"] <= out["step_length_m"] <= spread["max"]
    assert main(["simulate", "--controller", "zero", "--duration", "0.04", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["step_length_spread_m"] is None  # no footstep yet


def test_footfall_reports_the_swing_contacts_of_the_falls(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["analyze", "footfall", "--controller", "pd", "--terrain", "tiles:2", "--floors", "3"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["walks"] == 3 and set(out["failure_modes"]) >= {"toe_stub", "bent_knee_touchdown"}
    contacts = out["swing_contacts"]
    assert contacts["n"] == out["failure_modes"]["toe_stub"] + out["failure_modes"]["bent_knee_touchdown"]
    assert main(argv) == 0
    assert "falls" in capsys.readouterr().out


def test_simulate_a_policy_says_how_much_of_its_gait_the_tile_ranges_miss(
    learned_policy_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["simulate", "--controller", str(learned_policy_file), "--duration", "5"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    shares = out["state_outside_tile_ranges"]
    assert set(shares) == {*STATE_NAMES, "any"}
    assert 0.0 < shares["any"] < 1.0  # this walker swings its thigh beyond the range
    assert max(v for k, v in shares.items() if k != "any") <= shares["any"]
    assert main(argv) == 0
    assert "clipped states" in capsys.readouterr().out
    # Controllers without a tile coder have nothing to report.
    assert main(["simulate", "--controller", "pd", "--duration", "2", "--json"]) == 0
    assert "state_outside_tile_ranges" not in json.loads(capsys.readouterr().out)


def test_simulate_human_summary_and_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gif = tmp_path / "walk.gif"
    assert main(["simulate", "--duration", "2", "--animate", str(gif)]) == 0
    text = capsys.readouterr().out
    assert "footsteps" in text and "ended by" in text
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 51  # 2 s at 25 fps, plus the initial frame
        assert im.size == (480, 320)


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--duration", "-1"],
        ["simulate", "--duration", "abc"],
        ["simulate", "--terrain", "lava"],
        ["simulate", "--terrain", "tiles:-2"],
        ["simulate", "--controller", "nonsense"],
        ["simulate", "--controller", "spring:-3"],
        ["simulate", "--controller", "pd:abc"],
        ["simulate", "--control-hz", "30"],
        ["simulate", "--max-footsteps", "0"],
        ["simulate", "--bogus-flag"],
        ["frobnicate"],
        ["model"],
    ],
)
def test_bad_arguments_give_one_line_and_nonzero_exit(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(argv)
    err = capsys.readouterr().err
    assert code != 0
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("error:")
    assert "Traceback" not in err


def test_console_script_errors_without_traceback() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "metawalker.cli", "simulate", "--terrain", "lava"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "terrain" in proc.stderr


@pytest.mark.parametrize("terrain", ["flat", "tiles:1:2", "ramp:2"])
def test_model_writes_loadable_mjcf(tmp_path: Path, terrain: str) -> None:
    path = tmp_path / "meta.xml"
    assert main(["model", "--xml", str(path), "--terrain", terrain]) == 0
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nu == 1 and model.nq == 9


def test_learn_writes_its_folder_and_prints_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    argv = ["learn", "--problem", "walk", "--seed", "9", "--minutes", "1", "--out", str(out), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["problem"] == "walk" and summary["seed"] == 9
    assert "first_walk_minutes" in summary
    assert {p.name for p in out.iterdir()} == {
        ".metawalker",
        "config.json",
        "curve.csv",
        "policy.npz",
        "summary.json",
    }
    # ... and learning can continue from its policy.
    more = tmp_path / "more"
    assert (
        main(
            [
                "learn",
                "--from",
                str(out / "policy.npz"),
                "--minutes",
                "0.5",
                "--out",
                str(more),
                "--json",
                "--seed",
                "10",
            ]
        )
        == 0
    )
    cont = json.loads(capsys.readouterr().out)
    assert cont["learning_time_min"] > summary["learning_time_min"]
    assert cont["from"]["policy"].endswith("policy.npz")
    # The continued policy keeps the first run's initial table (seed 9) as its base.
    policy = load_policy(more / "policy.npz")
    assert policy.config["seed"] == 10 and policy.init.seed == 9
    # ... and the tile coder its weights were learned with, not the one seed 10 would draw.
    first = load_policy(out / "policy.npz")
    assert np.array_equal(policy.coder.offsets, first.coder.offsets)
    assert not np.array_equal(policy.coder.offsets, make_coder(RunConfig(seed=10)).offsets)


def test_learn_from_a_policy_keeps_its_seed_and_refuses_other_torques(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["learn", "--seed", "5", "--minutes", "0.2", "--quiet"]) == 0
    capsys.readouterr()
    # The policy's seed, and by default a folder of its own (not the one the policy is in).
    argv = ["learn", "--from", "runs/walk-seed5/policy.npz", "--minutes", "1", "--json"]
    assert main(argv) == 0
    cont = json.loads(capsys.readouterr().out)
    assert cont["seed"] == 5 and cont["out"] == str(Path("runs") / "walk-seed5-1min")
    assert (tmp_path / "runs" / "walk-seed5" / "policy.npz").is_file()
    assert main([*argv, "--force", "--torque-limit-nm", "6"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "torque" in err and "policy" in err


def test_learn_summary_names_the_runs_footstep_count(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["learn", "--minutes", "0.2", "--max-footsteps", "4", "--quiet", "--out", str(tmp_path / "r")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "first 4-footstep test run" in out and "16-footstep" not in out


@pytest.mark.parametrize(
    "argv",
    [
        ["learn", "--problem", "dance"],
        ["learn", "--minutes", "0"],
        ["learn", "--seed", "-3"],
        ["learn", "--control-hz", "33"],
        ["learn", "--terrain", "tiles:abc"],
        ["bench", "warp"],
    ],
)
def test_learn_bad_arguments(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error:")


def test_bench_sim_reports_a_consistent_ratio(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "sim", "--seconds", "1", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["simulated_seconds"] == 1 and r["pd_rate_hz"] == 2000.0
    assert r["raw_real_time_factor"] == pytest.approx(r["raw_mj_step_per_s"] * r["physics_dt_s"])
    assert 0 < r["ratio"] < 2


def test_bench_sim_interleaves_the_walk_and_raw_physics_in_pairs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "sim", "--seconds", "2", "--pairs", "5", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["pairs"] == 5 and len(r["ratios"]) == 5 and len(r["pd_walk_real_time_factors"]) == 5
    assert r["ratio"] == pytest.approx(float(np.median(r["ratios"])))
    assert r["ratio_min"] <= r["ratio"] <= r["ratio_max"]
    for walk, raw, ratio in zip(
        r["pd_walk_real_time_factors"], r["raw_real_time_factors"], r["ratios"], strict=True
    ):
        assert ratio == pytest.approx(walk / raw)


def test_simulate_takes_every_kind_of_controller(capsys: pytest.CaptureFixture[str]) -> None:
    """Meta's PD at its own rate, sampled at 25 Hz, no torque and a passive spring are different walks."""
    results = {}
    for name in ("pd", "pd:25", "zero", "spring:5"):
        assert main(["simulate", "--controller", name, "--duration", "10", "--json"]) == 0
        results[name] = json.loads(capsys.readouterr().out)
    assert results["pd"]["pd_rate_hz"] == 2000.0 and results["pd:25"]["pd_rate_hz"] == 25.0
    assert results["pd"]["ended_by"] == results["pd:25"]["ended_by"] == "timeout"
    assert results["pd"]["cost_of_transport"] < results["pd:25"]["cost_of_transport"]
    assert results["zero"]["ended_by"] == "fall" and results["zero"]["motor_work_j"] == 0.0
    assert results["spring:5"]["ended_by"] == "fall" and results["spring:5"]["motor_work_j"] > 0.0
    pd = results["pd"]
    assert pd["positive_work_cost_of_transport"] < pd["cost_of_transport"]
    assert 0.3 < pd["step_length_m"] < 0.5


def test_continuing_is_the_librarys_and_the_command_line_gives_the_same_policy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from metawalker.runs import Continuation

    first = tmp_path / "first"
    assert main(["learn", "--seed", "3", "--minutes", "0.2", "--quiet", "--out", str(first)]) == 0
    argv = ["learn", "--from", str(first / "policy.npz"), "--minutes", "0.2", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "cli")]) == 0
    capsys.readouterr()
    cont = Continuation.from_policy(
        load_policy(first / "policy.npz"), {"minutes": 0.2}, str(first / "policy.npz")
    )
    assert (
        cont.name == "walk-seed3-0.42min"
    )  # 0.22 min behind the weights (the run that crossed 0.2), 0.2 more
    cont.learn(out_dir=tmp_path / "lib")
    cli, lib = load_policy(tmp_path / "cli" / "policy.npz"), load_policy(tmp_path / "lib" / "policy.npz")
    assert cli.weights.tobytes() == lib.weights.tobytes()
    assert cli.metadata["learning_time_s"] == lib.metadata["learning_time_s"]
    with pytest.raises(ValueError, match="torque"):
        Continuation.from_policy(load_policy(first / "policy.npz"), {"torque_limit_nm": 6.0})


def test_learn_sets_any_run_setting(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Every run setting is reachable from the command line through --set, checked by RunConfig."""
    out = tmp_path / "r"
    argv = ["learn", "--minutes", "0.1", "--quiet", "--out", str(out), "--preset", "residual"]
    sets = ["--set", "learner.alpha=0.1", "--set", "tiles.n_tilings=8", "--set", "residual_pd_kp=30"]
    assert main([*argv, *sets]) == 0
    run = json.loads((out / "config.json").read_text())["run"]
    assert (run["learner"]["alpha"], run["tiles"]["n_tilings"], run["residual_pd_kp"]) == (0.1, 8, 30.0)
    assert run["learner"]["n_actions"] == 21  # the preset's, merged key by key with --set's
    capsys.readouterr()
    for bad, match in (
        (["--set", "learner.alfa=0.1"], "unknown key"),
        (["--set", "learner.alpha=-1"], "learner.alpha"),
        (["--set", "a.b.c=1"], "table.setting"),
        (["--set", "seed=3", "--seed", "4"], "both given"),
        (["--set", "alpha"], "KEY=VALUE"),
    ):
        assert main(["learn", "--minutes", "0.1", *bad]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and match in err, err
