"""Learned walkers and Meta's PDs walked on the evaluation floors of other tile heights.

A robustness experiment tests its walkers at the height they learned on. The
heights study walks each finished learned walker of an experiment, greedily,
on the first ``floors`` evaluation floors of ``eval_seed`` at every height of a
list, beside Meta's PD with its default gains and with other gains, on the
very same floors; with a footstep cap above 16 the walks go on (the mean
first-passage time, footsteps to a fall). The outcomes are kept in
``OUT/heights-floors<N>-seed<S>[-cap<C>][-lag<L>ms]/``: ``<run_id>-<h>cm.json`` for a
learned walker, with its policy file's SHA-256 (walked again when that
changes), and ``pd_<kp>_<kd>_<ref>-<h>cm.json`` for a PD. A walk the verdict
floors already made (``OUT/floors<N>-seed<S>/``,
:mod:`metawalker.experiments.floors` and ``scripts/more_floors.py``) at the
same height, seed, cap and actuator is read from there instead of walked again. With a motor lag
(the actuator as the paper gives it: ``--motor-lag-ms 8``) every controller of the study, learned
or PD, walks with that lag, whatever it learned with.
"""

from __future__ import annotations

import contextlib
import re
from dataclasses import astuple, dataclass, field
from pathlib import Path
from typing import Any

from metawalker.control.gains import PDGains
from metawalker.control.pd import PDController
from metawalker.experiments.config import MAX_EVAL_FLOORS
from metawalker.experiments.tasks import evaluate_on_floors
from metawalker.experiments.transfer import file_sha256
from metawalker.io.files import read_json, write_json_atomic
from metawalker.io.policyfile import load_policy
from metawalker.runs import RunConfig
from metawalker.task.spec import MAX_LAG_MS, Outcome

META_PD = PDGains()
"""Meta's PD with its default gains: always walked beside the learned walkers."""
SUCCESS_AT = 16
"""Footsteps of a successful walk (the paper's test runs)."""
MAX_CAP = 1000
"""The largest footstep cap of a heights study."""
MAX_HEIGHT_CM = 5.0
"""The largest tile height of a heights study (cm)."""
SECONDS_PER_FOOTSTEP = 1.2
"""A capped walk's time limit per footstep of its cap (s): Meta's gaits take 0.55-0.9 s a footstep."""

_FOLDER = re.compile(r"heights-floors(\d+)-seed(\d+)(?:-cap(\d+))?(?:-lag([0-9.]+)ms)?")
_PD_FILE = re.compile(r"pd_([^_]+)_([^_]+)_([^_]+)-(.+)cm\.json")


def pd_key(gains: PDGains) -> str:
    """A PD's name in the study's files and rows: ``pd_<kp>_<kd>_<ref>``."""
    return f"pd_{gains.kp_nm_per_rad:g}_{gains.kd_nms_per_rad:g}_{gains.reference_rad:g}"


@dataclass(frozen=True)
class HeightsSettings:
    """What a heights study walks.

    :param heights_cm: tile heights (cm; floors of heights uniform in [0, h]), in row order.
    :param floors: evaluation floors per height (the first ``floors`` of ``eval_seed``).
    :param eval_seed: seed of the evaluation floors.
    :param pds: PD gains walked beside Meta's default PD (which is always walked, first).
    :param cap: footsteps a walk may go to (16: success only; more: the first-passage time).
    :param experiments: the experiments whose walkers to walk (empty: every one that qualifies).
    :param motor_lag_ms: the actuator's lag every controller walks with (ms; 0: the ideal torque).
    """

    heights_cm: tuple[float, ...]
    floors: int = 200
    eval_seed: int = 1000
    pds: tuple[PDGains, ...] = ()
    cap: int = SUCCESS_AT
    experiments: tuple[str, ...] = field(default=())
    motor_lag_ms: float = 0.0

    def __post_init__(self) -> None:
        if not self.heights_cm:
            raise ValueError("--heights: give at least one tile height")
        if any(not 0 < h <= MAX_HEIGHT_CM for h in self.heights_cm):
            raise ValueError(f"--heights must be in (0, {MAX_HEIGHT_CM:g}] cm, got {list(self.heights_cm)}")
        if not 1 <= self.floors <= MAX_EVAL_FLOORS:
            raise ValueError(f"--floors must be in [1, {MAX_EVAL_FLOORS}], got {self.floors}")
        if not SUCCESS_AT <= self.cap <= MAX_CAP:
            raise ValueError(f"--max-footsteps must be in [{SUCCESS_AT}, {MAX_CAP}], got {self.cap}")
        if not 0 <= self.motor_lag_ms <= MAX_LAG_MS:
            raise ValueError(f"--motor-lag-ms must be in [0, {MAX_LAG_MS:g}], got {self.motor_lag_ms:g}")

    @property
    def all_pds(self) -> list[PDGains]:
        """Meta's PD first, then the other gains in their order (each once)."""
        out = [META_PD]
        for g in self.pds:
            if g not in out:
                out.append(g)
        return out

    def folder(self, out: Path) -> Path:
        """Where results folder ``out`` keeps this study's outcomes."""
        return heights_folder(out, self.floors, self.eval_seed, self.cap, self.motor_lag_ms)


def heights_folder(
    out: Path, floors: int, eval_seed: int, cap: int = SUCCESS_AT, motor_lag_ms: float = 0.0
) -> Path:
    """``OUT/heights-floors<N>-seed<S>``, with ``-cap<C>`` when walks go past 16 footsteps and
    ``-lag<L>ms`` when they walk with a motor lag."""
    suffix = "" if cap == SUCCESS_AT else f"-cap{cap}"
    suffix += f"-lag{motor_lag_ms:g}ms" if motor_lag_ms else ""
    return Path(out) / f"heights-floors{floors}-seed{eval_seed}{suffix}"


def parse_heights_folder(name: str) -> tuple[int, int, int, float] | None:
    """``(floors, eval_seed, cap, motor_lag_ms)`` of a folder named by :func:`heights_folder`,
    or ``None``."""
    m = _FOLDER.fullmatch(name)
    if m is None:
        return None
    try:
        lag = float(m[4]) if m[4] else 0.0
    except ValueError:
        return None
    if heights_folder(Path(), int(m[1]), int(m[2]), int(m[3]) if m[3] else SUCCESS_AT, lag).name != name:
        return None
    return int(m[1]), int(m[2]), int(m[3]) if m[3] else SUCCESS_AT, lag


def kept_names(folder: Path, run_ids: list[str]) -> tuple[set[float], dict[str, PDGains], set[float]]:
    """What a study folder holds, by its file names: the heights (cm) of the walkers ``run_ids``,
    the PDs (by :func:`pd_key`) and their heights. Empty when the folder does not exist."""
    walker_heights: set[float] = set()
    pds: dict[str, PDGains] = {}
    pd_heights: set[float] = set()
    names = [p.name for p in folder.glob("*cm.json")] if folder.is_dir() else []
    for name in names:
        m = _PD_FILE.fullmatch(name)
        if m is not None:
            try:
                gains = PDGains(float(m[1]), float(m[2]), float(m[3]))
                height = float(m[4])
            except ValueError:
                continue
            if f"{pd_key(gains)}-{height:g}cm.json" == name:
                pds[pd_key(gains)] = gains
                pd_heights.add(height)
            continue
        for run_id in run_ids:
            if name.startswith(f"{run_id}-"):
                with contextlib.suppress(ValueError):
                    walker_heights.add(float(name[len(run_id) + 1 : -len("cm.json")]))
    return walker_heights, pds, pd_heights


@dataclass(frozen=True)
class HeightWalk:
    """One controller on the floors of one height: what it is and where its outcomes are kept.

    :param key: its name in the rows: ``seed<N>`` for a learned walker, :func:`pd_key` for a PD.
    :param policy_file: the learned walker's policy file (``None`` for a PD).
    :param gains: the PD's gains (``None`` for a learned walker).
    :param height_cm: tile height (cm).
    :param path: the study's file of these outcomes.
    :param also: the verdict floors' file that may hold them already.
    """

    key: str
    policy_file: Path | None
    gains: PDGains | None
    height_cm: float
    floors: int
    eval_seed: int
    cap: int
    path: Path
    also: Path
    motor_lag_ms: float = 0.0


def height_walks(out: Path, walkers: dict[int, str], settings: HeightsSettings) -> list[HeightWalk]:
    """Every walk of a study on results folder ``out``: per height, the learned walkers
    (``walkers``: run id by learning seed) in seed order, then the PDs of ``settings.all_pds``."""
    out = Path(out)
    keep, other = settings.folder(out), out / f"floors{settings.floors}-seed{settings.eval_seed}"
    n, seed, cap, lag = settings.floors, settings.eval_seed, settings.cap, settings.motor_lag_ms
    jobs = []
    for h in settings.heights_cm:
        for s, run_id in sorted(walkers.items()):
            policy = out / "runs" / run_id / "policy.npz"
            path, also = keep / f"{run_id}-{h:g}cm.json", other / f"{run_id}.json"
            jobs.append(HeightWalk(f"seed{s}", policy, None, h, n, seed, cap, path, also, lag))
        for g in settings.all_pds:
            also = other / f"pd-{g.kp_nm_per_rad:g}-{g.kd_nms_per_rad:g}-{g.reference_rad:g}-{h:g}.json"
            path = keep / f"{pd_key(g)}-{h:g}cm.json"
            jobs.append(HeightWalk(pd_key(g), None, g, h, n, seed, cap, path, also, lag))
    return jobs


def kept_walk(job: HeightWalk) -> dict[str, Any] | None:
    """The kept outcomes of ``job`` (its study file first, then the verdict floors'), or ``None``
    when neither holds this height, seed, cap and number of floors, with this policy file."""
    digest = file_sha256(job.policy_file) if job.policy_file is not None else None
    for kept_path in (job.path, job.also):
        if not kept_path.is_file():
            continue
        try:
            kept = read_json(kept_path)
            same = (
                abs(float(kept["height_cm"]) - job.height_cm) < 1e-9
                and int(kept["eval_seed"]) == job.eval_seed
            )
            capped = int(kept.get("max_footsteps", SUCCESS_AT)) == job.cap
            same = same and float(kept.get("motor_lag_ms", 0.0)) == job.motor_lag_ms
            if same and capped and len(kept["runs"]) == job.floors and kept.get("policy_sha256") == digest:
                return kept
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


def walk(job: HeightWalk) -> dict[str, Any]:
    """``job``'s outcomes: the kept ones, else walked greedily and kept (``evaluate_on_floors``'s
    record, with the controller's key, its policy file's SHA-256, the cap and a PD's gains)."""
    kept = kept_walk(job)
    if kept is not None:
        return kept
    digest = file_sha256(job.policy_file) if job.policy_file is not None else None
    if job.policy_file is not None:
        policy = load_policy(job.policy_file)
        controller, config = policy.greedy_controller(), RunConfig.from_dict(policy.config)
    else:
        controller, config = PDController(job.gains), RunConfig()
    timeout = max(config.episode_timeout_s, SECONDS_PER_FOOTSTEP * job.cap)
    limits = {"max_footsteps": job.cap, "episode_timeout_s": timeout, "motor_lag_ms": job.motor_lag_ms}
    config = RunConfig.from_dict(config.to_dict() | limits)
    ev = evaluate_on_floors(controller, config, job.height_cm / 100.0, job.floors, job.eval_seed)
    ev |= {"controller": job.key, "policy_sha256": digest, "max_footsteps": job.cap}
    if job.gains is not None:
        ev["gains"] = list(astuple(job.gains))
    write_json_atomic(job.path, ev)
    return ev


def walk_ends(ev: dict[str, Any]) -> tuple[list[int], list[bool]]:
    """The footsteps of every walk of a record, in floor order, and whether it ended by a fall."""
    return [int(r["footsteps"]) for r in ev["runs"]], [
        r["ended_by"] == Outcome.FELL.value for r in ev["runs"]
    ]


__all__ = [
    "MAX_CAP",
    "MAX_HEIGHT_CM",
    "META_PD",
    "SECONDS_PER_FOOTSTEP",
    "SUCCESS_AT",
    "HeightWalk",
    "HeightsSettings",
    "height_walks",
    "heights_folder",
    "kept_names",
    "kept_walk",
    "parse_heights_folder",
    "pd_key",
    "walk",
    "walk_ends",
]
