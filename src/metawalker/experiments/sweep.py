"""Run many tasks: skip the finished ones, schedule the rest, show progress, keep going on failure."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from metawalker.experiments.backends import Backend
from metawalker.experiments.tasks import Task
from metawalker.io.store import ResultsStore, claim_folder, folder_lock


@dataclass
class SweepOutcome:
    """What a sweep did.

    :param finished: run ids completed by this sweep.
    :param skipped: run ids already finished before it started.
    :param failed: run id -> one-line error, for runs that failed in this sweep.
    :param wall_s: wall time of the sweep (s).
    :param simulated_minutes: simulated learning minutes done by this sweep.
    :param quarantined: run id -> problems, for finished runs whose files were corrupt or
        edited: moved to ``quarantine/`` and done again.
    """

    finished: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    simulated_minutes: float = 0.0
    quarantined: dict[str, list[str]] = field(default_factory=dict)


def unique_tasks(tasks: Sequence[Task]) -> list[Task]:
    """Tasks with duplicate run ids removed (the first kept)."""
    seen: dict[str, Task] = {}
    for t in tasks:
        seen.setdefault(t.run_id, t)
    return list(seen.values())


def run_sweep(
    tasks: Sequence[Task],
    out: str | Path,
    backend: Backend,
    progress: bool = True,
    desc: str = "runs",
    force: bool = False,
    other_physics: bool = False,
) -> SweepOutcome:
    """Run every task not yet finished in ``out``; longest first.

    Finished runs are never redone, unless their files no longer match their
    ``files.json`` (then they are moved to ``quarantine/`` and redone); failed
    ones are retried. The folder is locked for the sweep: a second sweep on it
    raises :class:`metawalker.io.store.FolderBusyError`; a non-empty folder not
    made by metawalker is refused unless ``force``. A progress bar (on stderr)
    counts simulated minutes (so its estimate of the time left weighs long runs
    properly) and shows runs done, failed and left.
    """
    claim_folder(out, "results", force, other_physics)
    with folder_lock(out):
        return _sweep_locked(tasks, out, backend, progress, desc)


def _sweep_locked(
    tasks: Sequence[Task], out: str | Path, backend: Backend, progress: bool, desc: str
) -> SweepOutcome:
    store = ResultsStore(out)
    store.cleanup()
    quarantined = {}
    for run_id, problems in store.verify_all().items():
        store.quarantine(run_id, problems)
        quarantined[run_id] = problems
        print(
            f"run {run_id} is corrupt ({'; '.join(problems)}): moved to quarantine/, redoing it",
            file=sys.stderr,
        )
    todo_all = unique_tasks(tasks)
    done = store.finished()
    outcome = SweepOutcome(skipped=[t.run_id for t in todo_all if t.run_id in done], quarantined=quarantined)
    todo = sorted((t for t in todo_all if t.run_id not in done), key=lambda t: -t.cost_minutes)
    total = sum(t.cost_minutes for t in todo)
    bar = tqdm(
        total=round(total, 2),
        unit="sim min",
        desc=desc,
        file=sys.stderr,
        disable=not progress or not todo,
        bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim min [{elapsed}<{remaining}{postfix}]",
    )
    left = [len(todo)]

    def on_finish(task: Task, ok: bool, error: str | None) -> None:
        left[0] -= 1
        if ok:
            outcome.finished.append(task.run_id)
            outcome.simulated_minutes += task.cost_minutes
        else:
            outcome.failed[task.run_id] = error or "failed"
            bar.write(f"run {task.run_id} failed: {error}", file=sys.stderr)
        bar.set_postfix_str(
            f"{len(outcome.finished)} done, {len(outcome.failed)} failed, {left[0]} left", refresh=False
        )
        bar.update(task.cost_minutes)

    t0 = time.perf_counter()
    try:
        backend.run(todo, store, on_finish)
    finally:
        bar.close()
        outcome.wall_s = time.perf_counter() - t0
    return outcome
