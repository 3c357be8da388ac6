"""Learners beyond the paper: presets, and the residual on Meta's PD."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from metawalker.configtools import ConfigError
from metawalker.control.pd import PDController, PDGains
from metawalker.experiments.tasks import Task
from metawalker.io.policyfile import load_policy
from metawalker.learning.qlambda import GreedyPolicy, LearningController, QLambdaAgent
from metawalker.learning.tilecoding import TileCoder
from metawalker.runs import PRESETS, RunConfig, learn, make_episode
from metawalker.runtime import OnboardController, run_loop
from metawalker.runtime.robotstate import read_robot_state
from metawalker.sim.walker import Walker
from metawalker.task.episode import Episode, run_episode

SMALL = {"table_size": 2**14}
"""A small table: the C export compiles in a second."""


def _spelled_out(name: str) -> dict:
    """The preset's settings written out by hand, as a user would without the preset."""
    settings = PRESETS[name].settings
    return {k: (dict(v) if isinstance(v, dict) else v) for k, v in settings.items()}


@pytest.mark.parametrize("name", list(PRESETS))
def test_a_preset_and_its_settings_spelled_out_give_the_same_run_id(name: str) -> None:
    given = {"problem": "walk", "seed": 3, "minutes": 60.0}
    by_name = RunConfig.from_dict(given | {"preset": name})
    by_hand = RunConfig.from_dict(given | _spelled_out(name))
    assert by_name == by_hand
    ids = {Task("learn", config=c, label="x").run_id for c in (by_name, by_hand)}
    assert len(ids) == 1


def test_the_paper_preset_changes_nothing_and_keeps_the_published_run_ids() -> None:
    assert RunConfig.from_dict({"preset": "paper", "seed": 7}).to_dict() == RunConfig(seed=7).to_dict()
    assert not any(k.startswith("residual") for k in RunConfig(seed=7).to_dict())


def test_settings_given_beside_a_preset_win() -> None:
    config = RunConfig.from_dict({"preset": "residual", "residual_pd_nm": 1.0, "learner": {"n_actions": 11}})
    assert config.residual_pd_nm == 1.0 and config.learner.n_actions == 11
    assert config.learner.init_high == 0.0  # the rest of the preset's learner table stays


def test_an_unknown_preset_names_the_presets() -> None:
    with pytest.raises(ConfigError, match=r"run\.preset: unknown preset 'nope'.*residual"):
        RunConfig.from_dict({"preset": "nope"}, "run")


def test_a_residual_needs_an_odd_number_of_offsets_and_a_range_within_the_motor() -> None:
    with pytest.raises(ConfigError, match="n_actions: must be odd"):
        RunConfig.from_dict({"preset": "residual", "learner": {"n_actions": 20}})
    with pytest.raises(ConfigError, match="residual_pd_nm: must be at most torque_limit_nm = 8 N m"):
        RunConfig.from_dict({"preset": "residual", "residual_pd_nm": 9.0})


def test_residual_offsets_start_at_zero_and_span_the_range() -> None:
    actions = RunConfig.from_dict({"preset": "residual"}).actions()
    assert actions[0] == 0.0 and len(actions) == 21
    assert actions.min() == -2.0 and actions.max() == 2.0
    assert np.allclose(np.sort(actions), np.linspace(-2.0, 2.0, 21))


def _walk(controller, seconds: float = 3.0) -> list[np.ndarray]:
    walker = Walker()
    inner = controller.inner_pd
    walker.set_pd(*inner)
    walker.reset()
    states = []
    for _ in range(round(seconds * walker.control_hz)):
        walker.step_symmetric(controller.torque(walker.obs))
        states.append(walker.data.qpos.copy())
    return states


class _Offset:
    """A residual controller that always asks for the same offset."""

    name = "offset"

    def __init__(self, offset_nm: float, gains: PDGains) -> None:
        self.offset, self.inner_pd = offset_nm, (gains, None, True)

    def torque(self, obs: np.ndarray) -> float:
        return self.offset


def test_a_zero_residual_is_meta_s_pd_bit_for_bit() -> None:
    pd = PDController(rate_hz=None)
    assert [s.tobytes() for s in _walk(_Offset(0.0, pd.gains))] == [s.tobytes() for s in _walk(pd)]


def test_a_constant_residual_is_the_pd_with_its_reference_moved_by_offset_over_kp() -> None:
    # kp (ref - lead) + c == kp (ref + c / kp - lead): the offset is added before the clip and
    # mirrored with the PD at every heel strike (a wrongly mirrored one walks another gait).
    gains, c = PDGains(), 0.8
    moved = PDController(
        PDGains(gains.kp_nm_per_rad, gains.kd_nms_per_rad, gains.reference_rad + c / 20.0), rate_hz=None
    )
    plain = _walk(PDController(rate_hz=None))
    a, b = _walk(_Offset(c, gains)), _walk(moved)
    assert np.max(np.abs(np.array(a) - np.array(b))) < 1e-6
    assert np.max(np.abs(np.array(a) - np.array(plain))) > 1e-3


def test_a_fresh_residual_learner_walks_as_meta_s_pd(tmp_path: Path) -> None:
    config = RunConfig.from_dict({"preset": "residual", "seed": 2, "minutes": 0.2})
    pd = run_episode(make_episode(config, scheme=False), PDController())
    result = learn(config, out_dir=tmp_path)
    first = result.curve[0]
    assert first.footsteps == 16 and first.hip_speed_mps == pytest.approx(pd.hip_speed_mps, rel=0.02)
    # The policy file keeps the residual: loaded, it runs Meta's PD with its offsets.
    policy = load_policy(tmp_path / "policy.npz")
    greedy = policy.greedy_controller()
    assert greedy.inner_pd is not None and greedy.inner_pd[2] is True
    loaded = run_episode(make_episode(config, scheme=False), greedy)
    own = run_episode(
        make_episode(config, scheme=False), result.agent.greedy_controller(inner_pd=config.inner_pd())
    )
    assert loaded == own
    assert loaded.footsteps == result.curve[-1].footsteps


# --------------------------------------------------------------------------- on board
def _traced(config: RunConfig, controller, terrain: str = "flat") -> tuple:
    """The simulator's walk of ``controller``: every tick's readings and applied torque, the control ends."""
    start, ticks, torques, ends = [], [], [], []
    episode = make_episode(config, terrain)
    traced = Episode(
        episode.walker,
        episode.spec,
        episode.scheme,
        on_physics_step=lambda w: (ticks.append(w.readings()), torques.append(float(w.data.ctrl[0]))),
    )

    def on_step(ep: Episode) -> None:
        if ep.last is None:
            start.append(ep.walker.readings())
        else:
            ends.append(len(ticks))

    summary = run_episode(traced, controller, on_step=on_step)
    return start[0], ticks, torques, ends, summary


def _replay(ctl: OnboardController, start, ticks, torques, ends) -> None:
    cmd = ctl.start(start)
    assert cmd.hip_torque_nm == torques[0]
    for j, readings in enumerate(ticks):
        cmd = ctl.on_physics_tick(readings)
        if j + 1 in ends and ctl.outcome is None:
            cmd = ctl.on_control_tick(readings)
        if j + 1 < len(ticks):
            assert cmd.hip_torque_nm == torques[j + 1], f"torque of tick {j + 1}"


def test_the_on_board_runtime_runs_the_residual_tick_by_tick_as_the_simulator(tmp_path: Path) -> None:
    config = RunConfig.from_dict({"preset": "residual", "seed": 4, "minutes": 0.3, "terrain": "tiles:1.5"})
    result = learn(config, out_dir=tmp_path)
    assert len(set(result.agent.weights.tolist())) > 1  # it learned: not the all-zero table
    greedy = load_policy(tmp_path / "policy.npz").greedy_controller()
    walk = _traced(config, greedy, "tiles:1.5:3")
    assert len(set(walk[2])) > 100  # Meta's PD plus the offsets: a new torque at every tick
    _replay(OnboardController.from_file(tmp_path / "policy.npz"), *walk[:4])
    # Learning on board: the same weights as the simulator's learner after two episodes.
    policy = load_policy(tmp_path / "policy.npz")
    agent = QLambdaAgent(policy.coder, config.learner, config.seed, weights=policy.weights)
    learner = LearningController(
        agent, 1 / config.control_hz, policy.metadata["learning_time_s"], config.inner_pd()
    )
    walks = [_traced(config, learner, f"tiles:1.5:{k}") for k in (5, 6)]
    ctl = OnboardController.from_file(tmp_path / "policy.npz", keep_learning=True)
    for walk in walks:
        _replay(ctl, *walk[:4])
    assert ctl.weights.tobytes() == agent.weights.tobytes()
    assert ctl.weights.tobytes() != policy.weights.tobytes()


ALL_EXTRAS = ("swing_foot_height", "swing_foot_reach", "since_heel_strike", "footsteps")


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) on this machine")
@pytest.mark.parametrize(
    ("learning", "extras"), [(False, ()), (True, ()), (False, ALL_EXTRAS), (True, ALL_EXTRAS[::-1])]
)
def test_the_c_controller_runs_the_residual_as_the_on_board_runtime(
    tmp_path: Path, learning: bool, extras: tuple[str, ...]
) -> None:
    """The exported C controller, in its own process on the robot link (unpaced: no command late),
    runs Meta's PD with the learned offsets at every tick: its walk on tiles, greedy or learning, is
    the NumPy runtime's bit for bit (which is the simulator's, above), and so are the weights; with
    the extra state dimensions too."""
    from metawalker.runtime.cloop import CControllerProcess, build_robot_program, run_c_loop
    from metawalker.sim.link import SimLink

    config = RunConfig.from_dict(
        {"preset": "residual_robust", "seed": 4, "minutes": 0.3, "terrain": "tiles:1.5", "tiles": SMALL}
        | ({"state_extras": list(extras)} if extras else {})
    )
    learn(config, out_dir=tmp_path)
    policy = load_policy(tmp_path / "policy.npz")
    assert len(set(policy.weights.tolist())) > 1

    def link() -> SimLink:
        return SimLink(make_episode(config, "tiles:1.5:3").walker)

    program = build_robot_program(policy, tmp_path / "c", learning=learning)
    python_link, c_link = link(), link()
    ctl = OnboardController(policy, keep_learning=learning)
    expected = run_loop(python_link, ctl, 6.0)
    process = CControllerProcess(program, tmp_path / "robot.state")
    try:
        got = run_c_loop(c_link, process, 6.0, realtime=False, restart_after_end=learning)
        if learning:
            process.save()
    finally:
        process.close()
    assert got.footsteps == expected.footsteps >= 4 and got.outcomes == expected.outcomes
    assert (got.ticks, got.motor_work_j, got.distance_m) == (
        expected.ticks,
        expected.motor_work_j,
        expected.distance_m,
    )
    assert c_link.walker.data.qpos.tobytes() == python_link.walker.data.qpos.tobytes()
    assert got.late_commands == 0
    if learning:
        assert got.episodes == expected.episodes
        assert read_robot_state(tmp_path / "robot.state").weights.tobytes() == ctl.weights.tobytes()


# --------------------------------------------------------------------------- what the learner sees


def test_state_extras_add_tile_coded_dimensions_and_keep_the_published_run_ids() -> None:
    assert "state_extras" not in RunConfig(seed=7).to_dict()  # the paper's runs keep their ids
    config = RunConfig(seed=7, state_extras=("footsteps", "swing_foot_height"))
    tiles = config.tiles
    assert tiles.n_state == 8
    assert tiles.state_ranges[6:] == ((0.0, 16.0), (-0.02, 0.27))  # the extras' defaults, in their order
    assert tiles.state_tiles[6:] == (4, 5)
    spelled = RunConfig.from_dict(
        {"seed": 7, "state_extras": ["footsteps", "swing_foot_height"], "tiles": tiles.to_dict()}
    )
    assert spelled == config
    ids = {Task("learn", config=c, label="x").run_id for c in (config, spelled)}
    assert len(ids) == 1
    assert RunConfig.from_dict(config.to_dict()) == config


@pytest.mark.parametrize(
    ("run", "message"),
    [
        ({"state_extras": ["knee_height"]}, r"state_extras\[0\]: must be one of swing_foot_height"),
        ({"state_extras": ["footsteps", "footsteps"]}, "'footsteps' is named twice"),
        (
            {"state_extras": ["footsteps"], "tiles": {"state_ranges": [[0, 1]] * 8, "state_tiles": [5] * 8}},
            r"tiles\.state_ranges: needs 6 entries .* or 7",
        ),
        ({"tiles": {"state_ranges": [[0, 1]] * 7, "state_tiles": [5] * 7}}, r"tiles\.state_ranges: needs 6"),
    ],
)
def test_bad_state_extras_are_refused_by_name(run: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        RunConfig.from_dict(run, "run")


class _SeeingPD(PDController):
    state_extras = ALL_EXTRAS


def test_the_extras_are_the_ankles_where_mujoco_puts_them_and_the_logic_s_clock_and_count() -> None:
    import mujoco

    from metawalker.task.spec import TaskSpec

    episode = make_episode(TaskSpec(terrain="tiles:1.5:3", max_footsteps=16), scheme=False)
    walker = episode.walker
    model, kin = walker.model, mujoco.MjData(walker.model)
    ankles = [model.joint(f"ankle_{side}").id for side in "LR"]
    rows = []

    def check(ep: Episode) -> None:
        kin.qpos[:] = walker.data.qpos
        mujoco.mj_kinematics(model, kin)  # data.xanchor is of the step's start: recompute it
        stance = 0 if walker.stance == "L" else 1
        swing, ahead = kin.xanchor[ankles[1 - stance]], kin.xanchor[ankles[stance]]
        rows.append((*walker.obs[6:], swing[2] - ahead[2], swing[0] - ahead[0], walker.footsteps))

    summary = run_episode(episode, _SeeingPD(PDGains(40.0, 2.0, 0.7)), on_step=check)
    assert summary.footsteps == 16
    x = np.array(rows)
    assert walker.obs.shape == (10,)
    np.testing.assert_allclose(x[:, 0], x[:, 4], rtol=0, atol=1e-12)  # swing ankle height above the stance's
    np.testing.assert_allclose(x[:, 1], x[:, 5], rtol=0, atol=1e-12)  # and its lead
    assert x[:, 0].max() > 0.1 and x[:, 1].min() < -0.3 < 0.3 < x[:, 1].max()
    assert np.array_equal(x[:, 3], x[:, 6])  # the footsteps so far
    clock = x[1:, 2]
    restarts = np.flatnonzero(np.diff(clock) < 0) + 1
    assert len(restarts) >= 16 and np.all(clock[restarts] < 0.04)  # reset at every heel strike
    # Without extras the walker is back to the six dimensions.
    run_episode(episode, PDController())
    assert walker.obs.shape == (6,)


def test_a_policy_that_sees_extras_runs_on_board_as_in_the_simulator(tmp_path: Path) -> None:
    config = RunConfig.from_dict(
        {
            "preset": "residual_robust",
            "state_extras": list(ALL_EXTRAS),
            "seed": 4,
            "minutes": 0.3,
            "terrain": "tiles:1.5",
        }
    )
    result = learn(config, out_dir=tmp_path)
    assert len(set(result.agent.weights.tolist())) > 1
    policy = load_policy(tmp_path / "policy.npz")
    assert policy.metadata["state"][6:] == list(ALL_EXTRAS)
    greedy = policy.greedy_controller()
    assert greedy.state_extras == ALL_EXTRAS
    walk = _traced(config, greedy, "tiles:1.5:3")
    _replay(OnboardController.from_file(tmp_path / "policy.npz"), *walk[:4])
    agent = QLambdaAgent(policy.coder, config.learner, config.seed, weights=policy.weights)
    learner = LearningController(
        agent, 1 / config.control_hz, policy.metadata["learning_time_s"], config.inner_pd(), ALL_EXTRAS
    )
    walks = [_traced(config, learner, f"tiles:1.5:{k}") for k in (5, 6)]
    ctl = OnboardController.from_file(tmp_path / "policy.npz", keep_learning=True)
    for walk in walks:
        _replay(ctl, *walk[:4])
    assert ctl.weights.tobytes() == agent.weights.tobytes() != policy.weights.tobytes()


def test_a_state_of_the_wrong_size_is_refused_not_hashed(tmp_path: Path) -> None:
    config = RunConfig(seed=2, state_extras=("footsteps",))
    agent = QLambdaAgent(TileCoder(config.tiles, config.actions(), seed=2), config.learner, 2)
    with pytest.raises(ValueError, match="the tile coder has 7 state dimensions, the state 8"):
        agent.greedy_controller(state_extras=("swing_foot_height", "since_heel_strike"))
    blind = GreedyPolicy(agent.weights, agent.coder, state_extras=("footsteps",))
    blind.state_extras = ()  # as if a loop forgot to set the walker up
    with pytest.raises(ValueError, match="the state has 6 dimensions, the policy's tile coder 7"):
        run_episode(make_episode(config, scheme=False), blind)
