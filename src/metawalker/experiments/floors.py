"""Robustness runs tested again on more evaluation floors, without learning again.

A robustness run tests its controller (a learned walker's final policy, or
Meta's PD) on the experiment's ``eval_floors`` fixed random floors as part of
the run (``evaluation.json``; the floors are part of its run id). Twenty floors
give a success rate an interval of about +-0.17, too wide to decide "slightly
better than the PD". An experiment's ``verdict_floors = N`` has the same
controllers tested again after the sweep on the first N floors of the same
evaluation seed: the run's own floors come first, and their outcomes must
repeat ``evaluation.json`` outcome for outcome (else the folder was made by
another model or version, and the test is refused). The outcomes are kept in
``OUT/floors<N>-seed<S>/<run_id>.json`` with the policy file's SHA-256, so
each controller is tested once; the report judges on them.
``metawalker report DIR --verdict-floors N`` does the same for every robustness experiment of a
folder (``scripts/more_floors.py`` too, with PDs of other gains, as a study).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from metawalker import __version__
from metawalker.experiments.tasks import Task, evaluate_on_floors, evaluated_controller, floors_result
from metawalker.experiments.transfer import file_sha256
from metawalker.io.files import read_json, write_json_atomic


class FloorsMismatchError(RuntimeError):
    """A controller's first floors do not repeat the outcomes its run recorded."""


def verdict_floors_of(experiment: dict[str, Any], floors: int = 0) -> int:
    """A manifest entry's ``verdict_floors`` (0 when it is not a robustness experiment or an older
    manifest has no such key); ``floors`` instead, when given, for every robustness experiment
    (``metawalker report --verdict-floors``; :func:`check_verdict_floors` first)."""
    if experiment.get("kind") != "robustness":
        return 0
    return floors or int((experiment.get("experiment") or {}).get("verdict_floors", 0) or 0)


def check_verdict_floors(experiments: list[dict[str, Any]], floors: int) -> None:
    """Raise ``ValueError`` unless ``floors`` is more than every robustness experiment's
    ``eval_floors`` (the runs' own floors come first among the verdict floors)."""
    for e in experiments:
        if e.get("kind") != "robustness":
            continue
        own = int((e.get("experiment") or {}).get("eval_floors", 0) or 0)
        if floors and floors <= own:
            raise ValueError(
                f"--verdict-floors {floors}: must be more than the {own} evaluation floors of {e['name']!r} "
                "(its own floors come first)"
            )


def floors_path(out: Path, run_id: str, floors: int, eval_seed: int) -> Path:
    """Where a results folder keeps run ``run_id``'s outcomes on ``floors`` floors of ``eval_seed``."""
    return Path(out) / f"floors{floors}-seed{eval_seed}" / f"{run_id}.json"


def policy_digest(folder: Path, kind: str) -> str | None:
    """SHA-256 of a ``learn_eval`` run's policy file; ``None`` for Meta's PD (``pd_eval``)."""
    return file_sha256(Path(folder) / "policy.npz") if kind == "learn_eval" else None


def repeats_evaluation(new: dict[str, Any], old: dict[str, Any]) -> bool:
    """Whether the first floors of ``new`` give the footsteps of the run's own ``evaluation.json``."""
    n = len(old["runs"])
    return len(new["runs"]) >= n and [r["footsteps"] for r in new["runs"][:n]] == [
        r["footsteps"] for r in old["runs"]
    ]


def floor_outcomes(evaluation: dict[str, Any], max_footsteps: int) -> np.ndarray:
    """1.0 for each floor walked to ``max_footsteps`` footsteps, else 0.0 (in floor order)."""
    return np.array([r["footsteps"] >= max_footsteps for r in evaluation["runs"]], dtype=float)


def _run_files(folder: Path) -> tuple[Task, dict[str, Any]]:
    task = Task.from_dict(read_json(folder / "task.json"))
    if task.kind not in ("learn_eval", "pd_eval"):
        raise ValueError(f"{folder.name}: a {task.kind!r} run was not tested on floors")
    return task, read_json(folder / "evaluation.json")


def retest(folder: Path, floors: int) -> dict[str, Any]:
    """The controller of finished run ``folder`` on the first ``floors`` floors of its evaluation seed.

    The run's own floors are walked first and must repeat ``evaluation.json`` (else
    :class:`FloorsMismatchError`, before the rest are walked).
    """
    folder = Path(folder)
    task, old = _run_files(folder)
    n = len(old["runs"])
    if floors < n:
        raise ValueError(f"{floors} floors are fewer than the {n} {folder.name} was tested on")
    seed = int(task.params["eval_seed"])
    height_m = task.params["height_cm"] / 100.0
    controller = evaluated_controller(task, folder)
    own = evaluate_on_floors(controller, task.config, height_m, n, seed)
    if not repeats_evaluation(own, old):
        raise FloorsMismatchError(
            f"{folder.name}: its first {n} floors do not repeat the run's evaluation.json: the results "
            "folder was made by another model or version of metawalker; test it with that version"
        )
    rest = evaluate_on_floors(controller, task.config, height_m, floors, seed, start=n)
    runs = own["runs"] + rest["runs"]
    ev = floors_result(height_m, seed, runs, task.config.max_footsteps, task.config.motor_lag_ms)
    return {
        "run_id": task.run_id,
        "kind": task.kind,
        "seed": task.config.seed,
        "policy_sha256": policy_digest(folder, task.kind),
        "metawalker": __version__,
    } | ev


def _well_formed(kept: Any, floors: int, seed: int) -> bool:
    """Whether a kept file has the form :func:`retest` writes, for these floors."""
    runs = kept.get("runs") if isinstance(kept, dict) else None
    return (
        isinstance(runs, list)
        and len(runs) == floors
        and all(
            isinstance(r, dict)
            and isinstance(r.get("footsteps"), int)
            and not isinstance(r["footsteps"], bool)
            for r in runs
        )
        and kept.get("floors") == floors
        and kept.get("eval_seed") == seed
    )


def kept_outcomes(out: Path, run_id: str, floors: int) -> dict[str, Any] | None:
    """The kept outcomes of run ``run_id`` on ``floors`` floors, or ``None`` if missing or stale
    (another policy file, or first floors that no longer repeat the run's evaluation)."""
    folder = Path(out) / "runs" / run_id
    try:
        task, old = _run_files(folder)
        seed = int(task.params["eval_seed"])
        kept = read_json(floors_path(out, run_id, floors, seed))
        ok = (
            _well_formed(kept, floors, seed)
            and kept.get("policy_sha256", "") == policy_digest(folder, task.kind)
            and repeats_evaluation(kept, old)
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return kept if ok else None


def retest_and_keep(out: Path, run_id: str, floors: int) -> dict[str, Any]:
    """:func:`retest` for run ``run_id`` of results folder ``out``, computed once and kept."""
    kept = kept_outcomes(out, run_id, floors)
    if kept is not None:
        return kept
    ev = retest(Path(out) / "runs" / run_id, floors)
    write_json_atomic(floors_path(out, run_id, floors, int(ev["eval_seed"])), ev)
    return ev


__all__ = [
    "FloorsMismatchError",
    "check_verdict_floors",
    "floor_outcomes",
    "floors_path",
    "kept_outcomes",
    "policy_digest",
    "repeats_evaluation",
    "retest",
    "retest_and_keep",
    "verdict_floors_of",
]
