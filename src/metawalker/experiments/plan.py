"""Expand experiment files into tasks, and the paper's protocol into one plan."""

from __future__ import annotations

import json
import platform
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

from metawalker import __version__
from metawalker.experiments.config import ExperimentFile, load_experiment
from metawalker.experiments.tasks import Task
from metawalker.io.files import write_json_atomic
from metawalker.runs import RunConfig, TerrainChange
from metawalker.task.spec import EpisodeSpec, setting_docs

PAPER_EXPERIMENTS = ("fig5", "table2", "robustness", "ramp", "convergence")
"""The experiment files ``metawalker reproduce`` runs, in report order."""


def packaged_configs() -> Path:
    """The folder of the experiment configs shipped with metawalker (``configs/`` in the repo)."""
    return Path(str(resources.files("metawalker") / "experiments" / "configs"))


def _fmt(x: float) -> str:
    return f"{x:g}"


def pd_config(base: RunConfig, terrain: str) -> RunConfig:
    """The settings a ``pd_eval`` task runs Meta's PD under: the episode settings of ``base``
    (control rate, physics step, footstep and time limits, torque limit, robot logic) on
    ``terrain``, and nothing of the learner's, so that experiments which differ only in
    what or how the learner learns share one PD run."""
    episode = {name: getattr(base, name) for name in setting_docs(EpisodeSpec)}
    return RunConfig(**episode, problem="walk", seed=0, minutes=1.0, terrain=terrain)


def tasks_for(loaded: ExperimentFile) -> list[Task]:
    """The tasks of one experiment."""
    e = loaded.experiment
    base = loaded.base_run()
    tasks: list[Task] = []
    if e.kind == "learning":
        for p in e.problems:
            for s in e.seed_list:
                cfg = replace(base, problem=p, seed=s, minutes=e.minutes, terrain=e.terrain)
                tasks.append(Task("learn", cfg, label=f"{p}-s{s}"))
    elif e.kind == "robustness":
        for h in e.heights_cm:
            ev = {"height_cm": float(h), "eval_floors": e.eval_floors, "eval_seed": e.eval_seed}
            for p in e.problems:
                for s in e.seed_list:
                    heights = [*e.curriculum_cm, h]  # a curriculum's heights, then the experiment's
                    floors = [f"tiles:{_fmt(x)}:{s}" for x in heights]
                    stages = tuple(
                        TerrainChange(e.curriculum_minutes * i, floor) for i, floor in enumerate(floors) if i
                    )
                    cfg = replace(
                        base,
                        problem=p,
                        seed=s,
                        minutes=e.minutes,
                        terrain=floors[0],
                        terrain_changes=(*base.terrain_changes, *stages),
                    )
                    tasks.append(Task("learn_eval", cfg, ev, label=f"tiles{_fmt(h)}-{p}-s{s}"))
            pd_cfg = pd_config(base, f"tiles:{_fmt(h)}")
            tasks.append(Task("pd_eval", pd_cfg, ev, label=f"pd-tiles{_fmt(h)}"))
    elif e.kind == "ramp":
        for slope in e.slopes_deg:
            ramp = f"ramp:{_fmt(slope)}:{_fmt(e.ramp_start_m)}"
            for p in e.problems:
                for s in e.seed_list:
                    cfg = replace(
                        base,
                        problem=p,
                        seed=s,
                        minutes=e.flat_minutes + e.minutes,
                        terrain="flat",
                        terrain_changes=(TerrainChange(e.flat_minutes, ramp),),
                    )
                    tasks.append(Task("learn", cfg, label=f"ramp{_fmt(slope)}-{p}-s{s}"))
    else:  # pragma: no cover - Experiment validates kind
        raise ValueError(e.kind)
    return tasks


def _shown_path(path: Path) -> str:
    """``path`` relative to the working directory when it lies below it, else as given."""
    try:
        return path.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def manifest_entry(loaded: ExperimentFile, tasks: list[Task]) -> dict[str, Any]:
    """What the report needs to know of an experiment."""
    e = loaded.experiment
    return {
        "name": e.name,
        "kind": e.kind,
        "sections": list(e.sections),
        "description": e.description,
        "file": loaded.path.name,
        "path": _shown_path(loaded.path),
        "config_text": loaded.path.read_text(),
        "experiment": {k: (list(v) if isinstance(v, tuple) else v) for k, v in e.__dict__.items()},
        "run": loaded.run,
        "run_ids": [t.run_id for t in tasks],
    }


def plan(
    paths: list[Path],
    mode: str,
    overrides: dict[str, Any] | None = None,
) -> tuple[list[Task], dict[str, Any]]:
    """Tasks and manifest for a list of experiment files (``overrides``: see :func:`load_experiment`)."""
    tasks: list[Task] = []
    entries = []
    for path in paths:
        loaded = load_experiment(path, mode, overrides)
        exp_tasks = tasks_for(loaded)
        tasks += exp_tasks
        entries.append(manifest_entry(loaded, exp_tasks))
    manifest = {
        "mode": mode,
        "created": time.strftime("%Y-%m-%d %H:%M:%S"),
        "experiments": entries,
        "metawalker": __version__,
        "python": platform.python_version(),
    }
    return tasks, manifest


def write_manifest(out: Path, manifest: dict[str, Any], sweep: dict[str, Any] | None = None) -> None:
    """Write ``manifest.json``, keeping the record of earlier sweeps on the same folder."""
    path = out / "manifest.json"
    history: list[Any] = []
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            old = None
        if isinstance(old, dict) and isinstance(old.get("sweeps"), list):
            history = old["sweeps"]
    if sweep is not None:
        history.append(sweep)
    write_json_atomic(path, manifest | {"sweeps": history})
