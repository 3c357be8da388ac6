"""The analysis scripts under scripts/ on real runs."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import results_folders
from metawalker.control.gains import PDGains
from metawalker.experiments.heights import HeightsSettings
from metawalker.report.analysis import manifest_experiments
from metawalker.report.beyond import kept_study, learned_walkers

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_value_vs_return_walks_as_the_final_test_run(learned_policy_file: Path) -> None:
    """The script's greedy walk is the run's final test run: its footsteps and its return."""
    w = _script("value_vs_return").walk(learned_policy_file)
    with (learned_policy_file.parent / "curve.csv").open() as fh:
        last = list(csv.DictReader(fh))[-1]
    assert w["footsteps"] == int(last["footsteps"]) == 16
    assert w["return_after"][0] == pytest.approx(float(last["return"]), rel=1e-9, abs=1e-6)
    assert w["footsteps_before"][0] == 0 and w["footsteps_before"][-1] == 15
    assert len(w["q"]) == len(w["return_after"]) == len(w["footsteps_before"])


def test_value_vs_return_command_line(learned_policy_file: Path, tmp_path: Path) -> None:
    run = subprocess.run(
        [sys.executable, str(SCRIPTS / "value_vs_return.py"), "--json", str(learned_policy_file.parent)],
        capture_output=True,
        text=True,
        check=True,
    )
    (row,) = [json.loads(line) for line in run.stdout.splitlines()]
    assert row["footsteps"] == 16 and len(row["overestimation_by_footsteps"]) == 4
    bad = subprocess.run(
        [sys.executable, str(SCRIPTS / "value_vs_return.py"), str(tmp_path / "none.npz")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "no such policy file" in bad.stderr
    (tmp_path / "junk.npz").write_bytes(b"not a policy")
    junk = subprocess.run(
        [sys.executable, str(SCRIPTS / "value_vs_return.py"), str(tmp_path / "junk.npz")],
        capture_output=True,
        text=True,
    )
    assert junk.returncode == 2 and "not a readable policy file" in junk.stderr


@pytest.fixture(scope="module")
def two_robustness_experiments(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A results folder with two robustness experiments of one seed each, 2 evaluation floors."""
    return results_folders.two_robustness_experiments(tmp_path_factory.mktemp("robustness"))


def test_more_floors_repeats_the_evaluation_and_adds_floors(two_robustness_experiments: Path) -> None:
    out = two_robustness_experiments
    cmd = [sys.executable, str(SCRIPTS / "more_floors.py"), str(out), "--floors", "3", "--json"]
    run = subprocess.run([*cmd, "--baseline", "base"], capture_output=True, text=True, check=True)
    rows = {r["experiment"]: r for r in map(json.loads, run.stdout.splitlines())}
    assert set(rows) == {"base", "change"} and rows["base"]["floors"] == 3
    assert "against_baseline" in rows["change"] and "against_baseline" not in rows["base"]
    kept = results_folders.kept_on_three_floors(out)
    pd = json.loads(next(p for p in kept if p.name.startswith("pd-")).read_text())
    assert rows["base"]["pd"][0] == pytest.approx(pd["success_rate"])
    assert all(json.loads(p.read_text())["policy_sha256"] for p in kept if not p.name.startswith("pd-"))
    # A second call tests nothing again and prints the same.
    again = subprocess.run([*cmd, "--baseline", "base"], capture_output=True, text=True, check=True)
    assert again.stdout == run.stdout and "testing" not in again.stderr
    # A kept file that no longer repeats the run's own floors is stale: tested again, and mended.
    stale = json.loads(kept[0].read_text())
    stale["runs"][0]["footsteps"] += 1
    kept[0].write_text(json.dumps(stale))
    mended = subprocess.run([*cmd, "--baseline", "base"], capture_output=True, text=True, check=True)
    assert "testing 1 controllers" in mended.stderr and mended.stdout == run.stdout
    few = subprocess.run([*cmd[:3], "--floors", "1"], capture_output=True, text=True)
    assert few.returncode == 2 and "fewer than the 2 floors" in few.stderr
    bad = subprocess.run([*cmd, "--experiments", "other"], capture_output=True, text=True)
    assert bad.returncode == 2 and "no robustness experiment 'other'" in bad.stderr
    none = subprocess.run([*cmd, "--heights", "0.5"], capture_output=True, text=True)
    assert none.returncode == 2 and "no finished robustness runs to test" in none.stderr


def test_beyond_heights_walks_every_controller_on_the_same_floors(
    two_robustness_experiments: Path, tmp_path: Path
) -> None:
    """The learned walker at its own height repeats its evaluation; at another height, and Meta's PD
    with other gains, walk the same floors; a cap past 16 footsteps gives the first-passage time."""
    out = two_robustness_experiments
    cmd = [sys.executable, str(SCRIPTS / "beyond_heights.py"), str(out), "--experiment", "base"]
    cmd += ["--floors", "2", "--heights", "1", "0.5", "--pd", "40,2,0.7", "--out", str(tmp_path / "h.jsonl")]
    subprocess.run([*cmd, "--plot", str(tmp_path / "h.png")], capture_output=True, text=True, check=True)
    rows = [json.loads(line) for line in (tmp_path / "h.jsonl").read_text().splitlines()]
    assert [r["height_cm"] for r in rows] == [1.0, 0.5] and (tmp_path / "h.png").stat().st_size > 0
    results = json.loads((out / "report" / "results.json").read_text())
    own = results["experiments"]["base"]["robustness"]["rows"][0]
    assert rows[0]["learned"][0] == pytest.approx(own["learned_mean"])  # its own 2 floors at 1 cm
    assert rows[0]["pd_20_3_0.6"][0] == pytest.approx(own["pd"])
    assert set(rows[1]) >= {"pd_40_2_0.7", "learned_minus_pd_40_2_0.7"}
    # The report reads the same kept files into the same rows, walking nothing.
    settings = HeightsSettings((1.0, 0.5), floors=2, pds=(PDGains(40.0, 2.0, 0.7),))
    (base,) = manifest_experiments(out, "robustness", ["base"])
    study = kept_study(out, "base", learned_walkers(out, base), settings)
    assert study.missing == [] and study.rows == rows
    capped = subprocess.run([*cmd, "--max-footsteps", "24"], capture_output=True, text=True, check=True)
    row = json.loads((tmp_path / "h.jsonl").read_text().splitlines()[0])
    assert row["max_footsteps"] == 24 and "to a fall" in capped.stdout
    est, low, high = row["pd_20_3_0.6_mfpt"]
    assert est > 0 and low <= est <= high
    bad = subprocess.run([*cmd, "--max-footsteps", "3"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--max-footsteps" in bad.stderr
