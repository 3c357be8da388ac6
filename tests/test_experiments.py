"""Experiments: config validation, sweeps (resume, failures, worker deaths), backends, analysis."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import tiny_experiment
from metawalker.cli import main
from metawalker.configtools import ConfigError
from metawalker.experiments import backends as backends_module
from metawalker.experiments.backends import LocalBackend, RayBackend
from metawalker.experiments.config import load_experiment
from metawalker.experiments.plan import PAPER_EXPERIMENTS, packaged_configs, plan, tasks_for
from metawalker.experiments.sweep import run_sweep
from metawalker.io.store import ResultsStore
from metawalker.pipeline import paper_paths, pending_candidates, run_experiments
from metawalker.report import analysis


def _tiny(tmp_path: Path, seeds: int = 3, minutes: float = 0.2, name: str = "tiny.toml") -> Path:
    return tiny_experiment(tmp_path, seeds, minutes, name)


# --------------------------------------------------------------------------- configs
DOCS_DATA = Path(__file__).parents[1] / "docs" / "data"
DOCUMENTED_CONFIGS = sorted(DOCS_DATA.rglob("*.toml"))


@pytest.mark.parametrize("path", DOCUMENTED_CONFIGS, ids=lambda p: p.stem)
def test_the_documented_ablations_load(path: Path) -> None:
    """Every experiment file the docs cite plans (no stale or misspelled key); an ablation, one
    change against a baseline, on at least 10 seeds."""
    tasks, _ = plan([path], "default")
    learning = [t for t in tasks if t.kind in ("learn", "learn_eval")]
    assert learning
    if "one change against" in path.read_text().lower():
        assert len({t.config.seed for t in learning}) >= 10


RECORDED_RUN_IDS = json.loads((Path(__file__).parent / "data" / "experiment_run_ids.json").read_text())[
    "files"
]


@pytest.mark.parametrize("path", DOCUMENTED_CONFIGS, ids=lambda p: p.stem)
@pytest.mark.parametrize("mode", ["default", "full"])
def test_each_documented_file_keeps_its_run_ids(path: Path, mode: str) -> None:
    """The files under docs/data plan the very runs they planned before they listed only their
    change (``extends``): run ids recorded from the full files, compared file by file."""
    name = path.relative_to(DOCS_DATA).as_posix()
    assert name in RECORDED_RUN_IDS, f"{name}: a new experiment file; record its run ids"
    assert [t.run_id for t in tasks_for(load_experiment(path, mode))] == RECORDED_RUN_IDS[name][mode]


def test_every_ablation_lists_only_its_change() -> None:
    """An ablation names its baseline (``extends``) and sets no key to its baseline's value, the
    run settings' defaults included (a run key is compared with the baseline's resolved run)."""
    import tomllib

    from metawalker.configtools import to_dict
    from metawalker.experiments.config import TABLES

    for path in DOCUMENTED_CONFIGS:
        if path.stem.endswith("_baseline") or "extends" not in (text := path.read_text()):
            assert path.parent.name != "ablations" or path.stem.endswith("_baseline"), path.name
            continue
        own = tomllib.loads(text)
        base = load_experiment(path.parent / own["extends"])
        resolved = to_dict(base.base_run())
        inherited = {"experiment": base.experiment.__dict__, "run": base.run | resolved}
        for table in TABLES[:2]:
            for key, value in own.get(table, {}).items():
                if key == "name" or key not in inherited[table]:
                    continue
                old = inherited[table][key]
                old = list(old) if isinstance(old, tuple) else old
                if isinstance(value, dict):
                    assert any(old.get(k) != v for k, v in value.items()), f"{path.name}: {table}.{key}"
                else:
                    assert value != old, f"{path.name}: {table}.{key} repeats its baseline's value"


@pytest.mark.parametrize("name", PAPER_EXPERIMENTS)
@pytest.mark.parametrize("mode", ["default", "quick", "full"])
def test_the_paper_configs_load(name: str, mode: str) -> None:
    """Each paper config plans one task per (problem, seed[, height or slope]) with its own settings."""
    loaded = load_experiment(packaged_configs() / f"{name}.toml", mode)
    e = loaded.experiment
    assert e.name == name
    tasks = tasks_for(loaded)
    per_cell = len(e.problems) * len(e.seed_list)
    if e.kind == "learning":
        assert len(tasks) == per_cell
        assert {(t.config.problem, t.config.seed) for t in tasks} == {
            (p, s) for p in e.problems for s in e.seed_list
        }
        assert all(t.kind == "learn" and t.config.minutes == e.minutes for t in tasks)
    elif e.kind == "robustness":
        assert len(tasks) == len(e.heights_cm) * (per_cell + 1)  # + Meta's PD per height
        assert sum(t.kind == "pd_eval" for t in tasks) == len(e.heights_cm)
        assert {t.config.terrain.split(":")[1] for t in tasks} == {f"{h:g}" for h in e.heights_cm}
    else:
        assert len(tasks) == len(e.slopes_deg) * per_cell
        assert all(t.config.minutes == e.flat_minutes + e.minutes for t in tasks)
        assert all(t.config.terrain_changes[0].at_minutes == e.flat_minutes for t in tasks)
    assert all(t.config.control_hz == loaded.base_run().control_hz for t in tasks)
    assert len({t.run_id for t in tasks}) == len(tasks)


def test_experiments_that_differ_only_in_the_learner_share_their_pd_run() -> None:
    """Meta's PD on the evaluation floors runs under the episode settings only: a learner or
    reward setting of the experiment does not make it a new run, an episode setting does."""
    docs = Path(__file__).parents[1] / "docs" / "data"

    def pd_ids(name: str) -> set[str]:
        tasks, _ = plan([docs / name], "full")
        return {t.run_id for t in tasks if t.kind == "pd_eval"}

    baseline = pd_ids("robustness_1cm.toml")
    assert pd_ids("ablations/tiles1cm_reward50.toml") == baseline  # walk_footstep_reward
    assert pd_ids("ablations/tiles1cm_action_tiles10.toml") == baseline  # the tile coder
    assert pd_ids("ablations/tiles1cm_knee_release40ms.toml").isdisjoint(baseline)  # the robot's logic
    assert pd_ids("ablations/tiles1cm_control20hz.toml").isdisjoint(baseline)  # the episode's step


def test_fig5_and_table2_share_their_runs() -> None:
    tasks, manifest = plan(paper_paths(), "full")
    by_name = {e["name"]: e["run_ids"] for e in manifest["experiments"]}
    assert by_name["fig5"] == by_name["table2"]
    assert len(by_name["fig5"]) == 3 * 50
    assert len({t.run_id for t in tasks}) < len(tasks)


@pytest.mark.parametrize(
    ("text", "path"),
    [
        ('[experiment]\nname = "x"\nsedes = 3\n', "x.toml: experiment.sedes: unknown key"),
        ('[experiment]\nname = "x"\nseeds = "many"\n', "x.toml: experiment.seeds:"),
        ('[experiment]\nname = "x"\nminutes = -5\n', "x.toml: experiment.minutes: must be in (0, 100000]"),
        ('[experiment]\nname = "x"\nproblems = ["walk", "fly"]\n', "x.toml: experiment.problems[1]:"),
        ('[experiment]\nname = "x"\n[quick]\nseeds = 0\n', "x.toml: quick.seeds:"),
        ('[experiment]\nname = "x"\nkind = "robustness"\n', "x.toml: experiment.heights_cm:"),
        (
            '[experiment]\nname = "x"\nkind = "robustness"\nheights_cm = [1, 50]\n',
            "x.toml: experiment.heights_cm[1]:",
        ),
        (
            '[experiment]\nname = "x"\nkind = "robustness"\nheights_cm = [1]\nverdict_floors = 5\n',
            "x.toml: experiment.verdict_floors: must be 0 or more than eval_floors = 20",
        ),
        ('[experiment]\nname = "x"\n[run]\ncontrol_hz = "fast"\n', "x.toml: run.control_hz:"),
        ('[experiment]\nname = "x"\n[run.learner]\nalpha = 7\n', "x.toml: run.learner.alpha:"),
        ('[experiment]\nname = "x"\n[run.tiles]\ntable_size = 3\n', "x.toml: run.tiles.table_size:"),
        ('[experiment]\nname = "x"\n[runs]\n', "x.toml: runs: unknown table"),
        ("[experiment\n", "x.toml: not valid TOML"),
    ],
)
def test_config_errors_name_the_key_path(tmp_path: Path, text: str, path: str) -> None:
    f = tmp_path / "x.toml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_experiment(f, "quick")
    assert str(info.value).startswith(path), str(info.value)


def test_a_file_extends_its_baseline_with_only_its_change(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text(
        '[experiment]\nname = "base"\nproblems = ["cot"]\nseeds = 10\n'
        "[run]\ncontrol_hz = 25.0\n[run.learner]\nalpha = 0.2\ngamma = 0.99\n[quick]\nseeds = 2\n"
    )
    (tmp_path / "sub").mkdir()
    child = tmp_path / "sub" / "child.toml"
    child.write_text('extends = "../base.toml"\n[experiment]\nname = "child"\n[run.learner]\nalpha = 0.1\n')
    loaded = load_experiment(child)
    assert loaded.experiment.name == "child" and loaded.experiment.problems == ("cot",)
    assert loaded.run == {"control_hz": 25.0, "learner": {"alpha": 0.1, "gamma": 0.99}}
    assert load_experiment(child, "quick").experiment.seed_list == [0, 1]  # the base's [quick] too
    full = tmp_path / "full.toml"
    full.write_text(
        '[experiment]\nname = "child"\nproblems = ["cot"]\nseeds = 10\n'
        "[run]\ncontrol_hz = 25.0\n[run.learner]\nalpha = 0.1\ngamma = 0.99\n"
    )
    assert [t.run_id for t in tasks_for(loaded)] == [t.run_id for t in tasks_for(load_experiment(full))]


@pytest.mark.parametrize(
    ("files", "message"),
    [
        (
            {"x.toml": 'extends = "nowhere.toml"\n[experiment]\nname = "x"\n'},
            "x.toml: extends nowhere.toml: ",
        ),
        (
            {"x.toml": 'extends = "b.toml"\n', "b.toml": '[experiment]\nname = "b"\n'},
            "x.toml: experiment.name:",
        ),
        ({"x.toml": 'extends = 3\n[experiment]\nname = "x"\n'}, "x.toml: extends: expected the path"),
        (
            {
                "x.toml": 'extends = "b.toml"\n[experiment]\nname = "x"\n',
                "b.toml": 'extends = "x.toml"\n[experiment]\nname = "b"\n',
            },
            "x.toml: extends b.toml: b.toml: extends: x.toml extends b.toml again (a circle)",
        ),
        (
            {
                "x.toml": 'extends = "b.toml"\n[experiment]\nname = "x"\n',
                "b.toml": "[experiment]\nseds = 1\n",
            },
            "x.toml: experiment.seds: unknown key",
        ),
    ],
)
def test_extends_errors_name_the_file(tmp_path: Path, files: dict[str, str], message: str) -> None:
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError) as info:
        load_experiment(tmp_path / "x.toml")
    assert str(info.value).startswith(message), str(info.value)
    assert "\n" not in str(info.value)


def test_overrides_apply_and_are_validated(tmp_path: Path) -> None:
    f = _tiny(tmp_path)
    assert load_experiment(f, overrides={"seeds": 1}).experiment.seed_list == [0]
    with pytest.raises(ConfigError, match=r"overrides\.seeds"):
        load_experiment(f, overrides={"seeds": -1})


# --------------------------------------------------------------------------- sweeps
def _finished(out: Path) -> dict[str, bytes]:
    """Committed runs (a ``.tmp-*`` folder may already hold its task.json just before its rename)."""
    return {
        p.name: (p / "task.json").read_bytes()
        for p in (out / "runs").iterdir()
        if not p.name.startswith(".") and (p / "task.json").is_file()
    }


def test_a_killed_sweep_resumes_without_losing_or_redoing_runs(tmp_path: Path) -> None:
    cfg = _tiny(tmp_path, seeds=6, minutes=0.3)
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "metawalker.cli",
        "sweep",
        str(cfg),
        "--workers",
        "1",
        "--out",
        str(out),
        "--json",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(_finished(out) if (out / "runs").is_dir() else {}) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker, mid-run
    proc.wait()
    before = _finished(out)
    assert 2 <= len(before) < 6
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    after = _finished(out)
    assert len(after) == 6
    for run_id, content in before.items():
        assert after[run_id] == content  # not done again (task.json carries the wall time)
    assert not list((out / "runs").glob(".tmp-*"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["sweeps"][-1]["skipped"] == len(before)
    assert (out / "report" / "report.md").is_file()


def test_a_run_that_raises_is_recorded_and_the_others_finish(tmp_path: Path, monkeypatch) -> None:
    tasks, _ = plan([_tiny(tmp_path, seeds=3)], "default")
    bad = tasks[1].run_id
    real = backends_module.execute_task

    def flaky(task, folder):
        if task.run_id == bad:
            raise RuntimeError("simulated failure")
        return real(task, folder)

    monkeypatch.setattr(backends_module, "execute_task", flaky)  # the forked workers see it
    out = tmp_path / "out"
    outcome = run_sweep(tasks, out, LocalBackend(2), progress=False)
    assert set(outcome.failed) == {bad}
    assert "simulated failure" in outcome.failed[bad]
    store = ResultsStore(out)
    assert store.finished() == {t.run_id for t in tasks} - {bad}
    assert "RuntimeError: simulated failure" in store.failures()[bad]["error"]
    assert "Traceback" in store.failures()[bad]["detail"]
    # A rerun retries the failed run only.
    monkeypatch.setattr(backends_module, "execute_task", real)
    again = run_sweep(tasks, out, LocalBackend(2), progress=False)
    assert again.finished == [bad] and len(again.skipped) == 2
    assert not store.failures()


def test_a_worker_that_dies_is_recorded_and_the_others_finish(tmp_path: Path, monkeypatch) -> None:
    tasks, _ = plan([_tiny(tmp_path, seeds=3)], "default")
    doomed = tasks[0].run_id
    real = backends_module.execute_task

    def dies(task, folder):
        if task.run_id == doomed:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(task, folder)

    monkeypatch.setattr(backends_module, "execute_task", dies)
    outcome = run_sweep(tasks, tmp_path / "out", LocalBackend(2), progress=False)
    assert set(outcome.failed) == {doomed}
    assert "worker process died" in outcome.failed[doomed]
    assert len(outcome.finished) == 2


def test_ray_backend_gives_the_same_results_as_local(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the ray extra is part of the test dependencies")
    tasks, _ = plan([_tiny(tmp_path, seeds=2, minutes=0.3)], "default")
    local = run_sweep(tasks, tmp_path / "local", LocalBackend(2), progress=False)
    ray_out = run_sweep(tasks, tmp_path / "ray", RayBackend(workers=2), progress=False)
    assert not local.failed and not ray_out.failed
    for t in tasks:
        a, b = tmp_path / "local/runs" / t.run_id, tmp_path / "ray/runs" / t.run_id
        assert (a / "curve.csv").read_bytes() == (b / "curve.csv").read_bytes()
        assert (a / "policy.npz").read_bytes() == (b / "policy.npz").read_bytes()


# --------------------------------------------------------------------------- analysis
def _run(
    problem: str,
    seed: int,
    first: float | None,
    tests: list[tuple[float, int, float, float | None]],
) -> analysis.Run:
    curve = [
        {
            "learning_runs": 20 * (i + 1),
            "learning_time_min": t,
            "footsteps": fs,
            "hip_speed_mps": v,
            "cost_of_transport": c,
            "return": 10.0 * fs,
            "ended_by": "footsteps",
            "terrain": "flat",
        }
        for i, (t, fs, v, c) in enumerate(tests)
    ]
    return analysis.Run(
        f"{problem}-{seed}",
        {"kind": "learn", "config": {"problem": problem, "seed": seed}},
        {"first_walk_minutes": first},
        curve,
    )


def test_walking_follows_each_runs_own_footstep_limit(tmp_path: Path) -> None:
    """A 64-footstep run walks at 64 footsteps, not at the paper's 16: its converged verdict, its
    learned gait, its windows over learning time, its walking-only curves and its plots."""
    tests = [(0.0, 1, 0.1, None), (30.0, 16, 0.50, 0.10), (50.0, 64, 0.55, 0.09), (60.0, 16, 0.60, 0.08)]
    short = _run("speed", 0, 30.0, tests)
    long = _run("speed", 1, 50.0, tests)
    long.task["config"]["max_footsteps"] = 64
    assert (short.max_footsteps, long.max_footsteps) == (16, 64)
    assert analysis.converged(short) and not analysis.converged(long)  # its final test: 16 of 64
    assert [r["footsteps"] for r in analysis.steady_tests(short)] == [64, 16]
    assert [r["footsteps"] for r in analysis.steady_tests(long)] == [64]
    assert analysis.gait_measures(long)["speed"] == pytest.approx(0.55)
    assert analysis.table2_row([short, long])["converged"] == 1
    grid = np.array([55.0, 65.0])
    assert np.isnan(analysis.resample(long, grid, "hip_speed_mps", walking_only=True)[1])
    assert analysis.resample(short, grid, "hip_speed_mps", walking_only=True)[1] == 0.60
    windows = {r.run_id: analysis.convergence(r)["quarters"][3] for r in (short, long)}
    assert windows[short.run_id]["walking_fraction"] == 1.0
    assert windows[long.run_id]["walking_fraction"] == 0.5
    from metawalker.report import plots

    plots.convergence_plot([short, long], tmp_path / "c.png")  # the axis reaches 64
    assert (tmp_path / "c.png").stat().st_size > 0


def test_table2_and_learning_speed_from_hand_made_runs() -> None:
    runs = [
        # Walks from 10 min; last quarter of 0..40 min = tests at >= 30 min: 0.50 / 0.52 m/s.
        _run(
            "cot",
            0,
            10.0,
            [(0.0, 1, 0.1, None), (10.0, 16, 0.40, 0.2), (30.0, 16, 0.50, 0.10), (40.0, 16, 0.52, 0.08)],
        ),
        # Walks, last quarter tests: 0.60 (and a non-walking test, ignored).
        _run(
            "cot",
            1,
            2.0,
            [(0.0, 1, 0.1, None), (2.0, 16, 0.55, 0.3), (35.0, 4, 0.30, 0.5), (40.0, 16, 0.60, 0.12)],
        ),
        # Never walks: a failure to converge.
        _run("cot", 2, None, [(0.0, 1, 0.1, None), (40.0, 3, 0.2, None)]),
    ]
    row = analysis.table2_row(runs)
    assert row["seeds"] == 3 and row["converged"] == 2 and row["failures"] == 1
    assert row["avg_speed"] == pytest.approx(((0.50 + 0.52) / 2 + 0.60) / 2)
    assert row["max_speed"] == pytest.approx(0.60)
    assert row["avg_cot"] == pytest.approx(((0.10 + 0.08) / 2 + 0.12) / 2)
    assert row["min_cot"] == pytest.approx(0.09)
    ls = analysis.learning_speed(runs)
    assert ls["walked"] == 2 and ls["failures"] == 1
    assert ls["median"] == pytest.approx(6.0)
    assert ls["min"] == 2.0 and ls["max"] == 10.0 and ls["under_3"] == 1 and ls["under_30"] == 2
    ranked = analysis.ranking(runs)  # cot: lower is better
    assert [r["seed"] for r in ranked] == [0, 1]


def test_curves_resample_by_holding_the_latest_test() -> None:
    run = _run("speed", 0, 1.0, [(1.0, 2, 0.3, 0.4), (3.0, 16, 0.5, 0.2)])
    grid = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    got = analysis.resample(run, grid, "footsteps")
    assert np.isnan(got[0])
    np.testing.assert_array_equal(got[1:], [2, 2, 16, 16])
    walking_speed = analysis.resample(run, grid, "hip_speed_mps", walking_only=True)
    assert np.isnan(walking_speed[1]) and walking_speed[3] == 0.5


def test_adaptivity_measures_drop_and_recovery() -> None:
    tests = [
        (25.0, 16, 0.5, 0.1),
        (28.0, 16, 0.5, 0.1),
        (31.0, 6, 0.4, 0.2),
        (33.0, 10, 0.4, 0.2),
        (36.0, 16, 0.5, 0.1),
    ]
    a = analysis.adaptivity(_run("walk", 0, 1.0, tests), change_min=30.0)
    assert a["before_footsteps"] == 16 and a["after_min_footsteps"] == 6
    assert a["recovery_min"] == pytest.approx(6.0)


# --------------------------------------------------------------------------- reproduce
def test_reproduce_smoke_writes_every_table_and_plot(tmp_path: Path) -> None:
    overrides = {
        "seeds": [31],  # walks after about 1 simulated minute at the default settings
        "minutes": 2.5,
        "flat_minutes": 2.5,
        "heights_cm": [0.0, 1.0],
        "eval_floors": 2,
        "slopes_deg": [2.0],
        "problems": ["walk"],
        "transfer_episodes": 2,
    }
    outcome, report = run_experiments(
        paper_paths(), "quick", tmp_path, LocalBackend(2), progress=False, overrides=overrides
    )
    assert not outcome.failed
    text = report.read_text()
    for section in (
        "## fig5",
        "## table2",
        "## robustness",
        "## ramp",
        "## convergence",
        "### Learning speed",
        "### Ranking",
        "### Download candidates",
        "| walk |",
        "Configuration and software",
    ):
        assert section in text, section
    for png in (
        "fig5_footsteps.png",
        "fig5_speed.png",
        "fig5_cot.png",
        "robustness.png",
        "ramp.png",
        "convergence.png",
    ):
        assert (report.parent / png).stat().st_size > 10_000, png
        assert f"]({png})" in text
    assert list((tmp_path / "best" / "walk").glob("rank1-seed31.npz"))
    results = json.loads((report.parent / "results.json").read_text())
    assert results["table2"]["walk"]["converged"] == 1
    assert "learned against PD" in text
    assert "| long walk |" in text  # the download candidates' uncapped walk
    assert "m per footstep" in text  # the long runs' gait, beside speed and CoT
    assert [r["versus_pd"] for r in results["robustness"]["rows"]] == ["undecided", "undecided"]  # 1 seed
    # The paper's claims, each with the experiment it was judged on (1 seed: undecided).
    assert {(c["experiment"], c["verdict"]) for c in results["claims"]} == {("robustness", "undecided")}
    # The download candidate was tested under the mix once, and the result is kept.
    (candidate,) = results["download_candidates"]["walk"]["rows"]
    assert candidate["download_rank"] == 1 and candidate["mix_episodes"] == 2
    assert candidate["long_walk_seconds"] == 60.0 and isinstance(candidate["long_walk_all"], bool)
    assert (tmp_path / "transfer" / f"{candidate['run_id']}.json").is_file()
    assert (tmp_path / "best" / "walk" / "download_candidates.json").is_file()
    assert pending_candidates(tmp_path) == []


def test_verdict_floors_test_the_robustness_runs_again_without_learning_again(tmp_path: Path) -> None:
    cfg = tmp_path / "rob.toml"
    text = (
        '[experiment]\nname = "rob"\nkind = "robustness"\nproblems = ["walk"]\nseeds = 1\n'
        "minutes = 0.2\nheights_cm = [1.0]\neval_floors = 2\nverdict_floors = {}\n"
    )
    cfg.write_text(text.format(4))
    out = tmp_path / "out"
    outcome, report = run_experiments([cfg], "default", out, LocalBackend(2), progress=False)
    assert not outcome.failed and len(outcome.finished) == 2  # the learned walker and the PD
    kept = sorted((out / "floors4-seed1000").glob("*.json"))
    assert [p.stem for p in kept] == sorted(outcome.finished)
    for path in kept:
        more = json.loads(path.read_text())
        own = json.loads((out / "runs" / path.stem / "evaluation.json").read_text())
        assert len(more["runs"]) == 4 and more["runs"][:2] == own["runs"]
    (row,) = json.loads((report.parent / "results.json").read_text())["robustness"]["rows"]
    pd = json.loads(next(p for p in kept if p.name.startswith("pd-")).read_text())
    assert row["verdict_floors"]["floors"] == 4 and row["verdict_floors"]["pd"] == pd["success_rate"]
    assert "learned - PD, 4 floors" in report.read_text()
    # More verdict floors: the same runs tested again, nothing learned again.
    cfg.write_text(text.format(6))
    again, report = run_experiments([cfg], "default", out, LocalBackend(2), progress=False)
    assert again.finished == [] and len(again.skipped) == 2
    assert len(list((out / "floors6-seed1000").glob("*.json"))) == 2
    assert "learned - PD, 6 floors" in report.read_text()
    # metawalker report tests what is missing again, in parallel.
    for path in (out / "floors6-seed1000").glob("*.json"):
        path.unlink()
    assert main(["report", str(out), "--workers", "2"]) == 0
    assert len(list((out / "floors6-seed1000").glob("*.json"))) == 2
    with pytest.raises(ConfigError, match="verdict_floors"):
        cfg.write_text(text.format(1))  # fewer than the runs' own 2
        load_experiment(cfg, "default")


def test_compare_smoke_writes_its_table(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3", reason="the deeprl extra is part of the test dependencies")
    from metawalker.pipeline import run_compare

    outcome, report = run_compare(
        ["walk"], [31], 2.5, ["qlambda", "ppo", "sac"], tmp_path, LocalBackend(2), progress=False
    )
    assert not outcome.failed
    rows = json.loads((tmp_path / "compare.json").read_text())
    assert {r["algorithm"] for r in rows} == {"qlambda", "ppo", "sac"}
    q = next(r for r in rows if r["algorithm"] == "qlambda")
    assert q["walked"] == 1  # seed 31 walks within 2.5 minutes
    text = report.read_text()
    assert "| ppo | walk |" in text and "| sac | walk |" in text
    assert (tmp_path / "compare.png").stat().st_size > 10_000
    assert (tmp_path / "compare.csv").read_text().startswith("algorithm,")


def test_results_json_keeps_each_experiment_and_a_top_level(tmp_path: Path) -> None:
    from metawalker.report.build import _Report

    rep = _Report(tmp_path)
    for name, value, top in (("a", 1, None), ("b", 2, None), ("c", 3, True), ("d", 4, False)):
        rep.experiment = name
        rep.put("table2", value, top=top)
    assert rep.results["experiments"] == {n: {"table2": v} for n, v in zip("abcd", (1, 2, 3, 4), strict=True)}
    assert rep.results["table2"] == 3  # the first, unless a later one is asked to replace it


def test_two_ablations_of_one_kind_keep_their_own_figures(tmp_path: Path) -> None:
    """Two long-run experiments in one folder: each section shows its own figure and its own results,
    none is overwritten."""
    files = []
    for name in ("base", "change"):
        path = tmp_path / f"{name}.toml"
        path.write_text(
            f'[experiment]\nname = "{name}"\nkind = "learning"\nreport = ["long_runs"]\n'
            f'problems = ["walk"]\nseeds = 1\nminutes = {0.2 if name == "base" else 0.3}\n'
        )
        files.append(path)
    outcome, report = run_experiments(files, "default", tmp_path / "out", LocalBackend(2), progress=False)
    assert not outcome.failed
    text = report.read_text()
    assert "](convergence.png)" in text and "](convergence_change.png)" in text
    assert (report.parent / "convergence_change.png").stat().st_size > 10_000
    # results.json keeps each experiment's own section, the top level the first one's.
    results = json.loads((report.parent / "results.json").read_text())
    base, change = (results["experiments"][n]["convergence"] for n in ("base", "change"))
    assert set(base) != set(change)  # two runs of other minutes: other run ids
    assert results["convergence"] == base
