"""The Gymnasium environment: API compliance, determinism, rewards, observations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import metawalker  # noqa: F401 - registers the environments
from metawalker.envs import DISCRETE_ENV_ID, ENV_ID
from metawalker.envs.meta import FULL_OBSERVATION, MetaEnv
from metawalker.task.rewards import PROBLEMS


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        (ENV_ID, {}),
        (ENV_ID, {"observation": "symmetric", "problem": "cot"}),
        (DISCRETE_ENV_ID, {}),
        (ENV_ID, {"terrain": "tiles:1", "render_mode": "rgb_array"}),
    ],
)
def test_check_env_passes(env_id: str, kwargs: dict) -> None:
    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_spaces() -> None:
    env = gym.make(ENV_ID)
    assert env.action_space.shape == (1,) and env.action_space.high[0] == 8.0
    assert env.observation_space.shape == (len(FULL_OBSERVATION),)
    d = gym.make(DISCRETE_ENV_ID)
    assert d.action_space.n == 60
    assert gym.make(ENV_ID, observation="symmetric").observation_space.shape == (6,)


def _rollout(env: gym.Env, seed: int, steps: int = 200) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    rows = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-8, 8, size=1).astype(np.float32))
        rows.append(np.append(obs, r))
        if term or trunc:
            obs, _ = env.reset()
    return np.concatenate([np.ravel(r) for r in rows])


def test_reset_with_a_seed_is_deterministic() -> None:
    kwargs = {"terrain": "tiles:1", "reset_noise_scale": 0.02}
    a = _rollout(gym.make(ENV_ID, **kwargs), seed=5)
    b = _rollout(gym.make(ENV_ID, **kwargs), seed=5)
    c = _rollout(gym.make(ENV_ID, **kwargs), seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("problem", PROBLEMS)
def test_info_parts_sum_to_the_reward(problem: str) -> None:
    env = gym.make(ENV_ID, problem=problem, observation="symmetric")
    obs, _ = env.reset(seed=0)
    seen_footstep = False
    for _ in range(300):
        tau = 6.0 * np.tanh(2.0 * (0.6 - (obs[0] - obs[2])) - 0.3 * (obs[1] - obs[3]))  # a PD-like policy
        obs, reward, term, trunc, info = env.step(np.array([tau], dtype=np.float32))
        parts = sum(info[f"reward_{k}"] for k in ("footstep", "work", "time", "backward"))
        assert reward == pytest.approx(parts, abs=1e-12)
        seen_footstep |= info["reward_footstep"] > 0
        if term or trunc:
            break
    assert seen_footstep


def test_observation_matches_the_walker_state() -> None:
    env = MetaEnv()
    obs, _ = env.reset(seed=0)
    for _ in range(12):  # into the first swing, the left leg still standing
        obs, *_ = env.step(np.array([2.0], dtype=np.float32))
    s = env.walker.state()
    assert obs[0] == pytest.approx(s.body_angle)
    assert tuple(obs[1:3]) == pytest.approx(s.thigh_angles)
    assert tuple(obs[3:5]) == pytest.approx(s.knee_angles)
    assert tuple(obs[8:10]) == pytest.approx(s.thigh_rates)
    assert obs[14] == pytest.approx(s.hip_xz[1] - env.walker.floor_height_at(s.hip_xz[0]))
    assert obs[15] == pytest.approx(s.hip_velocity_xz[0])
    assert tuple(obs[16:18]) == tuple(float(x) for x in s.foot_switches)
    assert obs[18] == (1.0 if s.stance == "R" else 0.0)
    sym = MetaEnv(observation="symmetric")
    sym_obs, _ = sym.reset(seed=0)
    np.testing.assert_array_equal(sym_obs, sym.walker.obs)


def _pd(obs: np.ndarray) -> np.ndarray:
    tau = float(np.clip(20 * (0.6 - (obs[0] - obs[2])) - 3 * (obs[1] - obs[3]), -8, 8))
    return np.array([tau], dtype=np.float32)


def test_symmetric_actions_are_mirrored_onto_the_motor() -> None:
    """The swing-leg torque reaches the motor as is while the left leg stands, negated once the right does."""
    env = MetaEnv(observation="symmetric")
    obs, _ = env.reset(seed=0)
    env.step(np.array([3.0], dtype=np.float32))
    assert env.walker.data.ctrl[0] == pytest.approx(3.0)  # left leg stands at the start
    while env.walker.stance == "L":
        obs, _, term, trunc, _ = env.step(_pd(obs))
        assert not (term or trunc)
    env.step(np.array([3.0], dtype=np.float32))
    assert env.walker.data.ctrl[0] == pytest.approx(-3.0)
    # The full observation's actions are the motor's own, whichever leg stands.
    raw = MetaEnv()
    raw.reset(seed=0)
    raw.step(np.array([3.0], dtype=np.float32))
    assert raw.walker.data.ctrl[0] == pytest.approx(3.0)


def test_episode_ends() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    while True:
        _, _, term, trunc, info = env.step(np.array([0.0], dtype=np.float32))
        if term or trunc:
            break
    assert term and info["outcome"] == "fall"
    pd = MetaEnv(observation="symmetric", max_footsteps=3)
    obs, _ = pd.reset(seed=0)
    while True:
        obs, _, term, trunc, info = pd.step(_pd(obs))
        if term or trunc:
            break
    # Reaching the footstep limit ends the task: terminal, as for the paper's learner.
    assert term and not trunc and info["outcome"] == "footsteps" and info["footsteps"] == 3
    slow = MetaEnv(observation="symmetric", episode_timeout_s=0.2)
    obs, _ = slow.reset(seed=0)
    for _ in range(5):
        obs, _, term, trunc, info = slow.step(_pd(obs))
    assert trunc and not term and info["outcome"] == "timeout"


class _Scripted:
    """Plays a torque function of (step, obs) through the learner's episode loop."""

    name = "scripted"
    inner_pd = None

    def __init__(self, fn) -> None:
        self.fn, self.k, self.rewards, self.outcomes = fn, 0, [], []

    def reset(self, obs) -> None:
        self.k = 0

    def torque(self, obs) -> float:
        return float(np.float32(self.fn(self.k, obs)))

    def observe(self, reward, obs, outcome) -> None:
        self.k += 1
        self.rewards.append(reward)
        self.outcomes.append(outcome)


@pytest.mark.parametrize(
    ("problem", "script", "max_footsteps"),
    [
        ("walk", lambda k, obs: 0.0, 16),  # falls
        ("speed_cot", lambda k, obs: _pd(obs)[0], 4),  # reaches the footstep limit
        ("cot", lambda k, obs: 6.0 * np.sin(0.3 * k), 16),  # falls after flailing
    ],
)
def test_the_env_and_the_learner_agree_on_every_end_and_reward(problem, script, max_footsteps) -> None:
    from metawalker.runs import RunConfig, make_episode
    from metawalker.task.episode import run_episode

    config = RunConfig(problem=problem, max_footsteps=max_footsteps)
    learner = _Scripted(script)
    summary = run_episode(make_episode(config), learner)
    env = MetaEnv(**config.task_kwargs(), observation="symmetric")
    obs, _ = env.reset(seed=0)
    rewards, k = [], 0
    while True:
        obs, r, term, trunc, info = env.step(np.array([script(k, obs)], dtype=np.float32))
        rewards.append(r)
        k += 1
        if term or trunc:
            break
    assert rewards == learner.rewards
    assert info["outcome"] == summary.outcome.value
    assert term == summary.outcome.terminal and trunc == (not summary.outcome.terminal)
    assert info["footsteps"] == summary.footsteps


def test_render_gives_frames() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (320, 480, 3) and frame.dtype == np.uint8
    assert frame.std() > 5


def test_bad_arguments_are_refused() -> None:
    for kwargs in (
        {"problem": "dance"},
        {"observation": "pixels"},
        {"render_mode": "human"},
        {"terrain": "lava"},
        {"control_hz": 30.0},
    ):
        with pytest.raises(ValueError):
            MetaEnv(**kwargs)


def test_the_symmetric_observation_is_the_robots_state_layout() -> None:
    """The environment's symmetric observation and its documented table are the robot logic's one
    state layout (index, description, unit)."""
    import re

    from metawalker.envs.meta import SYMMETRIC_OBSERVATION, MetaEnv
    from metawalker.robot.logic import STATE_LAYOUT

    assert tuple((name, unit) for name, unit, _ in STATE_LAYOUT) == SYMMETRIC_OBSERVATION
    doc = MetaEnv.__doc__.split('``observation="symmetric"``, ``Box', 1)[1]
    rows = re.findall(r"^\s*\| (\d+) \| ([^|]+) \| ([^|]+) \|$", doc, flags=re.M)[: len(STATE_LAYOUT)]
    assert [(int(i), d.strip(), u.strip()) for i, d, u in rows] == [
        (i, desc, unit) for i, (_, unit, desc) in enumerate(STATE_LAYOUT)
    ]


def test_v1_ids_are_todays_model_and_v0_is_refused_as_deprecated() -> None:
    """Gymnasium's version history: the ids moved to v1 with the physics and reward changes; a v0
    id names its successor."""
    from gymnasium.error import DeprecatedEnv

    from metawalker.envs.meta import MetaEnv

    assert (ENV_ID, DISCRETE_ENV_ID) == ("metawalker/Meta-v1", "metawalker/MetaDiscrete-v1")
    for old, new in (("metawalker/Meta-v0", ENV_ID), ("metawalker/MetaDiscrete-v0", DISCRETE_ENV_ID)):
        with pytest.raises(DeprecatedEnv, match=new.replace("/", ".")):
            gym.make(old)
    env = gym.make(ENV_ID).unwrapped
    assert env.walker.physics.physics_dt_s == 0.0005 and env.task.work_measure == "positive"
    assert "1 ms steps" not in MetaEnv.__doc__ and "## Version History" in MetaEnv.__doc__


OTHER_VALUES = {
    "control_hz": 50.0,
    "physics_dt_s": 0.00025,
    "max_footsteps": 8,
    "episode_timeout_s": 5.0,
    "torque_limit_nm": 6.0,
    "knee_release_delay_s": 0.05,
    "min_step_length_m": 0.2,
    "touch_threshold_n": 1.0,
    "knee_straight_rad": 0.03,
    "knee_flexed_rad": 0.15,
    "max_hip_angle_rad": 1.0,
    "min_step_interval_s": 0.15,
    "max_speed": 500.0,
    "motor_lag_ms": 8.0,
    "problem": "cot",
    "terrain": "tiles:1:0",
    "walk_footstep_reward": 5.0,
    "work_measure": "motor",
}
"""A valid value other than the default for every task setting (a new setting needs one here)."""
ENV_ONLY = {"observation", "reset_noise_scale", "n_discrete", "render_mode"}


def test_the_env_takes_exactly_the_task_settings_with_their_declared_defaults() -> None:
    """Walk ``TaskSpec``'s settings against the environment: each is a keyword argument of
    ``MetaEnv`` (its signature, ``help()``) with the declared default, reaches the env's task when
    given, also through ``gymnasium.make``; no other argument is taken."""
    import inspect
    import pydoc
    import re

    from metawalker.task.spec import TaskSpec, setting_docs

    settings = setting_docs(TaskSpec)
    params = inspect.signature(MetaEnv).parameters
    assert set(params) == set(settings) | ENV_ONLY
    assert all(p.kind is p.KEYWORD_ONLY for p in params.values())
    assert set(OTHER_VALUES) == set(settings), "give each task setting a non-default value here"
    helped = pydoc.plain(pydoc.render_doc(MetaEnv))
    for name, d in settings.items():
        assert params[name].default == d["default"], name
        assert re.search(rf"\b{name}: [^=]+ = {re.escape(repr(d['default']))}", helped), name
        assert OTHER_VALUES[name] != d["default"], name
        assert getattr(MetaEnv(**{name: OTHER_VALUES[name]}).task, name) == OTHER_VALUES[name], name
    assert MetaEnv().task == TaskSpec()
    assert gym.make(ENV_ID, **OTHER_VALUES).unwrapped.task == TaskSpec(**OTHER_VALUES)
    discrete = gym.make(DISCRETE_ENV_ID, problem="speed", terrain="tiles:1:0").unwrapped
    assert discrete.task == TaskSpec(problem="speed", terrain="tiles:1:0") and discrete.action_space.n == 60
    with pytest.raises(TypeError) as refused:
        MetaEnv(max_footstep=3, seed=0)
    message = str(refused.value)
    assert "\n" not in message and "'max_footstep'" in message and "'seed'" in message
    assert all(name in message for name in params)


def test_the_docstring_tables_every_argument_from_its_declaration() -> None:
    """``MetaEnv``'s table of arguments has one row per task setting, with the default, unit and
    doc of its declaration, and one per argument of the environment's own."""
    import re

    from metawalker.task.spec import TaskSpec, setting_docs

    rows = re.findall(r"^\s*\| ``(\w+)`` \| ``(.*?)`` \| (.*?) \| (.*) \|$", MetaEnv.__doc__, flags=re.M)
    table = {name: (default, unit, doc) for name, default, unit, doc in rows}
    assert len(rows) == len(table)
    assert set(table) == set(setting_docs(TaskSpec)) | ENV_ONLY
    for name, d in setting_docs(TaskSpec).items():
        default, unit, doc = table[name]
        assert default == repr(d["default"]) and unit == (d["unit"] or "-"), name
        assert doc.replace("\\|", "|").startswith(d["doc"]), name
