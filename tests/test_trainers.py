"""The trainer's reward schemes against the paper's reward constants (sections III-E to III-H)."""

from __future__ import annotations

import pytest

from metawalker.sim.walker import StepResult
from metawalker.task.rewards import PROBLEMS, WALK_FOOTSTEP_REWARD, reward_scheme

DT = 0.04
STEP = StepResult(footsteps=1, step_length_m=0.4, touchdowns=1, work_j=2.0, hip_dx_m=0.02)
BACK = StepResult(footsteps=0, step_length_m=0.0, touchdowns=0, work_j=0.5, hip_dx_m=-0.001)

EXPECTED = {
    # problem: (reward of STEP, reward of BACK)
    "walk": (WALK_FOOTSTEP_REWARD, -333 * DT),
    "cot": (200 * 0.4 - 8.3 * 2.0, -8.3 * 0.5 - 333 * DT),
    "speed": (150 * 0.4 - 56 * DT, -56 * DT - 333 * DT),
    "speed_cot": (350 * 0.4 - 8.3 * 2.0 - 56 * DT, -8.3 * 0.5 - 56 * DT - 333 * DT),
}


@pytest.mark.parametrize("problem", PROBLEMS)
def test_rewards_match_the_spec(problem: str) -> None:
    scheme = reward_scheme(problem)
    forward, backward = EXPECTED[problem]
    assert scheme.reward(STEP, DT, STEP.work_j) == pytest.approx(forward)
    assert scheme.reward(BACK, DT, BACK.work_j) == pytest.approx(backward)


@pytest.mark.parametrize("problem", ["cot", "speed_cot"])
def test_a_reward_charging_positive_work_needs_that_work(problem: str) -> None:
    scheme = reward_scheme(problem)
    with pytest.raises(ValueError, match=r"positive work.*work_j"):
        scheme.reward(STEP, DT)
    with pytest.raises(ValueError, match=r"positive work.*work_j"):
        scheme.parts(STEP, DT)
    assert reward_scheme(problem, work_measure="motor").reward(STEP, DT) == pytest.approx(
        scheme.reward(STEP, DT, 2.0)
    )
    assert reward_scheme("speed").reward(STEP, DT) == pytest.approx(EXPECTED["speed"][0])


@pytest.mark.parametrize("problem", PROBLEMS)
def test_parts_sum_to_the_reward(problem: str) -> None:
    scheme = reward_scheme(problem)
    for step in (STEP, BACK):
        parts = scheme.parts(step, DT, step.work_j)
        assert set(parts) == {"footstep", "work", "time", "backward"}
        assert sum(parts.values()) == pytest.approx(scheme.reward(step, DT, step.work_j))


def test_only_counted_footsteps_pay() -> None:
    stretched = StepResult(footsteps=0, step_length_m=0.0, touchdowns=1, work_j=0.0, hip_dx_m=0.01)
    for problem in PROBLEMS:
        assert reward_scheme(problem).parts(stretched, DT, 0.0)["footstep"] == 0.0


def test_unknown_problem_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown problem"):
        reward_scheme("dance")


def test_work_measures_charge_what_they_name() -> None:
    """motor: the kernel's |tau w| integral; positive: its positive part; decision: from the state."""
    import numpy as np

    from metawalker.learning.tilecoding import STATE_NAMES
    from metawalker.robot.logic import STANCE_THIGH_RATE, SWING_THIGH_RATE
    from metawalker.runs import RunConfig, make_episode

    assert (STATE_NAMES[STANCE_THIGH_RATE], STATE_NAMES[SWING_THIGH_RATE]) == (
        "stance_thigh_rate",
        "swing_thigh_rate",
    )
    torques = [6.0, -6.0, 3.0, -8.0, 8.0, 0.0, -2.0, 5.0] * 3
    charged = {}
    for measure in ("motor", "positive", "decision"):
        episode = make_episode(RunConfig(problem="cot", work_measure=measure))
        obs = episode.reset()
        rows = []
        for t in torques:
            before = obs.copy()
            positive = episode.walker.positive_work_j
            reward, outcome = episode.step(t)
            expected = {
                "motor": episode.last.work_j,
                "positive": episode.walker.positive_work_j - positive,
                "decision": abs(t) * abs(before[3] - before[1]) / 25.0,
            }[measure]
            assert episode.last_work_j == pytest.approx(expected, rel=1e-12, abs=1e-15)
            assert reward == pytest.approx(
                200.0 * episode.last.step_length_m
                - 8.3 * expected
                - (333.0 / 25 if episode.last.hip_dx_m < 0 else 0)
            )
            rows.append(episode.last_work_j)
            if outcome is not None:
                break
        charged[measure] = np.array(rows)
    n = min(len(v) for v in charged.values())
    # Braking happens in this sequence, so the positive part is less, never more.
    assert np.all(charged["positive"][:n] <= charged["motor"][:n] + 1e-12)
    assert charged["positive"][:n].sum() < charged["motor"][:n].sum()
    assert not np.allclose(charged["decision"][:n], charged["motor"][:n])


def test_unknown_work_measure_is_refused() -> None:
    from metawalker.runs import RunConfig

    with pytest.raises(ValueError, match="work_measure"):
        RunConfig(work_measure="electrical")
