"""The report's "Beyond the paper": the heights study of a preset experiment, read from its kept files.

A synthetic results folder: one robustness experiment learning with a preset, five learned
walkers and Meta's PD, with the heights study's files written by hand, so that every number
of the section is known and nothing is walked.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import pytest

from metawalker.cli import main
from metawalker.control.gains import PDGains
from metawalker.experiments.heights import HeightsSettings, heights_folder, pd_key
from metawalker.pipeline import pending_heights
from metawalker.report import beyond
from metawalker.report.build import build_report
from metawalker.report.stats import wilson_interval

SEEDS = 5
FLOORS = 4
ROBUST = PDGains(40.0, 2.0, 0.7)
META = PDGains()


def _walks(footsteps: list[int]) -> list[dict]:
    return [
        {
            "footsteps": f,
            "ended_by": "footsteps" if f >= 16 else "fall",
            "hip_speed_mps": 0.5,
            "cost_of_transport": 0.1,
        }
        for f in footsteps
    ]


def _record(height: float, footsteps: list[int], **extra) -> dict:
    successes = sum(f >= 16 for f in footsteps)
    return {
        "height_cm": height,
        "floors": len(footsteps),
        "eval_seed": 1000,
        "successes": successes,
        "success_rate": successes / len(footsteps),
        "runs": _walks(footsteps),
        **extra,
    }


def _write(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def _folder(root: Path, preset: str | None = "residual_robust") -> tuple[Path, dict[int, str]]:
    """Five walkers learned on 1 cm; the study: 1 and 2 cm (1.5 cm lacks seed 4), and 1 cm capped at 32."""
    walkers = {s: f"tiles1-walk-s{s}-{s:010x}" for s in range(SEEDS)}
    pd_run = "pd-tiles1-0000000000"
    run = {"control_hz": 25.0} | ({"preset": preset} if preset else {})
    manifest = {
        "mode": "default",
        "experiments": [
            {
                "name": "screen",
                "kind": "robustness",
                "sections": ["robustness"],
                "description": "a preset on 1 cm tiles",
                "file": "screen.toml",
                "config_text": "[experiment]\nname = 'screen'\n",
                "experiment": {"name": "screen", "kind": "robustness", "heights_cm": [1.0]},
                "run": run,
                "run_ids": [*walkers.values(), pd_run],
            }
        ],
    }
    _write(root / "manifest.json", manifest)
    digests = {}
    for seed, run_id in walkers.items():
        folder = root / "runs" / run_id
        config = {"seed": seed, "problem": "walk", "max_footsteps": 16}
        _write(folder / "task.json", {"run_id": run_id, "kind": "learn_eval", "config": config, "params": {}})
        _write(folder / "evaluation.json", _record(1.0, [16] * FLOORS))
        (folder / "policy.npz").write_bytes(f"policy {seed}".encode())
        digests[seed] = hashlib.sha256(f"policy {seed}".encode()).hexdigest()
    config = {"seed": 0, "problem": "walk", "max_footsteps": 16}
    _write(root / "runs" / pd_run / "task.json", {"run_id": pd_run, "kind": "pd_eval", "config": config})
    _write(root / "runs" / pd_run / "evaluation.json", _record(1.0, [16, 16, 3, 3]))

    study = heights_folder(root, FLOORS, 1000)
    # 1 cm: every walker walks all 4 floors, Meta's PD 2, the robust PD all; 2 cm: walkers 3 of 4
    # (seed 0 all 4), Meta's PD none, the robust PD all.
    for seed, run_id in walkers.items():
        two = [16] * FLOORS if seed == 0 else [16, 16, 16, 5]
        for h, steps in ((1.0, [16] * FLOORS), (2.0, two), (1.5, [16] * FLOORS)):
            if h == 1.5 and seed == 4:
                continue
            extra = {"controller": f"seed{seed}", "policy_sha256": digests[seed], "max_footsteps": 16}
            _write(study / f"{run_id}-{h:g}cm.json", _record(h, steps, **extra))
    for g, by_height in (
        (META, {1.0: [16, 16, 3, 3], 2.0: [2] * 4, 1.5: [4] * 4}),
        (ROBUST, {1.0: [16] * 4, 2.0: [16] * 4}),
    ):
        for h, steps in by_height.items():
            extra = {"controller": pd_key(g), "policy_sha256": None, "max_footsteps": 16}
            _write(study / f"{pd_key(g)}-{h:g}cm.json", _record(h, steps, **extra, gains=[*vars(g).values()]))
    capped = heights_folder(root, FLOORS, 1000, 32)
    for seed, run_id in walkers.items():
        extra = {"controller": f"seed{seed}", "policy_sha256": digests[seed], "max_footsteps": 32}
        _write(capped / f"{run_id}-1cm.json", _record(1.0, [32, 32, 10, 32], **extra))
    extra = {"controller": pd_key(META), "policy_sha256": None, "max_footsteps": 32}
    _write(capped / f"{pd_key(META)}-1cm.json", _record(1.0, [5] * 4, **extra))
    return root, walkers


def test_the_section_shows_the_kept_study_with_its_intervals_and_verdicts(tmp_path: Path) -> None:
    out, _ = _folder(tmp_path)
    text = build_report(out).read_text()
    section = text[text.index("## Beyond the paper") :]
    assert "### screen: preset `residual_robust`, learned on 1 cm tiles" in section
    assert f"learned: mean success, {SEEDS} seeds x {FLOORS} floors" in section
    meta = wilson_interval(2, 4)
    one = next(line for line in section.splitlines() if line.startswith("| 1 |"))
    cells = [c.strip() for c in one.strip("|").split("|")]
    # height, learned, per seed, Meta's PD, robust PD, learned - Meta's PD, learned - robust PD
    assert cells[1] == "1.000 [1.000, 1.000]" and cells[2] == "1.000-1.000"
    assert cells[3] == f"0.500 [{meta.low:.3f}, {meta.high:.3f}]"
    assert cells[6] == "+0.000 [+0.000, +0.000]: level"
    two = next(line for line in section.splitlines() if line.startswith("| 2 |"))
    cells = [c.strip() for c in two.strip("|").split("|")]
    assert cells[1].startswith("0.800 ") and cells[2] == "0.750-1.000"
    assert cells[5].startswith("+0.800 [+") and cells[5].endswith(": better")  # Meta's PD walks none
    # 3 of 4 floors drawn without the fourth leave the walkers level with the robust PD: high 0
    assert cells[6].startswith("-0.200 [-") and cells[6].endswith(", +0.000]: level")
    assert "| 1.5 |" not in section  # seed 4 has no outcomes there
    assert "Not walked yet at 1.5 cm in `heights-floors4-seed1000/`" in section
    assert "--heights 1.5 --floors 4 --pd 40,2,0.7`" in section
    assert (out / "report" / "beyond_heights.png").stat().st_size > 0
    # Beyond 16 footsteps: each walker 106 footsteps for one fall, Meta's PD 5 for each of its 4.
    fp = next(line for line in section.splitlines() if line.startswith("| 1 | learned, 5 seeds"))
    assert fp.split("|")[3].strip().startswith("106 [")
    pd_fp = next(line for line in section.splitlines() if line.startswith("| 1 | Meta's PD"))
    assert "| 5.0 [5.0, 5.0] |" in pd_fp and pd_fp.rstrip(" |").endswith("better")
    results = json.loads((out / "report" / "results.json").read_text())
    studies = results["experiments"]["screen"]["beyond_heights"]
    assert [(s["max_footsteps"], s["missing_heights_cm"]) for s in studies] == [(16, [1.5]), (32, [])]
    assert [r["height_cm"] for r in studies[0]["rows"]] == [1.0, 2.0]


def test_kept_study_rows_are_the_study_rows(tmp_path: Path) -> None:
    out, walkers = _folder(tmp_path)
    settings = HeightsSettings((1.0, 2.0), floors=FLOORS, pds=(ROBUST,))
    (study,) = [s for s in beyond.kept_studies(out, "screen", walkers) if s.settings.cap == 16]
    assert study.settings.heights_cm == (1.0, 1.5, 2.0) and study.settings.pds == (ROBUST,)
    assert beyond.kept_study(out, "screen", walkers, settings).rows == study.rows
    row = study.rows[1]
    assert row["learned_per_seed"] == [1.0, 0.75, 0.75, 0.75, 0.75]
    assert row[pd_key(META)][0] == 0.0 and row[f"learned_minus_{pd_key(META)}"][0] == pytest.approx(0.8)


def test_what_the_report_options_would_walk(tmp_path: Path) -> None:
    out, walkers = _folder(tmp_path)
    done = HeightsSettings((1.0, 2.0), floors=FLOORS, pds=(ROBUST,))
    assert pending_heights(out, done) == []
    more = HeightsSettings((1.0, 1.5), floors=FLOORS, pds=(ROBUST,))
    missing = sorted(job.path.name for job in pending_heights(out, more))
    assert missing == sorted([f"{walkers[4]}-1.5cm.json", f"{pd_key(ROBUST)}-1.5cm.json"])
    with pytest.raises(ValueError, match="--experiment other"):
        pending_heights(out, HeightsSettings((1.0,), floors=FLOORS, experiments=("other",)))


def test_an_experiment_without_a_preset_has_no_such_section(tmp_path: Path) -> None:
    out, _ = _folder(tmp_path, preset=None)
    assert "Beyond the paper" not in build_report(out).read_text()
    with pytest.raises(ValueError, match="no finished learned runs"):
        pending_heights(out, HeightsSettings((1.0,), floors=FLOORS))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--floors", "3"], "--floors need --heights"),
        (["--heights", "6"], "--heights must be in (0, 5]"),
        (["--heights", "1", "--max-footsteps", "8"], "--max-footsteps must be in [16, 1000]"),
        (["--heights", "1", "--pd", "1,2"], "--pd takes KP,KD,REF"),
    ],
)
def test_report_refuses_bad_study_options(tmp_path: Path, capsys, args: list[str], message: str) -> None:
    out, _ = _folder(tmp_path)
    assert main(["report", str(out), *args]) == 2
    assert message in capsys.readouterr().err
    assert not (out / "report" / "report.md").exists()


def test_first_passage_counts_censored_walks_and_falls() -> None:
    import numpy as np

    # Walks of 10 and 30 footsteps that fell, one capped at 40 (censored): 80 footsteps, 2 falls.
    est, low, high = beyond.first_passage(np.array([[10, 30, 40]]), np.array([[True, True, False]]))
    assert est == 40.0 and low <= est <= high
    assert beyond.first_passage(np.array([[40, 40]]), np.array([[False, False]]))[0] == math.inf
