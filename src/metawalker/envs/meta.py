"""Meta as a Gymnasium environment: ``gymnasium.make("metawalker/Meta-v1")``."""

from __future__ import annotations

import inspect
import re
import typing
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from metawalker.robot.logic import STATE_LAYOUT
from metawalker.robot.terrain import Terrain, TileTerrain, parse_terrain
from metawalker.sim.walker import PAPER_INITIAL, InitialCondition
from metawalker.task.episode import Episode
from metawalker.task.rewards import REWARD_PARTS
from metawalker.task.spec import Outcome, TaskSpec, setting_docs

FULL_OBSERVATION = (
    ("body_angle", "rad"),
    ("left_thigh_angle", "rad"),
    ("right_thigh_angle", "rad"),
    ("left_knee_angle", "rad"),
    ("right_knee_angle", "rad"),
    ("left_ankle_angle", "rad"),
    ("right_ankle_angle", "rad"),
    ("body_rate", "rad/s"),
    ("left_thigh_rate", "rad/s"),
    ("right_thigh_rate", "rad/s"),
    ("left_knee_rate", "rad/s"),
    ("right_knee_rate", "rad/s"),
    ("left_ankle_rate", "rad/s"),
    ("right_ankle_rate", "rad/s"),
    ("hip_height", "m"),
    ("hip_forward_velocity", "m/s"),
    ("left_foot_switch", "0/1"),
    ("right_foot_switch", "0/1"),
    ("right_leg_stands", "0/1"),
)
SYMMETRIC_OBSERVATION = tuple((name, unit) for name, unit, _ in STATE_LAYOUT)
"""The symmetric observation: the learner's state, in the robot logic's one layout."""
TASK_SETTINGS = setting_docs(TaskSpec)
"""The task's settings (:func:`~metawalker.task.spec.setting_docs` of ``TaskSpec``): the
environment's keyword arguments besides its own, with their defaults, units and docs."""
ENV_ARGUMENTS = {
    "observation": ("", '``"full"`` (19 numbers) or ``"symmetric"`` (the paper\'s 6)'),
    "reset_noise_scale": ("rad, rad/s", "uniform noise on the initial condition"),
    "n_discrete": ("", "``Discrete(n)`` torques instead of the ``Box``"),
    "render_mode": ("", '``"rgb_array"``: stick-figure frames (320 x 480 x 3)'),
}
"""The environment's own arguments, not task settings: ``{name: (unit, doc)}``."""


class MetaEnv(gym.Env[np.ndarray, np.ndarray]):
    """Meta, the planar 7-link passive dynamic walker of Schuitema et al. (2005), with one hip motor.

    The robot walks on a floor (flat, random tiles or a ramp) under a hip torque
    chosen once per control step (``control_hz``, 25 Hz by default); the physics
    (MuJoCo, ``physics_dt_s`` steps, 0.5 ms by default: 80 per control step) and
    the robot's own logic (foot switches, knee latches, heel-strike detection) run in
    between. The reward is one of the paper's optimization problems, computed by
    the same trainer as metawalker's Q(lambda) learner. See ``docs/model.md``
    for the model and ``docs/learner.md`` for the reward schemes.

    ## Action Space

    ``Box(-8, 8, (1,), float32)``: the hip torque in N m (the paper's motor
    limit). With ``observation="full"`` it is the motor torque on the angle
    ``left thigh - right thigh`` (positive swings the right leg forward relative
    to the left); with ``observation="symmetric"`` it is the torque on the swing
    leg relative to the stance leg (positive swings the swing leg forward), and
    the environment negates it on the motor when the right leg stands, as the
    paper's learner does. With ``n_discrete=60`` (``metawalker/MetaDiscrete-v1``)
    the action space is ``Discrete(60)``: the paper's 60 torques evenly spaced
    over [-8, 8] N m.

    ## Observation Space

    ``observation="full"`` (default), ``Box(-inf, inf, (19,), float64)``. Angles
    are absolute (from the vertical, positive when the top of the link is ahead
    of its bottom) for the body and thighs, relative for knees (flexion positive)
    and ankles (toe-down positive):

    | index | observation | unit |
    |-------|-------------|------|
    | 0 | body angle | rad |
    | 1 | left thigh angle | rad |
    | 2 | right thigh angle | rad |
    | 3 | left knee angle | rad |
    | 4 | right knee angle | rad |
    | 5 | left ankle angle | rad |
    | 6 | right ankle angle | rad |
    | 7 | body angular velocity | rad/s |
    | 8 | left thigh angular velocity | rad/s |
    | 9 | right thigh angular velocity | rad/s |
    | 10 | left knee angular velocity | rad/s |
    | 11 | right knee angular velocity | rad/s |
    | 12 | left ankle angular velocity | rad/s |
    | 13 | right ankle angular velocity | rad/s |
    | 14 | hip height above the floor under it | m |
    | 15 | hip forward velocity | m/s |
    | 16 | left foot switch | 0 or 1 |
    | 17 | right foot switch | 0 or 1 |
    | 18 | right leg is the stance leg | 0 or 1 |

    ``observation="symmetric"``, ``Box(-inf, inf, (6,), float64)``: the paper's
    learner state, in stance/swing terms (mirrored whenever the stance leg
    changes; the feet are not in it):

    | index | observation | unit |
    |-------|-------------|------|
    | 0 | stance thigh angle (absolute) | rad |
    | 1 | stance thigh angular velocity | rad/s |
    | 2 | swing thigh angle (absolute) | rad |
    | 3 | swing thigh angular velocity | rad/s |
    | 4 | swing shank angle (absolute) | rad |
    | 5 | swing shank angular velocity | rad/s |

    ## Rewards

    The trainer of ``problem`` (the paper, sections III-E to III-H; ``docs/learner.md``)::

        reward = footstep + work + time + backward

    with ``footstep`` = +10 per counted footstep (walk) or +200/+150/+350 per
    metre of footstep length (cot/speed/speed_cot), ``work`` = -8.3 per joule of
    positive motor work by default (cot, speed_cot; ``work_measure``), ``time`` =
    -56 per second (speed, speed_cot),
    ``backward`` = -333 per second in which the hip moves backward (all). The
    parts are in ``info["reward_footstep"]``, ``info["reward_work"]``,
    ``info["reward_time"]`` and ``info["reward_backward"]``; they sum to the reward.

    ## Starting State

    The paper's initial condition: left leg 0.17 rad, right leg -0.5 rad (the
    swing leg reaching forward), every body turning forward at 0.55 rad/s about
    the stance foot's contact; the left leg stands. ``reset_noise_scale`` adds
    uniform noise of that size (rad, rad/s) to the two leg angles and the
    angular velocity. On a tiled floor the tile heights are drawn anew at every
    reset, from the environment's seeded generator.

    ## Episode End

    The same rules as the paper's learner (:class:`metawalker.task.Outcome`,
    in ``info["outcome"]``): ``terminated`` when the robot falls (head, hip or a
    knee touches the floor) or after ``max_footsteps`` counted footsteps (16, the
    paper's episode length: the task is done); ``truncated`` after
    ``episode_timeout_s`` of simulated time or at the end of a finite floor.
    A numerical blow-up of the simulation is ``truncated`` too, with
    ``info["discard_transition"] = True``: Gymnasium has no way to say "learn
    nothing from this step", which is what metawalker's own learner does; the
    observation returned is then the last physical one, from before the step.

    ## Arguments

    ``gymnasium.make("metawalker/Meta-v1", problem="cot", terrain="tiles:1",
    control_hz=25.0, observation="symmetric")``

    Every argument is a keyword. The task's settings are those of
    :class:`metawalker.task.TaskSpec` (``docs/settings.md``), under the same
    names and with the same defaults as the learner's ``RunConfig`` and the
    command line; ``observation``, ``reset_noise_scale``, ``n_discrete`` and
    ``render_mode`` are the environment's own. This table is generated from
    their declarations:

    {arguments}

    ## Info

    ``footsteps`` (counted so far), ``outcome`` (``None`` while running, else
    ``footsteps``, ``fall``, ``timeout``, ``floor_ended`` or ``blowup``),
    ``discard_transition``, ``hip_x_m``, ``hip_speed_mps`` (instantaneous),
    ``average_speed_mps``, ``motor_work_j``, ``cost_of_transport`` (so far;
    ``inf`` before the hip has moved forward), ``time_s``, ``stance`` and the
    four reward parts.

    ## Version History

    * v1: today's model: a 0.5 ms physics step with the converged contact (time
      constant 1.25 ms, ``docs/model.md``), Meta's PD at 2 kHz in the physics
      loop, and the per-joule reward charging positive motor work by default
      (``work_measure="positive"``: braking is free).
    * v0: the former model (a 1 ms physics step, a 10 ms contact, the per-joule
      reward charging all motor work); no longer registered, since this package
      no longer builds that contact: ``gymnasium.make`` of a v0 id says that it
      is deprecated and names v1.

    Reference: E. Schuitema, D. G. E. Hobbelen, P. P. Jonker, M. Wisse,
    J. G. D. Karssen, "Using a controller based on reinforcement learning for a
    passive dynamic walking robot", TU Delft, 2005.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        *,
        terrain: str | Terrain = TaskSpec.terrain,
        observation: str = "full",
        reset_noise_scale: float = 0.0,
        n_discrete: int | None = None,
        render_mode: str | None = None,
        **task: Any,
    ) -> None:
        """Meta on ``terrain`` (a spec string or a :class:`~metawalker.robot.terrain.Terrain`) under
        the task settings ``task`` (:data:`TASK_SETTINGS`; the class docstring's table).

        An argument that is neither raises ``TypeError``; a bad value, ``ValueError``.
        """
        unknown = [name for name in task if name not in TASK_SETTINGS]
        if unknown:
            raise TypeError(
                f"MetaEnv() got unexpected keyword argument(s) {', '.join(map(repr, unknown))}; "
                f"it takes {', '.join(inspect.signature(MetaEnv).parameters)}"
            )
        floor = parse_terrain(terrain) if isinstance(terrain, str) else terrain
        self.task = TaskSpec(**task, terrain=floor.spec())
        if observation not in ("full", "symmetric"):
            raise ValueError(f"observation must be 'full' or 'symmetric', got {observation!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not (np.isfinite(reset_noise_scale) and 0 <= reset_noise_scale <= 0.2):
            raise ValueError(f"reset_noise_scale must be in [0, 0.2] rad (rad/s), got {reset_noise_scale}")
        self.problem = self.task.problem
        self.symmetric = observation == "symmetric"
        self.reset_noise_scale = reset_noise_scale
        self.render_mode = render_mode
        self.walker = self.task.walker(floor)
        self.episode = Episode(self.walker, self.task, self.task.scheme())
        self.scheme = self.episode.scheme
        self.metadata = dict(self.metadata, render_fps=self.task.control_hz)
        self.torques: np.ndarray | None = None
        torque_limit_nm = self.task.torque_limit_nm
        if n_discrete is None:
            self.action_space = spaces.Box(-torque_limit_nm, torque_limit_nm, shape=(1,), dtype=np.float32)
        else:
            if (
                isinstance(n_discrete, bool)
                or not isinstance(n_discrete, int | np.integer)
                or not (2 <= n_discrete <= 10_000)
            ):
                raise ValueError(f"n_discrete must be an integer in [2, 10000], got {n_discrete!r}")
            self.torques = np.linspace(-torque_limit_nm, torque_limit_nm, int(n_discrete))
            self.action_space = spaces.Discrete(int(n_discrete))
        n = len(SYMMETRIC_OBSERVATION) if self.symmetric else len(FULL_OBSERVATION)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
        self._renderer = None
        self._last_parts = dict.fromkeys(REWARD_PARTS, 0.0)
        self._last_obs: np.ndarray | None = None

    # ------------------------------------------------------------------ gym API
    def reset(
        self,
        *,
        seed: int | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode from the paper's initial condition (plus optional noise)."""
        super().reset(seed=seed)
        terrain = self.walker.terrain
        if isinstance(terrain, TileTerrain):
            self.walker.set_tile_heights(terrain.draw_heights(self.np_random))
        initial = PAPER_INITIAL
        if self.reset_noise_scale > 0:
            u = self.np_random.uniform(-self.reset_noise_scale, self.reset_noise_scale, size=3)
            initial = InitialCondition(
                PAPER_INITIAL.stance_thigh_rad + u[0],
                PAPER_INITIAL.swing_thigh_rad + u[1],
                PAPER_INITIAL.angular_velocity_rps + u[2],
            )
        self.episode.reset(initial)
        self._last_parts = dict.fromkeys(REWARD_PARTS, 0.0)
        self._last_obs = self._get_obs()
        return self._last_obs, self._get_info(None)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply the hip torque (or the torque of a discrete action) for one control step."""
        tau = self._torque_of(action)
        reward, outcome = self.episode.step(tau, symmetric=self.symmetric)
        self._last_parts = self.scheme.parts(
            self.episode.last, self.walker.control_dt_s, self.episode.last_work_j
        )
        terminated = outcome is not None and outcome.terminal
        truncated = outcome is not None and not outcome.terminal
        if outcome is Outcome.BLEW_UP:
            obs = self._last_obs
        else:
            obs = self._last_obs = self._get_obs()
        return obs, float(reward), terminated, truncated, self._get_info(outcome)

    def _torque_of(self, action: Any) -> float:
        """The hip torque (N m) of ``action``; ``ValueError`` if it is not in the action space."""
        if self.torques is not None:
            if isinstance(action, np.ndarray) and action.shape == ():
                action = action.item()
            if isinstance(action, bool) or not isinstance(action, int | np.integer):
                raise ValueError(f"a Discrete({len(self.torques)}) action must be an integer, got {action!r}")
            if not 0 <= action < len(self.torques):
                raise ValueError(f"action {action} is outside Discrete({len(self.torques)})")
            return float(self.torques[int(action)])
        a = np.asarray(action)
        if a.shape not in ((1,), ()) or a.dtype.kind not in "fiu":
            raise ValueError(f"the action must be one hip torque, shape (1,), got {action!r}")
        tau = float(a.reshape(-1)[0])
        if not np.isfinite(tau):
            raise ValueError(f"the action (hip torque) must be finite, got {tau}")
        limit = self.walker.torque_limit_nm
        if abs(tau) > limit * (1 + 1e-6):  # float32 rounding of the bounds is allowed
            raise ValueError(f"the action {tau:g} N m is outside the action space [-{limit:g}, {limit:g}]")
        return min(max(tau, -limit), limit)

    def render(self) -> np.ndarray | None:
        """A stick-figure frame (``render_mode="rgb_array"``), else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        from metawalker.sim.stickfigure import StickFigureRenderer, snapshot

        if self._renderer is None:
            self._renderer = StickFigureRenderer()
        w = self.walker
        label = f"{self.problem}  t = {w.time_s:5.2f} s   footsteps {w.footsteps}"
        return self._renderer.rgb(snapshot(w, self._renderer, label))

    # ------------------------------------------------------------------ parts
    def _get_obs(self) -> np.ndarray:
        w = self.walker
        if self.symmetric:
            return w.obs.copy()
        angles, rates = w.joint_angles(), w.joint_rates()
        left, right = w.foot_switches()
        return np.array(
            [
                angles.body,
                *angles.thighs,
                *angles.knees,
                *angles.ankles,
                rates.body,
                *rates.thighs,
                *rates.knees,
                *rates.ankles,
                w.hip_height_m,
                w.hip_speed_mps,
                float(left),
                float(right),
                1.0 if w.mirrored else 0.0,
            ]
        )

    def _get_info(self, outcome: Outcome | None) -> dict[str, Any]:
        w = self.walker
        info = {
            "footsteps": w.footsteps,
            "outcome": None if outcome is None else outcome.value,
            "discard_transition": outcome is not None and outcome.discards_last,
            "hip_x_m": w.hip_x_m,
            "hip_speed_mps": w.hip_speed_mps,
            "average_speed_mps": w.average_speed_mps,
            "motor_work_j": w.motor_work_j,
            "cost_of_transport": w.cost_of_transport,
            "time_s": w.time_s,
            "stance": w.stance,
        }
        for name, value in self._last_parts.items():
            info[f"reward_{name}"] = value
        return info


def _signature() -> inspect.Signature:
    """``MetaEnv.__init__``'s signature as callers see it: ``self``, the task settings in their
    declaration order (``terrain`` with its ``Terrain`` too), then the environment's own."""
    params = list(inspect.signature(MetaEnv.__init__, eval_str=True).parameters.values())
    own = {p.name: p for p in params}
    hints = typing.get_type_hints(TaskSpec)
    settings = [
        own.get(name)
        or inspect.Parameter(
            name, inspect.Parameter.KEYWORD_ONLY, default=d["default"], annotation=hints[name]
        )
        for name, d in TASK_SETTINGS.items()
    ]
    env_only = [p for p in params[1:] if p.name not in TASK_SETTINGS and p.kind is not p.VAR_KEYWORD]
    return inspect.Signature([params[0], *settings, *env_only], return_annotation=None)


def _arguments_table(signature: inspect.Signature) -> list[str]:
    """The docstring's table of arguments: name, default, unit and doc of each, in signature order."""
    rows = ["| argument | default | unit | meaning |", "|----------|---------|------|---------|"]
    for name, p in list(signature.parameters.items())[1:]:
        if name in TASK_SETTINGS:
            d = TASK_SETTINGS[name]
            unit, doc = d["unit"], d["doc"] + (", or a ``Terrain``" if name == "terrain" else "")
        else:
            unit, doc = ENV_ARGUMENTS[name]
        doc = doc.replace("|", "\\|")
        rows.append(f"| ``{name}`` | ``{p.default!r}`` | {unit or '-'} | {doc} |")
    return rows


MetaEnv.__init__.__signature__ = _signature()  # type: ignore[attr-defined]
if MetaEnv.__doc__:  # None under python -OO
    MetaEnv.__doc__ = re.sub(
        r"^( *)\{arguments\}$",
        lambda m: "\n".join(m.group(1) + row for row in _arguments_table(MetaEnv.__init__.__signature__)),
        MetaEnv.__doc__,
        flags=re.M,
    )
