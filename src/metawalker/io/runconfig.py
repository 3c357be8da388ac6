"""The run configuration: every setting of one learning session, what a run's ``config.json``
and a policy file's config hold.

:class:`RunConfig` inherits the task's settings (:class:`metawalker.task.TaskSpec`) and adds
the session's own (seed, minutes, the learner, the tile coder, the residual on Meta's PD,
domain randomisation), each declared with :func:`~metawalker.configtools.setting`. A
:class:`Preset` is a named bundle of them, expanded before a run's id is made.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from metawalker.configtools import ConfigError, FieldError, from_dict, to_dict
from metawalker.control.gains import RESIDUAL_DEFAULTS, RESIDUAL_RANGES, residual_inner_pd, residual_offsets
from metawalker.learning.qlambda import LearnerParams
from metawalker.learning.tilecoding import TileCodingConfig
from metawalker.robot.logic import (
    EXTRA_STATE_NAMES,
    EXTRA_STATE_RANGES,
    EXTRA_STATE_TILES,
    STATE_NAMES,
    GaitLogic,
    state_extra_codes,
)
from metawalker.task.spec import (
    GAIT_SETTINGS,
    MAX_MINUTES,
    MAX_SEED,
    MAX_TORQUE_NM,
    TaskSpec,
    require_range,
    require_terrain,
    setting,
)

RANDOMIZE = (
    "none",
    "delay",
    "sensor_noise",
    "quantization",
    "torque_ripple",
    "motor_lag",
    "masses",
    "inertias",
    "ankle_stiffness",
    "friction",
    "tiles",
    "mix",
)
"""What a learning session may randomise: nothing, one perturbation of
:data:`metawalker.task.perturbations.CONDITIONS` or the mix (spelled out here: that module
imports MuJoCo, which the on-board runtime's policy loader must not; a test keeps the two equal)."""


OMITTED_AT_DEFAULT = {
    "randomize": "none",
    "state_extras": [],
    "motor_lag_ms": 0.0,
    **{name: getattr(GaitLogic, name) for name in GAIT_SETTINGS},
    **RESIDUAL_DEFAULTS,
}
"""Settings added after runs were published: written to run files (and so to run ids) only when
they differ from these defaults."""


@dataclass(frozen=True)
class Preset:
    """A named bundle of run settings, beyond the paper's learner.

    :param name: the name (``--preset NAME``, ``[run] preset = "NAME"``).
    :param reason: why, in one line.
    :param settings: the run settings it sets (nested tables as dicts, e.g. ``learner``).
    """

    name: str
    reason: str
    settings: dict[str, Any]


_RESIDUAL = {"residual_pd_nm": 2.0, "learner": {"n_actions": 21, "init_low": 0.0, "init_high": 0.0}}
_ROBUST_PD = {"residual_pd_kp": 40.0, "residual_pd_kd": 2.0, "residual_pd_reference_rad": 0.7}
_CHEAP_PD = {"residual_pd_kp": 15.0}

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("paper", "the paper's learner as published: every default", {}),
        Preset(
            "footstep030",
            "a heel strike needs a 0.3 m step: no reward for the short stumbling steps that end on tiles",
            {"min_step_length_m": 0.3},
        ),
        Preset(
            "residual",
            "learn an offset of +-2 N m on Meta's PD (in the loop at 2 kHz), starting at the PD's own walk",
            _RESIDUAL,
        ),
        Preset(
            "residual_robust",
            "the residual on the gain grid's most tile-robust PD (Kp 40, Kd 2, reference 0.7 rad)",
            _RESIDUAL | _ROBUST_PD,
        ),
        Preset(
            "residual_cheap",
            "the residual on the gain grid's cheapest PD (Kp 15, Kd 3, reference 0.6 rad), for the CoT",
            _RESIDUAL | _CHEAP_PD,
        ),
    )
}
"""The presets, by name. A preset is expanded into its settings before a run's id is made,
so a preset and its settings spelled out give the same run."""


def expand_preset(data: dict[str, Any], path: str = "run") -> dict[str, Any]:
    """``data`` with its ``preset`` key replaced by the preset's settings (``data``'s own
    settings win; nested tables are merged key by key)."""
    name = data["preset"]
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"{path}.preset: unknown preset {name!r} (the presets: {', '.join(PRESETS)})")
    out = {k: v for k, v in data.items() if k != "preset"}
    for key, value in PRESETS[name].settings.items():
        if isinstance(value, dict) and isinstance(out.get(key, {}), dict):
            out[key] = value | out.get(key, {})
        else:
            out.setdefault(key, value)
    return out


@dataclass(frozen=True)
class TerrainChange:
    """Switch the floor during learning, without telling the learner.

    :param at_minutes: simulated learning minutes after which the new floor applies.
    :param terrain: the new floor (command-line form, e.g. ``ramp:2``).
    """

    at_minutes: float
    terrain: str

    def __post_init__(self) -> None:
        require_range("at_minutes", self.at_minutes, 0.0, MAX_MINUTES, "min")
        require_terrain("terrain", self.terrain)


MAX_TEST_EVERY = 10**6
"""The longest gap between test runs (learning runs)."""


def with_extras(tiles: TileCodingConfig, codes: tuple[int, ...]) -> TileCodingConfig:
    """``tiles`` over the six state dimensions and the extras ``codes``: where its ranges and tile
    counts name the six only, the extras' defaults (``robot.logic.EXTRA_STATE_*``) follow them."""
    n, want = len(STATE_NAMES), len(STATE_NAMES) + len(codes)
    if tiles.n_state == want:
        return tiles
    if tiles.n_state != n:
        raise FieldError(
            "tiles.state_ranges",
            f"needs {n} entries (the extras then take their defaults) or {want}, one per state dimension "
            f"with state_extras = {[EXTRA_STATE_NAMES[c] for c in codes]}, got {tiles.n_state}",
        )
    return replace(
        tiles,
        state_ranges=(*tiles.state_ranges, *(EXTRA_STATE_RANGES[c] for c in codes)),
        state_tiles=(*tiles.state_tiles, *(EXTRA_STATE_TILES[c] for c in codes)),
    )


def _residual(name: str, doc: str) -> Any:
    """The setting of the residual's PD field ``name``: its default and range from
    :data:`~metawalker.control.gains.RESIDUAL_RANGES` (which ``--pd KP,KD,REF`` checks too)."""
    low, high, unit = RESIDUAL_RANGES[name]
    return setting(RESIDUAL_DEFAULTS[name], unit, doc, low=low, high=high)


@dataclass(frozen=True)
class RunConfig(TaskSpec):
    """Everything that defines one learning session.

    The task's settings (problem, terrain, control rate, physics step, footstep
    and time limits, torque limit, walk footstep reward) are inherited from
    :class:`metawalker.task.TaskSpec`, where each is declared with its unit and doc.

    Its own settings are declared with :func:`~metawalker.configtools.setting` too, with their
    unit, doc and range (the learner's and the tile coder's in their classes).

    :param learner: Watkins' Q(lambda) and exploration parameters.
    :param tiles: the tile coder.
    """

    seed: int = setting(0, "", "seed of the weights, exploration and floors", low=0, high=MAX_SEED)
    minutes: float = setting(
        60.0, "min", "simulated minutes of learning", low=0.0, low_open=True, high=MAX_MINUTES
    )
    terrain_changes: tuple[TerrainChange, ...] = setting(
        (),
        "",
        "floors that replace the terrain during learning, without telling the learner: a list of "
        "tables {at_minutes = M, terrain = T} (after M simulated minutes of learning, a floor as "
        "--terrain takes it)",
    )
    test_every: int = setting(
        20, "learning runs", "a test run after every this many learning runs", low=1, high=MAX_TEST_EVERY
    )
    learner: LearnerParams = field(default_factory=LearnerParams)
    state_extras: tuple[str, ...] = setting(
        (),
        "",
        "what the learner sees beyond the paper's 6-D state, appended in this order (each a tile-coded "
        "dimension; its range and tiles follow tiles.state_ranges' and tiles.state_tiles' six, or take "
        "their defaults): the swing foot's height and reach from the joint angles, the time since heel "
        "strike, the footsteps so far; none: the paper",
        choices=EXTRA_STATE_NAMES,
    )
    tiles: TileCodingConfig = field(default_factory=TileCodingConfig)
    randomize: str = setting(
        "none",
        "",
        "learn on robots drawn anew every learning run (domain randomisation), on the level floor: "
        "mix, or one perturbation of 'metawalker transfer'; none: the paper",
        choices=RANDOMIZE,
    )
    residual_pd_nm: float = setting(
        RESIDUAL_DEFAULTS["residual_pd_nm"],
        "N m",
        "0 (the paper): the learned action is the hip torque; above 0, Meta's PD runs in the physics "
        "loop at 2 kHz and the learned action, chosen at the control rate, is an offset in [-this, +this] "
        "added to its torque before the motor's clip (learner.n_actions offsets, odd, 0 first, so that "
        "equal initial weights start at the PD's own walk); at most torque_limit_nm",
        low=0.0,
        high=MAX_TORQUE_NM,
    )
    residual_pd_kp: float = _residual("residual_pd_kp", "the residual's PD gain on the inter-thigh angle")
    residual_pd_kd: float = _residual("residual_pd_kd", "its gain on the angle's rate")
    residual_pd_reference_rad: float = _residual(
        "residual_pd_reference_rad", "its reference lead of the swing thigh"
    )

    def __post_init__(self) -> None:
        super().__post_init__()  # every declared range (the residual's too), the task's checks
        try:
            codes = state_extra_codes(self.state_extras)
        except ValueError as exc:
            raise FieldError("state_extras", str(exc)) from None
        object.__setattr__(self, "tiles", with_extras(self.tiles, codes))
        if self.randomize != "none" and (self.terrain != "flat" or self.terrain_changes):
            raise FieldError(
                "randomize",
                f"draws its robots on the level floor: needs terrain = 'flat' and no terrain_changes, "
                f"got terrain {self.terrain!r}" + (" with terrain_changes" if self.terrain_changes else ""),
            )
        if self.residual_pd_nm > self.torque_limit_nm:
            raise FieldError(
                "residual_pd_nm",
                f"must be at most torque_limit_nm = {self.torque_limit_nm:g} N m, "
                f"got {self.residual_pd_nm!r}",
            )
        if self.residual_pd_nm > 0 and self.learner.n_actions % 2 == 0:
            raise FieldError(
                "learner.n_actions",
                f"must be odd with a residual on the PD (so that an offset of 0 is an action), "
                f"got {self.learner.n_actions}",
            )

    def actions(self) -> np.ndarray:
        """The learner's actions (N m): hip torques evenly spaced over [-limit, limit] (the
        paper), or with a residual the offsets on Meta's PD, 0 first, then -d, +d, -2d, ..."""
        if self.residual_pd_nm <= 0:
            return self.learner.actions(self.torque_limit_nm)
        return residual_offsets(self.learner.n_actions, self.residual_pd_nm)

    def inner_pd(self) -> tuple | None:
        """What the learned controller hands the Walker: ``None``, or Meta's PD with the residual."""
        return residual_inner_pd(self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any], path: str = "run") -> RunConfig:
        """Build from a plain dict; errors name the key path (e.g. ``run.learner.alpha``).

        A ``preset`` key names a bundle of settings (:data:`PRESETS`) expanded first; the
        dict's own settings override the preset's. Older files kept the torque limit as
        ``learner.torque_limit_nm``; it is read there too.
        """
        if "preset" in data:
            data = expand_preset(data, path)
        learner = data.get("learner")
        if isinstance(learner, dict) and "torque_limit_nm" in learner:
            data = dict(data, learner={k: v for k, v in learner.items() if k != "torque_limit_nm"})
            data.setdefault("torque_limit_nm", learner["torque_limit_nm"])
        return from_dict(cls, data, path)

    def to_dict(self) -> dict[str, Any]:
        """A JSON/TOML-ready dict; the settings of :data:`OMITTED_AT_DEFAULT` only when set,
        so the runs from before they existed keep their ids."""
        data = to_dict(self)
        for name, default in OMITTED_AT_DEFAULT.items():
            if data[name] == default:
                del data[name]
        return data
