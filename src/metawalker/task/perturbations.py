"""What differs on the real robot: perturbations drawn per episode, and episodes on the drawn robots.

A learned walker is ranked in a perfect simulation, but runs on a robot whose
motor answers late and softly, whose sensors are noisy and coarse, whose links
are not quite the Table I values and whose floor is neither perfectly level nor
as grippy as the model's. :class:`Perturbations` describes each of these as a
distribution; :class:`PerturbedEpisodes` draws one robot per episode
(:class:`RobotDraw`), builds (or reuses) its Walker and runs a controller on it
through :func:`metawalker.task.episode.run_episode`, seen through
:class:`SensedController`. The same machinery evaluates a controller
(``metawalker transfer``) and randomises a learner's world (domain
randomisation, ``RunConfig.randomize``).

Per episode: the delay (whole physics steps), the motor's lag, each link's
mass and inertia, the ankle stiffness, the floor's friction and the tile
heights. Per control step: the torque ripple and the learned controller's
sensor noise. Per physics step: the in-loop PD's sensor noise (it reads its
sensors at its own rate). Everything is drawn from the generators the caller
passes, so one seed gives one result, bit for bit.

:data:`PERTURBATIONS` names the single perturbations and the fields each uses;
:data:`MIX` holds every one at its default magnitude (``docs/experiments.md``,
"Transfer robustness", gives each magnitude and why); :func:`condition` gives
``nominal``, one perturbation alone at the mix's magnitude, or ``mix``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from metawalker.configtools import FieldError
from metawalker.robot.params import META, RobotParams
from metawalker.robot.terrain import FlatTerrain, Terrain, TileTerrain
from metawalker.sim.walker import Actuation, Walker
from metawalker.task.episode import Controller, Episode, EpisodeSummary, pd_residual, run_episode
from metawalker.task.rewards import RewardScheme
from metawalker.task.spec import MAX_LAG_MS, EpisodeSpec, Outcome

ANGLES, RATES = (0, 2, 4), (1, 3, 5)
"""Where the angles (rad) and the rates (rad/s) sit in the stance/swing state."""

MAX_DELAY_MS = 100.0
"""The longest control delay (ms): two and a half control steps at 25 Hz, a fifth of a step period."""
MAX_SCALE = 0.5
"""The largest relative error of a mass, an inertia or the ankle stiffness (+-50 %)."""
MAX_TILE_CM = 5.0
"""The highest floor tiles of a perturbation (cm)."""
LINKS = ("body", "upper_leg", "lower_leg", "foot")
"""The links whose masses and inertias are perturbed (each drawn on its own; both legs alike)."""


def _range(name: str, value: tuple[float, float], low: float, high: float, unit: str) -> None:
    ok = (
        len(value) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
        and low <= value[0] <= value[1] <= high
    )
    if not ok:
        raise FieldError(
            name, f"must be [low, high] with {low:g} <= low <= high <= {high:g} {unit}, got {value!r}"
        )


def _bounded(name: str, value: float, high: float, unit: str) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and 0 <= value <= high):
        raise FieldError(name, f"must be in [0, {high:g}] {unit}".rstrip() + f", got {value!r}")


@dataclass(frozen=True)
class Perturbations:
    """Distributions of what may differ on the real robot; all off by default (the nominal robot).

    :param delay_ms: control delay (ms), uniform over the whole physics steps in
        [low, high]: the torque chosen at a control tick (or a PD sample) acts that much later.
    :param angle_noise_rad: standard deviation of Gaussian noise on every angle the
        controller reads (rad).
    :param rate_noise_rps: standard deviation of Gaussian noise on every rate it reads (rad/s).
    :param encoder_bits: angle readings quantised to ``2 pi / 2**bits`` rad (an encoder of
        that many bits per turn); 0: exact.
    :param torque_ripple: standard deviation of a multiplicative torque error, drawn anew
        every control step: the motor gives ``max(0, 1 + ripple * N(0, 1))`` times the command.
    :param motor_lag_ms: time constant of a first-order lag of the motor torque (ms),
        uniform in [low, high]; bandwidth ``1 / (2 pi tau)``.
    :param mass_scale: each link's mass times a factor uniform in [1 - s, 1 + s].
    :param inertia_scale: each link's inertia times a factor uniform in [1 - s, 1 + s].
    :param ankle_stiffness_scale: the ankle springs' stiffness times a factor uniform in [1 - s, 1 + s].
    :param friction_scale: the foot-floor friction coefficient times a factor uniform in [low, high].
    :param tile_height_cm: a floor of tiles with heights uniform in [0, h] cm, drawn per
        episode (0: the level floor).
    """

    delay_ms: tuple[float, float] = (0.0, 0.0)
    angle_noise_rad: float = 0.0
    rate_noise_rps: float = 0.0
    encoder_bits: int = 0
    torque_ripple: float = 0.0
    motor_lag_ms: tuple[float, float] = (0.0, 0.0)
    mass_scale: float = 0.0
    inertia_scale: float = 0.0
    ankle_stiffness_scale: float = 0.0
    friction_scale: tuple[float, float] = (1.0, 1.0)
    tile_height_cm: float = 0.0

    def __post_init__(self) -> None:
        _range("delay_ms", self.delay_ms, 0.0, MAX_DELAY_MS, "ms")
        _bounded("angle_noise_rad", self.angle_noise_rad, 0.5, "rad")
        _bounded("rate_noise_rps", self.rate_noise_rps, 10.0, "rad/s")
        bits = self.encoder_bits
        if isinstance(bits, bool) or not isinstance(bits, int) or not (bits == 0 or 4 <= bits <= 32):
            raise FieldError("encoder_bits", f"must be 0 (exact) or 4..32 bits per turn, got {bits!r}")
        _bounded("torque_ripple", self.torque_ripple, 1.0, "")
        _range("motor_lag_ms", self.motor_lag_ms, 0.0, MAX_LAG_MS, "ms")
        for name in ("mass_scale", "inertia_scale", "ankle_stiffness_scale"):
            _bounded(name, getattr(self, name), MAX_SCALE, "")
        _range("friction_scale", self.friction_scale, 0.05, 2.0, "")
        _bounded("tile_height_cm", self.tile_height_cm, MAX_TILE_CM, "cm")

    @property
    def nominal(self) -> bool:
        """True when nothing is perturbed."""
        return self == Perturbations()

    def only(self, name: str) -> Perturbations:
        """The perturbation ``name`` (a key of :data:`PERTURBATIONS`) alone, at this magnitude."""
        if name not in PERTURBATIONS:
            raise ValueError(f"unknown perturbation {name!r}: use one of {', '.join(PERTURBATIONS)}")
        return Perturbations(**{f: getattr(self, f) for f in PERTURBATIONS[name]})

    def describe(self) -> str:
        """The perturbed quantities and their magnitudes, in words (``nominal`` when none)."""
        parts = []
        if self.delay_ms != (0.0, 0.0):
            parts.append(f"delay {_span(self.delay_ms)} ms")
        if self.angle_noise_rad or self.rate_noise_rps:
            parts.append(f"noise {self.angle_noise_rad:g} rad, {self.rate_noise_rps:g} rad/s")
        if self.encoder_bits:
            parts.append(f"{self.encoder_bits}-bit angles")
        if self.torque_ripple:
            parts.append(f"ripple {self.torque_ripple:.0%}")
        if self.motor_lag_ms != (0.0, 0.0):
            parts.append(f"lag {_span(self.motor_lag_ms)} ms")
        for name, label in (
            ("mass_scale", "masses"),
            ("inertia_scale", "inertias"),
            ("ankle_stiffness_scale", "ankle"),
        ):
            if getattr(self, name):
                parts.append(f"{label} +-{getattr(self, name):.0%}")
        if self.friction_scale != (1.0, 1.0):
            parts.append(f"friction x{_span(self.friction_scale)}")
        if self.tile_height_cm:
            parts.append(f"tiles {self.tile_height_cm:g} cm")
        return ", ".join(parts) or "nominal"


def _span(r: tuple[float, float]) -> str:
    return f"{r[0]:g}" if r[0] == r[1] else f"{r[0]:g}-{r[1]:g}"


PERTURBATIONS: dict[str, tuple[str, ...]] = {
    "delay": ("delay_ms",),
    "sensor_noise": ("angle_noise_rad", "rate_noise_rps"),
    "quantization": ("encoder_bits",),
    "torque_ripple": ("torque_ripple",),
    "motor_lag": ("motor_lag_ms",),
    "masses": ("mass_scale",),
    "inertias": ("inertia_scale",),
    "ankle_stiffness": ("ankle_stiffness_scale",),
    "friction": ("friction_scale",),
    "tiles": ("tile_height_cm",),
}
"""The single perturbations and the :class:`Perturbations` fields each one sets."""

MIX = Perturbations(
    delay_ms=(0.0, 20.0),
    angle_noise_rad=0.01,
    rate_noise_rps=0.1,
    encoder_bits=12,
    torque_ripple=0.1,
    motor_lag_ms=(0.0, 10.0),
    mass_scale=0.1,
    inertia_scale=0.1,
    ankle_stiffness_scale=0.1,
    friction_scale=(0.5, 1.0),
    tile_height_cm=0.5,
)
"""Every perturbation at its default magnitude (``docs/experiments.md`` says why each)."""

CONDITIONS = ("nominal", *PERTURBATIONS, "mix")
"""The conditions of a transfer evaluation, in report order."""


def condition(name: str, mix: Perturbations = MIX) -> Perturbations:
    """``nominal``, a perturbation of :data:`PERTURBATIONS` alone at ``mix``'s magnitude, or ``mix``."""
    if name == "nominal":
        return Perturbations()
    if name == "mix":
        return mix
    if name not in PERTURBATIONS:
        raise ValueError(f"unknown condition {name!r}: use one of {', '.join(CONDITIONS)}")
    return mix.only(name)


def physics_steps(delay_ms: tuple[float, float], physics_dt_s: float) -> tuple[int, int]:
    """The whole physics steps in a delay range (ms); ``ValueError`` when it holds none."""
    dt_ms = physics_dt_s * 1e3
    low = math.ceil(delay_ms[0] / dt_ms - 1e-9)
    high = math.floor(delay_ms[1] / dt_ms + 1e-9)
    if low > high:
        raise ValueError(
            f"delay_ms {_span(delay_ms)} ms holds no whole physics step of {dt_ms:g} ms: "
            "the delay acts at the physics step"
        )
    return low, high


@dataclass(frozen=True, eq=False)
class RobotDraw:
    """One episode's robot, drawn from :class:`Perturbations` by :meth:`PerturbedEpisodes.draw`.

    :param params: the robot (masses, inertias, ankle stiffness, friction as drawn).
    :param terrain: its floor.
    :param tile_heights_m: the tile heights of a tiled floor (m), else ``None``.
    :param delay_steps: control delay (physics steps).
    :param lag_s: motor time constant (s).
    :param torque_ripple: standard deviation of the torque factor per control step.
    :param angle_noise_rad: standard deviation of the angle readings' noise (rad).
    :param rate_noise_rps: standard deviation of the rate readings' noise (rad/s).
    :param angle_quantum_rad: resolution of the angle readings (rad); 0: exact.
    :param factors: the drawn factors by name (``mass_body``, ``inertia_foot``, ``ankle_stiffness``,
        ``friction``, ...), for the record.
    """

    params: RobotParams
    terrain: Terrain
    tile_heights_m: np.ndarray | None = None
    delay_steps: int = 0
    lag_s: float = 0.0
    torque_ripple: float = 0.0
    angle_noise_rad: float = 0.0
    rate_noise_rps: float = 0.0
    angle_quantum_rad: float = 0.0
    factors: dict[str, float] = field(default_factory=dict)

    @property
    def senses(self) -> bool:
        """Whether the readings differ from the state (noise or quantisation)."""
        return bool(self.angle_noise_rad or self.rate_noise_rps or self.angle_quantum_rad)

    def actuation(self, in_loop_pd: bool) -> Actuation | None:
        """The Walker's motor model for this robot, or ``None`` when the ideal motor's loop will do.

        ``in_loop_pd``: Meta's PD runs in the physics loop, so its readings are made there.
        """
        pd_sensing = in_loop_pd and self.senses
        if not (self.delay_steps or self.lag_s or self.torque_ripple or pd_sensing):
            return None
        quantum = self.angle_quantum_rad if in_loop_pd else 0.0
        return Actuation(delay_steps=self.delay_steps, lag_s=self.lag_s, pd_angle_quantum_rad=quantum)


def _scaled(
    params: RobotParams, p: Perturbations, rng: np.random.Generator, factors: dict[str, float]
) -> RobotParams:
    links: dict[str, Any] = {name: getattr(params, name) for name in LINKS}
    for scale, attr, key in ((p.mass_scale, "mass_kg", "mass"), (p.inertia_scale, "inertia_kgm2", "inertia")):
        if scale:
            for name in LINKS:
                f = float(rng.uniform(1.0 - scale, 1.0 + scale))
                factors[f"{key}_{name}"] = f
                links[name] = replace(links[name], **{attr: getattr(links[name], attr) * f})
    changes: dict[str, Any] = dict(links)
    if p.ankle_stiffness_scale:
        s = p.ankle_stiffness_scale
        f = float(rng.uniform(1.0 - s, 1.0 + s))
        factors["ankle_stiffness"] = f
        changes["ankle_stiffness_nm_per_rad"] = params.ankle_stiffness_nm_per_rad * f
    if p.friction_scale != (1.0, 1.0):
        f = float(rng.uniform(*p.friction_scale))
        factors["friction"] = f
        changes["contact"] = replace(params.contact, friction=params.contact.friction * f)
    if not factors:
        return params
    return params.with_changes(**changes)


class SensedController:
    """A controller as it runs on the drawn robot: through its sensors, on its motor.

    The wrapped controller sees the stance/swing state with Gaussian noise on every
    angle and rate and the angles quantised (drawn anew at every control step); the
    motor's torque factor (ripple) is drawn before every control step; for Meta's PD in
    the physics loop, its readings' noise is drawn for every physics step of the coming
    control step (the Walker adds it and quantises). A :class:`~metawalker.task.Controller`.

    :param inner: the controller (a learner learns from what it sees).
    :param walker: the drawn robot's Walker (its motor model already set).
    :param draw: the drawn robot.
    :param rng: the generator of the noise.
    """

    def __init__(self, inner: Controller, walker: Walker, draw: RobotDraw, rng: np.random.Generator) -> None:
        self.inner = inner
        self.name = inner.name
        self.inner_pd = getattr(inner, "inner_pd", None)
        self._walker = walker
        self._rng = rng
        self._ripple = draw.torque_ripple
        self._sigma = np.zeros(6)
        self._sigma[list(ANGLES)] = draw.angle_noise_rad
        self._sigma[list(RATES)] = draw.rate_noise_rps
        self._noisy = bool(draw.angle_noise_rad or draw.rate_noise_rps)
        self._quantum = draw.angle_quantum_rad
        self._pd_noise = (
            np.array([draw.angle_noise_rad, draw.rate_noise_rps])
            if self.inner_pd is not None and self._noisy
            else None
        )
        # A residual on the PD sees the sensors too; a plain in-loop PD reads its own.
        self._sense = draw.senses and (self.inner_pd is None or pd_residual(self.inner_pd))
        self._seen = np.zeros(6)

    def _see(self, obs: np.ndarray) -> np.ndarray:
        if not self._sense:
            return obs
        seen = self._seen
        if self._noisy:
            self._rng.standard_normal(out=seen)
            seen *= self._sigma
            seen += obs
        else:
            seen[:] = obs
        q = self._quantum
        if q:
            for i in ANGLES:
                seen[i] = math.floor(seen[i] / q + 0.5) * q
        return seen

    def reset(self, obs: np.ndarray) -> None:
        """Start an episode: the inner controller gets its first reading."""
        self.inner.reset(self._see(obs))

    def torque(self, obs: np.ndarray) -> float:
        """The inner controller's torque for what it saw; the motor's factor and the PD's noise drawn."""
        w = self._walker
        if self._ripple:
            w.torque_gain = max(0.0, 1.0 + self._ripple * float(self._rng.standard_normal()))
        if self._pd_noise is not None:
            noise = w.pd_sensor_noise
            self._rng.standard_normal(out=noise)
            noise *= self._pd_noise
        return self.inner.torque(self._seen if self._sense else obs)

    def observe(self, reward: float, obs: np.ndarray, outcome: Outcome | None) -> None:
        """The inner controller gets the reward and its reading of the new state."""
        self.inner.observe(reward, self._see(obs), outcome)


class PerturbedEpisodes:
    """Episodes of a task on robots drawn from ``perturbations``.

    :param spec: the episode's settings (control rate, physics step, limits, torque limit).
    :param perturbations: what is drawn per episode.
    :param scheme: the reward scheme (``None``: no rewards, for evaluation).
    :param params: the nominal robot.
    :param terrain: the nominal floor (level by default); tiles are drawn only on a level floor.
    """

    def __init__(
        self,
        spec: EpisodeSpec,
        perturbations: Perturbations,
        scheme: RewardScheme | None = None,
        *,
        params: RobotParams = META,
        terrain: Terrain | None = None,
    ) -> None:
        self.spec = spec
        self.perturbations = perturbations
        self.scheme = scheme
        self.params = params
        self.terrain: Terrain = terrain if terrain is not None else FlatTerrain()
        if perturbations.tile_height_cm and not isinstance(self.terrain, FlatTerrain):
            raise ValueError(f"tiles are drawn on the level floor, not on {self.terrain.spec()}")
        self._delays = physics_steps(perturbations.delay_ms, spec.physics_dt_s)
        self._tiles = (
            TileTerrain(perturbations.tile_height_cm / 100.0) if perturbations.tile_height_cm else None
        )
        self._cached: tuple[tuple[RobotParams, Terrain], Episode] | None = None

    def draw(self, rng: np.random.Generator) -> RobotDraw:
        """One robot: every perturbation drawn from ``rng``, in a fixed order."""
        p = self.perturbations
        factors: dict[str, float] = {}
        delay = int(rng.integers(self._delays[0], self._delays[1] + 1)) if self._delays[1] else 0
        lag_ms = float(rng.uniform(*p.motor_lag_ms)) if p.motor_lag_ms[1] else 0.0
        params = _scaled(self.params, p, rng, factors)
        terrain, heights = self.terrain, None
        if self._tiles is not None:
            terrain, heights = self._tiles, self._tiles.draw_heights(rng)
        if delay:
            factors["delay_ms"] = delay * self.spec.physics_dt_s * 1e3
        if lag_ms:
            factors["motor_lag_ms"] = lag_ms
        return RobotDraw(
            params=params,
            terrain=terrain,
            tile_heights_m=heights,
            delay_steps=delay,
            lag_s=(lag_ms or self.spec.motor_lag_ms) / 1e3,  # a drawn lag replaces the nominal one
            torque_ripple=p.torque_ripple,
            angle_noise_rad=p.angle_noise_rad,
            rate_noise_rps=p.rate_noise_rps,
            angle_quantum_rad=2 * math.pi / 2**p.encoder_bits if p.encoder_bits else 0.0,
            factors=factors,
        )

    def episode(self, draw: RobotDraw) -> Episode:
        """The episode on ``draw``'s robot and floor (its Walker built, or reused for the same robot)."""
        key = (draw.params, draw.terrain)
        if self._cached is None or self._cached[0] != key:
            s = self.spec
            walker = s.walker(draw.terrain, draw.params)
            self._cached = (key, Episode(walker, s, self.scheme))
        episode = self._cached[1]
        if draw.tile_heights_m is not None:
            episode.walker.set_tile_heights(draw.tile_heights_m)
        return episode

    def run(self, controller: Controller, draw: RobotDraw, rng: np.random.Generator) -> EpisodeSummary:
        """Run ``controller`` for one episode on ``draw``'s robot; noise from ``rng``."""
        episode = self.episode(draw)
        walker = episode.walker
        in_loop = getattr(controller, "inner_pd", None) is not None
        walker.set_actuation(draw.actuation(in_loop))
        sensed = draw.senses or draw.torque_ripple
        return run_episode(episode, SensedController(controller, walker, draw, rng) if sensed else controller)


def perturbation_fields() -> tuple[str, ...]:
    """The names of the :class:`Perturbations` fields (the keys ``--set`` and configs accept)."""
    return tuple(f.name for f in fields(Perturbations))


__all__ = [
    "CONDITIONS",
    "MIX",
    "PERTURBATIONS",
    "Perturbations",
    "PerturbedEpisodes",
    "RobotDraw",
    "SensedController",
    "condition",
    "perturbation_fields",
    "physics_steps",
]
