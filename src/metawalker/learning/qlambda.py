"""Watkins' Q(lambda) on a tile-coded, linear Q function.

The learner of the paper (section III-C/D), as in Sutton and Barto's linear
gradient-descent Watkins' Q(lambda) with replacing traces:

* ``delta = r + gamma * max_a' Q(s', a') - Q(s, a)`` after every transition;
  every weight in the eligibility trace moves by ``alpha * delta * e``, so
  Q(s, a) itself (the average of its tiles) moves by ``alpha * delta``, as in the
  paper's equation (2);
* the weights of (s, a) get trace 1 (**replacing** traces, *[choice]*: with
  consecutive control steps sharing most tiles, accumulating traces would grow
  to about 1 / (1 - gamma lambda) = 12.5 and multiply the step size);
* after a greedy action every trace decays by ``gamma * lambda``; after an
  **exploratory** action (one whose Q is below the maximum) the trace is cut to
  zero: this is what makes it Watkins' Q(lambda) and not "naive" Q(lambda);
* traces below ``trace_threshold`` are dropped, so memory stays bounded.

Exploration is epsilon-greedy; the caller passes epsilon for each step (the
paper's ``0.05 * 0.9999 ** t``, t in simulated seconds of learning). Random
numbers come from a seeded NumPy generator in blocks, so one seed gives one
result, bit for bit.

The arithmetic (:mod:`metawalker.learning.arithmetic`: ``step``,
``greedy_action`` and what they call) is plain Python over NumPy arrays,
written once: :mod:`metawalker.learning.compiled` compiles it with Numba,
which the agent uses in simulation, and the on-board runtime runs it as is
(``QLambdaAgent(..., compiled=False)``). Importing this module needs neither
Numba nor MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from metawalker.configtools import FieldError, check_settings, setting
from metawalker.learning.arithmetic import (
    I_LAST_EXPLORED,
    I_NTRACE,
    I_RAND,
    I_SIZE,
    StepMode,
    clear_trace,
    greedy_action,
    step,
)
from metawalker.learning.tilecoding import TileCoder
from metawalker.robot.logic import STATE_SIZE

if TYPE_CHECKING:
    from metawalker.task.spec import Outcome

_CONTINUE, _TERMINAL, _TRUNCATED, _BEGIN = (
    int(m) for m in (StepMode.CONTINUE, StepMode.TERMINAL, StepMode.TRUNCATED, StepMode.BEGIN)
)


MAX_ACTIONS = 1000
"""The most discrete hip torques (the paper: 60): 1000 are 0.016 N m apart at Meta's 8 N m, finer
than its motor; every control step evaluates Q for all of them."""


@dataclass(frozen=True)
class LearnerParams:
    """Parameters of Watkins' Q(lambda) and its exploration (the paper's values).

    Each field is a run setting (``learner.NAME``) declared with its range; the paper gives
    every default but ``trace_threshold`` *[choice]*.
    """

    alpha: float = setting(0.25, "", "learning rate", low=0.0, low_open=True, high=1.0)
    gamma: float = setting(1.0, "", "discount per control step", low=0.0, high=1.0)
    lam: float = setting(0.92, "", "trace decay lambda", low=0.0, high=1.0)
    epsilon: float = setting(0.05, "", "exploration rate at the start of learning", low=0.0, high=1.0)
    epsilon_decay_per_s: float = setting(
        0.9999,
        "per s",
        "epsilon is multiplied by this per simulated second of learning",
        low=0.0,
        low_open=True,
        high=1.0,
    )
    n_actions: int = setting(
        60,
        "",
        "number of discrete hip torques, evenly spaced over the episode's [-torque limit, +torque limit]",
        low=2,
        high=MAX_ACTIONS,
    )
    trace_threshold: float = setting(
        1e-3,
        "",
        "traces below this are dropped [choice] (0.92^83: traces older than 83 greedy steps)",
        low=0.0,
        low_open=True,
        high=1.0,
        high_open=True,
    )
    init_low: float = setting(0.0, "", "weights start uniform in [init_low, init_high]", low=-1e9, high=1e9)
    init_high: float = setting(1.0, "", "the top of that range (at least init_low)", low=-1e9, high=1e9)

    def __post_init__(self) -> None:
        check_settings(self)
        if self.init_high < self.init_low:
            raise FieldError("init_high", f"must be >= init_low = {self.init_low}, got {self.init_high}")

    def actions(self, torque_limit_nm: float) -> np.ndarray:
        """The discrete hip torques (N m), evenly spaced over [-limit, limit]."""
        return np.linspace(-torque_limit_nm, torque_limit_nm, self.n_actions)

    def epsilon_at(self, learning_time_s: float) -> float:
        """Exploration rate after ``learning_time_s`` simulated seconds of learning."""
        return self.epsilon * self.epsilon_decay_per_s**learning_time_s

    def trace_capacity(self, n_tilings: int) -> int:
        """Largest number of trace entries the threshold allows."""
        decay = self.gamma * self.lam
        if decay <= 0:
            steps = 1
        elif decay >= 1:
            steps = 100_000
        else:
            steps = min(100_000, math.ceil(math.log(self.trace_threshold) / math.log(decay)) + 1)
        return n_tilings * (steps + 2)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        return asdict(self)


RAND_BLOCK = 4096

_STREAM = 0xA6E7  # the agent's stream, beside the seed


def agent_rng(seed: int) -> np.random.Generator:
    """The agent's random stream: the initial weights, then exploration (PCG64)."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), _STREAM])))


@dataclass(frozen=True)
class WeightInit:
    """How an initial weight table is drawn: ``size`` weights uniform in [low, high).

    They are the first draws of :func:`agent_rng` (``seed``), as
    :class:`QLambdaAgent` draws them, so :meth:`draw` rebuilds a fresh agent's
    table bit for bit (as long as NumPy's PCG64 and ``Generator.uniform`` do not
    change their streams).

    :param seed: the agent's seed.
    :param low: lower bound of the weights (``LearnerParams.init_low``).
    :param high: upper bound (``LearnerParams.init_high``).
    :param size: number of weights (the tile coder's table size).
    """

    seed: int
    low: float
    high: float
    size: int

    RECIPE = "numpy.random.Generator(PCG64(SeedSequence([seed, 0xA6E7]))).uniform(low, high, size)"
    """The recipe in words, as policy files record it."""

    def draw(self) -> np.ndarray:
        """The initial table, shape ``(size,)``, float64."""
        return self.draw_from(agent_rng(self.seed))

    def draw_from(self, rng: np.random.Generator) -> np.ndarray:
        """The table drawn from ``rng`` (the agent's fresh stream)."""
        return rng.uniform(self.low, self.high, self.size)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict, with the recipe in words."""
        return {"recipe": self.RECIPE, **asdict(self)}


class Kernels(NamedTuple):
    """The learner's arithmetic in one form: compiled (Numba) or plain Python."""

    step: Callable[..., int]
    greedy_action: Callable[..., int]
    clear_trace: Callable[..., None]


def _overflow_ignored(fn: Callable[..., int]) -> Callable[..., int]:
    """``fn`` under ``np.errstate(over="ignore")``: the tile hash wraps modulo 2^64 on purpose."""

    def plain(*args: Any) -> int:
        with np.errstate(over="ignore"):
            return fn(*args)

    plain.__doc__ = fn.__doc__
    return plain


PLAIN = Kernels(_overflow_ignored(step), _overflow_ignored(greedy_action), clear_trace)
"""The arithmetic as plain Python over NumPy: slow (about a millisecond a step), needs no Numba."""


def kernels(compiled: bool = True) -> Kernels:
    """The compiled kernels (importing Numba on first use), or :data:`PLAIN` ones."""
    if not compiled:
        return PLAIN
    from metawalker.learning import compiled as jit

    return Kernels(jit.step, jit.greedy_action, jit.clear_trace)


class QLambdaAgent:
    """Watkins' Q(lambda) with a tile-coded Q, driven one transition at a time.

    :param coder: the tile coder (defines the features and the actions).
    :param params: learning parameters.
    :param seed: seed of the initial weights and of exploration.
    :param weights: start from these weights instead of random ones (e.g. a
        loaded policy); copied.
    :param init: with ``weights``: the recipe of the table they grew from (a
        loaded policy's), so that a policy file can store only what differs.
    :param compiled: run the Numba-compiled arithmetic (default); ``False``
        runs the same arithmetic as plain Python (the on-board runtime, where
        Numba is not installed), with the same results bit for bit.

    :attr:`init` is the recipe of the table the weights started from
    (``None`` when given weights without one).
    """

    def __init__(
        self,
        coder: TileCoder,
        params: LearnerParams,
        seed: int,
        weights: np.ndarray | None = None,
        init: WeightInit | None = None,
        *,
        compiled: bool = True,
    ) -> None:
        self.coder = coder
        self.params = params
        self._kernels = kernels(compiled)
        self._step_kernel = self._kernels.step
        size = coder.config.table_size
        self._rng = agent_rng(seed)
        self.init: WeightInit | None
        if weights is None:
            if init is not None:
                raise ValueError("init describes given weights; without weights the seed draws them")
            self.init = WeightInit(int(seed), params.init_low, params.init_high, size)
            self.weights = self.init.draw_from(self._rng)
        else:
            if weights.shape != (size,):
                raise ValueError(f"weights must have shape ({size},), got {weights.shape}")
            if init is not None and init.size != size:
                raise ValueError(f"init draws {init.size} weights, the table has {size}")
            self.init = init
            self.weights = np.array(weights, dtype=np.float64)
        n_actions, n_tilings = len(coder.actions), coder.n_tilings
        self.torques = coder.actions.copy()
        self._feats = np.zeros((n_actions, n_tilings), dtype=np.int64)
        self._sa = np.zeros(n_tilings, dtype=np.int64)
        self._q = np.zeros(n_actions)
        cap = params.trace_capacity(n_tilings)
        self._trace_idx = np.zeros(cap, dtype=np.int64)
        self._trace_e = np.zeros(cap)
        self._slot_of = np.full(size, -1, dtype=np.int64)
        self._ist = np.zeros(I_SIZE, dtype=np.int64)
        self._rand = self._rng.random(RAND_BLOCK)
        self._coder_args = coder.kernel_args()
        # The kernel's arguments after (weights, state, reward, epsilon, mode), built once:
        # the parameters, the tile coder and the scratch arrays (all updated in place).
        self._step_args = (
            params.alpha,
            params.gamma,
            params.lam,
            params.trace_threshold,
            *self._coder_args,
            self._feats,
            self._sa,
            self._q,
            self._trace_idx,
            self._trace_e,
            self._slot_of,
            self._rand,
            self._ist,
        )

    def _call(self, state: np.ndarray, reward: float, epsilon: float, mode: int) -> int:
        """One call of the kernel; ``mode`` is a :class:`StepMode` as a plain int."""
        if self._ist[I_RAND] + 2 > RAND_BLOCK:
            self._rng.random(out=self._rand)  # the next block of random numbers, in place
            self._ist[I_RAND] = 0
        return self._step_kernel(self.weights, state, reward, epsilon, mode, *self._step_args)

    def begin(self, state: np.ndarray, epsilon: float) -> int:
        """Start an episode in ``state``: returns the first action index."""
        self._kernels.clear_trace(self._trace_idx, self._slot_of, self._ist)
        return self._call(state, 0.0, epsilon, _BEGIN)

    def step(self, reward: float, state: np.ndarray, epsilon: float) -> int:
        """Learn from (s, a, reward, state) and return the next action index."""
        return self._call(state, reward, epsilon, _CONTINUE)

    def end(self, reward: float, state: np.ndarray, terminal: bool) -> None:
        """Learn from the episode's last transition; ``terminal`` False bootstraps."""
        self._call(state, reward, 0.0, _TERMINAL if terminal else _TRUNCATED)

    def abort(self) -> None:
        """End an episode without learning from its last transition."""
        self._kernels.clear_trace(self._trace_idx, self._slot_of, self._ist)

    def greedy(self, state: np.ndarray) -> int:
        """The greedy action index for ``state`` (no learning, no exploration)."""
        return self._kernels.greedy_action(self.weights, state, *self._coder_args, self._feats, self._q)

    @property
    def last_action_explored(self) -> bool:
        """Whether the last chosen action was exploratory."""
        return bool(self._ist[I_LAST_EXPLORED])

    @property
    def trace_length(self) -> int:
        """Number of weights with a non-zero eligibility trace."""
        return int(self._ist[I_NTRACE])

    def trace(self) -> dict[int, float]:
        """The eligibility trace as {weight index: trace} (for tests and inspection)."""
        n = self.trace_length
        return {int(i): float(e) for i, e in zip(self._trace_idx[:n], self._trace_e[:n], strict=True)}

    def q_values(self, state: np.ndarray) -> np.ndarray:
        """Q(state, a) for all actions (a copy)."""
        self.greedy(state)
        return self._q.copy()

    def greedy_controller(
        self, name: str = "learned", inner_pd: tuple | None = None, state_extras: tuple[str, ...] = ()
    ) -> GreedyPolicy:
        """A controller that runs the agent's current weights greedily (shared, not copied);
        ``inner_pd`` and ``state_extras`` as :class:`GreedyPolicy` takes them."""
        return GreedyPolicy(self.weights, self.coder, name, inner_pd, state_extras)


def check_state_fits(coder: TileCoder, state_extras: tuple[str, ...]) -> None:
    """Raise ``ValueError`` unless ``coder`` codes the six state dimensions and ``state_extras``:
    a state of another size would hash to other weights without a word."""
    want = STATE_SIZE + len(state_extras)
    if coder.config.n_state != want:
        raise ValueError(
            f"the tile coder has {coder.config.n_state} state dimensions, the state {want} "
            f"(6 and the extras {list(state_extras)})"
        )


def check_state_size(obs: np.ndarray, coder: TileCoder) -> None:
    """Raise ``ValueError`` unless the state ``obs`` has the coder's number of dimensions."""
    if obs.shape != (coder.config.n_state,):
        raise ValueError(
            f"the state has {obs.shape[0] if obs.ndim == 1 else obs.shape} dimensions, the policy's tile "
            f"coder {coder.config.n_state}: run it with its state_extras (run_episode sets them "
            "from the controller)"
        )


class GreedyPolicy:
    """Runs tile-coded weights greedily: the torque of the action with the largest Q.

    A :class:`metawalker.task.Controller` that learns nothing.

    :param weights: the Q function's weights (used as given, not copied).
    :param coder: the tile coder the weights belong to.
    :param name: a label for reports.
    :param inner_pd: ``None`` (the paper: the action is the hip torque), or Meta's PD law,
        its rate and ``True`` (``(gains, rate_hz, True)``): the PD runs in the physics loop
        and the action is a residual offset added to its torque (see ``Walker.set_pd``).
    :param state_extras: the extra state dimensions the coder's state has after the six
        (``robot.logic.EXTRA_STATE_NAMES``), which the Walker appends (``Walker.set_state_extras``).
    """

    def __init__(
        self,
        weights: np.ndarray,
        coder: TileCoder,
        name: str = "learned",
        inner_pd: tuple | None = None,
        state_extras: tuple[str, ...] = (),
    ) -> None:
        check_state_fits(coder, state_extras)
        self.name = name
        self.inner_pd = inner_pd
        self.state_extras = tuple(state_extras)
        self.coder = coder
        self._w = weights
        self._coder_args = coder.kernel_args()
        self._feats = np.zeros((len(coder.actions), coder.n_tilings), dtype=np.int64)
        self._q = np.zeros(len(coder.actions))
        self._torques = coder.actions
        self._greedy = kernels().greedy_action

    def reset(self, obs: np.ndarray) -> None:
        """A greedy policy keeps no memory between episodes; the state must have its coder's size."""
        check_state_size(obs, self.coder)

    def action(self, obs: np.ndarray) -> int:
        """Index of the greedy action for the stance/swing state ``obs``."""
        return self._greedy(self._w, obs, *self._coder_args, self._feats, self._q)

    def torque(self, obs: np.ndarray) -> float:
        """Swing-leg hip torque (N m) of the greedy action (the offset on the PD's, for a residual)."""
        return float(self._torques[self.action(obs)])

    def observe(self, reward: float, obs: np.ndarray, outcome: Outcome | None) -> None:
        """A greedy policy learns nothing."""


class LearningController:
    """The agent as the episode loop drives it: epsilon-greedy actions, learning from every step.

    Exploration decays with the learning time: ``epsilon(t) = epsilon * decay ** t``,
    ``t`` in simulated seconds of learning, continued from :attr:`learning_time_s`
    at the start of each episode. A blow-up's last transition is discarded (its
    state is not physics); falls and the footstep limit are terminal; a timeout
    or the end of the floor bootstraps.

    :param agent: the learner.
    :param control_dt_s: the control step (s), the time one transition takes.
    :param learning_time_s: learning time already behind the agent (s).
    :param inner_pd: as :class:`GreedyPolicy` takes it (a residual on Meta's PD), or ``None``.
    :param state_extras: as :class:`GreedyPolicy` takes them.
    """

    name = "qlambda"

    def __init__(
        self,
        agent: QLambdaAgent,
        control_dt_s: float,
        learning_time_s: float = 0.0,
        inner_pd: tuple | None = None,
        state_extras: tuple[str, ...] = (),
    ) -> None:
        check_state_fits(agent.coder, state_extras)
        self.agent = agent
        self.inner_pd = inner_pd
        self.state_extras = tuple(state_extras)
        self.learning_time_s = learning_time_s
        self.blowups = 0
        self._dt = control_dt_s
        self._eps0 = agent.params.epsilon
        self._decay = agent.params.epsilon_decay_per_s
        self._torques = agent.torques.tolist()  # Python floats: no NumPy scalar per step
        self._steps = 0
        self._action = 0

    def reset(self, obs: np.ndarray) -> None:
        """Begin an episode: the first action, at the current exploration rate."""
        check_state_size(obs, self.agent.coder)
        self._steps = 0
        self._action = self.agent.begin(obs, self._eps0 * self._decay**self.learning_time_s)

    def torque(self, obs: np.ndarray) -> float:
        """Swing-leg hip torque (N m) of the action chosen for ``obs``."""
        return self._torques[self._action]

    def observe(self, reward: float, obs: np.ndarray, outcome: Outcome | None) -> None:
        """Learn from the transition; choose the next action while the episode goes on."""
        self._steps += 1
        if outcome is None:
            t = self.learning_time_s + self._steps * self._dt
            self._action = self.agent.step(reward, obs, self._eps0 * self._decay**t)
            return
        if outcome.discards_last:
            self.agent.abort()
            self.blowups += 1
        else:
            self.agent.end(reward, obs, terminal=outcome.terminal)
        self.learning_time_s += self._steps * self._dt
