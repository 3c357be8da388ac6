"""The worked example of one's own controller and learner (examples/own_controller.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from metawalker.cli import main
from metawalker.control.plugin import load_controller

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "own_controller.py"


def test_ones_own_controller_walks_from_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", "--controller", f"{EXAMPLE}:LeadController", "--duration", "10", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["controller"] == "lead-pd"
    assert out["footsteps"] >= 12 and out["ended_by"] == "timeout"  # it walks, as Meta's PD at 25 Hz


def test_ones_own_learner_runs_in_the_episode_loop_and_is_seeded() -> None:
    import sys

    learner = load_controller(f"{EXAMPLE}:ReferenceSearch")
    assert learner.name == "reference-search"
    module = sys.modules[type(learner).__module__]
    a, b = module.search(episodes=4, seed=3), module.search(episodes=4, seed=3)
    assert a == b and len(a) == 4
    assert len({ref for ref, _, _ in a}) == 4  # a new candidate every episode


@pytest.mark.parametrize(
    ("ref", "message"),
    [
        ("LeadController", "name a controller as FILE.py:NAME or package.module:NAME"),
        (f"{EXAMPLE}:Missing", "has no class or function 'Missing'"),
        ("no_such_module_xyz:Thing", "no_such_module_xyz: cannot import it"),
        ("collections:OrderedDict", "OrderedDict lacks reset, torque, observe"),
    ],
)
def test_a_bad_reference_is_a_one_line_error(ref: str, message: str) -> None:
    with pytest.raises(ValueError) as info:
        load_controller(ref)
    assert message in str(info.value) and "\n" not in str(info.value)
