"""Long learning runs (minutes of wall time): run with ``./run test -m slow``."""

from __future__ import annotations

import pytest

from metawalker.runs import RunConfig, learn


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_walk_is_learned_within_30_simulated_minutes(seed: int) -> None:
    """The paper: walking is found "often under 30 minutes of simulation time"."""
    result = learn(RunConfig(problem="walk", seed=seed, minutes=30.0))
    assert result.summary["first_walk_minutes"] is not None


@pytest.mark.slow
@pytest.mark.parametrize(
    ("problem", "minutes"),
    # CoT learns more slowly than the others (docs/results.md): 5 of 50 seeds had
    # not walked after 60 minutes; seed 0 walks after 5 (cot_baseline.toml, 2026-12-20).
    [("cot", 120.0), ("speed", 60.0), ("speed_cot", 60.0)],
)
def test_each_optimization_problem_learns_to_walk(problem: str, minutes: float) -> None:
    result = learn(RunConfig(problem=problem, seed=0, minutes=minutes))
    assert result.summary["walking_tests"] > 0
