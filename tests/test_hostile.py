"""Careless and hostile use of results folders: one sweep per folder, only our folders, whole runs.

Each test is a case of issue "nothing lost, nothing silently wrong": a clean,
named error or the right result, and nothing a user wrote is touched.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from conftest import tiny_experiment
from metawalker import cli
from metawalker.experiments.backends import LocalBackend
from metawalker.experiments.plan import plan
from metawalker.experiments.sweep import run_sweep
from metawalker.io.store import (
    FILES,
    FolderBusyError,
    NotOurFolderError,
    ResultsStore,
    claim_folder,
    folder_lock,
)
from metawalker.report.build import build_report

SRC = str(Path(__file__).resolve().parents[1] / "src")
ENV = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _tiny(tmp_path: Path, seeds: int = 2, minutes: float = 0.2, name: str = "tiny.toml") -> Path:
    return tiny_experiment(tmp_path, seeds, minutes, name)


def _wait_for(predicate, timeout: float = 60.0) -> None:
    deadline = time.time() + timeout
    while not predicate():
        if time.time() > deadline:
            raise AssertionError("timed out waiting")
        time.sleep(0.05)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0); it is dead for our purpose.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def _sweep_cmd(cfg: Path, out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "metawalker.cli", "sweep", str(cfg), "--out", str(out), "--json", *extra]


# --------------------------------------------------------------------------- 1. one sweep per folder
def test_a_second_sweep_is_refused_naming_the_holder_and_the_lock_dies_with_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    claim_folder(out, "results")
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\nfrom metawalker.io.store import folder_lock\n"
            f"with folder_lock({str(out)!r}):\n    print('held', flush=True)\n    time.sleep(60)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        tasks, _ = plan([_tiny(tmp_path, seeds=1)], "default")
        with pytest.raises(FolderBusyError, match=rf"in use by pid {holder.pid} on .*, started 20"):
            run_sweep(tasks, out, LocalBackend(1), progress=False)
        assert not ResultsStore(out).finished()  # nothing done while refused
        r = subprocess.run(_sweep_cmd(_tiny(tmp_path, seeds=1), out), capture_output=True, text=True, env=ENV)
        assert r.returncode == 2 and f"pid {holder.pid}" in r.stderr and r.stdout == ""
        assert "METAWALKER_DEBUG" not in r.stderr  # an ordinary refusal, not an unexpected error
    finally:
        holder.kill()  # kill -9: the operating system releases the lock
        holder.wait()
    outcome = run_sweep(tasks, out, LocalBackend(1), progress=False)
    assert len(outcome.finished) == 1


def test_two_sweeps_at_once_do_every_run_once(tmp_path: Path) -> None:
    cfg, out = _tiny(tmp_path, seeds=3), tmp_path / "out"
    first = subprocess.Popen(
        _sweep_cmd(cfg, out, "--workers", "1"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV
    )
    _wait_for(lambda: (out / ".lock").is_file() and str(first.pid) in (out / ".lock").read_text())
    second = subprocess.run(_sweep_cmd(cfg, out, "--workers", "1"), capture_output=True, text=True, env=ENV)
    assert second.returncode == 2 and "in use by pid" in second.stderr
    assert first.wait(timeout=300) == 0
    runs = sorted((out / "runs").iterdir())
    assert len(runs) == 3 and all((r / FILES).is_file() and (r / "config.json").is_file() for r in runs)


def test_cleanup_never_removes_a_live_process_temp_folder(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "out")
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    try:
        live = store.runs / f".tmp-walk-s0-abc-{sleeper.pid}"
        gone = store.runs / f".tmp-walk-s1-abc-{dead.pid}"
        user = store.runs / ".tmp-my-hidden"
        for p in (live, gone, user):
            p.mkdir()
            (p / "x").write_text("x")
        assert store.cleanup() == 1
        assert live.is_dir() and user.is_dir() and not gone.exists()
    finally:
        sleeper.kill()
        sleeper.wait()


def test_cleanup_removes_the_temp_folder_of_a_killed_worker_not_yet_reaped(tmp_path: Path) -> None:
    """A worker killed with its sweep can linger as a zombie; its half-built run is still removed."""
    store = ResultsStore(tmp_path / "out")
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.time() + 30
    while time.time() < deadline:  # exited, but not waited for: a zombie
        with open(f"/proc/{zombie.pid}/stat") as fh:
            if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
                break
        time.sleep(0.05)
    try:
        folder = store.runs / f".tmp-walk-s0-abc-{zombie.pid}"
        folder.mkdir()
        assert store.cleanup() == 1 and not folder.exists()
    finally:
        zombie.wait()


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_die_with_their_parent(tmp_path: Path, sig: int) -> None:
    cfg, out = _tiny(tmp_path, seeds=2, minutes=20.0), tmp_path / "out"
    parent = subprocess.Popen(
        _sweep_cmd(cfg, out, "--workers", "1"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=ENV,
        start_new_session=True,
    )
    try:
        _wait_for(lambda: (out / "runs").is_dir() and any((out / "runs").glob(".tmp-*")))
        temp = next((out / "runs").glob(".tmp-*"))
        worker = int(temp.name.rsplit("-", 1)[1])
        assert worker != parent.pid and _alive(worker)
        os.kill(parent.pid, sig)  # the parent only, not its process group
        parent.wait(timeout=30)
        _wait_for(lambda: not _alive(worker), timeout=10)
        assert not ResultsStore(out).finished()  # nothing committed after the parent died
        with folder_lock(out):  # and the folder is free again
            pass
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(parent.pid, signal.SIGKILL)


# --------------------------------------------------------------------------- 2. only our folders
def test_a_sweep_into_a_folder_of_user_files_is_refused_and_touches_nothing(tmp_path: Path) -> None:
    out = tmp_path / "mine"
    (out / "best" / "walk").mkdir(parents=True)
    notes = out / "best" / "walk" / "my_policy_notes.txt"
    notes.write_text("mine")
    (out / "manifest.json").write_text("my manifest")
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    r = subprocess.run(_sweep_cmd(_tiny(tmp_path, seeds=1), out), capture_output=True, text=True, env=ENV)
    assert r.returncode == 2 and "not made by metawalker" in r.stderr and "--force" in r.stderr
    assert "METAWALKER_DEBUG" not in r.stderr
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert (out / "manifest.json").read_text() == "my manifest"
    with pytest.raises(NotOurFolderError):
        claim_folder(out, "results")
    with pytest.raises(NotOurFolderError, match=r"manifest\.json"):  # a sweep would write its own
        claim_folder(out, "results", force=True)
    (out / "manifest.json").unlink()
    claim_folder(out, "results", force=True)  # adopting keeps every file
    assert notes.read_text() == "mine"


# --------------------------------------------------------------------------- issue 27, item 2: adopt, report
@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("report/report.md", "# my own report\n"),
        ("report/results.json", "[1, 2]"),
        ("manifest.json", '{"mine": true}'),
    ],
)
def test_adopting_a_folder_refuses_what_the_sweep_would_replace(tmp_path: Path, name: str, text: str) -> None:
    out = tmp_path / "mine"
    (out / "report").mkdir(parents=True)
    (out / name).write_text(text)
    with pytest.raises(NotOurFolderError, match=rf"{name}.*never replaced"):
        claim_folder(out, "results", force=True)
    assert (out / name).read_text() == text and not (out / ".metawalker").exists()


def test_the_report_never_replaces_a_report_md_it_did_not_write(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_sweep(
        plan([_tiny(tmp_path, seeds=1, minutes=0.05)], "default")[0], out, LocalBackend(1), progress=False
    )
    (out / "manifest.json").write_text(json.dumps({"experiments": []}))
    (out / "report").mkdir(exist_ok=True)
    (out / "report" / "report.md").write_text("my notes\n")
    with pytest.raises(NotOurFolderError, match=r"report\.md"):
        build_report(out)
    assert (out / "report" / "report.md").read_text() == "my notes\n"


def test_report_says_on_the_terminal_which_runs_it_quarantined(tmp_path: Path, capsys) -> None:
    tasks, _ = plan([_tiny(tmp_path, seeds=1, minutes=0.05)], "default")
    out = tmp_path / "out"
    run_sweep(tasks, out, LocalBackend(1), progress=False)
    (out / "manifest.json").write_text(json.dumps({"experiments": []}))
    run = next(iter(ResultsStore(out).finished()))
    with open(out / "runs" / run / "curve.csv", "a") as fh:
        fh.write("garbage\n")
    assert cli.main(["report", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"run {run} is corrupt" in err and "curve.csv" in err and "quarantine/" in err


def test_report_of_a_missing_folder_says_so(tmp_path: Path, capsys) -> None:
    assert cli.main(["report", str(tmp_path / "nonexistent")]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "manifest" not in err


def _fake_learn(files: dict[str, str], fail: bool = False):
    def learn(config, *, out_dir, **kwargs):
        for name, text in files.items():
            (Path(out_dir) / name).write_text(text)
        if fail:
            raise RuntimeError("killed mid-run")
        return SimpleNamespace(summary={"interrupted": False})

    return learn


def test_learn_out_onto_an_existing_folder_refuses_and_replaces_whole_or_not_at_all(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    import metawalker.runs

    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("old summary")
    (out / "policy.npz").write_text("old policy")
    argv = ["learn", "--minutes", "0.1", "--out", str(out), "--quiet"]
    assert cli.main(argv) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == "old summary"
    # Replaced, but killed mid-run: the old folder is untouched, no half-built folder left.
    monkeypatch.setattr(metawalker.runs, "learn", _fake_learn({"config.json": "new"}, fail=True))
    assert cli.main([*argv, "--force"]) == 1
    assert sorted(p.name for p in out.iterdir()) == ["policy.npz", "summary.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["run"]
    # Replaced and done: the new folder whole, nothing of the old one.
    monkeypatch.setattr(metawalker.runs, "learn", _fake_learn({"config.json": "new", "summary.json": "new"}))
    assert cli.main([*argv, "--force", "--json"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [".metawalker", "config.json", "summary.json"]
    assert (out / "summary.json").read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


# --------------------------------------------------------------------------- 3. run integrity
def test_corrupt_runs_are_named_quarantined_and_redone(tmp_path: Path) -> None:
    tasks, _ = plan([_tiny(tmp_path, seeds=4)], "default")
    out = tmp_path / "out"
    run_sweep(tasks, out, LocalBackend(2), progress=False)
    store = ResultsStore(out)
    ids = sorted(store.finished())
    assert len(ids) == 4 and not store.verify_all()
    a, b, c, d = (out / "runs" / i for i in ids)
    (a / "summary.json").write_text((a / "summary.json").read_text()[:10])  # truncated
    (b / "policy.npz").unlink()  # deleted
    text = (c / "summary.json").read_text()
    (c / "summary.json").write_text(text.replace('"walk"', '"wa1k"', 1))  # a hand edit, same size
    (d / "curve.csv").write_text("garbage\x00\n")
    bad = store.verify_all()
    assert set(bad) == set(ids)
    assert "summary.json" in bad[ids[0]][0] and "truncated" in bad[ids[0]][0]
    assert "policy.npz: missing" in bad[ids[1]][0]
    assert "summary.json: content differs from its recorded SHA-256" in bad[ids[2]][0]
    assert "curve.csv" in bad[ids[3]][0]
    outcome = run_sweep(tasks, out, LocalBackend(2), progress=False)
    assert set(outcome.quarantined) == set(ids) and sorted(outcome.finished) == ids
    assert not store.verify_all()
    assert len(list((out / "quarantine").iterdir())) == 4
    q = next((out / "quarantine").glob(f"{ids[1]}-*"))
    assert "policy.npz" in json.loads((q / "problems.json").read_text())["problems"][0]


def test_the_report_names_corrupt_files_and_counts_those_runs_missing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    cfg = _tiny(tmp_path, seeds=2)
    from metawalker.pipeline import run_experiments

    run_experiments([cfg], "default", out, LocalBackend(2), progress=False)
    store = ResultsStore(out)
    victim = sorted(store.finished())[0]
    (out / "runs" / victim / "task.json").write_text("{not json")
    report = build_report(out).read_text()
    assert "1 of 2 runs finished (1 missing or failed)" in report
    assert "## Corrupt runs" in report and f"{victim}" in report and "task.json" in report
    assert victim not in store.finished() and any((out / "quarantine").glob(f"{victim}-*"))


def test_unreadable_json_errors_name_the_file(tmp_path: Path) -> None:
    out = tmp_path / "out"
    claim_folder(out, "results")
    (out / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"manifest.json: not a metawalker manifest"):
        build_report(out)
    (out / "manifest.json").write_text("")
    with pytest.raises(ValueError, match=r"manifest.json: not a readable JSON file"):
        build_report(out)
    from metawalker.report.analysis import load_run, read_curve

    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text("{")
    with pytest.raises(ValueError, match=r"summary.json: not a readable JSON file"):
        load_run(run)
    (run / "curve.csv").write_text("test,learning_runs\n0,x\n")
    with pytest.raises(ValueError, match=r"curve.csv: not a readable learning curve"):
        read_curve(run / "curve.csv")


# --------------------------------------------------------------------------- 7. file modes
def test_local_and_ray_style_writes_give_the_same_file_modes(tmp_path: Path) -> None:
    store = ResultsStore(tmp_path / "out")
    store.write_files("a", {"task.json": b"{}", "curve.csv": b"x\n"})
    modes = {stat.S_IMODE(p.stat().st_mode) for p in (store.runs / "a").iterdir()}
    assert len(modes) == 1 and modes != {0o600}


# --------------------------------------------------------------------------- issue 27, item 2: learn --out
_HOLD_LEARN_FOLDER = """
import sys, time
from pathlib import Path
from metawalker.io.store import staged_folder
with staged_folder(sys.argv[1]) as build:
    (Path(build) / "summary.json").write_text("first")
    print("held", flush=True)
    sys.stdin.readline()
"""


def test_two_learns_into_one_new_folder_cannot_both_write_it(tmp_path: Path, monkeypatch, capsys) -> None:
    import metawalker.runs

    out = tmp_path / "new"
    first = subprocess.Popen(
        [sys.executable, "-c", _HOLD_LEARN_FOLDER, str(out)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        assert first.stdout.readline().strip() == "held"
        monkeypatch.setattr(metawalker.runs, "learn", _fake_learn({"summary.json": "second"}))
        assert cli.main(["learn", "--minutes", "0.1", "--out", str(out), "--quiet"]) == 2
        assert f"{out} is in use by pid {first.pid}" in capsys.readouterr().err
    finally:
        first.communicate("\n", timeout=60)
    assert first.returncode == 0 and (out / "summary.json").read_text() == "first"
    assert cli.main(["learn", "--minutes", "0.1", "--out", str(out), "--quiet"]) == 2  # finished: not empty
    assert (out / "summary.json").read_text() == "first"


def test_learn_force_never_replaces_a_folder_metawalker_did_not_make(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    import metawalker.runs

    monkeypatch.setattr(metawalker.runs, "learn", _fake_learn({"summary.json": "new"}))
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "thesis.tex").write_text("mine")
    assert cli.main(["learn", "--minutes", "0.1", "--out", str(mine), "--force", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "was not made by metawalker learn" in err and err.count("\n") == 1
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]
    monkeypatch.chdir(mine)  # --out . of a foreign folder: refused before learning, not at the swap
    assert cli.main(["learn", "--minutes", "0.1", "--out", ".", "--force", "--quiet"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["thesis"]


def test_learn_out_dot_force_replaces_the_learn_folder_one_stands_in(tmp_path: Path, monkeypatch) -> None:
    import metawalker.runs

    out = tmp_path / "run"
    monkeypatch.setattr(metawalker.runs, "learn", _fake_learn({"summary.json": "old"}))
    assert cli.main(["learn", "--minutes", "0.1", "--out", str(out), "--quiet", "--json"]) == 0
    monkeypatch.chdir(out)
    monkeypatch.setattr(metawalker.runs, "learn", _fake_learn({"summary.json": "new"}))
    assert cli.main(["learn", "--minutes", "0.1", "--out", ".", "--force", "--quiet", "--json"]) == 0
    assert (out / "summary.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no hidden ..tmp-* folder


def test_learn_out_empty_is_refused(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert cli.main(["learn", "--minutes", "0.1", "--out", "", "--quiet"]) == 2
    assert "--out needs a folder" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- issue 27, item 2: onboard --save
@pytest.fixture(scope="module")
def fresh_policy_file(tmp_path_factory) -> Path:
    from recorded_walks import fresh_policy

    return fresh_policy(tmp_path_factory.mktemp("fresh") / "fresh.npz", seed=2)


def _onboard(policy: Path, *extra: str) -> list[str]:
    return ["onboard", "--link", "sim", "--policy", str(policy), "--no-realtime", "--keep-learning", *extra]


def test_onboard_save_refuses_an_existing_file_or_a_folder_before_running(
    fresh_policy_file: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    import metawalker.runtime

    def never(*args, **kwargs):
        raise AssertionError("ran the robot before refusing --save")

    monkeypatch.setattr(metawalker.runtime, "run_loop", never)
    mine = tmp_path / "mine.npz"
    mine.write_bytes(b"my own file")
    assert cli.main(_onboard(fresh_policy_file, "--save", str(mine))) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and err.count("\n") == 1
    assert mine.read_bytes() == b"my own file"
    assert cli.main(_onboard(fresh_policy_file, "--save", str(tmp_path))) == 2
    assert "is a folder" in capsys.readouterr().err
    assert cli.main(_onboard(fresh_policy_file, "--save", str(tmp_path / "no" / "such" / "p.npz"))) == 2
    assert "does not exist" in capsys.readouterr().err


def test_onboard_save_force_replaces_and_counts_the_unfinished_episode(
    fresh_policy_file: Path, tmp_path: Path, capsys
) -> None:
    from metawalker.io.policyfile import load_policy

    saved = tmp_path / "p.npz"
    saved.write_bytes(b"old")
    assert (
        cli.main(_onboard(fresh_policy_file, "--seconds", "3", "--save", str(saved), "--force", "--json"))
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    meta = load_policy(saved).metadata
    # every control step learned from is counted, the unfinished episode's too (3 s in all)
    assert meta["learning_time_s"] == pytest.approx(3.0, abs=0.04)
    assert meta["learning_runs"] == len(result["outcomes"])


def test_onboard_ctrl_c_saves_what_was_learned(
    fresh_policy_file: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    import metawalker.runtime
    from metawalker.io.policyfile import load_policy

    real = metawalker.runtime.run_loop

    def interrupted(*args, **kwargs):
        def stop(report):
            if report.time_s >= 2.0:
                raise KeyboardInterrupt

        return real(*args, **{**kwargs, "on_second": stop})

    monkeypatch.setattr(metawalker.runtime, "run_loop", interrupted)
    saved = tmp_path / "p.npz"
    assert cli.main(_onboard(fresh_policy_file, "--seconds", "20", "--save", str(saved), "--json")) == 130
    assert "interrupted" in capsys.readouterr().err
    assert load_policy(saved).metadata["learning_time_s"] == pytest.approx(2.0, abs=0.04)


# --------------------------------------------------------------------------- issue 27, item 6
def test_every_run_records_its_platform_outside_its_id(tmp_path: Path) -> None:
    import mujoco
    import numba
    import numpy as np

    tasks, _ = plan([_tiny(tmp_path, seeds=1, minutes=0.05)], "default")
    out = tmp_path / "out"
    run_sweep(tasks, out, LocalBackend(1), progress=False)
    want = {"mujoco": mujoco.__version__, "numpy": np.__version__, "numba": numba.__version__}
    run = tasks[0].run_id
    for name in ("task.json", "summary.json"):
        recorded = json.loads((out / "runs" / run / name).read_text())["platform"]
        assert recorded == want | {"cpu": recorded["cpu"]} and recorded["cpu"]
    assert "platform" not in json.dumps(tasks[0].to_dict())  # nor in what the run id hashes


def test_runs_of_another_physics_version_are_not_adopted_unless_asked(tmp_path: Path) -> None:
    from metawalker.io.store import OtherPhysicsError, sha256_file

    cfg = _tiny(tmp_path, seeds=1, minutes=0.05)
    tasks, _ = plan([cfg], "default")
    out = tmp_path / "out"
    run_sweep(tasks, out, LocalBackend(1), progress=False)
    folder = out / "runs" / tasks[0].run_id
    task = json.loads((folder / "task.json").read_text())
    task["platform"]["mujoco"] = "4.2.0"
    (folder / "task.json").write_text(json.dumps(task))
    record = json.loads((folder / FILES).read_text())
    record["task.json"] = {
        "size": (folder / "task.json").stat().st_size,
        "sha256": sha256_file(folder / "task.json"),
    }
    (folder / FILES).write_text(json.dumps(record))
    with pytest.raises(OtherPhysicsError, match=r"1 with MuJoCo 4\.2\.0, and this is MuJoCo"):
        run_sweep(tasks, out, LocalBackend(1), progress=False)
    r = subprocess.run(_sweep_cmd(cfg, out), capture_output=True, text=True, env=ENV)
    assert r.returncode == 2 and "--allow-other-physics" in r.stderr
    outcome = run_sweep(tasks, out, LocalBackend(1), progress=False, other_physics=True)
    assert outcome.skipped == [tasks[0].run_id]
