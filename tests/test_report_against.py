"""The report's "Against the baseline" section (``metawalker report DIR --baseline NAME``) on real runs."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import results_folders
from metawalker.cli import main
from metawalker.report.against import AgainstSettings, window_changes, window_rows


def _report(out: Path, *options: str) -> tuple[int, dict]:
    code = main(["report", str(out), "--workers", "1", *options])
    return code, json.loads((out / "report" / "results.json").read_text())


@pytest.fixture(scope="module")
def two_robustness_experiments(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A results folder with two robustness experiments of one seed each, 2 evaluation floors."""
    return results_folders.two_robustness_experiments(tmp_path_factory.mktemp("robustness"))


def test_robustness_experiments_are_paired_over_their_seeds(two_robustness_experiments: Path) -> None:
    """One seed each: the change is the difference of their success on the same floors."""
    out = two_robustness_experiments
    code, results = _report(out, "--baseline", "base")
    assert code == 0
    rate = {n: results["experiments"][n]["robustness"]["rows"][0]["learned"][0] for n in ("base", "change")}
    rows = {r["experiment"]: r for r in results["against_baseline"]["robustness"]}
    assert {r["judged_on"] for r in results["against_baseline"]["robustness"]} == {"own"}
    assert results["against_baseline"]["baseline"] == "base"
    assert rows["base"]["learned"][0] == rate["base"] and "against_baseline" not in rows["base"]
    diff = rate["change"] - rate["base"]
    assert rows["change"]["against_baseline"] == pytest.approx([diff, diff, diff])
    assert rows["change"]["floors"] == 2 and rows["change"]["paired_seeds"] == 1
    text = (out / "report" / "report.md").read_text()
    assert "## Against the baseline: base" in text and "(the baseline)" in text


def test_verdict_floors_test_every_walker_again_and_the_pairing_uses_them(
    two_robustness_experiments: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = two_robustness_experiments
    code, results = _report(out, "--baseline", "base", "--verdict-floors", "3")
    assert code == 0
    kept = results_folders.kept_on_three_floors(out)
    table = results["against_baseline"]["robustness"]
    own = {r["experiment"]: r for r in table if r["judged_on"] == "own"}
    rows = {r["experiment"]: r for r in table if r["judged_on"] == "verdict"}
    assert own["base"]["floors"] == 2 and own["change"]["paired_floors"] == 2  # the runs' own, still
    assert rows["base"]["floors"] == 3 and rows["change"]["floors"] == 3
    assert rows["change"]["paired_floors"] == 3
    manifest = json.loads((out / "manifest.json").read_text())
    (base_ids,) = [e["run_ids"] for e in manifest["experiments"] if e["name"] == "base"]
    (walker,) = [p for p in kept if p.stem in base_ids and (out / "runs" / p.stem / "policy.npz").is_file()]
    success = np.mean([r["footsteps"] >= 16 for r in json.loads(walker.read_text())["runs"]])
    assert rows["base"]["learned"][0] == pytest.approx(success)
    robustness = results["experiments"]["change"]["robustness"]["rows"][0]
    assert robustness["verdict_floors"] is not None  # the robustness section judges on them too
    capsys.readouterr()
    assert main(["report", str(out), "--verdict-floors", "1"]) == 2
    assert "more than" in capsys.readouterr().err


def test_a_baseline_that_is_not_in_the_folder_is_a_one_line_error(
    two_robustness_experiments: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(two_robustness_experiments), "--baseline", "other"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--baseline other: no such experiment" in err
    assert main(["report", str(two_robustness_experiments), "--windows", "0-10", "20-30"]) == 2
    assert "--windows needs --baseline" in capsys.readouterr().err
    options = ["--baseline", "base", "--windows", "0-10", "20-30"]
    assert main(["report", str(two_robustness_experiments), *options]) == 2
    assert "--windows: compare learning experiments" in capsys.readouterr().err
    assert (
        main(["report", str(two_robustness_experiments), "--baseline", "base", "--windows", "9-5", "9-10"])
        == 2
    )
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--windows 9-5: needs 0 <= FROM < TO" in err
    # A wrong baseline is told before any controller is tested on more floors.
    options = ["--baseline", "other", "--verdict-floors", "5"]
    assert main(["report", str(two_robustness_experiments), *options]) == 2
    assert not (two_robustness_experiments / "floors5-seed1000").exists()
    assert main(["report", str(two_robustness_experiments), "--verdict-floors", "10001"]) == 2
    assert "--verdict-floors must be in [1, 10000]" in capsys.readouterr().err


def test_first_walks_count_a_seed_that_never_walked_as_its_run(tmp_path: Path) -> None:
    rest = 'kind = "learning"\nseeds = [31, 0]\nminutes = 1.5\n[run]\nwalk_footstep_reward = {}\n'
    out = results_folders.swept(tmp_path, {"base": rest.format(10.0), "more": rest.format(50.0)})
    code, results = _report(out, "--baseline", "base", "--windows", "0-0.7", "0.7-1.5")
    assert code == 0
    rows = {r["experiment"]: r for r in results["against_baseline"]["learning_speed"]}
    run_ids = {
        e["name"]: e["run_ids"] for e in json.loads((out / "manifest.json").read_text())["experiments"]
    }
    for name, row in rows.items():
        summaries = [json.loads((out / "runs" / rid / "summary.json").read_text()) for rid in run_ids[name]]
        minutes = [s["first_walk_minutes"] or s["learning_time_min"] for s in summaries]
        assert row["seeds"] == 2 and row["walked"] == sum(
            s["first_walk_minutes"] is not None for s in summaries
        )
        assert row["median"][0] == pytest.approx(float(np.median(minutes)))
    assert "against_baseline" not in rows["base"] and rows["more"]["paired_seeds"] == 2
    assert rows["more"]["walked_first"] + rows["more"]["walked_later"] <= 2
    assert {r["measure"] for r in results["against_baseline"]["windows"]} == {
        "speed [m/s]",
        "CoT",
        "m per footstep",
        "walking test return",
    }
    text = (tmp_path / "out" / "report" / "report.md").read_text()
    assert (
        "### Minutes to the first walk" in text
        and "### Over learning time: minutes 0-0.7 and 0.7-1.5" in text
    )


def _run(seed: int, speeds: list[tuple[float, float]]) -> SimpleNamespace:
    """A learning run whose 16-footstep test runs have these (minute, hip speed) values, 16 s each."""
    rows = [
        {
            "learning_time_min": t,
            "footsteps": 16,
            "hip_speed_mps": v,
            "cost_of_transport": 0.1,
            "test_time_s": 16.0,
            "return": 100.0 * v,
        }
        for t, v in speeds
    ]
    return SimpleNamespace(seed=seed, curve=rows, kind="learn", problem="speed", max_footsteps=16)


def test_a_change_over_learning_time_is_set_against_the_baselines_paired_over_seeds() -> None:
    windows = ((0.0, 10.0), (20.0, 30.0))
    base = [_run(0, [(5, 0.50), (25, 0.45)]), _run(1, [(5, 0.60), (25, 0.54)]), _run(2, [(5, 0.5)])]
    change = [
        _run(0, [(5, 0.50), (25, 0.50)]),
        _run(1, [(5, 0.60), (25, 0.57)]),
        _run(3, [(5, 0.5), (25, 0.5)]),
    ]
    got = window_changes(base, windows)
    assert set(got) == {0, 1}  # seed 2 does not walk in the second window
    assert got[0]["speed"] == pytest.approx(-0.10) and got[1]["speed"] == pytest.approx(-0.10)
    assert got[0]["step_m"] == pytest.approx(-0.10) and got[0]["cot"] == pytest.approx(0.0)
    rows = window_rows({"base": base, "change": change}, "base", windows)
    speed = next(r for r in rows if r["experiment"] == "change" and r["measure"] == "speed [m/s]")
    # seeds 0 and 1 only: +10 and +5 percentage points less drift, the interval spanning both
    assert speed["paired_seeds"] == 2
    assert speed["against_baseline"] == pytest.approx([0.075, 0.05, 0.10])
    assert speed["seeds"] == 3 and speed["change"][0] == pytest.approx((0.0 - 0.05 + 0.0) / 3)


def test_a_first_window_of_zero_has_no_relative_change() -> None:
    windows = ((0.0, 10.0), (20.0, 30.0))
    run = _run(0, [(5, 0.5), (25, 0.5)])
    run.curve[0]["return"] = 0.0
    got = window_changes([run], windows)
    assert "return" not in got[0] and got[0]["speed"] == pytest.approx(0.0)


def test_windows_must_be_ordered() -> None:
    with pytest.raises(ValueError, match="needs 0 <= FROM < TO"):
        AgainstSettings("base", ((10.0, 5.0), (20.0, 30.0)))
