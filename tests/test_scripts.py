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
