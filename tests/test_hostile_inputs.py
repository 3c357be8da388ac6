"""Careless and hostile numbers and files: every value range-checked where it enters, named errors."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from metawalker import cli
from metawalker.configtools import ConfigError
from metawalker.envs.meta import MetaEnv
from metawalker.experiments.backends import check_reachable
from metawalker.experiments.config import load_experiment
from metawalker.robot.terrain import parse_terrain
from metawalker.runs import RunConfig
from metawalker.task.spec import TaskSpec

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text('[experiment]\nname = "tiny"\nseeds = 1\nminutes = 0.1\n')
    return path


def _error(argv: list[str], capsys) -> tuple[int, str]:
    status = cli.main(argv)
    return status, capsys.readouterr().err


_X = '[experiment]\nname = "x"\n'


# --------------------------------------------------------------------------- 4. ranges
@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate", "--terrain", "ramp:1:nan"], "ramp start must be a finite distance in [0, 20] m"),
        (["simulate", "--terrain", "ramp:1:inf"], "ramp start must be a finite distance"),
        (["simulate", "--terrain", "ramp:1:-1e9"], "ramp start must be in [0, 20] m"),
        (["simulate", "--terrain", "ramp:1:1e12"], "ramp start must be in [0, 20] m"),
        (["model", "--xml", "-", "--terrain", "ramp:1:nan"], "ramp start must be a finite distance"),
        (["simulate", "--terrain", "tiles:5:-1"], "tile seed must be in [0, 2^63 - 1]"),
        (["simulate", "--duration", "1e308"], "--duration must be in (0, 86400]"),
        (["simulate", "--fps", "1e-9"], "--fps must be in [1, 100]"),
        (["simulate", "--animate", "x.png"], "--animate writes a GIF"),
        (["simulate", "--physics-dt", "0.003"], "physics steps that divide the control step: 0.5 ms, 1 ms"),
        (["simulate", "--controller", "src/"], "is a folder, not a policy file"),
        (["learn", "--minutes", "1e308"], "--minutes must be in (0, 100000]"),
        (["learn", "--torque-limit", "1e9"], "--torque-limit-nm must be in (0, 100] N m, got 1e9"),
        (["learn", "--episode-timeout-s", "1e300"], "--episode-timeout-s must be in (0, 86400] s"),
        (["bench", "sim", "--seconds", "1e308"], "--seconds must be in [1, 86400]"),
        (["bench", "sim", "--seconds", "1e-9"], "--seconds must be in [1, 86400]"),
        (["bench", "sim", "--control-hz", "0.001"], "--control-hz must be in [1, 100000] Hz"),
        (["bench", "learn", "--pairs", "0"], "--pairs must be in [1, 1000]"),
        (["compare", "--algos", "qlambda,qlambda"], "--algos names one twice"),
        (["compare", "--problems", "walk,walk", "--algos", "qlambda"], "--problems names one twice"),
        (["compare", "--algos", ","], "--algos needs at least one name"),
        (["compare", "--problems", ",", "--algos", "qlambda"], "--problems needs at least one name"),
        (["compare", "--seeds", "0"], "--seeds must be in [1, 1000], got 0"),
        (["compare", "--seeds", "1000000"], "--seeds must be in [1, 1000]"),
        (["compare", "--seeds", "5-2"], "--seeds needs 1 to 1000 different seeds (A-B with A <= B)"),
        (["compare", "--seeds", "1,1"], "--seeds needs 1 to 1000 different seeds"),
        (["compare", "--seeds", "0-x"], "--seeds takes N (seeds 0..N-1), A-B or A,B,..., got '0-x'"),
        (["compare", "--seeds", "-3"], "--seeds takes N (seeds 0..N-1), A-B or A,B,..."),
    ],
)
def test_bad_numbers_on_the_command_line_get_a_named_range(argv: list[str], needle: str, capsys) -> None:
    status, err = _error(argv, capsys)
    assert status == 2, err
    assert needle in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ({"minutes": 1e308}, "overrides.minutes: must be in (0, 100000] min"),
        ({"seeds": 1_000_000}, "overrides.seeds: must be a count in [1, 1000]"),
        ({"seeds": [0, -3]}, "overrides.seeds: a list of seeds must be distinct, each in [0, 2^63 - 1]"),
    ],
)
def test_set_overrides_are_range_checked(tmp_path: Path, override, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_experiment(_tiny(tmp_path), overrides=override)
    assert needle in str(info.value)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            '[experiment]\nname = "x"\nkind = "robustness"\nheights_cm = [1]\neval_seed = -5\n',
            "experiment.eval_seed: must be an integer in [0, 2^63 - 1]",
        ),
        ('[experiment]\nname = "x"\nkind = "ramp"\nslopes_deg = [1]\nramp_start_m = 40\n', "ramp_start_m"),
        ("experiment = 5\n", "x.toml: experiment: expected a table [experiment], got 5"),
        ('[experiment]\nname = "x"\n[run]\nminutes = 1e308\n', "x.toml: run.minutes: must be in (0, 100000]"),
        ('[experiment]\nname = "x"\n[run]\ntorque_limit_nm = inf\n', "run.torque_limit_nm: must be in"),
        # issue 27, items 3 and 4: hung or passed before
        (
            _X + "[run.learner]\nn_actions = 100000000\n",
            "run.learner.n_actions: must be an integer in [2, 1000], got 100000000",
        ),
        (
            _X + "[run.tiles]\nstate_tiles = [1000000000000, 5, 5, 5, 5, 5]\n",
            "run.tiles.state_tiles[0]: must be an integer in [1, 1000]",
        ),
        (
            _X + "[run.tiles]\nstate_tiles = [1e12, 5, 5, 5, 5, 5]\n",
            "run.tiles.state_tiles[0]: expected an integer",
        ),
        (
            _X + "[run.tiles]\naction_tiles = 100000000000000000\n",
            "run.tiles.action_tiles: must be an integer in [1, 1000]",
        ),
        (_X + "[run.tiles]\naction_tiles = 1e17\n", "run.tiles.action_tiles: expected an integer"),
        (_X + "[run.learner]\ninit_high = inf\n", "run.learner.init_high: must be in [-1e+09, 1e+09]"),
        (_X + "[run.learner]\ninit_low = -inf\n", "run.learner.init_low: must be in [-1e+09, 1e+09]"),
    ],
)
def test_toml_values_are_range_and_type_checked(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "x.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_experiment(f)
    assert needle in str(info.value)


def test_a_binary_toml_is_named_not_a_text_file(tmp_path: Path) -> None:
    f = tmp_path / "x.toml"
    f.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    with pytest.raises(ConfigError, match=r"x.toml: not a text file"):
        load_experiment(f)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"max_footsteps": float("nan")}, "max_footsteps"),
        ({"torque_limit_nm": float("inf")}, "torque_limit_nm: must be in (0, 100] N m"),
        ({"walk_footstep_reward": float("nan")}, "walk_footstep_reward: must be in [-1e+06, 1e+06]"),
        ({"episode_timeout_s": 1e308}, "episode_timeout_s"),
        ({"control_hz": 0.001}, "control_hz: must be in [1, 100000] Hz"),
        ({"reset_noise_scale": float("nan")}, "reset_noise_scale"),
        ({"reset_noise_scale": 1e9}, "reset_noise_scale"),
        ({"n_discrete": 10**9}, "n_discrete"),
        ({"terrain": "ramp:1:nan"}, "ramp start"),
    ],
)
def test_the_env_constructor_rejects_absurd_values(kwargs, needle: str) -> None:
    with pytest.raises(ValueError, match=needle.replace("(", r"\(").replace("[", r"\[").replace("+", r"\+")):
        MetaEnv(**kwargs)


def test_the_task_spec_names_the_setting_and_range() -> None:
    with pytest.raises(ValueError, match=r"episode_timeout_s: must be in \(0, 86400\] s, got inf"):
        TaskSpec(episode_timeout_s=float("inf"))
    with pytest.raises(ConfigError, match=r"run.minutes: must be in \(0, 100000\] min"):
        RunConfig.from_dict({"minutes": 1e308})
    assert parse_terrain("ramp:2:0").spec() == "ramp:2:0"


def test_sweep_json_keeps_stdout_clean_when_a_run_fails(tmp_path: Path) -> None:
    cfg = tmp_path / "t.toml"
    # A walker settings value only known to be bad once a run starts: a run that fails.
    cfg.write_text('[experiment]\nname = "t"\nseeds = 1\nminutes = 0.05\n')
    out = tmp_path / "out"
    code = (
        "import sys, metawalker.experiments.backends as b\n"
        "def boom(task, folder): raise RuntimeError('boom')\n"
        "b.execute_task = boom\n"
        "from metawalker.cli import main\n"
        f"sys.exit(main(['sweep', {str(cfg)!r}, '--out', {str(out)!r}, '--json', '--workers', '1']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 1
    import json

    assert json.loads(r.stdout)["failed"]  # stdout is exactly one JSON object
    assert "failed: RuntimeError: boom" in r.stderr


def test_a_closed_pipe_ends_quietly(tmp_path: Path) -> None:
    r = subprocess.run(
        f"{sys.executable} -m metawalker.cli simulate --duration 2 | head -c 1",
        shell=True,
        capture_output=True,
        text=True,
        env=ENV,
        timeout=120,
    )
    assert "Broken pipe" not in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_an_unreachable_ray_address_times_out_with_an_error() -> None:
    with pytest.raises(ConnectionError, match=r"cannot reach the Ray cluster at 127.0.0.1:1 within"):
        check_reachable("127.0.0.1:1", timeout_s=2.0)


def test_a_long_walk_ends_at_the_floor_end_not_in_a_blowup(capsys) -> None:
    assert cli.main(["simulate", "--terrain", "tiles:0", "--duration", "200", "--json"]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
    assert result["ended_by"] == "floor_ended", result
    assert result["distance_m"] > 40


def test_a_read_only_results_folder_gives_one_line(tmp_path: Path, monkeypatch, capsys) -> None:
    import metawalker.io.store as store

    def refuse(self, data):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(store.Path, "write_bytes", refuse)
    out = tmp_path / "out"
    status = cli.main(["sweep", str(_tiny(tmp_path)), "--out", str(out), "--json"])
    err = capsys.readouterr().err
    assert status == 2 and "cannot write in" in err and "Permission denied" in err
    assert "METAWALKER_DEBUG" not in err
    assert err.count("\n") == 1


def test_policy_rate_mismatch_is_refused_unless_forced(tmp_path: Path, capsys) -> None:
    assert cli.main(["learn", "--minutes", "0.05", "--out", str(tmp_path / "r"), "--quiet", "--json"]) == 0
    capsys.readouterr()
    policy = str(tmp_path / "r" / "policy.npz")
    argv = ["simulate", "--controller", policy, "--control-hz", "10", "--duration", "1"]
    status, err = _error(argv, capsys)
    assert status == 2 and "learned at control_hz = 25, not 10" in err and "--force-rate" in err
    status, err = _error([*argv, "--force-rate"], capsys)
    assert status == 0 and "warning: the policy was learned at control_hz = 25" in err


# --------------------------------------------------------------------------- issue 27, items 3-5
_ONBOARD = ["onboard", "--link", "sim", "--policy", "p.npz"]


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["analyze", "footfall", "--floors", "1000000000"], "--floors must be in [1, 10000], got 1000000000"),
        ([*_ONBOARD, "--delay-ms", "1e300"], "--delay-ms must be in [0, 1000] ms, got 1e300"),
        ([*_ONBOARD, "--noise", "1e300"], "--noise must be in [0, 1] rad and rad/s, got 1e300"),
        ([*_ONBOARD, "--noise", "1e308"], "--noise must be in [0, 1]"),
        ([*_ONBOARD, "--noise-seed", "-1"], "--noise-seed must be an integer in [0, 2^63 - 1], got -1"),
        ([*_ONBOARD, "--seed", "2e3"], "--seed must be an integer in [0, 2^63 - 1], got '2e3'"),
        (["learn", "--seed", "-1"], "--seed must be an integer in [0, 2^63 - 1], got -1"),
        (
            ["analyze", "footfall", "--eval-seed", "99999999999999999999999"],
            "--eval-seed must be an integer in [0, 2^63 - 1]",
        ),
        (["transfer", "--pd", "--seed", "-3"], "--seed must be an integer in [0, 2^63 - 1]"),
        (["transfer", "--pd", "--conditions", ""], "--conditions needs at least one name, got ''"),
        (["transfer", "--pd", "--conditions", " , "], "--conditions needs at least one name"),
        (["transfer", "--pd", "--conditions", "mix,mix"], "--conditions names one twice: 'mix,mix'"),
        (
            ["transfer", "--pd", "--set", "delay_ms=1", "--set", "delay_ms=2"],
            "--set delay_ms is given twice",
        ),
        (["model", "--xml", "-", "--torque-limit-nm", "1e9"], "--torque-limit-nm must be in (0, 100] N m"),
        (
            ["model", "--xml", "-", "--torque-limit-nm", "nan"],
            "--torque-limit-nm must be in (0, 100] N m, got nan",
        ),
    ],
)
def test_values_accepted_before_get_a_named_range(argv: list[str], needle: str, capsys) -> None:
    status, err = _error(argv, capsys)
    assert status == 2, err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_duplicate_set_keys_of_a_sweep_are_refused(tmp_path: Path, capsys) -> None:
    status, err = _error(["sweep", str(_tiny(tmp_path)), "--set", "seeds=1", "--set", "seeds=2"], capsys)
    assert status == 2 and "--set seeds is given twice" in err


def test_pd_faster_than_the_physics_says_so_without_internal_flags(capsys) -> None:
    status, err = _error(["analyze", "gait", "--controller", "pd:1e12"], capsys)
    assert status == 2 and "faster than the physics" in err and "2000 Hz" in err
    assert "slower" not in err and "in_loop" not in err


def test_the_ramp_limit_is_printed_as_the_limit() -> None:
    with pytest.raises(ValueError, match=r"within \+-17\.1887 degrees \(0\.3 rad\), got 20"):
        parse_terrain("ramp:20")
    assert parse_terrain("ramp:17.1887").slope_rad <= 0.3


def test_the_weights_checksum_message_blames_numpy_only_when_it_differs(tmp_path: Path) -> None:
    from metawalker.io.policyfile import PolicyFileError, load_policy
    from recorded_walks import fresh_policy
    from test_hostile_files import _rewrite

    good = fresh_policy(tmp_path / "p.npz", seed=1)
    bad = _rewrite(good, tmp_path / "bad.npz", lambda m: m.update(weights_sha256="0" * 64))
    with pytest.raises(PolicyFileError) as info:
        load_policy(bad)
    assert "corrupt or was edited" in str(info.value) and "may draw" not in str(info.value)
    other = _rewrite(
        good, tmp_path / "other.npz", lambda m: m.update(weights_sha256="0" * 64, numpy="1.26.4")
    )
    with pytest.raises(PolicyFileError, match=r"NumPy \(\S+\) may draw the initial table differently"):
        load_policy(other)


def test_a_transfer_error_of_one_of_two_policies_names_its_file(tmp_path: Path, capsys) -> None:
    from recorded_walks import fresh_policy

    fine = fresh_policy(tmp_path / "fine.npz", seed=1)
    coarse = fresh_policy(tmp_path / "coarse.npz", seed=1, physics_dt_s=0.001)
    status, err = _error(["transfer", str(fine), str(coarse), "--set", "delay_ms=0.5"], capsys)
    assert status == 2 and str(coarse) in err and str(fine) not in err
