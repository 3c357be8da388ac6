"""Results folders swept from small experiment files, for the tests of the report and the studies."""

from __future__ import annotations

import json
from pathlib import Path


def swept(folder: Path, experiments: dict[str, str]) -> Path:
    """``folder/out``, swept from experiment files ``{name: the rest of its [experiment] table}``."""
    from metawalker.experiments.backends import LocalBackend
    from metawalker.pipeline import run_experiments

    files = []
    for name, rest in experiments.items():
        path = folder / f"{name}.toml"
        path.write_text(f'[experiment]\nname = "{name}"\nproblems = ["walk"]\n{rest}')
        files.append(path)
    out = folder / "out"
    outcome, _ = run_experiments(files, "default", out, LocalBackend(2), progress=False)
    assert not outcome.failed
    return out


ROBUSTNESS = 'kind = "robustness"\nseeds = 1\nminutes = {}\nheights_cm = [1.0]\neval_floors = 2\n'
"""A robustness experiment of one seed, ``minutes`` of learning on 1 cm tiles, 2 evaluation floors."""


def two_robustness_experiments(folder: Path) -> Path:
    """A results folder with two robustness experiments, ``base`` and ``change``, of one seed each."""
    return swept(folder, {"base": ROBUSTNESS.format(0.2), "change": ROBUSTNESS.format(0.3)})


def kept_on_three_floors(out: Path) -> list[Path]:
    """The outcomes kept of :func:`two_robustness_experiments`'s controllers on 3 floors of seed
    1000, checked: two learned walkers and the PD (one run shared by both experiments), each
    repeating its run's own 2 floors first."""
    kept = sorted((out / "floors3-seed1000").glob("*.json"))
    assert len(kept) == 3
    for path in kept:
        more = json.loads(path.read_text())
        first = json.loads((out / "runs" / path.stem / "evaluation.json").read_text())
        assert len(more["runs"]) == 3 and more["runs"][:2] == first["runs"]
    return kept
