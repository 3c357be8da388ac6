"""Robustness evaluations on fixed floors: pinned outcomes of Meta's PD, and tests on more floors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from metawalker.control.pd import PDController
from metawalker.experiments.floors import (
    FloorsMismatchError,
    kept_outcomes,
    retest,
    retest_and_keep,
)
from metawalker.experiments.tasks import Task, evaluate_on_floors, execute_task
from metawalker.runs import RunConfig


# Meta's PD on the first 20 floors of evaluation seed 1000 (the robustness experiment's), on the
# converged model: docs/results.md, "Robustness: random tile floors" (20/20, 16/20, 6/20, 2/20).
@pytest.mark.parametrize(("height_cm", "walks"), [(0.5, 20), (1.0, 16), (1.5, 6), (2.0, 2)])
def test_meta_pd_walks_the_documented_share_of_the_evaluation_floors(height_cm: float, walks: int) -> None:
    ev = evaluate_on_floors(PDController(), RunConfig(), height_cm / 100.0, 20, 1000)
    assert ev["successes"] == walks


@pytest.mark.slow
def test_meta_pd_walks_177_of_200_floors_at_1_cm() -> None:
    """docs/results.md, "Uneven floors: 200 evaluation floors": 177/200 [0.833, 0.922]."""
    assert evaluate_on_floors(PDController(), RunConfig(), 0.01, 200, 1000)["successes"] == 177


def _pd_run(out: Path) -> str:
    cfg = RunConfig(problem="walk", seed=0, minutes=1.0, terrain="tiles:1")
    task = Task("pd_eval", cfg, {"height_cm": 1.0, "eval_floors": 3, "eval_seed": 1000}, label="pd-tiles1")
    execute_task(task, out / "runs" / task.run_id)
    return task.run_id


def test_a_retest_repeats_the_runs_own_floors_first_and_is_kept(tmp_path: Path) -> None:
    rid = _pd_run(tmp_path)
    own = json.loads((tmp_path / "runs" / rid / "evaluation.json").read_text())
    assert kept_outcomes(tmp_path, rid, 5) is None
    more = retest_and_keep(tmp_path, rid, 5)
    assert more["floors"] == 5 and more["runs"][:3] == own["runs"] and more["policy_sha256"] is None
    assert kept_outcomes(tmp_path, rid, 5) == more
    assert (tmp_path / "floors5-seed1000" / f"{rid}.json").is_file()
    with pytest.raises(ValueError, match="fewer than the 3"):
        retest(tmp_path / "runs" / rid, 2)


def test_a_retest_refuses_a_run_whose_own_floors_it_does_not_repeat(tmp_path: Path) -> None:
    rid = _pd_run(tmp_path)
    retest_and_keep(tmp_path, rid, 4)
    path = tmp_path / "runs" / rid / "evaluation.json"
    edited = json.loads(path.read_text())
    edited["runs"][0]["footsteps"] += 1  # as if another model or version had made the run
    path.write_text(json.dumps(edited))
    assert kept_outcomes(tmp_path, rid, 4) is None  # stale: no longer repeats the run
    with pytest.raises(FloorsMismatchError, match="another model or version"):
        retest_and_keep(tmp_path, rid, 4)


def test_a_damaged_kept_file_is_stale_and_tested_again(tmp_path: Path) -> None:
    rid = _pd_run(tmp_path)
    kept = retest_and_keep(tmp_path, rid, 5)
    path = tmp_path / "floors5-seed1000" / f"{rid}.json"
    for damage in (
        lambda d: d["runs"].pop(),  # fewer outcomes than floors
        lambda d: d["runs"][4].pop("footsteps"),
        lambda d: d.update(floors=6),
    ):
        data = json.loads(json.dumps(kept))
        damage(data)
        path.write_text(json.dumps(data))
        assert kept_outcomes(tmp_path, rid, 5) is None
    path.write_text("{not json")
    assert kept_outcomes(tmp_path, rid, 5) is None
    assert retest_and_keep(tmp_path, rid, 5) == kept  # mended
