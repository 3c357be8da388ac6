"""Run settings are declared once (metawalker.task.spec); every place that takes them derives from there."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from metawalker.cli import build_parser, main
from metawalker.commands.common import UsageError, run_overrides, spec_values, task_setting_names
from metawalker.configtools import ConfigError, FieldError
from metawalker.control.pd import PDController
from metawalker.envs.meta import MetaEnv
from metawalker.io.policyfile import load_policy
from metawalker.robot.logic import (
    KS_LOGIC_SIZE,
    LC_SHANK_M,
    LC_SIZE,
    LC_THIGH_M,
    OUT_FOOTSTEPS,
    OUT_LOGIC_SIZE,
    GaitLogic,
    logic_config,
    logic_tick,
    reset_logic,
    step_length,
)
from metawalker.robot.mjcf import MIN_PHYSICS_DT_S
from metawalker.runs import RunConfig, make_episode, make_walker
from metawalker.runtime import OnboardController
from metawalker.runtime.cexport import export_c
from metawalker.task.episode import Episode, run_episode
from metawalker.task.spec import EpisodeSpec, TaskSpec, setting_docs
from recorded_walks import fresh_policy

SETTINGS = setting_docs(TaskSpec)


def test_every_setting_has_a_unit_and_a_doc() -> None:
    assert set(setting_docs(EpisodeSpec)) <= set(SETTINGS)
    assert {"control_hz", "physics_dt_s", "max_footsteps", "episode_timeout_s", "torque_limit_nm"} <= set(
        SETTINGS
    )
    for name, d in SETTINGS.items():
        assert d["doc"], name
        assert d["unit"] or d["type"] == "str", name


def test_the_learner_config_inherits_every_setting_with_its_default() -> None:
    fields = {f.name: f for f in dataclasses.fields(RunConfig)}
    for name, d in SETTINGS.items():
        assert fields[name].default == d["default"], name
    # So they are TOML keys of [run] too.
    assert RunConfig.from_dict({"max_footsteps": 8, "episode_timeout_s": 5.0}).max_footsteps == 8


def test_the_environment_takes_every_setting_under_its_name_and_default() -> None:
    params = inspect.signature(MetaEnv.__init__).parameters
    for name, d in SETTINGS.items():
        assert name in params, name
        assert params[name].default == d["default"], name
    env = MetaEnv(max_footsteps=3, episode_timeout_s=4.0, torque_limit_nm=6.0)
    assert env.task == TaskSpec(max_footsteps=3, episode_timeout_s=4.0, torque_limit_nm=6.0)


def _commands(
    parser: argparse.ArgumentParser, prefix: str = ""
) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """Every command of the parser, nested ones (``analyze gait``) too, with its name."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f"{prefix}{name}", sub
                yield from _commands(sub, f"{prefix}{name} ")


NOT_THE_SETTING = {
    ("analyze footfall", "terrain"),
    ("compare", "minutes"),
    ("export", "seed"),
    ("onboard", "seed"),
    ("transfer", "seed"),
}
"""Options named after a setting that are not it: ``analyze footfall --terrain`` is the kind
of its evaluation floors (flat or tiles, default tiles:1); the task it runs keeps the flat floor.
``compare --minutes`` is the budget of each of its runs (its own default, 30); the ``--seed`` of
``export``, ``onboard`` and ``transfer`` seeds their exploration or their drawn robots."""
SESSION = {name: d for name, d in setting_docs(RunConfig).items() if name not in SETTINGS}
"""The learning session's own declared settings (``RunConfig``'s beyond the task's)."""


def _help_of(d: dict[str, Any]) -> str:
    """How an option's help ends: the declared default, then the declared range (numbers)."""
    shown = "" if d["type"] == "str" else f"; range {d['range'].text()}"
    return f"{d['default']}{shown})"


def test_every_option_of_a_setting_is_built_from_its_declaration() -> None:
    """Walk the settings against the command line: an option that takes a declared setting, in any
    command, has the setting's name, its doc, declared default and range in the help, and leaves the
    value to the declaration (its default is ``None``); learn has one for every task setting and for
    the session's seed, minutes and randomize."""
    declared = SETTINGS | SESSION
    seen = set()
    for command, parser in _commands(build_parser()):
        for action in parser._actions:
            names = {o.lstrip("-").replace("-", "_") for o in action.option_strings} | {action.dest}
            for name in sorted(names & set(declared)):
                if (command, name) in NOT_THE_SETTING:
                    continue
                seen.add((command, name))
                d = declared[name]
                assert action.dest == name, (command, name)
                assert "--" + name.replace("_", "-") in action.option_strings, (command, name)
                assert action.default is None, (command, name)
                assert d["doc"] in action.help and action.help.endswith(_help_of(d)), (command, name)
                if d["range"] is not None and d["range"].choices is not None and d["type"] == "str":
                    assert tuple(action.choices) == d["range"].choices, (command, name)
                elif d["range"] is not None and d["range"].choices is not None:  # a list of the choices
                    choices = d["range"].choices
                    assert action.type(",".join(choices)) == choices and action.type("") == (), name
                    with pytest.raises(argparse.ArgumentTypeError, match="'nope' is not one of"):
                        action.type(f"{choices[0]},nope")
    assert NOT_THE_SETTING.isdisjoint(seen)
    options = set(SESSION) - {"terrain_changes"}  # a list of tables: --set or TOML
    assert {name for command, name in seen if command == "learn"} == set(SETTINGS) | options
    assert {command for command, name in seen if name in SESSION} == {"learn"}
    assert ("bench", "control_hz") in seen


def test_learn_takes_every_setting_under_its_name() -> None:
    assert task_setting_names() == tuple(SETTINGS)
    parser = build_parser()
    for name, d in SETTINGS.items():
        args = parser.parse_args(["learn", "--" + name.replace("_", "-"), str(d["default"])])
        assert spec_values(args, task_setting_names()) == {name: d["default"]}, name


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_footsteps", 0),
        ("episode_timeout_s", -1.0),
        ("torque_limit_nm", float("inf")),
        ("control_hz", 30.0),
        ("control_hz", 4000.0),  # in the declared range, but over 1 / physics_dt_s
    ],
)
def test_one_check_refuses_a_bad_setting_everywhere(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        TaskSpec(**{field: value})
    with pytest.raises(ValueError, match=field):
        RunConfig(**{field: value})
    with pytest.raises(ValueError, match=field):
        MetaEnv(**{field: value})


# --------------------------------------------------------------------------- declared ranges
RANGED = {name: d for name, d in (SETTINGS | SESSION).items() if d["range"] is not None}


def _range_cases() -> list[tuple[str, Any, bool]]:
    """(setting, value, in its range) for every declared range: each bound (in the range unless
    open) and the nearest value beyond it (the next float, or integer); for choices, each choice
    and a name that is none of them."""
    cases = []
    for name, d in RANGED.items():
        r = d["range"]
        if r.choices is not None and d["type"] != "str":  # a list of the choices
            cases += [(name, (choice,), True) for choice in r.choices] + [(name, ("nowhere",), False)]
            continue
        if r.choices is not None:
            cases += [(name, choice, True) for choice in r.choices] + [(name, "nowhere", False)]
            continue
        for bound, is_open, side in ((r.low, r.low_open, -1), (r.high, r.high_open, 1)):
            if bound is not None:
                beyond = bound + side if r.integer else math.nextafter(bound, side * math.inf)
                cases += [(name, bound, not is_open), (name, beyond, False)]
    return cases


def _with(name: str, value: Any) -> dict[str, Any]:
    """What a case needs besides its setting: the fastest control rates need a physics step that short;
    a residual, an odd number of offsets within a torque limit at least as large."""
    if name == "control_hz" and value * TaskSpec.physics_dt_s > 1:
        return {"physics_dt_s": MIN_PHYSICS_DT_S}
    if name == "residual_pd_nm" and value > 0:
        limit = min(max(value, TaskSpec.torque_limit_nm), RANGED["torque_limit_nm"]["range"].high)
        return {"torque_limit_nm": limit, "learner": {"n_actions": 21}}
    return {}


def _flags(values: dict[str, Any]) -> list[str]:
    """The options that give ``values`` (``--name=VALUE``: a value such as -5e-324 is no option;
    a nested table's keys through ``--set``)."""
    flags = []
    for k, v in values.items():
        if isinstance(v, dict):
            flags += [f"--set={k}.{key}={value}" for key, value in v.items()]
        elif isinstance(v, tuple):
            flags.append(f"--{k.replace('_', '-')}={','.join(v)}")
        else:
            flags.append(f"--{k.replace('_', '-')}={v}")
    return flags


def test_every_number_setting_declares_its_range() -> None:
    for name, d in (SETTINGS | SESSION).items():
        assert d["range"] is not None or name in ("terrain", "terrain_changes"), name  # syntax: code
    assert RANGED["torque_limit_nm"]["range"].text() == "(0, 100]"
    assert RANGED["seed"]["range"].text() == "[0, 2^63 - 1]"
    assert RANGED["control_hz"]["range"].high == 1e5 and RANGED["control_hz"]["range"].text() == "[1, 100000]"


@pytest.mark.parametrize(("name", "value", "inside"), _range_cases(), ids=lambda v: repr(v))
def test_every_declared_range_is_enforced_alike_by_the_config_the_command_line_and_the_env(
    name: str, value: Any, inside: bool
) -> None:
    """The dataclass, ``learn``'s option and (a task setting) ``MetaEnv`` take a value at an
    inclusive bound and refuse the nearest value beyond one, each in one line naming the setting
    (the option) and the range."""
    d = RANGED[name]
    r, flag, also = d["range"], "--" + name.replace("_", "-"), _with(name, value)
    parser = build_parser()
    if inside:
        assert getattr(RunConfig.from_dict({name: value} | also), name) == value
        args = parser.parse_args(["learn", *_flags({name: value} | also)])
        given = spec_values(args, (*task_setting_names(), *SESSION)) | run_overrides(args.set, "learn")
        assert given == {name: value} | also
        assert getattr(RunConfig.from_dict(given, "learn"), name) == value
        if name in SETTINGS:
            assert getattr(TaskSpec(**{name: value}, **also), name) == value
            assert getattr(MetaEnv(**{name: value}, **also).task, name) == value
        return
    if isinstance(value, tuple):  # a list's first value
        must = re.escape(f"{name}[0]: must be {r.must(d['unit'])}, got {value[0]!r}")
    else:
        must = re.escape(f"{name}: must be {r.must(d['unit'])}, got {value!r}")
    with pytest.raises(ConfigError, match=must):
        RunConfig.from_dict({name: value} | also)
    with pytest.raises(UsageError) as refused:
        parser.parse_args(["learn", *_flags({name: value} | also)])
    message = str(refused.value)
    assert "\n" not in message and f"argument {flag}" in message, message
    if r.choices is None:
        assert f"{flag} must be {r.must(d['unit'])}, got {value}" in message, message
    else:
        assert all(choice in message for choice in r.choices), message
    if name in SETTINGS:
        with pytest.raises(FieldError, match=must):
            TaskSpec(**{name: value}, **also)
        with pytest.raises(ValueError, match=must):
            MetaEnv(**{name: value}, **also)


def test_the_settings_table_shows_every_declared_range() -> None:
    text = (Path(__file__).parents[1] / "docs" / "settings.md").read_text()
    rows = {row.split(" | ")[0].strip("| `"): row for row in text.splitlines() if row.startswith("| `")}
    for name, d in RANGED.items():
        assert f" | `{d['range'].text()}` | " in rows[name], name


def test_compare_takes_a_count_a_range_or_a_list_of_seeds() -> None:
    parser = build_parser()
    for text, seeds in (("3", [0, 1, 2]), ("4-6", [4, 5, 6]), ("7", list(range(7))), ("2,9,5", [2, 9, 5])):
        assert parser.parse_args(["compare", "--seeds", text]).seeds == seeds
    assert parser.parse_args(["compare"]).seeds == [0, 1, 2]


# --------------------------------------------------------------------------- knee-release delay
def test_the_knee_release_delay_is_a_run_setting_that_keeps_the_papers_run_ids() -> None:
    assert "knee_release_delay_s" not in RunConfig().to_dict()  # so every run id from before stays
    delayed = RunConfig(knee_release_delay_s=0.05)
    assert delayed.to_dict()["knee_release_delay_s"] == 0.05
    assert RunConfig.from_dict(delayed.to_dict()) == delayed
    assert make_walker(delayed).gait.knee_release_delay_s == 0.05
    assert make_walker(RunConfig()).gait == GaitLogic()
    env = MetaEnv(knee_release_delay_s=0.05)
    assert env.walker.gait.knee_release_delay_s == 0.05
    with pytest.raises(FieldError, match="knee_release_delay_s"):
        RunConfig(knee_release_delay_s=0.6)
    with pytest.raises(FieldError, match="knee_release_delay_s"):
        RunConfig(knee_release_delay_s=-0.01)


def test_a_later_knee_release_changes_the_walk() -> None:
    """The delay reaches the robot logic: the swing knee unlatches later, so the gait differs."""
    walks = []
    for delay in (0.0, 0.08):
        episode = make_episode(TaskSpec(knee_release_delay_s=delay, max_footsteps=6), scheme=False)
        released_at: list[float] = []  # when a latched knee unlatches (s), at the control rate
        latched = {"L": True, "R": True}

        def watch(ep: Episode, out: list[float] = released_at, was: dict[str, bool] = latched) -> None:
            for side in ("L", "R"):
                now = ep.walker.knee_latched(side)
                if was[side] and not now:
                    out.append(ep.walker.time_s)
                was[side] = now

        summary = run_episode(episode, PDController(), on_step=watch)
        walks.append((summary, released_at))
    (plain, released_plain), (late, released_late) = walks
    assert plain.footsteps == 6
    assert released_late[0] > released_plain[0] + 0.04  # after the first heel strike, by about the delay
    assert late.distance_m != plain.distance_m


def test_a_policy_runs_on_board_and_in_c_with_the_knee_release_delay_it_learned_with(tmp_path: Path) -> None:
    path = fresh_policy(tmp_path / "delayed.npz", knee_release_delay_s=0.05)
    policy = load_policy(path)
    assert policy.task_spec().gait().knee_release_delay_s == 0.05
    assert policy.walker_settings()["knee_release_delay_s"] == 0.05
    assert OnboardController(policy).gait.knee_release_delay_s == 0.05
    header = export_c(policy, tmp_path / "c").files
    text = next(f for f in header if f.name == "metawalker_policy.h").read_text()
    assert f"MW_KNEE_RELEASE_DELAY_S {(0.05).hex()}" in " ".join(text.split())
    plain = load_policy(fresh_policy(tmp_path / "plain.npz"))
    assert "knee_release_delay_s" not in plain.walker_settings() and plain.task_spec().gait() == GaitLogic()


def test_learn_takes_the_knee_release_delay_from_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["learn", "--knee-release-delay-s", "-1", "--minutes", "0.1"]) == 2
    assert "--knee-release-delay-s must be in [0, 0.5] s, got -1" in capsys.readouterr().err
    assert main(["learn", "--knee-release-delay-s", "0.9", "--minutes", "0.1"]) == 2
    assert "--knee-release-delay-s must be in [0, 0.5] s, got 0.9" in capsys.readouterr().err


# --------------------------------------------------------------------------- minimum step length
def test_the_minimum_step_is_a_run_setting_that_keeps_the_papers_run_ids() -> None:
    assert "min_step_length_m" not in RunConfig().to_dict()
    short = RunConfig(min_step_length_m=0.05)
    assert short.to_dict()["min_step_length_m"] == 0.05
    assert RunConfig.from_dict(short.to_dict()) == short
    assert make_walker(short).gait == GaitLogic(min_step_length_m=0.05)
    assert MetaEnv(min_step_length_m=0.2).walker.gait.min_step_length_m == 0.2
    for bad in (-0.01, 0.51, float("nan")):
        with pytest.raises(FieldError, match="min_step_length_m"):
            RunConfig(min_step_length_m=bad)


def _heel_strike_counts(gait: GaitLogic, hip_stance: float, hip_swing: float) -> tuple[bool, float]:
    """One tick of the robot logic at which the right (swing) foot's switch closes with both
    knees straight, the left leg standing at ``hip_stance`` and the right at ``hip_swing`` (rad):
    (whether it counts as a footstep, the step length it measured in m)."""
    cfg = np.zeros(LC_SIZE)
    logic_config(cfg, gait, 0.0005)
    ks, out, latches = np.zeros(KS_LOGIC_SIZE), np.zeros(OUT_LOGIC_SIZE), np.ones(2)
    reset_logic(ks, stance=0)
    angles = (hip_stance, hip_swing, 0.0, 0.0)
    logic_tick(ks, cfg, out, latches, 0, 1, 0.0, False, 1.0, 1.0, *angles, 0.0, 0.0, 0.0, *angles)
    step = step_length(0.0, *angles, 1, cfg[LC_THIGH_M], cfg[LC_SHANK_M])
    return out[OUT_FOOTSTEPS] == 1.0, step


def test_the_minimum_step_decides_which_heel_strikes_count() -> None:
    counted, step = _heel_strike_counts(GaitLogic(), 0.1, -0.08)
    assert 0.1 < step < 0.15 and counted
    assert not _heel_strike_counts(GaitLogic(min_step_length_m=0.15), 0.1, -0.08)[0]
    counted, step = _heel_strike_counts(GaitLogic(min_step_length_m=0.05), 0.05, -0.04)
    assert 0.05 < step < 0.06 and counted
    assert not _heel_strike_counts(GaitLogic(), 0.05, -0.04)[0]


def test_a_policy_runs_on_board_and_in_c_with_the_minimum_step_it_learned_with(tmp_path: Path) -> None:
    policy = load_policy(fresh_policy(tmp_path / "short.npz", min_step_length_m=0.05))
    assert policy.walker_settings()["min_step_length_m"] == 0.05
    assert OnboardController(policy).gait.min_step_length_m == 0.05
    header = export_c(policy, tmp_path / "c").files
    text = next(f for f in header if f.name == "metawalker_policy.h").read_text()
    assert f"MW_MIN_STEP_LENGTH_M {(0.05).hex()}" in " ".join(text.split())


def test_every_run_setting_is_documented_from_its_one_declaration() -> None:
    """docs/settings.md is the table the dataclasses declare; each setting has a doc and a default."""
    from metawalker.configtools import settings_rows
    from metawalker.experiments.config import Experiment, experiment_settings_markdown
    from metawalker.runs import settings_markdown, settings_reference

    text = (Path(__file__).parents[1] / "docs" / "settings.md").read_text()
    assert settings_markdown() in text, "docs/settings.md is stale: regenerate it (see its top)"
    assert text.endswith(experiment_settings_markdown()), "docs/settings.md's experiment keys are stale"
    keys = [s["key"] for s in settings_reference()]
    assert len(keys) == len(set(keys)) and all(s["doc"] for s in settings_reference())
    experiment = settings_rows(Experiment)
    assert [s["key"] for s in experiment] == [f.name for f in dataclasses.fields(Experiment)]
    assert all(s["doc"] for s in experiment)
    unranged = {s["key"] for s in settings_reference() if not s["range"]}
    assert unranged == {"terrain", "terrain_changes", "tiles.state_ranges"}, "a setting without a range"


def test_every_run_setting_reaches_the_run_through_the_command_line() -> None:
    """``learn --set KEY=VALUE`` with each setting's default gives the default run, and a TOML [run]
    table with it gives the same: the command line, TOML and the policy's config take every key."""
    import json
    import tomllib

    from metawalker.commands.common import run_overrides
    from metawalker.runs import RunConfig, settings_reference

    default = RunConfig()
    for s in settings_reference():
        value = json.dumps(s["default"])
        from_cli = RunConfig.from_dict(run_overrides([f"{s['key']}={value}"], "learn"), "learn")
        assert from_cli == default, s["key"]
        table, _, key = s["key"].rpartition(".")
        toml = f"[run{'.' + table if table else ''}]\n{key} = {value}\n"
        run = tomllib.loads(toml)["run"]
        assert RunConfig.from_dict(run, "run") == default, s["key"]
        assert RunConfig.from_dict(default.to_dict(), "policy.config") == default
