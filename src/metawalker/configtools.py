"""Build frozen dataclasses from plain dicts (TOML, JSON) with errors that name the key path.

``from_dict(RunConfig, data, "run")`` checks every key against the dataclass's
fields, converts lists to tuples, checks types (int, float, str, bool, tuples,
nested dataclasses) and lets the dataclass's own ``__post_init__`` check values.
Every error is a :class:`ConfigError` whose message starts with the dotted path
of the offending key, e.g. ``run.learner.alpha: must be in (0, 1], got 2``.

The schema of every settings dataclass is declared here too: :func:`setting` gives a field
its unit, one-line doc and range (:class:`Range`), :func:`setting_docs` reads them back
and :func:`check_settings` checks an instance against them. The run, the learner, the tile
coder, the robot's logic and the experiment files all declare their settings this way, and
the command line, the Gymnasium environment, TOML, the policy file and ``docs/settings.md``
read them from there.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names its key path."""


class FieldError(ValueError):
    """Raised by a dataclass's own checks: which field is wrong, and why.

    :param field: the field's name (a dotted path below the dataclass is allowed).
    :param message: what is wrong, e.g. ``must be > 0, got -1``.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(value: Any, tp: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{path}: unexpected value {value!r}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a table of {_type_name(tp)} settings, got {value!r}")
        return from_dict(tp, value, path)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{path}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{path}: expected one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any], path: str) -> T:
    """Build dataclass ``cls`` from ``data``; errors name ``path.key``."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{path}.{unknown[0]}: unknown key (known keys: {', '.join(sorted(known))})")
    kwargs = {name: _convert(value, hints[name], f"{path}.{name}") for name, value in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except FieldError as exc:
        raise ConfigError(f"{path}.{exc.field}: {exc.message}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{path}: {exc}") from None


def to_dict(obj: Any) -> Any:
    """A dataclass (possibly nested) as plain JSON/TOML-ready values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    return obj


def lazy_exports(package: str, homes: dict[str, str], namespace: dict[str, Any]) -> tuple[Any, Any]:
    """A package's ``__getattr__`` and ``__dir__`` that import each name of ``homes``
    (``{name: submodule}``) from its submodule on first use and keep it in ``namespace``
    (the package's ``globals()``), so that importing the package imports none of them."""
    import importlib

    def getattr_(name: str) -> Any:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{home}"), name)
        namespace[name] = value
        return value

    def dir_() -> list[str]:
        return sorted({*namespace, *homes})

    return getattr_, dir_


@dataclass(frozen=True)
class Range:
    """The values a setting takes: numbers between ``low`` and ``high`` (each bound included
    unless ``low_open``/``high_open``; ``None``: no bound), or one of ``choices`` (strings).

    :param low: the smallest value (or the open bound with ``low_open``); ``None``: none.
    :param high: the largest value (or the open bound with ``high_open``); ``None``: none.
    :param low_open: ``low`` itself is refused.
    :param high_open: ``high`` itself is refused.
    :param choices: the allowed strings, instead of bounds.
    :param integer: whole numbers only (``int`` values, not ``bool``); otherwise any finite number.
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None
    integer: bool = False

    def text(self) -> str:
        """The range as written in messages and docs: ``(0, 100]``, ``[1, 1e+09]``, ``walk, cot``."""
        if self.choices is not None:
            return ", ".join(self.choices)
        low = "-inf" if self.low is None else _bound(self.low)
        high = "inf" if self.high is None else _bound(self.high)
        left = "(" if self.low_open or self.low is None else "["
        right = ")" if self.high_open or self.high is None else "]"
        return f"{left}{low}, {high}{right}"

    def contains(self, value: Any) -> bool:
        """Whether ``value`` is in the range (of the right kind: a string, an integer, a finite number)."""
        if self.choices is not None:
            return isinstance(value, str) and value in self.choices
        if isinstance(value, bool) or not isinstance(value, int if self.integer else int | float):
            return False
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or (value < self.high if self.high_open else value <= self.high)

    def must(self, unit: str = "") -> str:
        """What a value must be, for an error message: ``in (0, 100] N m``, ``an integer in [1, 16]``."""
        if self.choices is not None:
            return f"one of {self.text()}"
        return f"{'an integer ' if self.integer else ''}in {self.text()}{' ' + unit if unit else ''}"

    def check(self, field: str, value: Any, unit: str = "") -> None:
        """Raise :class:`FieldError` naming ``field`` and the range unless ``value`` is in it."""
        if not self.contains(value):
            raise FieldError(field, f"must be {self.must(unit)}, got {value!r}")


def _bound(x: float) -> str:
    """A range's bound as written: ``2^63 - 1`` for the largest seed, ``2^28`` for a large power of
    two, else ``%g`` (``1e+09``, ``0.5``)."""
    if isinstance(x, int) and x > 2**32 and (x + 1).bit_count() == 1:
        return f"2^{(x + 1).bit_length() - 1} - 1"
    if isinstance(x, int) and x >= 2**16 and x.bit_count() == 1:
        return f"2^{x.bit_length() - 1}"
    return f"{x:g}"


def setting(
    default: Any,
    unit: str,
    doc: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with its unit, one-line doc and range (:class:`Range`) in the field's
    metadata. Without ``low``, ``high`` or ``choices`` the setting declares no range (its checks,
    if any, are its class's code); an ``int`` field's range takes whole numbers only."""
    declared = (low, high, choices) != (None, None, None)
    bounds = Range(low, high, low_open, high_open, choices) if declared else None
    return dataclasses.field(default=default, metadata={"unit": unit, "doc": doc, "range": bounds})


def setting_docs(cls: type) -> dict[str, dict[str, Any]]:
    """``{name: {"default", "unit", "doc", "type", "range"}}`` of the settings of a dataclass
    (``range``: its :class:`Range`, or ``None``)."""
    out = {}
    for f in dataclasses.fields(cls):
        if "doc" in f.metadata:
            bounds = f.metadata["range"]
            if bounds is not None and f.type in ("int", int, "tuple[int, ...]"):
                bounds = dataclasses.replace(bounds, integer=True)
            out[f.name] = {
                "default": f.default,
                "unit": f.metadata["unit"],
                "doc": f.metadata["doc"],
                "type": f.type,
                "range": bounds,
            }
    return out


def check_settings(obj: Any) -> None:
    """Raise :class:`FieldError` (naming the field and its range) for the first setting of the
    dataclass ``obj`` outside its declared range; a tuple's range is each of its values'
    (named ``field[i]``)."""
    for name, d in setting_docs(type(obj)).items():
        if d["range"] is not None:
            value = getattr(obj, name)
            if isinstance(value, tuple):
                for i, v in enumerate(value):
                    d["range"].check(f"{name}[{i}]", v, d["unit"])
            else:
                d["range"].check(name, value, d["unit"])


def require_range(
    field: str, value: Any, low: float, high: float, unit: str = "", low_open: bool = False
) -> None:
    """Raise :class:`FieldError` unless ``value`` is a finite number in [low, high] (or (low, high]),
    for a number that is not a declared setting (those check their :class:`Range`)."""
    Range(low, high, low_open=low_open).check(field, value, unit)


def settings_rows(cls: type, prefix: str = "", instance: Any = None) -> list[dict[str, Any]]:
    """The declared settings of dataclass ``cls`` as rows ``{"key", "default", "unit", "range",
    "doc"}`` in declaration order: ``key`` prefixed (``learner.alpha``), ``default`` JSON-ready
    (``None`` for a required setting; ``instance``'s value instead, where given), ``range`` as
    text (``""``: none declared)."""
    rows = []
    for name, d in setting_docs(cls).items():
        if instance is not None:
            default = to_dict(getattr(instance, name))
        else:
            default = None if d["default"] is dataclasses.MISSING else to_dict(d["default"])
        bounds = d["range"].text() if d["range"] is not None else ""
        rows.append(
            {"key": prefix + name, "default": default, "unit": d["unit"], "range": bounds, "doc": d["doc"]}
        )
    return rows


def settings_table(rows: list[dict[str, Any]]) -> str:
    """Rows of :func:`settings_rows` as a Markdown table (``docs/settings.md``)."""
    import json
    import re

    lines = ["| setting | default | unit | range | what |", "|---|---|---|---|---|"]
    for s in rows:
        default = "required" if s["default"] is None else f"`{json.dumps(s['default'])}`"
        doc = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", s["doc"]).replace("``", "`").replace("|", "\\|")
        bounds = f"`{s['range']}`" if s["range"] else "-"
        lines.append(f"| `{s['key']}` | {default} | {s['unit'] or '-'} | {bounds} | {doc} |")
    return "\n".join(lines) + "\n"
