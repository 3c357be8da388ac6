"""The Walker's modelled motor: delay, lag and gain at physics rate, the PD's readings; off by default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import episode_of
from metawalker.control.pd import PDController
from metawalker.sim import kernel
from metawalker.sim.walker import Actuation, Walker
from metawalker.task.episode import run_episode
from metawalker.task.spec import TaskSpec

SPEC = TaskSpec()
N_SUB = round(1 / (SPEC.control_hz * SPEC.physics_dt_s))


class Recorder:
    """Meta's PD sampled once per control step, recording the motor torques it chose (N m)."""

    name = "recorder"
    inner_pd = None

    def __init__(self, walker: Walker) -> None:
        self.pd = PDController(rate_hz=None, in_loop=False)
        self.walker = walker
        self.motor: list[float] = []

    def reset(self, obs: np.ndarray) -> None:
        self.motor = []

    def torque(self, obs: np.ndarray) -> float:
        tau = self.pd.torque(obs)
        self.motor.append(self.walker.motor_torque(tau))
        return tau

    def observe(self, reward, obs, outcome) -> None:
        pass


def _walk(walker: Walker, controller, seconds: float = 4.0) -> tuple[object, np.ndarray]:
    rows: list[np.ndarray] = []
    summary = run_episode(
        episode_of(walker, seconds), controller, on_step=lambda ep: rows.append(ep.walker.data.qpos.copy())
    )
    return summary, np.array(rows)


@pytest.mark.parametrize("controller", ["in_loop_pd", "sampled_pd"])
def test_a_motor_model_with_nothing_in_it_gives_the_ideal_walk_bit_for_bit(controller: str) -> None:
    make = {"in_loop_pd": PDController, "sampled_pd": lambda: PDController(rate_hz=None, in_loop=False)}
    ideal, modelled = Walker(), Walker()
    modelled.set_actuation(Actuation())
    a, qa = _walk(ideal, make[controller]())
    b, qb = _walk(modelled, make[controller]())
    assert a == b
    assert qa.tobytes() == qb.tobytes()
    modelled.set_actuation(None)
    assert modelled._stepper is modelled._ideal_stepper  # the ideal motor's loop, untouched
    c, qc = _walk(modelled, make[controller]())
    assert c == a and qc.tobytes() == qa.tobytes()


@pytest.mark.parametrize("delay", [1, 7, N_SUB, N_SUB + 13])
def test_the_delay_shifts_the_torque_by_that_many_physics_steps(delay: int) -> None:
    """A 25 Hz walk with the delay against a walker driven by hand, one physics step at a time."""
    walker = Walker()
    walker.set_actuation(Actuation(delay_steps=delay))
    recorder = Recorder(walker)
    applied: list[float] = []
    ep = episode_of(walker, 3.0)
    ep.on_physics_step = lambda w: applied.append(float(w.data.ctrl[0]))
    summary = run_episode(ep, recorder)
    commands = np.repeat(np.array(recorder.motor), N_SUB)
    expected = np.concatenate([np.zeros(delay), commands])[: len(applied)]
    np.testing.assert_array_equal(np.array(applied), expected)
    # The same torques by hand, physics step by physics step, give the same walk bit for bit.
    hand = Walker(control_hz=round(1 / SPEC.physics_dt_s))
    hand.reset()
    for tau in expected:
        hand.step(tau)
    assert hand.data.qpos.tobytes() == walker.data.qpos.tobytes()
    assert hand.footsteps == summary.footsteps and hand.motor_work_j == walker.motor_work_j


def test_the_lag_is_a_first_order_step_response_and_the_gain_scales_and_clips() -> None:
    walker = Walker()
    tau_s = 0.004
    walker.set_actuation(Actuation(lag_s=tau_s))
    walker.reset()
    applied: list[float] = []
    walker.step_traced(2.0, lambda w: applied.append(float(w.data.ctrl[0])))
    k = np.arange(1, N_SUB + 1)
    np.testing.assert_allclose(applied, 2.0 * (1 - np.exp(-k * SPEC.physics_dt_s / tau_s)), rtol=1e-12)
    walker.set_actuation(Actuation())
    walker.reset()
    walker.torque_gain = 1.5
    walker.step(3.0)
    assert walker.data.ctrl[0] == 4.5
    walker.torque_gain = 3.0
    walker.step(3.0)
    assert walker.data.ctrl[0] == walker.torque_limit_nm


def test_the_python_loop_models_the_motor_like_the_compiled_one() -> None:
    def run(compiled: bool) -> np.ndarray:
        walker = Walker()
        walker.set_actuation(Actuation(delay_steps=11, lag_s=0.003, pd_angle_quantum_rad=2 * math.pi / 4096))
        walker._stepper = kernel.make_actuated_stepper(
            walker.model, walker.data, walker._act, walker._line, walker._noise, compiled=compiled
        )
        walker.set_pd(*PDController().inner_pd)
        walker.reset()
        rng = np.random.default_rng(3)
        rows = []
        for _ in range(25):
            walker.torque_gain = 1.0 + 0.1 * rng.standard_normal()
            walker.pd_sensor_noise[:] = 0.01 * rng.standard_normal((N_SUB, 2))
            walker.step(0.0)
            rows.append(np.concatenate([walker.data.qpos, walker.data.qvel, [walker.motor_work_j]]))
        return np.array(rows)

    np.testing.assert_array_equal(run(False), run(True))


def test_a_snapshot_keeps_the_motor_and_refuses_another_one() -> None:
    walker = Walker()
    walker.set_actuation(Actuation(delay_steps=30, lag_s=0.005))
    walker.reset()
    for _ in range(5):
        walker.step(1.0)
    snap = walker.snapshot()
    a = [walker.step(-1.0) for _ in range(3)]
    walker.restore(snap)
    b = [walker.step(-1.0) for _ in range(3)]
    assert a == b
    walker.set_actuation(None)
    with pytest.raises(ValueError, match="another motor model"):
        walker.restore(snap)


@pytest.mark.parametrize(
    ("actuation", "match"),
    [
        (Actuation(delay_steps=-1), "whole number of physics steps"),
        (Actuation(delay_steps=2.5), "whole number of physics steps"),
        (Actuation(lag_s=-0.01), "lag_s"),
        (Actuation(pd_angle_quantum_rad=math.nan), "pd_angle_quantum_rad"),
    ],
)
def test_impossible_motors_are_refused(actuation: Actuation, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Walker().set_actuation(actuation)


def test_the_ideal_motor_has_no_gain_to_set() -> None:
    with pytest.raises(RuntimeError, match="set_actuation"):
        Walker().torque_gain = 1.1
