"""The analysis scripts under scripts/ on real runs."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_compare_robustness_pairs_the_seeds(tmp_path: Path) -> None:
    """Two robustness experiments of one seed each: the change is the difference of their success."""
    from metawalker.experiments.backends import LocalBackend
    from metawalker.pipeline import run_experiments

    files = []
    for name, minutes in (("base", 0.2), ("change", 0.3)):
        path = tmp_path / f"{name}.toml"
        path.write_text(
            f'[experiment]\nname = "{name}"\nkind = "robustness"\nproblems = ["walk"]\nseeds = 1\n'
            f"minutes = {minutes}\nheights_cm = [1.0]\neval_floors = 2\n"
        )
        files.append(path)
    out = tmp_path / "out"
    outcome, _ = run_experiments(files, "default", out, LocalBackend(2), progress=False)
    assert not outcome.failed
    results = json.loads((out / "report" / "results.json").read_text())
    rate = {n: results["experiments"][n]["robustness"]["rows"][0]["learned"][0] for n in ("base", "change")}
    run = subprocess.run(
        [sys.executable, str(SCRIPTS / "compare_robustness.py"), str(out), "--baseline", "base"],
        capture_output=True,
        text=True,
        check=True,
    )
    base_line, change_line = run.stdout.splitlines()
    assert base_line.startswith("base, 1 cm: 1 seeds") and "against" not in base_line
    diff = rate["change"] - rate["base"]
    assert change_line.endswith(f"against base on 1 seeds: {diff:+.3f} [{diff:+.3f}, {diff:+.3f}]")
    bad = subprocess.run(
        [sys.executable, str(SCRIPTS / "compare_robustness.py"), str(out), "--baseline", "other"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "no robustness experiment 'other'" in bad.stderr
