"""A curriculum of tile heights: a robustness experiment's runs learn lower tiles first.

The plan must start each run on the curriculum's first height and switch the floor
at each stage's end, the experiment's own height last; a run must learn on those
floors in turn; what cannot be a curriculum is refused with the key named.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from metawalker.configtools import ConfigError
from metawalker.experiments.config import load_experiment
from metawalker.experiments.plan import tasks_for
from metawalker.experiments.tasks import execute_task

BASE = """
[experiment]
name = "curriculum"
kind = "robustness"
problems = ["walk"]
seeds = 2
minutes = {minutes}
heights_cm = [2.0]
eval_floors = 2
curriculum_cm = [1.0, 1.5]
curriculum_minutes = {stage}

[run]
control_hz = 25.0
"""


def _file(tmp_path: Path, minutes: float = 60.0, stage: float = 20.0) -> Path:
    path = tmp_path / "curriculum.toml"
    path.write_text(BASE.format(minutes=minutes, stage=stage))
    return path


def test_the_plan_learns_the_curriculum_then_the_experiments_height(tmp_path: Path) -> None:
    tasks = tasks_for(load_experiment(_file(tmp_path)))
    learned = [t for t in tasks if t.kind == "learn_eval"]
    assert [t.config.seed for t in learned] == [0, 1]
    for t in learned:
        s = t.config.seed
        assert t.config.terrain == f"tiles:1:{s}"
        assert [(c.at_minutes, c.terrain) for c in t.config.terrain_changes] == [
            (20.0, f"tiles:1.5:{s}"),
            (40.0, f"tiles:2:{s}"),
        ]
        assert t.params["height_cm"] == 2.0  # tested at the experiment's height
    pd = [t for t in tasks if t.kind == "pd_eval"]
    assert len(pd) == 1 and pd[0].config.terrain == "tiles:2"


@pytest.mark.parametrize(
    ("stage", "match"),
    [
        (20.1, r"curriculum_minutes: must be in \(0, 20\]"),
        (0.0, r"curriculum_minutes: must be in \(0, 100000\] min"),
        (20.0, None),
    ],
)
def test_a_curriculum_too_long_for_its_run_is_refused(
    tmp_path: Path, stage: float, match: str | None
) -> None:
    path = _file(tmp_path, 60.0, stage)
    if match is None:
        load_experiment(path)
        return
    with pytest.raises(ConfigError, match=match):
        load_experiment(path)


def test_only_a_robustness_experiment_takes_a_curriculum(tmp_path: Path) -> None:
    path = tmp_path / "learning.toml"
    path.write_text('[experiment]\nname = "x"\nkind = "learning"\ncurriculum_cm = [1.0]\n')
    with pytest.raises(ConfigError, match="curriculum_cm: only a robustness experiment"):
        load_experiment(path)


def test_a_run_learns_on_each_height_in_turn(tmp_path: Path) -> None:
    task = next(t for t in tasks_for(load_experiment(_file(tmp_path, 3.0, 1.0))) if t.kind == "learn_eval")
    execute_task(task, tmp_path / "run")
    with (tmp_path / "run" / "curve.csv").open() as f:
        terrains = [row["terrain"] for row in csv.DictReader(f)]
    seen = list(dict.fromkeys(terrains))
    assert seen == ["tiles:1:0", "tiles:1.5:0", "tiles:2:0"], terrains
