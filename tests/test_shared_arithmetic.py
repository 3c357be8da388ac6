"""One implementation, compiled and plain: the robot's logic and the learner's arithmetic.

The physics loop and the learner run Numba-compiled forms of plain Python
functions that the on-board runtime runs as they are; these tests check the two
forms agree bit for bit, and that the loop's step length (forward kinematics of
the joint angles) is the feet's distance that MuJoCo computes.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import episode_of
from metawalker.control.pd import PDController
from metawalker.learning import compiled
from metawalker.learning.qlambda import LearnerParams, QLambdaAgent
from metawalker.learning.tilecoding import DEFAULT_STATE_RANGES, TileCoder, TileCodingConfig
from metawalker.robot import logic
from metawalker.robot.terrain import parse_terrain
from metawalker.sim import kernel
from metawalker.sim.walker import Walker
from metawalker.task.episode import run_episode


def _states(n: int, seed: int) -> np.ndarray:
    """States inside and well outside the tile coder's ranges."""
    lo = np.array([r[0] for r in DEFAULT_STATE_RANGES])
    hi = np.array([r[1] for r in DEFAULT_STATE_RANGES])
    return lo - 0.5 * (hi - lo) + np.random.default_rng(seed).random((n, 6)) * 2.0 * (hi - lo)


def test_compiled_and_plain_tile_hashing_give_the_same_weights() -> None:
    params = LearnerParams()
    coder = TileCoder(TileCodingConfig(), params.actions(8.0), seed=11)
    out_c = np.empty((60, 10), dtype=np.int64)
    for s in _states(300, seed=1):
        compiled.all_features(s, *coder.kernel_args(), out_c)
        np.testing.assert_array_equal(coder.all_features(s), out_c)  # the method runs the plain form


def test_a_plain_agent_learns_what_the_compiled_agent_learns_bit_for_bit() -> None:
    """Exploration, trace cuts, terminal and bootstrapped ends, two episodes: the same, bit for bit."""
    params = LearnerParams(epsilon=0.3)
    coder = TileCoder(TileCodingConfig(table_size=2**16), params.actions(8.0), seed=5)
    fast = QLambdaAgent(coder, params, seed=9)
    plain = QLambdaAgent(coder, params, seed=9, compiled=False)
    states = _states(120, seed=2)
    rewards = np.random.default_rng(3).normal(size=120)
    cuts = 0
    for episode, terminal in ((slice(0, 70), True), (slice(70, 120), False)):
        s = states[episode]
        assert fast.begin(s[0], 0.3) == plain.begin(s[0], 0.3)
        for state, r in zip(s[1:], rewards[episode][1:], strict=True):
            assert fast.step(r, state, 0.3) == plain.step(r, state, 0.3)
            assert fast.last_action_explored == plain.last_action_explored
            assert fast.trace() == plain.trace()
            cuts += fast.last_action_explored
        fast.end(1.0, s[-1], terminal)
        plain.end(1.0, s[-1], terminal)
        assert fast.weights.tobytes() == plain.weights.tobytes()
    assert cuts >= 10  # exploratory actions did cut the trace
    for state in states[:50]:
        assert fast.greedy(state) == plain.greedy(state)
        assert fast.q_values(state).tobytes() == plain.q_values(state).tobytes()


@pytest.mark.parametrize("terrain", ["flat", "ramp:3:0.5"])
def test_the_step_length_from_the_encoders_is_the_feet_distance_mujoco_computes(terrain: str) -> None:
    """At every heel strike: forward kinematics of the joint angles against MuJoCo's foot bodies.

    MuJoCo computes the touch sensors and body positions before it integrates
    a step, so after the step they describe the previous state: the loop takes
    the step length from the joint angles before the step, and so do the feet.
    """
    walker = Walker(terrain=parse_terrain(terrain))
    feet = [walker.model.body(f"foot_{s}").id for s in "LR"]
    checked = []

    def at_physics_step(w: Walker) -> None:
        if w._out[logic.OUT_FOOTSTEPS] == 1.0:
            landing = 0 if w.stance == "L" else 1
            xpos = w.data.xpos
            expected = xpos[feet[landing], 0] - xpos[feet[1 - landing], 0]
            checked.append((w._out[logic.OUT_STEP_LENGTH], expected))

    walker.step = lambda tau: Walker.step_traced(walker, tau, at_physics_step)
    run_episode(episode_of(walker, 6.0), PDController())
    assert len(checked) >= 3
    for measured, expected in checked:
        assert measured == pytest.approx(expected, abs=1e-12)
        assert 0.3 < measured < 0.5


def test_the_compiled_loop_and_the_plain_python_loop_share_the_robot_logic() -> None:
    """The loop's Python fallback runs the very functions the runtime runs: same trajectory, same events."""

    def run(compiled_loop: bool) -> tuple:
        walker = Walker()
        if not compiled_loop:
            walker._stepper = kernel.make_stepper(walker.model, walker.data, compiled=False)
        s = run_episode(episode_of(walker, 3.0), PDController())
        return s.footsteps, walker.touchdowns, walker.motor_work_j, walker.data.qpos.tobytes()

    assert run(False) == run(True)


def test_numba_cache_is_dropped_when_a_called_file_changes(tmp_path) -> None:
    from metawalker.jitcache import drop_stale_cache

    entry, dep = tmp_path / "entry.py", tmp_path / "dep.py"
    entry.write_text("x = 1\n")
    dep.write_text("def f(): return 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    compiled_file = cache / "entry.f-1.py311.nbi"
    other = cache / "other.f-1.py311.nbi"
    for p in (compiled_file, other):
        p.write_text("")
    assert drop_stale_cache(str(entry), [str(dep)])  # no stamp yet: dropped
    compiled_file.write_text("")
    assert not drop_stale_cache(str(entry), [str(dep)]) and compiled_file.exists()
    dep.write_text("def f(): return 2\n")
    assert drop_stale_cache(str(entry), [str(dep)])
    assert not compiled_file.exists() and other.exists()
