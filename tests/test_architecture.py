"""The rooms of the package and the one direction of their imports.

The flow is robot -> sim -> task -> control / learning -> io -> runs / runtime -> envs ->
experiments -> report -> pipeline / analysis -> benchmarks -> commands -> cli: a module
may import from its own room and from rooms before it, never after. Private
names (``_x``) are not imported across modules. Each module also imports
alone, in a fresh interpreter, so no import circle hides behind import order.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "metawalker"

ROOMS = [
    ("configtools", "jitcache"),
    ("robot",),
    ("sim",),
    ("task",),
    ("control", "learning"),
    ("io",),
    ("runs", "runtime"),
    ("envs",),
    ("experiments",),
    ("report",),
    ("pipeline", "analysis"),
    ("benchmarks",),
    ("commands",),
    ("cli",),
]
"""Rooms in flow order; rooms in one tuple are side by side and do not import each other."""

RANK = {room: rank for rank, rooms in enumerate(ROOMS) for room in rooms}


def _modules() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if p.name != "__init__.py" or p.parent != SRC)


def _room(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "metawalker" else None


def _name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out.extend((a.name, []) for a in node.names)
    return out


def test_every_room_is_placed() -> None:
    rooms = {_room(_name(p)) for p in _modules()}
    assert rooms - set(RANK) == set(), "a new room must be placed in the flow (ROOMS above)"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: _name(p))
def test_imports_flow_one_way_and_use_no_private_names(path: Path) -> None:
    me = _name(path)
    my_room = _room(me)
    for module, names in _imports(path):
        room = _room(module)
        if room is None:
            continue
        if my_room is not None and room != my_room:
            assert RANK[room] < RANK[my_room], f"{me} imports {module}: {room} comes after {my_room}"
        if module != me:
            private = [n for n in names if n.startswith("_")]
            assert not private, f"{me} imports private names {private} from {module}"


def test_every_module_imports_alone() -> None:
    names = [_name(p) for p in _modules()]
    code = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    for m in [m for m in sys.modules if m.startswith('metawalker')]:\n"
        "        del sys.modules[m]\n"
        "    importlib.import_module(name)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


def _edges() -> dict[str, set[str]]:
    """Module -> the package's modules it imports, at the top or inside a function."""
    names = {_name(p): p for p in _modules()}
    edges: dict[str, set[str]] = {}
    for me, path in names.items():
        out = edges.setdefault(me, set())
        for module, imported in _imports(path):
            subs = [f"{module}.{n}" for n in imported if f"{module}.{n}" in names]
            out.update(subs or ([module] if module in names else []))
        out.discard(me)
    return edges


def test_no_import_circle_even_inside_functions() -> None:
    edges = _edges()
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                circle = [*path[path.index(nxt) :], nxt]
                raise AssertionError("import circle: " + " -> ".join(circle))
            if nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
