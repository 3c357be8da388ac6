"""The on-board controller: everything Meta's own computer runs, from its sensor readings.

:class:`OnboardController` takes a policy file and, at every tick of the
robot's hardware loop, what the hardware reads (:class:`~metawalker.robot.logic.Readings`:
the two foot switches, the hip and knee encoders, the body's absolute angle and
rate, optionally a fall detector and the hip's position). It returns the motor
torque and the two knee-latch commands (:class:`Command`).

Two rates, as in the simulator:

* :meth:`OnboardController.on_physics_tick`, at the hardware rate (the physics
  step the policy was learned with, 2 kHz by default): foot switches, heel
  strikes, footsteps, the knee latches and motor work
  (:func:`metawalker.robot.logic.logic_tick`, the very function the simulator's
  physics loop runs). A knee must latch within a millisecond of heel strike and
  re-latch as it swings straight, so this cannot wait for the control rate.
* :meth:`OnboardController.on_control_tick`, every ``ticks_per_control`` ticks
  (25 Hz by default), after the hardware tick of the same readings: the
  stance/swing state (mirrored when the right leg stands), the action, the
  motor torque (negated when the right leg stands), and with ``keep_learning``
  the trainer's reward and Watkins' Q(lambda) update. The torque is held on
  the motor until the next control tick, even across a heel strike.

:meth:`OnboardController.tick` calls both at the right ticks. Nothing else is
needed on the robot: the logic, the tile coder, the learner and the reward
schemes are the package's own plain Python, which the simulator runs compiled;
given the readings of a simulated walk, this controller gives the simulator's
torques, latch commands and footsteps bit for bit (``tests/test_runtime.py``).
Importing this module imports neither MuJoCo nor Numba.

See ``docs/runtime.md`` for the inputs, units and signs, the episode rules and
what "hip moves backward" needs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from metawalker.configtools import from_dict
from metawalker.control.gains import PDGains, residual_inner_pd
from metawalker.io.policyfile import Policy, load_policy, save_policy
from metawalker.learning.qlambda import PLAIN, LearnerParams, QLambdaAgent
from metawalker.robot.ends import EndRules, first_end
from metawalker.robot.logic import (
    KS_FOOTSTEPS,
    KS_LOGIC_SIZE,
    KS_POSITIVE_WORK,
    KS_STANCE,
    KS_TOUCHDOWNS,
    KS_WORK,
    LC_SHANK_M,
    LC_SIZE,
    LC_THIGH_M,
    OUT_FOOTSTEPS,
    OUT_LOGIC_SIZE,
    OUT_STEP_LENGTH,
    OUT_TOUCHDOWNS,
    OUT_WORK,
    STATE_SIZE,
    Command,
    GaitLogic,
    Readings,
    ankle_behind_hip,
    extra_state,
    logic_config,
    logic_tick,
    reset_logic,
    stance_swing_state,
    state_extra_codes,
    step_length,
    steps_per_control,
)
from metawalker.robot.params import META, RobotParams
from metawalker.task.spec import Outcome

Side = Literal["L", "R"]


class StepMeasures(NamedTuple):
    """What the trainer pays for, measured on board over one control step.

    :param footsteps: counted footsteps.
    :param step_length_m: their summed length (m), from the joint angles at heel strike.
    :param touchdowns: heel strikes, counted or not.
    :param work_j: motor work (J), the integral of ``|torque * hip rate|``.
    :param hip_dx_m: the hip's forward displacement (m): from ``Readings.hip_x_m``,
        else estimated by leg odometry (see :attr:`OnboardController.hip_x_m`).
    """

    footsteps: int
    step_length_m: float
    touchdowns: int
    work_j: float
    hip_dx_m: float


class OnboardController:
    """A learned policy running on the robot from its sensor readings.

    :param policy: a loaded policy file (:func:`metawalker.io.policyfile.load_policy`).
    :param keep_learning: run Watkins' Q(lambda) on board, epsilon-greedy, with the
        reward of the policy's own problem computed from on-board measures;
        exploration continues from the policy's learning time. ``False``: greedy.
    :param seed: seed of the exploration stream (default: the policy's seed, as
        ``metawalker learn --from`` continues).
    :param episode_limits: end episodes at the policy's footstep and time limits
        (``max_footsteps``, ``episode_timeout_s``), as learning runs end in the
        simulator; default: when learning. Without them only a fall, or the
        ``end`` given to :meth:`on_control_tick`, ends an episode.
    :param gait: the logic's thresholds (default: the simulator's, with the policy's
        ``knee_release_delay_s`` and ``min_step_length_m``).
    :param robot: the robot, for its leg lengths (Table I).
    """

    def __init__(
        self,
        policy: Policy,
        *,
        keep_learning: bool = False,
        seed: int | None = None,
        episode_limits: bool | None = None,
        gait: GaitLogic | None = None,
        robot: RobotParams = META,
    ) -> None:
        config = policy.config
        self.policy = policy
        self.spec = policy.task_spec()
        self.keep_learning = keep_learning
        self.control_dt_s = 1.0 / float(self.spec.control_hz)
        self.physics_dt_s = float(self.spec.physics_dt_s)
        self.ticks_per_control = steps_per_control(self.control_dt_s, self.physics_dt_s)
        self.torque_limit_nm = float(self.spec.torque_limit_nm)
        self.scheme = self.spec.scheme()
        if keep_learning and self.scheme.work_measure not in ("motor", "positive"):
            raise ValueError(
                f"the policy was learned with work_measure={self.scheme.work_measure!r}; on-board learning "
                "pays for the motor work it measures: work_measure 'motor' or 'positive'"
            )
        self._positive_work = self.scheme.work_measure == "positive"
        self._pw0 = 0.0
        self.gait = gait if gait is not None else self.spec.gait()
        self.episode_limits = keep_learning if episode_limits is None else episode_limits
        self.rules = (
            EndRules.of(self.spec.max_footsteps, self.spec.episode_timeout_s, self.control_dt_s)
            if self.episode_limits
            else EndRules()
        )
        """What ends an episode on board: the rulebook's :class:`~metawalker.robot.ends.EndRules`
        (with ``episode_limits`` the policy's footstep and time limits, else none)."""
        self._torques = policy.coder.actions
        residual = residual_inner_pd(config)
        self.residual_pd: PDGains | None = None if residual is None else residual[0]
        """Meta's PD under a residual policy (its torque plus the learned offset, every tick), or ``None``."""
        self._coder_args = policy.coder.kernel_args()
        n_actions, n_tilings = len(self._torques), policy.coder.n_tilings
        self._feats = np.zeros((n_actions, n_tilings), dtype=np.int64)
        self._q = np.zeros(n_actions)
        self.params = from_dict(LearnerParams, config.get("learner", {}), "policy.config.learner")
        self._eps0, self._decay = self.params.epsilon, self.params.epsilon_decay_per_s
        self.agent: QLambdaAgent | None = None
        self._weights = policy.weights
        if keep_learning:
            self.agent = QLambdaAgent(
                policy.coder,
                self.params,
                int(config["seed"]) if seed is None else int(seed),
                weights=policy.weights,
                init=policy.init,
                compiled=False,
            )
            self._weights = self.agent.weights
        self.learning_time_s = float(policy.metadata.get("learning_time_s", 0.0))
        """Simulated (or walked) seconds of learning behind the weights (s)."""
        self.learning_runs = int(policy.metadata.get("learning_runs", 0))
        """Learning episodes behind the weights."""
        self.discarded = 0
        """Episodes whose last transition was discarded (ended with ``Outcome.BLEW_UP``)."""
        self._ks = np.zeros(KS_LOGIC_SIZE)
        self._cfg = np.zeros(LC_SIZE)
        logic_config(self._cfg, self.gait, self.physics_dt_s, robot)
        self._out = np.zeros(OUT_LOGIC_SIZE)
        self._latches = np.ones(2, dtype=np.uint8)
        self.state_extras = tuple(config.get("state_extras", ()))
        """The extra state dimensions the policy sees after the six (``robot.logic.EXTRA_STATE_NAMES``)."""
        self._extras = state_extra_codes(self.state_extras)
        self._obs = np.zeros(STATE_SIZE + len(self._extras))
        self._prev: Readings | None = None
        self._torque = 0.0
        self._action = -1
        self._ticks = 0
        self._control_steps = 0
        self._steps = 0
        self._outcome: Outcome | None = None
        self._started = False
        self._x0 = 0.0
        self._ankle_x = 0.0
        self.last_measures: StepMeasures | None = None
        """The measures of the last control step (``None`` before the first)."""
        self.last_reward = 0.0
        """The trainer's reward of the last control step."""

    @classmethod
    def from_file(cls, path: str | Path, **options: Any) -> OnboardController:
        """Load a policy file and run it on board; ``options`` as for the constructor."""
        return cls(load_policy(path), **options)

    # ------------------------------------------------------------------ episodes
    def start(self, readings: Readings, stance: Side = "L") -> Command:
        """Begin an episode: the robot stands on leg ``stance``, both knees latched.

        The stance foot's switch is taken as closed and the other as open
        (the simulator's reset does the same), and the first action is chosen
        from ``readings``.
        """
        s = 0 if stance == "L" else 1
        reset_logic(self._ks, s)
        self._latches[:] = 1
        self._out[:] = 0.0
        self._prev = readings
        self._ticks = 0
        self._control_steps = 0
        self._steps = 0
        self._outcome = None
        self._started = True
        self._ankle_x = 0.0
        self._x0 = self.hip_x_m(readings)
        self._pw0 = float(self._ks[KS_POSITIVE_WORK])
        obs = self._state(readings)
        if self.agent is not None:
            self._action = self.agent.begin(obs, self._eps0 * self._decay**self.learning_time_s)
        else:
            self._action = self._greedy(obs)
        self._set_torque()
        return self.command

    def on_physics_tick(self, readings: Readings) -> Command:
        """One tick of the hardware loop (every physics step): switches, heel strikes, latches, work.

        A fall detector's contact (``readings.fallen``) ends the episode here, with
        the reward of the control step so far (terminal when learning); the motor
        then gets no torque.
        """
        if not self._started:
            raise RuntimeError("call start() first")
        if self._outcome is not None:
            return self.command
        p = self._prev
        touchdowns = self._ks[KS_TOUCHDOWNS]
        fell = logic_tick(
            self._ks,
            self._cfg,
            self._out,
            self._latches,
            0,
            1,
            self._torque,
            bool(readings.fallen),
            1.0 if readings.foot_switch_l else 0.0,
            1.0 if readings.foot_switch_r else 0.0,
            readings.hip_l_rad,
            readings.hip_r_rad,
            readings.knee_l_rad,
            readings.knee_r_rad,
            readings.hip_rate_l_rps,
            readings.hip_rate_r_rps,
            p.body_rad,
            p.hip_l_rad,
            p.hip_r_rad,
            p.knee_l_rad,
            p.knee_r_rad,
        )
        if self._ks[KS_TOUCHDOWNS] != touchdowns:
            # Leg odometry: the new stance ankle is where the landing foot came down.
            landed = int(self._ks[KS_STANCE])
            self._ankle_x += step_length(
                p.body_rad,
                p.hip_l_rad,
                p.hip_r_rad,
                p.knee_l_rad,
                p.knee_r_rad,
                landed,
                self._cfg[LC_THIGH_M],
                self._cfg[LC_SHANK_M],
            )
        self._prev = readings
        self._ticks += 1
        if self.residual_pd is not None:
            self._set_torque()  # Meta's PD, at every hardware tick, on the new readings
        if fell:
            self._end_control_step(readings, Outcome.FELL)
        return self.command

    def on_control_tick(self, readings: Readings, end: Outcome | None = None) -> Command:
        """End the control step (after :meth:`on_physics_tick` of these readings): reward, learning, torque.

        :param readings: this tick's readings (the state is computed from them).
        :param end: end the episode after this step for a reason the robot cannot
            see itself, e.g. ``Outcome.FLOOR_ENDED`` (learns with a bootstrapped
            target) or ``Outcome.BLEW_UP`` (the last transition is discarded,
            e.g. after a sensor fault); it may come before the control step is
            complete. The footstep and time limits are checked here too (with
            ``episode_limits``).
        """
        if not self._started:
            raise RuntimeError("call start() first")
        if self._outcome is not None:
            return self.command
        if end is None and self._ticks != self.ticks_per_control:
            raise RuntimeError(
                f"a control tick after {self._ticks} hardware ticks; the policy's control step is "
                f"{self.ticks_per_control} ticks of {self.physics_dt_s * 1e3:g} ms"
            )
        self._end_control_step(readings, end)
        return self.command

    def tick(self, readings: Readings, end: Outcome | None = None) -> Command:
        """:meth:`on_physics_tick`, and :meth:`on_control_tick` every ``ticks_per_control`` ticks, with
        ``end`` (an end the robot cannot see, e.g. the link's ``Outcome.FLOOR_ENDED``) if that is now."""
        command = self.on_physics_tick(readings)
        if self._outcome is None and self._ticks == self.ticks_per_control:
            command = self.on_control_tick(readings, end)
        return command

    def _end_control_step(self, readings: Readings, end: Outcome | None) -> None:
        out = self._out
        self._control_steps += 1
        measures = StepMeasures(
            int(out[OUT_FOOTSTEPS]),
            float(out[OUT_STEP_LENGTH]),
            int(out[OUT_TOUCHDOWNS]),
            float(out[OUT_WORK]),
            self.hip_x_m(readings) - self._x0,
        )
        self.last_measures = measures
        work = -self._pw0 + float(self._ks[KS_POSITIVE_WORK]) if self._positive_work else None
        self.last_reward = reward = self.scheme.reward(measures, self.control_dt_s, work)
        limit = self.rules.end(False, False, self.footsteps, self._control_steps)
        outcome = first_end(e for e in (end, limit) if e is not None)
        # A discarded end (the readings may be garbage) does without the state.
        obs = self._obs if outcome is not None and outcome.discards_last else self._state(readings)
        if self.agent is not None:
            self._steps += 1
            if outcome is None:
                t = self.learning_time_s + self._steps * self.control_dt_s
                self._action = self.agent.step(reward, obs, self._eps0 * self._decay**t)
            else:
                if outcome.discards_last:
                    self.agent.abort()
                    self.discarded += 1
                else:
                    self.agent.end(reward, obs, terminal=outcome.terminal)
                self.learning_time_s += self._steps * self.control_dt_s
                self.learning_runs += 1
        elif outcome is None:
            self._action = self._greedy(obs)
        self._out[:] = 0.0
        self._ticks = 0
        self._x0 = self.hip_x_m(readings)
        self._pw0 = float(self._ks[KS_POSITIVE_WORK])
        if outcome is None:
            self._set_torque()
        else:
            self._outcome = outcome
            self._torque = 0.0

    # ------------------------------------------------------------------ the controller
    def _state(self, r: Readings) -> np.ndarray:
        stance_swing_state(
            r.body_rad,
            r.hip_l_rad,
            r.hip_r_rad,
            r.knee_l_rad,
            r.knee_r_rad,
            r.body_rate_rps,
            r.hip_rate_l_rps,
            r.hip_rate_r_rps,
            r.knee_rate_l_rps,
            r.knee_rate_r_rps,
            int(self._ks[KS_STANCE]),
            self._obs,
        )
        if self._extras:
            extra_state(
                self._ks,
                self._cfg,
                r.body_rad,
                r.hip_l_rad,
                r.hip_r_rad,
                r.knee_l_rad,
                r.knee_r_rad,
                self._extras,
                self._obs,
            )
        if not np.all(np.isfinite(self._obs)):
            raise ValueError(f"non-finite sensor readings: {r}")
        return self._obs

    def _greedy(self, obs: np.ndarray) -> int:
        return PLAIN.greedy_action(self._weights, obs, *self._coder_args, self._feats, self._q)

    def _set_torque(self) -> None:
        swing = self._torques[self._action]
        gains = self.residual_pd
        if gains is not None:
            # The simulator's in-loop PD law (sim.kernel._pd_law), with the offset, on the readings.
            r, stance = self._prev, int(self._ks[KS_STANCE])
            hips, rates = (r.hip_l_rad, r.hip_r_rad), (r.hip_rate_l_rps, r.hip_rate_r_rps)
            lead, lead_rate = hips[stance] - hips[1 - stance], rates[stance] - rates[1 - stance]
            tau = gains.torque(lead, lead_rate, self.torque_limit_nm, float(swing))
            self._torque = -tau if stance == 1 else tau
            return
        tau = float(-swing if self._ks[KS_STANCE] != 0 else swing)
        limit = self.torque_limit_nm
        self._torque = limit if tau > limit else (-limit if tau < -limit else tau)

    def hip_x_m(self, readings: Readings) -> float:
        """The hip's forward position (m): ``readings.hip_x_m`` when the robot measures it.

        Otherwise leg odometry: the stance ankle's position (advanced by the
        measured step length at every heel strike, from 0 at :meth:`start`) plus
        the stance leg's reach behind the hip. It ignores the stance foot rolling
        over heel and toe and any slip, so it is an estimate (see
        ``docs/runtime.md``); only the trainer's "hip moves backward" penalty
        uses it.
        """
        if readings.hip_x_m is not None:
            return float(readings.hip_x_m)
        stance = int(self._ks[KS_STANCE])
        hip = readings.hip_r_rad if stance == 1 else readings.hip_l_rad
        knee = readings.knee_r_rad if stance == 1 else readings.knee_l_rad
        return self._ankle_x + ankle_behind_hip(
            readings.body_rad, hip, knee, self._cfg[LC_THIGH_M], self._cfg[LC_SHANK_M]
        )

    # ------------------------------------------------------------------ what it says
    @property
    def command(self) -> Command:
        """The current motor torque and knee-latch commands."""
        return Command(self._torque, bool(self._latches[0]), bool(self._latches[1]))

    @property
    def outcome(self) -> Outcome | None:
        """What ended the episode, or ``None`` while it goes on."""
        return self._outcome

    @property
    def stance(self) -> Side:
        """The current stance leg."""
        return "L" if self._ks[KS_STANCE] == 0 else "R"

    @property
    def footsteps(self) -> int:
        """Counted footsteps since :meth:`start`."""
        return int(self._ks[KS_FOOTSTEPS])

    @property
    def touchdowns(self) -> int:
        """Heel strikes since :meth:`start`, counted or not."""
        return int(self._ks[KS_TOUCHDOWNS])

    @property
    def motor_work_j(self) -> float:
        """Motor work since :meth:`start` (J)."""
        return float(self._ks[KS_WORK])

    @property
    def positive_work_j(self) -> float:
        """Positive motor work since :meth:`start` (J)."""
        return float(self._ks[KS_POSITIVE_WORK])

    @property
    def control_steps(self) -> int:
        """Control steps since :meth:`start`."""
        return self._control_steps

    @property
    def action(self) -> int:
        """Index of the action being applied."""
        return self._action

    @property
    def state(self) -> np.ndarray:
        """The last stance/swing state (a copy; rad, rad/s)."""
        return self._obs.copy()

    @property
    def weights(self) -> np.ndarray:
        """The Q function's weights in use (learning updates them in place)."""
        return self._weights

    @property
    def epsilon(self) -> float:
        """The exploration rate now (0 when greedy)."""
        if self.agent is None:
            return 0.0
        return self._eps0 * self._decay**self.learning_time_s_so_far

    @property
    def learning_time_s_so_far(self) -> float:
        """Learning time behind the weights now (s): the finished episodes' and the control steps
        of the episode under way."""
        under_way = self._started and self._outcome is None
        return self.learning_time_s + (self._steps * self.control_dt_s if under_way else 0.0)

    def save(self, path: str | Path) -> Path:
        """Write the weights learned on board as a policy file (atomically), with learning time (that
        of the episode under way included) and runs."""
        if self.agent is None:
            raise RuntimeError("nothing was learned: save a controller made with keep_learning=True")
        return save_policy(
            path,
            self.agent,
            self.policy.config,
            learning_time_s=self.learning_time_s_so_far,
            learning_runs=self.learning_runs,
            summary=self.policy.metadata.get("summary"),
        )


__all__ = ["Command", "OnboardController", "StepMeasures"]
