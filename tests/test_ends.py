"""The rulebook of episode ends (metawalker.robot.ends): its order, its limits, its blow-ups."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from metawalker.robot.ends import (
    MAX_PENETRATION_M,
    OUTCOME_ORDER,
    EndRules,
    Outcome,
    clock_jumped,
    first_end,
    ran_away,
    timeout_steps,
    too_deep,
)
from metawalker.task.spec import Outcome as TaskOutcome


def test_the_task_and_the_rulebook_share_one_outcome() -> None:
    assert TaskOutcome is Outcome
    assert [o.value for o in OUTCOME_ORDER] == ["fall", "blowup", "footsteps", "timeout", "floor_ended"]


CASES = [
    # fell, blew_up, footsteps, control_steps, hip_x_m -> outcome (16 footsteps, 500 steps, floor to 10 m)
    ((True, True, 16, 500, 20.0), Outcome.FELL),
    ((False, True, 16, 500, 20.0), Outcome.BLEW_UP),
    ((False, False, 16, 500, 20.0), Outcome.FOOTSTEPS),
    ((False, False, 15, 500, 20.0), Outcome.TIMED_OUT),
    ((False, False, 15, 499, 9.5), Outcome.FLOOR_ENDED),
    ((False, False, 15, 499, 9.49), None),
]


@pytest.mark.parametrize(("state", "outcome"), CASES)
def test_the_first_end_in_the_documented_order_wins(state: tuple, outcome: Outcome | None) -> None:
    rules = EndRules.of(16, 20.0, 0.04, floor_end_x_m=10.0)
    assert rules.timeout_steps == 500
    assert rules.end(*state) is outcome
    every = [o for o in OUTCOME_ORDER if EndRules(*_only(o)).end(*state) is o]
    assert first_end(every) is outcome


def _only(outcome: Outcome) -> tuple:
    """EndRules arguments under which only ``outcome``'s limit applies."""
    limits = {Outcome.FOOTSTEPS: (16, None, math.inf), Outcome.TIMED_OUT: (None, 500, math.inf)}
    return limits.get(outcome, (None, None, 10.0 if outcome is Outcome.FLOOR_ENDED else math.inf))


def test_without_limits_only_a_fall_or_a_blowup_ends() -> None:
    rules = EndRules()
    assert rules.end(False, False, 10**6, 10**9, 1e6) is None
    assert rules.end(True, False, 0, 0) is Outcome.FELL
    assert not rules.floor_ends and EndRules(floor_end_x_m=3.0).floor_ends


@pytest.mark.parametrize("control_hz", [1.0, 20.0, 25.0, 30.0, 50.0, 400.0])
@pytest.mark.parametrize("timeout_s", [0.04, 1.0, 3.0, 20.0, 80.0, 33.3])
def test_the_timeout_is_the_first_control_step_at_the_limit(control_hz: float, timeout_s: float) -> None:
    """In control steps, as the on-board runtime counted it in seconds (``k dt >= timeout - 1e-9``)."""
    dt = 1.0 / control_hz
    k = timeout_steps(timeout_s, dt)
    assert k * dt >= timeout_s - 1e-9 and not (k - 1) * dt >= timeout_s - 1e-9


def test_blowups() -> None:
    v = np.zeros(9)
    assert not ran_away(v, 0.5, 100.0)
    assert ran_away(np.where(np.arange(9) == 4, np.nan, v), 0.5, 100.0)
    assert ran_away(np.where(np.arange(9) == 8, -100.0, v), 0.5, 100.0)
    assert ran_away(v, 10.0, 100.0) and ran_away(v, math.nan, 100.0)
    assert clock_jumped(0.0, 0.04, 0.02) and not clock_jumped(0.04 + 1e-12, 0.04, 0.02)
    assert too_deep(-MAX_PENETRATION_M - 1e-9) and not too_deep(-MAX_PENETRATION_M)
    assert not too_deep(math.nan) and not too_deep(math.inf)


def test_the_rulebook_imports_only_the_standard_library() -> None:
    import ast

    import metawalker.robot.ends as ends

    tree = ast.parse(Path(ends.__file__).read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert imported <= {"__future__", "enum", "math", "collections.abc", "dataclasses"}, imported
    code = (
        "import sys, metawalker.robot.ends\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('mujoco', 'numba')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
