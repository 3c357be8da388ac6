"""Experiment configs: TOML files that say which learning runs an experiment needs.

An experiment file has one ``[experiment]`` table and optional ``[run]``,
``[quick]`` and ``[full]`` tables::

    [experiment]
    name = "fig5"
    kind = "learning"            # learning | robustness | ramp
    problems = ["cot", "speed", "speed_cot"]
    seeds = 50                   # a count (seeds 0..N-1) or a list
    minutes = 60.0

    [run]                        # any RunConfig field, for every run
    terrain = "tiles:1"

    [quick]                      # replaces [experiment] keys under --quick
    seeds = 4
    minutes = 30.0

A file may begin with ``extends = "baseline.toml"`` (relative to the file)
and list only what it changes: its tables are merged into the baseline's key
by key (nested tables too, lists replaced whole) and it names its own
experiment; the runs, and their ids, are those of the file written out in full.

A ``learning`` experiment whose report has a ``ranking`` section also says
how its download candidates are chosen: ``transfer_top`` walkers per problem
(the best on the nominal ranking; 0: no such table) are tested on
``transfer_episodes`` robots drawn from the transfer mix, seeded by
``transfer_seed``.

Kind-specific keys: ``robustness`` takes ``heights_cm`` (list), ``eval_floors``
(floors each learned walker and the PD controller are tested on),
``eval_seed``, ``verdict_floors`` (after the sweep, the same controllers on
that many floors of ``eval_seed``, the report's verdict; 0: none) and a
curriculum, ``curriculum_cm`` (heights learned first, each for
``curriculum_minutes``, before the experiment's own); ``ramp``
takes ``slopes_deg``, ``flat_minutes`` and ``ramp_start_m``. Loading
validates everything and names the key path of the first problem (e.g.
``fig5.toml: experiment.seeds: expected an integer or a list of integers,
got 'many'``).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from metawalker.configtools import (
    ConfigError,
    FieldError,
    check_settings,
    from_dict,
    setting,
    settings_rows,
    settings_table,
)
from metawalker.robot.terrain import MAX_RAMP_START_M, MAX_SEED
from metawalker.runs import RunConfig
from metawalker.task.rewards import PROBLEMS
from metawalker.task.spec import MAX_MINUTES, require_range, require_terrain

MAX_SEEDS = 1000
"""The most seeds of one experiment (the paper uses 50; each is a learning run)."""
MAX_EVAL_FLOORS = 10_000
"""The most evaluation floors of a robustness experiment."""
MAX_TRANSFER_TOP = 100
"""The most download candidates per problem."""
MAX_TRANSFER_EPISODES = 10_000
"""The most transfer episodes per download candidate."""
MAX_TILE_HEIGHT_CM = 20.0
"""The highest tiles of a robustness experiment (cm): a third of Meta's leg."""
MAX_SLOPE_DEG = 15.0
"""The steepest ramp of a ramp experiment (degrees, up or down)."""

KINDS = ("learning", "robustness", "ramp")

REPORT_SECTIONS = {
    "learning": ("curves", "performance", "learning_speed", "ranking"),
    "robustness": ("robustness",),
    "ramp": ("ramp",),
}
"""The report sections each kind of experiment may ask for; the first tuple is also the default
of ``learning`` experiments (``long_runs`` is the convergence plot of long runs)."""
ALL_SECTIONS = (*REPORT_SECTIONS["learning"], "long_runs")


@dataclass(frozen=True)
class Experiment:
    """One experiment of the paper (or of the user): the keys of an ``[experiment]`` table, each
    declared with its unit, doc and range (``docs/settings.md``); ``robustness`` keys act only in
    a robustness experiment, ``ramp`` keys only in a ramp experiment, and every key's range is
    checked in every kind."""

    name: str = setting(
        dataclasses.MISSING, "", "short name (letters, digits, '-', '_'); the title of its report section"
    )
    kind: str = setting(
        "learning",
        "",
        "learning (problems x seeds), robustness (x tile heights, then an evaluation against the PD "
        "controller) or ramp (flat, then a ramp without notice)",
        choices=KINDS,
    )
    description: str = setting("", "", "one line for the report")
    problems: tuple[str, ...] = setting(("walk",), "", "optimization problems to learn", choices=PROBLEMS)
    seeds: int | tuple[int, ...] = setting(
        1, "", f"number of seeds (0..N-1, N in [1, {MAX_SEEDS}]) or a list of that many distinct seeds"
    )
    minutes: float = setting(
        60.0,
        "min",
        "simulated learning minutes per run (ramp: after the ramp appears)",
        low=0.0,
        low_open=True,
        high=MAX_MINUTES,
    )
    terrain: str = setting("flat", "", "the floor of learning runs, as --terrain takes it")
    heights_cm: tuple[float, ...] = setting(
        (), "cm", "robustness: maximum tile heights", low=0.0, high=MAX_TILE_HEIGHT_CM
    )
    eval_floors: int = setting(
        20, "floors", "robustness: random floors each controller is tested on", low=1, high=MAX_EVAL_FLOORS
    )
    eval_seed: int = setting(1000, "", "robustness: seed of those floors", low=0, high=MAX_SEED)
    verdict_floors: int = setting(
        0,
        "floors",
        "robustness: after the sweep, test the same controllers again on the first this many floors of "
        "eval_seed (more than eval_floors; the runs' own floors come first) and judge learned against PD "
        "on them; not part of the run ids, so raising it tests again without learning again; 0: judge "
        "on eval_floors",
        low=0,
        high=MAX_EVAL_FLOORS,
    )
    curriculum_cm: tuple[float, ...] = setting(
        (),
        "cm",
        "robustness: tile heights learned first, in this order, each for curriculum_minutes, before the "
        "experiment's height for the rest of minutes (empty: its height from the start)",
        low=0.0,
        low_open=True,
        high=MAX_TILE_HEIGHT_CM,
    )
    curriculum_minutes: float = setting(
        20.0,
        "min",
        "robustness: simulated minutes at each height of curriculum_cm (at most minutes / (stages + 1))",
        low=0.0,
        low_open=True,
        high=MAX_MINUTES,
    )
    slopes_deg: tuple[float, ...] = setting(
        (), "deg", "ramp: ramp slopes (positive uphill)", low=-MAX_SLOPE_DEG, high=MAX_SLOPE_DEG
    )
    flat_minutes: float = setting(
        30.0,
        "min",
        "ramp: minutes on the flat floor before the ramp (with minutes, at most the longest session)",
        low=0.0,
        low_open=True,
        high=MAX_MINUTES,
    )
    ramp_start_m: float = setting(2.0, "m", "ramp: where the ramp starts", low=0.0, high=MAX_RAMP_START_M)
    report: tuple[str, ...] = setting(
        (),
        "",
        "the report's sections for a learning experiment (default: curves, performance, learning_speed, "
        "ranking; long_runs: the convergence plot); robustness and ramp experiments have their own",
        choices=ALL_SECTIONS,
    )
    transfer_top: int = setting(
        3,
        "walkers",
        "ranking: walkers per problem, best first on the nominal ranking, tested under the transfer mix "
        "for the download candidates table (0: no table)",
        low=0,
        high=MAX_TRANSFER_TOP,
    )
    transfer_episodes: int = setting(
        20, "episodes", "ranking: mix episodes per candidate", low=1, high=MAX_TRANSFER_EPISODES
    )
    transfer_seed: int = setting(
        0,
        "",
        "ranking: seed of the candidates' drawn robots (the same for every candidate)",
        low=0,
        high=MAX_SEED,
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.name or not all(c.isalnum() or c in "-_" for c in self.name):
            raise FieldError("name", f"must be letters, digits, '-' or '_', got {self.name!r}")
        if not self.problems:
            raise FieldError("problems", "needs at least one problem")
        n_seeds = self.seeds if isinstance(self.seeds, int) else len(self.seeds)
        if not 1 <= n_seeds <= MAX_SEEDS:
            raise FieldError(
                "seeds", f"must be a count in [1, {MAX_SEEDS}] or a list of that many, got {n_seeds}"
            )
        seeds = self.seed_list
        if any(not 0 <= s <= MAX_SEED for s in seeds) or len(set(seeds)) != len(seeds):
            raise FieldError(
                "seeds", f"a list of seeds must be distinct, each in [0, 2^63 - 1], got {self.seeds}"
            )
        require_terrain("terrain", self.terrain)
        allowed = ALL_SECTIONS if self.kind == "learning" else REPORT_SECTIONS[self.kind]
        for i, section in enumerate(self.report):
            if section not in allowed:
                raise FieldError(
                    f"report[{i}]",
                    f"a {self.kind} experiment's sections are {', '.join(allowed)}; got {section!r}",
                )
        if self.kind == "robustness":
            if not self.heights_cm:
                raise FieldError("heights_cm", "a robustness experiment needs tile heights")
            if self.verdict_floors and not self.eval_floors < self.verdict_floors:
                raise FieldError(
                    "verdict_floors",
                    f"must be 0 or more than eval_floors = {self.eval_floors} (at most {MAX_EVAL_FLOORS}), "
                    f"got {self.verdict_floors}",
                )
            if self.curriculum_cm:
                stages = len(self.curriculum_cm)
                require_range(
                    "curriculum_minutes",
                    self.curriculum_minutes,
                    0.0,
                    self.minutes / (stages + 1),
                    "min (each stage's, at most minutes / (stages + 1), so that the experiment's height "
                    "gets as long)",
                    low_open=True,
                )
        elif self.curriculum_cm:
            raise FieldError(
                "curriculum_cm", f"only a robustness experiment learns a curriculum, not {self.kind}"
            )
        if self.kind == "ramp":
            if not self.slopes_deg:
                raise FieldError("slopes_deg", "a ramp experiment needs slopes")
            require_range(
                "flat_minutes", self.flat_minutes, 0.0, MAX_MINUTES - self.minutes, "min", low_open=True
            )

    @property
    def sections(self) -> tuple[str, ...]:
        """The report sections of this experiment (its ``report``, else its kind's default)."""
        return self.report or REPORT_SECTIONS[self.kind]

    @property
    def seed_list(self) -> list[int]:
        """The seeds as a list."""
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)


@dataclass(frozen=True)
class ExperimentFile:
    """A loaded experiment file: the experiment and the run settings shared by its runs."""

    path: Path
    experiment: Experiment
    run: dict[str, Any] = field(default_factory=dict)

    def base_run(self) -> RunConfig:
        """The RunConfig every run of the experiment starts from."""
        return RunConfig.from_dict(self.run, f"{self.path.name}: run")


TABLES = ("experiment", "run", "quick", "full")
"""The tables of an experiment file (beside the ``extends`` key)."""
MAX_EXTENDS = 8
"""The longest chain of ``extends``."""


def _read(path: Path) -> dict[str, Any]:
    """One experiment file's TOML, its tables checked; ``ConfigError`` naming the file."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such experiment file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: a folder, not an experiment file") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path.name}: not a text file (an experiment file is UTF-8 TOML)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path.name}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {*TABLES, "extends"})
    if unknown:
        raise ConfigError(f"{path.name}: {unknown[0]}: unknown table (known: extends, {', '.join(TABLES)})")
    for table in ("run", "quick", "full"):
        if table in data and not isinstance(data[table], dict):
            kind = "a table of run settings" if table == "run" else "a table"
            raise ConfigError(f"{path.name}: {table}: expected {kind}")
    return data


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over``'s keys replacing its own, tables merged key by key (lists replaced)."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def _resolved(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """The tables of ``path`` over those of the file it ``extends`` (relative to its folder), recursively.

    The extending file must name its own experiment (``experiment.name``), so
    that an ablation never reports under its baseline's name.
    """
    data = _read(path)
    extends = data.pop("extends", None)
    if extends is None:
        if "experiment" not in data:
            raise ConfigError(f"{path.name}: experiment: missing table [experiment]")
        return data
    if not isinstance(extends, str) or not extends:
        raise ConfigError(f"{path.name}: extends: expected the path of the file it extends, got {extends!r}")
    own = data.get("experiment")
    if not isinstance(own, dict) or "name" not in own:
        raise ConfigError(
            f"{path.name}: experiment.name: a file that extends {extends} needs a name of its own"
        )
    base = (path.parent / extends).resolve()
    here = (*chain, path.resolve())
    if base in here:
        raise ConfigError(f"{path.name}: extends: {extends} extends {path.name} again (a circle)")
    if len(here) > MAX_EXTENDS:
        raise ConfigError(f"{path.name}: extends: more than {MAX_EXTENDS} files in a chain")
    try:
        inherited = _resolved(base, here)
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: extends {extends}: {exc}") from None
    return _merged(inherited, data)


def load_experiment(
    path: str | Path, mode: str = "default", overrides: dict[str, Any] | None = None
) -> ExperimentFile:
    """Load and validate an experiment TOML file; ``mode`` is ``default``, ``quick`` or ``full``.

    ``overrides`` replaces ``[experiment]`` keys after the mode's table (e.g.
    ``{"seeds": 2}`` for a smaller sweep). Raises :class:`ConfigError` whose
    message starts with the file name and key path.
    """
    path = Path(path)
    if mode not in ("default", "quick", "full"):
        raise ValueError(f"mode must be default, quick or full, got {mode!r}")
    data = _resolved(path, ())
    if not isinstance(data["experiment"], dict):
        raise ConfigError(
            f"{path.name}: experiment: expected a table [experiment], got {data['experiment']!r}"
        )
    exp = dict(data["experiment"])
    section = "experiment"
    if mode in data:
        exp.update(data[mode])
        section = mode
    if overrides:
        exp.update(overrides)
        section = "overrides"
    if isinstance(exp.get("seeds"), list):
        exp["seeds"] = tuple(exp["seeds"])
    experiment = from_dict(Experiment, exp, f"{path.name}: {section}")
    loaded = ExperimentFile(path=path, experiment=experiment, run=dict(data.get("run", {})))
    loaded.base_run()  # validate now, with the key path
    return loaded


def experiment_settings_markdown() -> str:
    """The keys of an ``[experiment]`` table (:class:`Experiment`'s declarations) as the Markdown
    table of ``docs/settings.md``."""
    return settings_table(settings_rows(Experiment))
