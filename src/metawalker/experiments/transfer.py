"""Transfer robustness: how likely a walker is to survive the real robot.

:func:`evaluate` runs a controller under each condition of
:data:`metawalker.task.perturbations.CONDITIONS` (the nominal robot, every
perturbation alone at its default magnitude, and all of them drawn together:
the mix) for a number of episodes from the paper's initial condition, and
counts the successes (the footstep limit, 16, reached) with the mean speed and
cost of transport of the successful episodes. The nominal robot is
deterministic, so it gets one episode.

Episode ``k`` of a condition draws its robot from a generator seeded with
``(seed, condition, k)`` and its noise from a second one, so every controller
evaluated with the same seed meets the same robots (common random numbers: a
ranking compares the walkers, not their luck), and one seed gives one result,
bit for bit.

:func:`evaluate_candidate` evaluates a finished run's policy for the report's
"download candidates" table and keeps the result in
``OUT/transfer/<run_id>.json``, reused while the policy file and the settings
are the same.
"""

from __future__ import annotations

import dataclasses
import hashlib
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metawalker import __version__
from metawalker.configtools import FieldError, to_dict
from metawalker.control.gains import PDGains
from metawalker.experiments.config import Experiment
from metawalker.io.files import read_json, write_json_atomic
from metawalker.io.policyfile import Policy, load_policy
from metawalker.robot.ends import EndRules
from metawalker.robot.sensing import Sensing
from metawalker.runs import RunConfig, make_coder
from metawalker.runtime.link import run_loop
from metawalker.runtime.onboard import OnboardController
from metawalker.sim.link import SimLink
from metawalker.sim.walker import Actuation
from metawalker.task.episode import Controller
from metawalker.task.perturbations import CONDITIONS, MIX, Perturbations, PerturbedEpisodes, condition
from metawalker.task.spec import MAX_EPISODE_S, MAX_FOOTSTEPS, Outcome, TaskSpec, require_range

DEFAULT_EPISODES = 100
"""Episodes per perturbed condition of ``metawalker transfer``."""
MAX_EPISODES = 100_000
"""The most episodes per condition."""
TRANSFER_FOLDER = "transfer"
"""Where a results folder keeps its candidates' transfer evaluations."""
CANDIDATE_CONDITIONS = ("nominal", "mix")
"""What a download candidate is evaluated under."""
CANDIDATE_LONG_WALK_S = 60.0
"""A download candidate's walk with no footstep limit (s): a walker that falls in it is downloaded last."""
LONG_WALK_MIN_RATE = 0.5
"""Footsteps per second a long walk needs to count as walking (Meta's gaits take 1.1-1.8): a walker
that stands still or stops stepping without falling has not walked it."""


@dataclass(frozen=True)
class TransferSettings:
    """How a transfer evaluation runs.

    :param episodes: episodes per perturbed condition (the nominal one gets one: it is
        deterministic).
    :param seed: seed of the drawn robots and their noise.
    :param conditions: the conditions, names from :data:`~metawalker.task.perturbations.CONDITIONS`.
    :param perturbations: the magnitudes (the mix; each single perturbation uses its part).
    :param long_walk_s: after the conditions, one walk of the nominal robot this long with no
        footstep limit (s; 0: none): whether the walker keeps walking past the test runs' end.
    """

    episodes: int = DEFAULT_EPISODES
    seed: int = 0
    conditions: tuple[str, ...] = CONDITIONS
    perturbations: Perturbations = MIX
    long_walk_s: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int):
            raise FieldError("episodes", f"must be an integer, got {self.episodes!r}")
        if not 1 <= self.episodes <= MAX_EPISODES:
            raise FieldError("episodes", f"must be in [1, {MAX_EPISODES}], got {self.episodes}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**63:
            raise FieldError("seed", f"must be an integer in [0, 2^63 - 1], got {self.seed!r}")
        if not self.conditions:
            raise FieldError("conditions", "needs at least one condition")
        for name in self.conditions:
            if name not in CONDITIONS:
                raise FieldError("conditions", f"unknown condition {name!r}: use {', '.join(CONDITIONS)}")
        if len(set(self.conditions)) != len(self.conditions):
            raise FieldError("conditions", f"names one twice: {', '.join(self.conditions)}")
        require_range("long_walk_s", self.long_walk_s, 0.0, MAX_EPISODE_S, "s")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (the record of what was evaluated)."""
        return to_dict(self)


def condition_key(name: str) -> int:
    """A fixed integer for a condition's name, part of its episodes' seeds."""
    return zlib.crc32(name.encode())


def episode_generators(seed: int, name: str, episode: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The generators of episode ``episode`` of condition ``name``: (the robot's draw, the noise)."""
    draw, noise = np.random.SeedSequence([seed, condition_key(name), episode]).spawn(2)
    return np.random.default_rng(draw), np.random.default_rng(noise)


def policy_spec(policy: Policy) -> TaskSpec:
    """The episode a policy is evaluated in: its control rate, physics step and torque limit; 16 footsteps."""
    c = policy.config
    return TaskSpec(
        control_hz=c["control_hz"],
        physics_dt_s=c["physics_dt_s"],
        torque_limit_nm=c.get("torque_limit_nm", TaskSpec.torque_limit_nm),
    )


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _tally(
    name: str, p: Perturbations, max_footsteps: int, walks: list[tuple[int, float, float | None, str]]
) -> dict[str, Any]:
    """A condition's row from its walks, each (footsteps, speed m/s, CoT or ``None``, what ended it)."""
    successes, speeds, cots = 0, [], []
    ended: dict[str, int] = {}
    for footsteps, speed, cot, ended_by in walks:
        ended[ended_by] = ended.get(ended_by, 0) + 1
        if footsteps >= max_footsteps:
            successes += 1
            speeds.append(speed)
            if cot is not None:
                cots.append(cot)
    n = len(walks)
    return {
        "condition": name,
        "perturbation": p.describe(),
        "episodes": n,
        "successes": successes,
        "success_rate": successes / n,
        "speed_mps": _mean(speeds),
        "cost_of_transport": _mean(cots),
        "ended_by": dict(sorted(ended.items())),
    }


def evaluate_condition(
    controller: Controller, spec: TaskSpec, name: str, settings: TransferSettings
) -> dict[str, Any]:
    """Run ``controller`` under condition ``name``: successes, speed and CoT of the successes, ends."""
    p = condition(name, settings.perturbations)
    robots = PerturbedEpisodes(spec, p)
    walks = []
    for k in range(1 if p.nominal else settings.episodes):
        draw_rng, noise_rng = episode_generators(settings.seed, name, k)
        s = robots.run(controller, robots.draw(draw_rng), noise_rng)
        walks.append((s.footsteps, s.hip_speed_mps, s.cost_of_transport, s.ended_by))
    return _tally(name, p, spec.max_footsteps, walks)


def long_walk(controller: Controller, spec: TaskSpec, seconds: float) -> dict[str, Any]:
    """``controller`` on the nominal robot for ``seconds`` (s) with no footstep limit: its footsteps,
    how long it walked (s), what ended the walk, speed (m/s) and CoT, and ``walked_all``: it was
    still walking at the end (no fall, at least :data:`LONG_WALK_MIN_RATE` footsteps per second)."""
    walk_spec = dataclasses.replace(spec, max_footsteps=MAX_FOOTSTEPS, episode_timeout_s=seconds)
    robots = PerturbedEpisodes(walk_spec, condition("nominal", MIX))
    draw_rng, noise_rng = episode_generators(0, "nominal", 0)
    s = robots.run(controller, robots.draw(draw_rng), noise_rng)
    walk = {"seconds": seconds} | s.to_dict(("footsteps", "time_s", "ended_by"))
    walk |= {"speed_mps": s.hip_speed_mps} | s.to_dict(("cost_of_transport",))  # its records' name
    return walk | {"walked_all": walked_all(walk)}


def walked_all(walk: dict[str, Any]) -> bool:
    """Whether a :func:`long_walk` kept walking to its end: not ended by a fall or a failed
    simulation, and at least :data:`LONG_WALK_MIN_RATE` footsteps per second."""
    steps_needed = LONG_WALK_MIN_RATE * walk["time_s"]
    return Outcome(walk["ended_by"]).bootstraps and walk["footsteps"] >= steps_needed


def evaluate(
    controller: Controller,
    spec: TaskSpec,
    settings: TransferSettings | None = None,
    progress: Any = None,
) -> dict[str, Any]:
    """Evaluate ``controller`` under every condition of ``settings``; ``progress(name)`` after each.
    With ``settings.long_walk_s`` the result also has its :func:`long_walk` (``long_walk``)."""
    settings = settings if settings is not None else TransferSettings()
    rows = []
    for name in settings.conditions:
        rows.append(evaluate_condition(controller, spec, name, settings))
        if progress is not None:
            progress(name)
    result = {
        "controller": controller.name,
        "control_hz": spec.control_hz,
        "max_footsteps": spec.max_footsteps,
        **({"motor_lag_ms": spec.motor_lag_ms} if spec.motor_lag_ms else {}),
        "settings": settings.to_dict(),
        "conditions": rows,
    }
    if settings.long_walk_s > 0.0:
        result["long_walk"] = long_walk(controller, spec, settings.long_walk_s)
    return result


LINK_UNMODELLED = {
    "torque_ripple": 0.0,
    "angle_noise_rad": 0.0,
    "rate_noise_rps": 0.0,
    "encoder_bits": 0,
}
"""What the robot link does not model (its sensing replaces the quantisation), at the values that are off."""


def link_unmodelled(p: Perturbations) -> list[str]:
    """The perturbations of ``p`` that the robot link does not model (:data:`LINK_UNMODELLED`)."""
    return [k for k, v in LINK_UNMODELLED.items() if getattr(p, k) != v]


LINK_CONDITIONS = tuple(c for c in CONDITIONS if not link_unmodelled(condition(c, MIX)))
"""The conditions :func:`evaluate_on_link` runs (at the mix's default magnitudes)."""


def pd_policy(
    gains: PDGains, *, control_hz: float = TaskSpec.control_hz, physics_dt_s: float | None = None
) -> Policy:
    """Meta's PD with ``gains`` as a policy the on-board runtime runs tick by tick.

    It is a residual on that PD with every weight 0: its greedy offset is the first, 0 N m, so
    every tick's torque is the PD's law on the readings (the runtime's residual is the
    simulator's in-loop PD bit for bit: ``tests/test_presets.py``). It learns nothing.
    """
    settings: dict[str, Any] = {
        "preset": "residual",
        "control_hz": control_hz,
        "residual_pd_kp": gains.kp_nm_per_rad,
        "residual_pd_kd": gains.kd_nms_per_rad,
        "residual_pd_reference_rad": gains.reference_rad,
    }
    if physics_dt_s is not None:
        settings["physics_dt_s"] = physics_dt_s
    config = RunConfig.from_dict(settings)
    meta = {"config": config.to_dict(), "learning_time_s": 0.0, "learning_runs": 0}
    return Policy(np.zeros(config.tiles.table_size), make_coder(config), meta)


def check_link_conditions(settings: TransferSettings) -> None:
    """``ValueError`` naming the first condition of ``settings`` that the robot link does not model."""
    for cond in settings.conditions:
        off = link_unmodelled(condition(cond, settings.perturbations))
        if off:
            raise ValueError(
                f"condition {cond!r} perturbs {', '.join(off)}, which the robot link does not model; "
                f"with sensing options evaluate {', '.join(LINK_CONDITIONS)}"
            )


def evaluate_on_link(
    policy: Policy, spec: TaskSpec, settings: TransferSettings, sensing: Sensing, name: str | None = None
) -> dict[str, Any]:
    """Evaluate ``policy`` as the robot runs it: the on-board runtime on the simulated robot's link,
    tick by tick, seeing its joints through ``sensing``; the result as :func:`evaluate`'s.

    Each condition's robots and floors are drawn as :func:`evaluate` draws them (the same
    seeds); the link models the delay and the motor's lag, and the masses, inertias, ankle springs,
    friction and tiles through the drawn robot, not the torque ripple or Gaussian noise
    (``ValueError`` naming the condition). With exact sensing the walks are the simulator's.
    """
    check_link_conditions(settings)
    rows = []
    for cond in settings.conditions:
        p = condition(cond, settings.perturbations)
        robots = PerturbedEpisodes(spec, p)
        walks = []
        for k in range(1 if p.nominal else settings.episodes):
            draw_rng, _ = episode_generators(settings.seed, cond, k)
            draw = robots.draw(draw_rng)
            walker = robots.episode(draw).walker
            walker.set_actuation(Actuation(lag_s=draw.lag_s) if draw.lag_s else None)  # the link's delay
            link = SimLink(walker, delay_steps=draw.delay_steps, sensing=sensing)
            controller = OnboardController(policy, episode_limits=True)
            controller.rules = EndRules.of(
                spec.max_footsteps, spec.episode_timeout_s, controller.control_dt_s
            )
            mass = draw.params.total_mass_kg
            r = run_loop(link, controller, spec.episode_timeout_s, restart_after_end=False, mass_kg=mass)
            walks.append((r.footsteps, r.speed_mps, r.cost_of_transport, r.outcome))
        rows.append(_tally(cond, p, spec.max_footsteps, walks))
    return {
        "controller": name or policy.greedy_controller().name,
        "control_hz": spec.control_hz,
        "max_footsteps": spec.max_footsteps,
        **({"motor_lag_ms": spec.motor_lag_ms} if spec.motor_lag_ms else {}),
        "settings": settings.to_dict(),
        "sensing": sensing.to_dict(),
        "runtime": "on-board runtime on the robot link",
        "conditions": rows,
    }


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def candidate_path(out: Path, run_id: str) -> Path:
    """Where a results folder keeps a run's transfer evaluation."""
    return Path(out) / TRANSFER_FOLDER / f"{run_id}.json"


def cached_candidate(out: Path, run_id: str, settings: TransferSettings) -> dict[str, Any] | None:
    """The stored evaluation of a run's policy with ``settings``, or ``None`` if there is none (or stale)."""
    path = candidate_path(out, run_id)
    policy = Path(out) / "runs" / run_id / "policy.npz"
    if not path.is_file() or not policy.is_file():
        return None
    try:
        stored = read_json(path)
    except (OSError, ValueError):
        return None
    if not isinstance(stored, dict) or stored.get("settings") != settings.to_dict():
        return None
    if stored.get("policy_sha256") != file_sha256(policy):
        return None
    return stored


def evaluate_candidate(out: Path, run_id: str, settings: TransferSettings) -> dict[str, Any]:
    """The transfer evaluation of finished run ``run_id``'s policy, computed once and kept."""
    stored = cached_candidate(out, run_id, settings)
    if stored is not None:
        return stored
    policy_file = Path(out) / "runs" / run_id / "policy.npz"
    digest = file_sha256(policy_file)
    policy = load_policy(policy_file)
    result = evaluate(policy.greedy_controller(), policy_spec(policy), settings)
    result |= {"run_id": run_id, "policy_sha256": digest, "metawalker": __version__}
    write_json_atomic(candidate_path(out, run_id), result)
    return result


def candidate_settings(experiment: dict[str, Any]) -> tuple[int, TransferSettings]:
    """Download candidates per problem and their settings, from a manifest's ``experiment`` entry.

    Keys an older manifest lacks take :class:`~metawalker.experiments.config.Experiment`'s defaults.
    """
    top = int(experiment.get("transfer_top", Experiment.transfer_top))
    settings = TransferSettings(
        episodes=int(experiment.get("transfer_episodes", Experiment.transfer_episodes)),
        seed=int(experiment.get("transfer_seed", Experiment.transfer_seed)),
        conditions=CANDIDATE_CONDITIONS,
        long_walk_s=CANDIDATE_LONG_WALK_S,
    )
    return top, settings


__all__ = [
    "CANDIDATE_CONDITIONS",
    "DEFAULT_EPISODES",
    "LINK_CONDITIONS",
    "LINK_UNMODELLED",
    "TransferSettings",
    "cached_candidate",
    "candidate_settings",
    "check_link_conditions",
    "evaluate",
    "evaluate_candidate",
    "evaluate_condition",
    "evaluate_on_link",
    "long_walk",
    "pd_policy",
    "policy_spec",
]
