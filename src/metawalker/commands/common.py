"""What the commands share: one-line errors, argument types, output, settings and sensing options."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn


class UsageError(Exception):
    """A bad argument: reported in one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, no usage dump
        raise UsageError(f"{self.prog}: {message} (see '{self.prog} --help')")


def positive_float(name: str, maximum: float = math.inf, minimum: float = 0.0) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(value) and value > 0 and minimum <= value <= maximum):
            allowed = f"in [{minimum:g}, {maximum:g}]" if minimum > 0 else f"in (0, {maximum:g}]"
            raise argparse.ArgumentTypeError(
                f"{name} must be {allowed if math.isfinite(maximum) else '> 0'}, got {text}"
            )
        return value

    return parse


def non_negative_float(name: str, maximum: float = math.inf, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite number in [0, maximum] (of ``unit``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(value) and 0 <= value <= maximum):
            allowed = ">= 0" if math.isinf(maximum) else f"in [0, {maximum:g}]{' ' + unit if unit else ''}"
            raise argparse.ArgumentTypeError(f"{name} must be {allowed}, got {text}")
        return value

    return parse


def int_at_least(name: str, minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [minimum, maximum]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            allowed = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
            raise argparse.ArgumentTypeError(f"{name} must be {allowed}, got {text}")
        return value

    return parse


def nonneg_int(name: str) -> Callable[[str], int]:
    return int_at_least(name, 0)


MAX_DELAY_MS = 1000.0
"""The longest on-board control delay (ms): about two of Meta's steps; the transfer study's reach 20 ms."""
MAX_NOISE = 1.0
"""The largest on-board encoder noise (rad, rad/s): already wider than the leg angles' whole range."""
MAX_SEED = 2**63 - 1
"""The largest seed (NumPy's seeds and the run ids take 63 bits)."""


def seed_type(name: str) -> Callable[[str], int]:
    """An argparse type: a seed, an integer in [0, 2^63 - 1]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = -1
            text = repr(text)
        if not 0 <= value <= MAX_SEED:
            raise argparse.ArgumentTypeError(f"{name} must be an integer in [0, 2^63 - 1], got {text}")
        return value

    return parse


def positive_int(name: str) -> Callable[[str], int]:
    return int_at_least(name, 1)


def seed_count(text: str) -> int:
    from metawalker.experiments.config import MAX_SEEDS

    return int_at_least("--seeds", 1, MAX_SEEDS)(text)


def seed_selection(text: str) -> list[int]:
    """``--seeds``: ``N`` (seeds 0..N-1), a range ``A-B`` (A..B, both included) or a list ``A,B,...``."""
    from metawalker.experiments.config import MAX_SEEDS
    from metawalker.task.spec import MAX_SEED

    if "-" not in text and "," not in text:
        return list(range(seed_count(text)))
    try:
        if "-" in text:
            low, high = (int(part) for part in text.split("-"))
            seeds = list(range(low, high + 1))
        else:
            seeds = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--seeds takes N (seeds 0..N-1), A-B or A,B,..., got {text!r}"
        ) from None
    if not seeds or len(set(seeds)) != len(seeds) or len(seeds) > MAX_SEEDS:
        raise argparse.ArgumentTypeError(
            f"--seeds needs 1 to {MAX_SEEDS} different seeds (A-B with A <= B), got {text!r}"
        )
    if min(seeds) < 0 or max(seeds) > MAX_SEED:
        raise argparse.ArgumentTypeError(f"--seeds: seeds lie in [0, 2^63 - 1], got {text!r}")
    return seeds


def terrain_type(text: str):
    from metawalker.robot.terrain import parse_terrain

    try:
        return parse_terrain(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def fmt(x: Any, digits: int = 3) -> str:
    """A number with ``digits`` decimals, or ``-`` for none."""
    return "-" if x is None else f"{x:.{digits}f}"


def emit(obj: dict[str, Any], as_json: bool, human: Callable[[dict[str, Any]], str]) -> None:
    if as_json:
        print(json.dumps(obj, indent=None, sort_keys=False, default=json_default))
    else:
        print(human(obj))


def json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# --------------------------------------------------------------------------- settings
def setting_type(flag: str, bounds: Any, unit: str, integer: bool) -> Callable[[str], Any]:
    """An argparse type for a setting with a declared range (:class:`metawalker.task.spec.Range`):
    the number (an integer with ``integer``) if the range has it, else argparse's one-line error
    naming ``flag`` and the range."""

    def parse(text: str) -> Any:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} must be {bounds.must(unit)}, got {text!r}") from None
        if not bounds.contains(value):
            raise argparse.ArgumentTypeError(f"{flag} must be {bounds.must(unit)}, got {text}")
        return value

    return parse


def names_type(flag: str, choices: tuple[str, ...]) -> Callable[[str], tuple[str, ...]]:
    """An argparse type for a comma-separated list of ``choices`` (``""``: none)."""

    def parse(text: str) -> tuple[str, ...]:
        names = tuple(n.strip() for n in text.split(",") if n.strip())
        for name in names:
            if name not in choices:
                raise argparse.ArgumentTypeError(f"{flag}: {name!r} is not one of {', '.join(choices)}")
        return names

    return parse


def spec_options(
    parser: argparse.ArgumentParser,
    names: Sequence[str],
    default_from: str,
    declared_in: type | None = None,
) -> None:
    """Options for settings, derived from their declaration (:func:`metawalker.task.spec.setting`)
    in ``declared_in`` (default :class:`metawalker.task.TaskSpec`; ``RunConfig`` for a learning
    session's own settings).

    ``--control-hz`` for ``control_hz`` and so on; every default is ``None``
    (meaning: ``default_from``, else the declared default, shown in the help). A declared range
    is the option's: its type refuses a value outside (the help shows the range), its choices
    are the declared ones.
    """
    from metawalker.task.spec import TaskSpec, setting_docs

    docs = setting_docs(declared_in or TaskSpec)
    for name in names:
        d = docs[name]
        flags = ["--" + name.replace("_", "-"), *_FLAG_ALIASES.get(name, ())]
        unit = f" [{d['unit']}]" if d["unit"] and d["type"] != "str" else ""
        bounds, shown = d["range"], ""
        extra: dict[str, Any] = {}
        if name == "terrain":
            kind: Callable[[str], Any] = terrain_type
        elif d["type"] == "str":
            kind = str
            if bounds is not None:
                extra["choices"] = bounds.choices
        elif d["type"] == "tuple[str, ...]":
            kind = names_type(flags[0], bounds.choices)
            shown = f"; range {bounds.text()}"
            extra["metavar"] = "NAME,..."  # comma-separated
        elif bounds is None:
            kind = int if d["type"] == "int" else float
        else:
            kind = setting_type(flags[0], bounds, d["unit"], bounds.integer)
            shown = f"; range {bounds.text()}"
        parser.add_argument(
            *flags,
            dest=name,
            type=kind,
            default=None,
            help=f"{d['doc']}{unit} (default: {default_from}{d['default']}{shown})",
            **extra,
        )


_FLAG_ALIASES = {"physics_dt_s": ("--physics-dt",), "torque_limit_nm": ("--torque-limit",)}
"""Older spellings of setting options, still accepted."""


def spec_values(args: argparse.Namespace, names: Sequence[str]) -> dict[str, Any]:
    """The settings the user gave (options left at ``None`` are omitted); terrains as strings."""
    out = {}
    for name in names:
        value = getattr(args, name, None)
        if value is not None:
            out[name] = value.spec() if hasattr(value, "spec") else value
    return out


def task_setting_names() -> tuple[str, ...]:
    """Every task setting's name, in the order :class:`metawalker.task.TaskSpec` declares them."""
    from metawalker.task.spec import TaskSpec, setting_docs

    return tuple(setting_docs(TaskSpec))


def gait_setting_names() -> tuple[str, ...]:
    """The robot-logic task settings' names (:data:`metawalker.task.spec.GAIT_SETTINGS`)."""
    from metawalker.task.spec import GAIT_SETTINGS

    return tuple(GAIT_SETTINGS)


CONTROLLERS_HELP = (
    "'pd' (Meta's own, at its own rate), 'pd:HZ' (at HZ), 'zero' (no torque), 'spring:K' (a passive "
    "hip spring of K N m/rad), a policy file (.npz) or your own, FILE.py:NAME or package.module:NAME "
    "(see examples/own_controller.py)"
)


def controller_from_name(name: str) -> tuple[Any, dict[str, Any]]:
    """A controller by its command-line name, and the walker settings it brings (a policy's)."""
    from metawalker.control.pd import PDController, ZeroController, hip_spring

    kind, _, arg = name.partition(":")
    try:
        if name == "pd":
            return PDController(), {}
        if kind == "pd" and arg:
            return PDController(rate_hz=float(arg)), {}
        if name == "zero":
            return ZeroController(), {}
        if kind == "spring" and arg:
            return hip_spring(float(arg)), {}
    except ValueError as exc:
        raise UsageError(f"metawalker: controller {name!r}: {exc}") from None
    path = Path(name)
    if path.is_dir():
        raise UsageError(f"metawalker: controller {name!r} is a folder, not a policy file (.npz)")
    if path.suffix == ".npz" or path.exists():
        from metawalker.io.policyfile import PolicyFileError, load_policy

        try:
            policy = load_policy(path)
        except PolicyFileError as exc:
            raise UsageError(f"metawalker: {exc}") from None
        return policy.greedy_controller(), policy.walker_settings()
    if ":" in name and kind not in ("pd", "spring"):
        from metawalker.control.plugin import load_controller

        try:
            return load_controller(name), {}
        except ValueError as exc:
            raise UsageError(f"metawalker: controller {name!r}: {exc}") from None
    raise UsageError(f"metawalker: unknown controller {name!r}: use {CONTROLLERS_HELP}")


def check_rates(policy: dict[str, Any], given: dict[str, Any], force: bool, command: str) -> None:
    """Refuse a control rate or physics step other than the policy's, unless ``force`` (then warn)."""
    for name in ("control_hz", "physics_dt_s"):
        if name in policy and name in given and given[name] != policy[name]:
            msg = (
                f"the policy was learned at {name} = {policy[name]:g}, not {given[name]:g}: its actions "
                "mean something else at another rate"
            )
            if not force:
                raise UsageError(f"metawalker {command}: {msg} (--force-rate to run it anyway)")
            print(f"warning: {msg}", file=sys.stderr)


def finite(obj: Any) -> Any:
    """``obj`` with non-finite floats as ``None`` (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def split_names(text: str, option: str, command: str) -> list[str]:
    """A comma-separated list of names: at least one, none twice."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise UsageError(f"metawalker {command}: {option} needs at least one name, got {text!r}")
    if len(set(names)) != len(names):
        raise UsageError(f"metawalker {command}: {option} names one twice: {text!r}")
    return names


def set_items(items: list[str] | None, command: str) -> list[tuple[str, str]]:
    """``--set KEY=VALUE`` items as (key, value text); each key at most once."""
    pairs: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"metawalker {command}: --set needs KEY=VALUE, got {item!r}")
        if key in pairs:
            raise UsageError(
                f"metawalker {command}: --set {key} is given twice ({key}={pairs[key]} and {item}); "
                "give it once"
            )
        pairs[key] = value
    return list(pairs.items())


def perturbation_overrides(items: list[str] | None, command: str) -> dict[str, Any]:
    """``--set KEY=VALUE`` items as :class:`Perturbations` fields (TOML values; a number for a range)."""
    import tomllib

    from metawalker.task.perturbations import perturbation_fields

    known = perturbation_fields()
    ranges = {"delay_ms", "motor_lag_ms", "friction_scale"}
    out: dict[str, Any] = {}
    for key, value in set_items(items, command):
        if key not in known:
            raise UsageError(
                f"metawalker {command}: --set {key}: unknown perturbation (known: {', '.join(known)})"
            )
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            raise UsageError(
                f"metawalker {command}: --set {key}: not a number or a list: {value!r}"
            ) from None
        if key in ranges and isinstance(parsed, int | float) and not isinstance(parsed, bool):
            parsed = [parsed, parsed]
        out[key] = parsed
    return out


def run_overrides(items: list[str] | None, command: str) -> dict[str, Any]:
    """``--set KEY=VALUE`` items as run settings (``RunConfig`` keys; a dotted key sets a nested table's,
    e.g. ``learner.alpha=0.1`` or ``tiles.n_tilings=8``; TOML values, a bare word as a string). The
    run configuration checks the keys and values when it is made."""
    import tomllib

    out: dict[str, Any] = {}
    for key, value in set_items(items, command):
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value  # a bare word: a string setting such as terrain or problem
        table, *rest = key.split(".")
        if len(rest) > 1 or not table or (rest and not rest[0]):
            raise UsageError(
                f"metawalker {command}: --set {key}: a setting or table.setting, e.g. learner.alpha"
            )
        if rest:
            nested = out.setdefault(table, {})
            if not isinstance(nested, dict):
                raise UsageError(f"metawalker {command}: --set {key}: {table} is given as a value too")
            nested[rest[0]] = parsed
        elif isinstance(out.get(table), dict):
            raise UsageError(f"metawalker {command}: --set {key}: {table} is a table; set {table}.KEY")
        else:
            out[table] = parsed
    return out


def check_save_path(name: str, path: Path, force: bool) -> None:
    """Refuse a ``--save`` path before the run: a folder, a missing or unwritable folder, or
    an existing file without ``--force``."""
    if not str(path).strip():
        raise UsageError(f"{name}: --save needs a file name, got an empty path")
    if path.is_dir():
        raise UsageError(f"{name}: --save {path} is a folder; give a file name, e.g. {path / 'policy.npz'}")
    if not path.parent.is_dir():
        raise UsageError(f"{name}: --save {path}: the folder {path.parent} does not exist")
    if path.exists() and not force:
        raise UsageError(f"{name}: --save {path} exists; choose another file, or --force to replace it")
    if not os.access(path.parent, os.W_OK):
        raise UsageError(f"{name}: --save {path}: cannot write in {path.parent}")


def pd_gains_type(text: str) -> Any:
    """An argparse type: Meta's PD gains as KP,KD,REF (``control.gains.parse_pd_gains``)."""
    from metawalker.control.gains import parse_pd_gains

    try:
        return parse_pd_gains(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--pd-gains {exc}") from None


def add_sensing(p: argparse.ArgumentParser) -> None:
    """The robot's sensing options (``metawalker.robot.sensing.Sensing``)."""
    p.add_argument(
        "--encoder-cpr",
        type=int_at_least("--encoder-cpr", 0, 2**24),
        default=0,
        metavar="N",
        help="joint angles as encoder counts, N per revolution, and rates as their differences per tick "
        "(default 0: exact angles and rates)",
    )
    p.add_argument(
        "--rate-filter-hz",
        type=non_negative_float("--rate-filter-hz", 1e5, "Hz"),
        default=0.0,
        metavar="HZ",
        help="with --encoder-cpr: a first-order low-pass filter on the differenced counts (default 0: none)",
    )
    p.add_argument(
        "--body-from",
        choices=["inclinometer", "ankle"],
        default="inclinometer",
        help="the body's absolute angle from an inclinometer (default, exact) or from the stance ankle's "
        "encoder, the foot taken as flat",
    )


def sensing_of(args: argparse.Namespace, name: str) -> Any:
    from metawalker.robot.sensing import Sensing

    try:
        return Sensing(args.encoder_cpr, args.rate_filter_hz, args.body_from)
    except ValueError as exc:
        raise UsageError(f"{name}: {exc}") from None
