"""Whole jobs: plan and sweep experiments, then write their report.

The one room that drives both ``experiments`` (running) and ``report``
(reading what was run), so neither imports the other's way round. Between
the two it evaluates the download candidates (the best walkers of each
ranking, under the transfer mix), which needs both: the ranking to choose
them, the simulation to test them; it tests the robustness runs'
controllers on their experiment's ``verdict_floors``; and, asked to, it walks
the heights study of the experiments beyond the paper.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from metawalker.experiments.backends import Backend, die_with_parent
from metawalker.experiments.compare import compare_manifest, compare_tasks
from metawalker.experiments.config import REPORT_SECTIONS
from metawalker.experiments.floors import (
    check_verdict_floors,
    kept_outcomes,
    retest_and_keep,
    verdict_floors_of,
)
from metawalker.experiments.heights import HeightsSettings, HeightWalk, height_walks, kept_walk, walk
from metawalker.experiments.plan import PAPER_EXPERIMENTS, packaged_configs, plan, write_manifest
from metawalker.experiments.sweep import SweepOutcome, run_sweep
from metawalker.experiments.transfer import (
    TransferSettings,
    cached_candidate,
    candidate_settings,
    evaluate_candidate,
)
from metawalker.io.files import read_json
from metawalker.io.store import ResultsStore, claim_folder, folder_lock
from metawalker.report import analysis, beyond
from metawalker.report.against import AgainstSettings, check_baseline
from metawalker.report.build import build_report, check_runs
from metawalker.report.compare import write_compare_report


def run_experiments(
    paths: list[Path],
    mode: str,
    out: Path,
    backend: Backend,
    *,
    progress: bool = True,
    overrides: dict[str, Any] | None = None,
    force: bool = False,
    other_physics: bool = False,
) -> tuple[SweepOutcome, Path]:
    """Plan, sweep, and write the report; returns the sweep outcome and the report path.

    Rerunning the same command on the same folder resumes: finished runs are
    skipped, failed ones retried. The folder is locked for the whole job, and
    must be new, empty or metawalker's own (``force`` adopts another); its finished
    runs must be of this MuJoCo (``other_physics`` adopts others).
    """
    tasks, manifest = plan(paths, mode, overrides)
    claim_folder(out, "results", force, other_physics)
    with folder_lock(out):
        return _experiments_locked(tasks, manifest, out, backend, progress, mode, other_physics)


def _experiments_locked(
    tasks: list[Any],
    manifest: dict[str, Any],
    out: Path,
    backend: Backend,
    progress: bool,
    mode: str,
    other_physics: bool = False,
) -> tuple[SweepOutcome, Path]:
    write_manifest(out, manifest)
    outcome: SweepOutcome | None = None
    try:
        outcome = run_sweep(
            tasks, out, backend, progress=progress, desc=f"{mode} sweep", other_physics=other_physics
        )
    finally:
        record: dict[str, Any] | None = None
        if outcome is not None:
            record = {
                "finished": outcome.finished,
                "skipped": len(outcome.skipped),
                "failed": outcome.failed,
                "wall_s": outcome.wall_s,
                "simulated_minutes": outcome.simulated_minutes,
                "backend": backend.name,
                "workers": getattr(backend, "workers", None),
            }
        write_manifest(out, manifest, sweep=record)
    return outcome, write_report(out, workers=getattr(backend, "workers", None) or 1, progress=progress)


def pending_candidates(out: Path) -> list[tuple[str, TransferSettings]]:
    """The download candidates of a results folder whose transfer evaluation is missing or stale."""
    manifest = read_json(out / "manifest.json")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("experiments"), list):
        return []  # build_report says what is wrong with it
    corrupt = check_runs(ResultsStore(out))
    jobs: dict[str, TransferSettings] = {}
    for exp in manifest["experiments"]:
        if "ranking" not in (exp.get("sections") or REPORT_SECTIONS.get(exp.get("kind", ""), ())):
            continue
        top, settings = candidate_settings(exp.get("experiment", {}))
        runs = analysis.load_runs(out, [r for r in exp["run_ids"] if r not in corrupt])
        for ranked in analysis.candidates(runs, top).values():
            for row in ranked:
                if cached_candidate(out, row["run_id"], settings) is None:
                    jobs[row["run_id"]] = settings
    return list(jobs.items())


def _evaluate(out: Path, run_id: str, settings: TransferSettings) -> str:
    evaluate_candidate(out, run_id, settings)
    return run_id


def _retest(out: Path, run_id: str, floors: int) -> str:
    retest_and_keep(out, run_id, floors)
    return run_id


def _run_jobs(
    jobs: list[tuple[str, Callable[..., str], tuple[Any, ...]]],
    what: str,
    unit: str,
    workers: int,
    progress: bool,
) -> list[str]:
    """Run ``(name, function, args)`` jobs, ``workers`` processes at a time; the names that failed
    (a warning on stderr says why for each)."""
    from tqdm import tqdm

    failed: list[str] = []
    if not jobs:
        return failed
    bar = tqdm(total=len(jobs), unit=unit, desc=what, disable=not progress)

    def fail(name: str, exc: BaseException) -> None:
        failed.append(name)
        print(f"warning: {what}: {name} not evaluated: {exc}", file=sys.stderr)

    if workers <= 1 or len(jobs) == 1:
        for name, fn, fn_args in jobs:
            try:
                fn(*fn_args)
            except Exception as exc:
                fail(name, exc)
            bar.update(1)
    else:
        context = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        with ProcessPoolExecutor(
            min(workers, len(jobs)), mp_context=context, initializer=die_with_parent, initargs=(os.getpid(),)
        ) as pool:
            futures = {pool.submit(fn, *fn_args): name for name, fn, fn_args in jobs}
            for future in as_completed(futures):
                try:
                    future.result()
                except Exception as exc:
                    fail(futures[future], exc)
                bar.update(1)
    bar.close()
    return failed


def evaluate_candidates(out: Path, *, workers: int = 1, progress: bool = False) -> list[str]:
    """Evaluate the pending download candidates (kept in ``OUT/transfer/``), ``workers`` at a time.

    Returns the candidates that could not be evaluated (a warning on stderr names each);
    the report shows them as not evaluated.
    """
    jobs = [(run_id, _evaluate, (out, run_id, settings)) for run_id, settings in pending_candidates(out)]
    return _run_jobs(jobs, "download candidates", "walker", workers, progress)


def pending_retests(out: Path, floors: int = 0) -> list[tuple[str, int]]:
    """The finished robustness runs of a results folder, with their experiment's ``verdict_floors``
    (``floors`` instead, when given), whose outcomes on those floors are missing or stale
    (:mod:`metawalker.experiments.floors`)."""
    manifest = read_json(out / "manifest.json")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("experiments"), list):
        return []  # build_report says what is wrong with it
    check_verdict_floors(manifest["experiments"], floors)
    corrupt = check_runs(ResultsStore(out))
    jobs: dict[tuple[str, int], None] = {}
    for exp in manifest["experiments"]:
        n = verdict_floors_of(exp, floors)
        if n <= 0:
            continue
        for run in analysis.load_runs(out, [r for r in exp["run_ids"] if r not in corrupt]):
            if run.evaluation is not None and kept_outcomes(out, run.run_id, n) is None:
                jobs[run.run_id, n] = None
    return list(jobs)


def retest_on_verdict_floors(
    out: Path, *, floors: int = 0, workers: int = 1, progress: bool = False
) -> list[str]:
    """Test the robustness runs' controllers on their experiment's ``verdict_floors`` (``floors``
    instead, when given; kept in ``OUT/floors<N>-seed<S>/``), ``workers`` at a time; the runs that
    could not be tested (a warning on stderr names each): the report judges their height on the
    ``eval_floors``."""
    jobs = [(run_id, _retest, (out, run_id, n)) for run_id, n in pending_retests(out, floors)]
    return _run_jobs(jobs, "verdict floors", "controller", workers, progress)


def pending_heights(out: Path, settings: HeightsSettings) -> list[HeightWalk]:
    """The walks of the heights study ``settings`` whose outcomes ``out`` does not keep yet: of the
    learned walkers of ``settings.experiments`` (every experiment beyond the paper when empty,
    :func:`metawalker.report.beyond.is_beyond`) and of the PDs, each once. ``ValueError`` when a
    named experiment is not one of them or none has finished learned runs."""
    manifest = read_json(out / "manifest.json")
    if not isinstance(manifest, dict) or not isinstance(manifest.get("experiments"), list):
        return []  # build_report says what is wrong with it
    chosen = beyond.beyond_experiments(manifest["experiments"])
    have = [e["name"] for e in chosen]
    for name in settings.experiments:
        if name not in have:
            raise ValueError(
                f"--experiment {name}: not a robustness experiment with a preset in {out / 'manifest.json'} "
                f"(those: {', '.join(have) or 'none'})"
            )
    if settings.experiments:
        chosen = [e for e in chosen if e["name"] in settings.experiments]
    corrupt = check_runs(ResultsStore(out))
    jobs: dict[Path, HeightWalk] = {}
    for exp in chosen:
        walkers = beyond.learned_walkers(out, exp, corrupt)
        if walkers:
            for job in height_walks(out, walkers, settings):
                jobs.setdefault(job.path, job)
    if not any(job.policy_file is not None for job in jobs.values()):
        raise ValueError(
            f"--heights: no finished learned runs of {', '.join(have) or 'any preset experiment'}"
        )
    return [job for job in jobs.values() if kept_walk(job) is None]


def _walk_height(job: HeightWalk) -> str:
    walk(job)
    return job.path.name


def walk_heights(
    out: Path, settings: HeightsSettings, *, workers: int = 1, progress: bool = False
) -> list[str]:
    """Walk what the heights study ``settings`` misses in ``out`` (kept in its
    ``heights-floors<N>-seed<S>[-cap<C>]/``), ``workers`` at a time; the files that could not be
    walked (a warning on stderr names each): the report shows those heights as not walked yet."""
    jobs = [(job.path.name, _walk_height, (job,)) for job in pending_heights(out, settings)]
    return _run_jobs(jobs, "heights study", "walk", workers, progress)


def write_report(
    out: str | Path,
    *,
    workers: int = 1,
    progress: bool = False,
    notify: Callable[[str], None] | None = None,
    heights: HeightsSettings | None = None,
    verdict_floors: int = 0,
    against: AgainstSettings | None = None,
) -> Path:
    """Evaluate the pending download candidates, test the robustness runs on their verdict floors
    (every robustness experiment's on ``verdict_floors``, when given), walk what the heights study
    ``heights`` misses (if given), then (re)write the report of ``out``, with the experiments
    against a baseline (``against``); ``notify`` is told of corrupt runs (one line each)."""
    out = Path(out)
    if (out / "manifest.json").is_file():
        manifest = read_json(out / "manifest.json")
        if (
            against is not None
            and isinstance(manifest, dict)
            and isinstance(manifest.get("experiments"), list)
        ):
            check_baseline(out, manifest, against)  # before the tests that take long
        check_runs(ResultsStore(out), notify)  # first, so that the corrupt runs are told of once
        evaluate_candidates(out, workers=workers, progress=progress)
        retest_on_verdict_floors(out, floors=verdict_floors, workers=workers, progress=progress)
        if heights is not None:
            walk_heights(out, heights, workers=workers, progress=progress)
    return build_report(out, notify, verdict_floors=verdict_floors, against=against)


def paper_paths(config_dir: Path | None = None) -> list[Path]:
    """The experiment files of the paper's protocol."""
    folder = config_dir or packaged_configs()
    return [folder / f"{name}.toml" for name in PAPER_EXPERIMENTS]


def run_compare(
    problems: list[str],
    seeds: list[int],
    minutes: float,
    algos: list[str],
    out: Path,
    backend: Backend,
    progress: bool = True,
    force: bool = False,
    other_physics: bool = False,
) -> tuple[SweepOutcome, Path]:
    """Run the comparison into ``out`` (resumable like every sweep) and write its report."""
    tasks = compare_tasks(problems, seeds, minutes, algos)
    claim_folder(out, "results", force, other_physics)
    with folder_lock(out):
        write_manifest(out, compare_manifest(problems, seeds, minutes, algos))
        outcome = run_sweep(
            tasks, out, backend, progress=progress, desc="compare", other_physics=other_physics
        )
        return outcome, write_compare_report(out, [t.run_id for t in tasks])
