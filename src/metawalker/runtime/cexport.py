"""A policy as dependency-free C99: the greedy controller for the robot's own microcontroller.

:func:`export_c` writes five files into a folder:

================================  ==============================================
``metawalker_controller.h``       the API: readings, commands, the controller
``metawalker_controller.c``       the robot's logic (heel strikes, footsteps,
                                  knee latches, motor work), mirroring, tile
                                  hashing and the greedy action: a line-for-line
                                  port of the Python the simulator runs
``metawalker_policy.h``           the policy's sizes and settings (generated)
``metawalker_policy.c``           the policy's numbers: tile coder, actions,
                                  weights (generated)
``metawalker_test.c``             a test program: states or readings from a
                                  file, actions or commands printed; timing
================================  ==============================================

Every double (ranges, widths, displacements, torques, thresholds) is written as
a C99 hexadecimal literal, exactly. The weights are stored as IEEE half
(``float16``, the default), single (``float32``) or double (``float64``)
precision bit patterns; the controller widens each to a double exactly and sums
in Python's order, so it chooses what Python chooses with the same rounded
weights, bit for bit (``tests/test_cexport.py``). Rounding the weights is the
only difference from the float64 policy; ``docs/runtime.md`` measures how many
greedy actions it changes.

Build (any C99 compiler; floating-point contraction off, never ``-ffast-math``)::

    cc -std=c99 -O2 -ffp-contract=off metawalker_controller.c metawalker_policy.c metawalker_test.c -lm
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from metawalker.configtools import from_dict
from metawalker.control.gains import residual_inner_pd
from metawalker.io.files import write_text_atomic
from metawalker.io.policyfile import Policy, weights_digest
from metawalker.learning.qlambda import LearnerParams, agent_rng
from metawalker.learning.tilecoding import STATE_NAMES, TileCoder
from metawalker.robot.ends import END_CODES, timeout_steps
from metawalker.robot.logic import EXTRA_STATE_LAYOUT, EXTRA_STATE_NAMES, GaitLogic, steps_per_control
from metawalker.robot.params import META, RobotParams

WEIGHT_TYPES = {
    "float16": (np.float16, np.uint16),
    "float32": (np.float32, np.uint32),
    "float64": (np.float64, np.uint64),
}
"""The weight precisions the export writes, with the NumPy types of their values and bit patterns."""

DEFAULT_WEIGHTS = "float16"
"""The default precision *[choice]*: see ``docs/runtime.md`` for the measured agreement."""

LEARNING_WEIGHTS = ("float64", "float32")
"""The table's precisions a learning export can update (float64: bit for bit with Python)."""

WORK_MEASURE_CODES = {"motor": 0, "positive": 1, "decision": 2}
"""``MW_WORK_MEASURE``: what the per-joule reward charges (``task.rewards.WORK_MEASURES``)."""

STATIC_FILES = (
    "metawalker_controller.h",
    "metawalker_controller.c",
    "metawalker_test.c",
    "metawalker_robot.c",
)
"""The controller's code, the same for every policy (``metawalker/runtime/c``)."""

BUILD = "cc -std=c99 -O2 -ffp-contract=off metawalker_controller.c metawalker_policy.c metawalker_test.c -lm"
"""A build line for the test program, in the export folder."""

BUILD_ROBOT = (
    "cc -std=c99 -O2 -ffp-contract=off metawalker_controller.c metawalker_policy.c metawalker_robot.c -lm"
)
"""A build line for the controller as a process of its own on a byte bus (POSIX), in the export folder."""


@dataclass(frozen=True)
class CExport:
    """What :func:`export_c` wrote.

    :param files: the files, in the export folder.
    :param weights: the weight precision.
    :param weight_bytes: the size of the weight table (bytes).
    :param data_bytes: the size of all the policy's constant data (bytes; a learning export's
        table, ``weight_bytes`` more, is the initial one's copy).
    """

    files: tuple[Path, ...]
    weights: str
    weight_bytes: int
    data_bytes: int


def rounded_weights(weights: np.ndarray, precision: str) -> np.ndarray:
    """The weights as the C controller sees them: rounded to ``precision``, widened back to float64."""
    value_type, _ = _weight_type(precision)
    with np.errstate(over="ignore"):  # checked below
        rounded = np.asarray(weights, dtype=np.float64).astype(value_type)
    if not np.all(np.isfinite(rounded)):
        raise ValueError(f"weights beyond the range of {precision} (largest |w| {np.abs(weights).max():.3g})")
    return rounded.astype(np.float64)


def _weight_type(precision: str) -> tuple[type, type]:
    try:
        return WEIGHT_TYPES[precision]
    except KeyError:
        raise ValueError(f"weights must be one of {', '.join(WEIGHT_TYPES)}, got {precision!r}") from None


def _hex(x: float, suffix: str = "") -> str:
    """A C99 hexadecimal floating literal of ``x``, exactly (``suffix`` ``f``: a float literal)."""
    if not math.isfinite(x):
        raise ValueError(f"not a finite number: {x}")
    text = float(x).hex() + suffix
    return f"({text})" if x < 0 else text


def _rows(values: list[str], per_line: int, indent: str = "    ") -> str:
    return ",\n".join(indent + ", ".join(values[i : i + per_line]) for i in range(0, len(values), per_line))


def coder_digest(coder: TileCoder) -> str:
    """SHA-256 of the tile coder's arrays and actions (float64/int64, little-endian), in kernel order."""
    h = hashlib.sha256()
    for a in (coder.lows, coder.inv_widths, coder.offsets, coder.tiles, coder.action_coords, coder.actions):
        a = np.ascontiguousarray(a)
        h.update(a.astype(a.dtype.newbyteorder("<")).tobytes())
    return h.hexdigest()


def _u64(value: int) -> str:
    return f"UINT64_C(0x{value & (2**64 - 1):016x})"


TRACE_WINDOW_TICKS = 16
"""The learning C controller moves the traced weights of an update over this many hardware ticks
after the control tick (8 ms at 2 kHz), a slice per tick, instead of all in the control tick."""


def _learning_settings(policy: Policy, seed: int | None) -> list[tuple[str, str, str]]:
    """The learner's ``#define`` lines: its parameters, rewards, episode limits, learning time and stream."""
    config = policy.config
    spec = policy.task_spec()
    scheme = spec.scheme()
    params = from_dict(LearnerParams, config.get("learner", {}), "policy.config.learner")
    # The episode charges the scheme's work measure only when it pays per joule (task.episode).
    measure = "motor" if scheme.per_joule == 0.0 else scheme.work_measure
    stream = agent_rng(int(config["seed"]) if seed is None else int(seed)).bit_generator.state["state"]
    meta = policy.metadata
    capacity = params.trace_capacity(policy.coder.n_tilings)
    ticks = steps_per_control(1.0 / float(config["control_hz"]), float(config["physics_dt_s"]))
    window = min(TRACE_WINDOW_TICKS, max(1, ticks - 1))
    return [
        ("MW_TRACE_CAPACITY", str(capacity), "largest eligibility trace"),
        (
            "MW_TRACE_SLICE",
            str(-(-capacity // window)),
            f"traced weights moved per hardware tick: the update done within {window} ticks",
        ),
        (
            "MW_SLOT_MAP_SIZE",
            str(1 << (2 * capacity - 1).bit_length()),
            "the trace's slot map: a power of two, at least twice the trace",
        ),
        ("MW_ALPHA", _hex(params.alpha), "learning rate"),
        ("MW_GAMMA", _hex(params.gamma), "discount per control step"),
        ("MW_LAMBDA", _hex(params.lam), "trace decay"),
        ("MW_TRACE_THRESHOLD", _hex(params.trace_threshold), "traces below this are dropped"),
        ("MW_EPSILON", _hex(params.epsilon), "exploration rate at the start of learning"),
        ("MW_EPSILON_DECAY_PER_S", _hex(params.epsilon_decay_per_s), "per second of learning"),
        ("MW_CONTROL_DT_S", _hex(1.0 / float(spec.control_hz)), "the control step (s)"),
        ("MW_PER_FOOTSTEP", _hex(scheme.per_footstep), f"reward of problem {scheme.name}: per footstep"),
        ("MW_PER_METER", _hex(scheme.per_meter), "per metre of footstep length"),
        ("MW_PER_JOULE", _hex(scheme.per_joule), "per joule of work"),
        ("MW_PER_SECOND", _hex(scheme.per_second), "per second"),
        ("MW_BACKWARD_PER_SECOND", _hex(scheme.backward_per_second), "per second the hip moves backward"),
        ("MW_WORK_MEASURE", str(WORK_MEASURE_CODES[measure]), f"the work charged: {measure}"),
        ("MW_MAX_FOOTSTEPS", _hex(float(spec.max_footsteps)), "footstep limit of an episode"),
        (
            "MW_TIMEOUT_STEPS",
            str(timeout_steps(spec.episode_timeout_s, spec.control_dt_s)),
            "time limit of an episode in control steps (the rulebook's timeout_steps)",
        ),
        (
            "MW_LEARNING_TIME_S",
            _hex(float(meta.get("learning_time_s", 0.0))),
            "learning behind the weights (s)",
        ),
        ("MW_LEARNING_RUNS", f"{int(meta.get('learning_runs', 0))}L", "learning episodes behind the weights"),
        ("MW_RNG_STATE_HI", _u64(stream["state"] >> 64), "the exploration stream: PCG64 state"),
        ("MW_RNG_STATE_LO", _u64(stream["state"]), ""),
        ("MW_RNG_INC_HI", _u64(stream["inc"] >> 64), "and increment"),
        ("MW_RNG_INC_LO", _u64(stream["inc"]), ""),
    ]


def _policy_json(policy: Policy, seed: int | None) -> str:
    """What ``metawalker import`` needs of the policy the robot starts from, as one JSON line:
    config, initial-weight recipe, checksum, learning time and runs, summary, exploration seed,
    the tile coder's SHA-256 and its actions (N m)."""
    meta = policy.metadata
    record = {
        "config": policy.config,
        "initial_weights": None if policy.init is None else policy.init.to_dict(),
        "checksum": meta.get("checksum"),
        "learning_time_s": float(meta.get("learning_time_s", 0.0)),
        "learning_runs": int(meta.get("learning_runs", 0)),
        "summary": meta.get("summary"),
        "exploration_seed": int(policy.config["seed"]) if seed is None else int(seed),
        "coder_sha256": coder_digest(policy.coder),
        "actions": [float(a) for a in policy.coder.actions],
    }
    return json.dumps(record, sort_keys=True, allow_nan=False)


def _c_string(text: str) -> str:
    """``text`` (ASCII) as C string literals of 100 characters a line, escaped."""
    text.encode("ascii")  # json.dumps escapes everything else
    pieces = [
        text[i : i + 100].replace("\\", "\\\\").replace('"', '\\"').replace("?", "\\?")
        for i in range(0, len(text), 100)
    ]
    return "\n".join(f'    "{piece}"' for piece in pieces)


def check_exportable(policy: Policy) -> None:
    """``ValueError`` unless the C controller computes this policy's state and actions.

    The controller's state is the stance/swing state (``STATE_NAMES``) and the extras of
    ``EXTRA_STATE_NAMES`` the policy sees, and an action is a swing-leg torque of the tile
    coder's action set (or an offset on Meta's PD), mirrored; a policy with another state
    layout or another kind of action needs the C code to grow those first.
    """
    extras = list(policy.config.get("state_extras", ()))
    want = [*STATE_NAMES, *extras]
    state = policy.metadata.get("state", want)
    if list(state) != want or len(policy.coder.tiles) != len(want) + 1:
        raise ValueError(
            f"the policy's state is {list(state)}; the C controller computes {list(STATE_NAMES)} and "
            f"the extras of its config.state_extras ({extras})"
        )


OVERRIDABLE = ("MW_TRACE_SLICE",)
"""Settings a build line may override (``-DMW_TRACE_SLICE=N``): they change when, not what, it computes."""


def _define(name: str, value: str, doc: str) -> str:
    line = f"#define {name} {value}" + (f" /* {doc} */" if doc else "")
    return f"#ifndef {name}\n{line}\n#endif" if name in OVERRIDABLE else line


def action_runs(coords: np.ndarray) -> tuple[list[list[int]], np.ndarray]:
    """The runs of equal action tile coordinates of each tiling, and which run each action is in.

    :param coords: the coder's action tile coordinates, (n_tilings, n_actions).
    :returns: per tiling, the coordinate of each run (in action order), and ``run[a, t]``, the
        index of action ``a``'s run in tiling ``t`` (n_actions, n_tilings). An action's weight index
        in a tiling is its run's (``tilecoding.all_features`` hashes once per run).
    """
    runs: list[list[int]] = []
    run = np.zeros(coords.shape[::-1], dtype=np.int64)
    for t, row in enumerate(coords):
        coords_t: list[int] = []
        for a, c in enumerate(row):
            if not coords_t or int(c) != coords_t[-1]:
                coords_t.append(int(c))
            run[a, t] = len(coords_t) - 1
        runs.append(coords_t)
    return runs, run


def _header(
    policy: Policy,
    precision: str,
    gait: GaitLogic,
    robot: RobotParams,
    learning: bool,
    seed: int | None,
    export_id: str,
) -> str:
    config = policy.config
    coder = policy.coder
    control_dt = 1.0 / float(config["control_hz"])
    physics_dt = float(config["physics_dt_s"])
    ticks = steps_per_control(control_dt, physics_dt)
    c_type = {"float16": "uint16_t", "float32": "uint32_t", "float64": "uint64_t"}[precision]
    if learning:
        c_type = {"float32": "float", "float64": "double"}[precision]
    bits = {"float16": 16, "float32": 32, "float64": 64}[precision]
    settings = [
        ("MW_CONTROL_HZ", _hex(float(config["control_hz"])), "control rate (Hz)"),
        ("MW_PHYSICS_DT_S", _hex(physics_dt), "hardware tick: the physics step learned with (s)"),
        ("MW_TICKS_PER_CONTROL", str(ticks), "hardware ticks per control step"),
        ("MW_TORQUE_LIMIT_NM", _hex(float(config.get("torque_limit_nm", 8.0))), "motor torque limit (N m)"),
        ("MW_KNEE_STRAIGHT_RAD", _hex(gait.knee_straight_rad), "a knee below this is straight (rad)"),
        ("MW_KNEE_FLEXED_RAD", _hex(gait.knee_flexed_rad), "flexion that arms the re-latch (rad)"),
        ("MW_MIN_STEP_LENGTH_M", _hex(gait.min_step_length_m), "shortest heel strike (m)"),
        ("MW_MAX_HIP_ANGLE_RAD", _hex(gait.max_hip_angle_rad), "a wider heel strike is no footstep (rad)"),
        (
            "MW_KNEE_RELEASE_DELAY_S",
            _hex(gait.knee_release_delay_s),
            "swing knee release after heel strike (s)",
        ),
        ("MW_MIN_STEP_INTERVAL_S", _hex(gait.min_step_interval_s), "shortest time between heel strikes (s)"),
        ("MW_THIGH_M", _hex(robot.upper_leg.length_m), "hip to knee (m)"),
        ("MW_SHANK_M", _hex(robot.lower_leg.length_m), "knee to ankle (m)"),
    ]
    residual = residual_inner_pd(config)
    settings.append(
        ("MW_RESIDUAL", str(int(residual is not None)), "1: the actions are offsets on Meta's PD")
    )
    if residual is not None:
        gains = residual[0]
        settings += [
            ("MW_PD_KP", _hex(gains.kp_nm_per_rad), "the residual's PD gain on the thighs' lead (N m/rad)"),
            ("MW_PD_KD", _hex(gains.kd_nms_per_rad), "its gain on the lead's rate (N m s/rad)"),
            ("MW_PD_REFERENCE_RAD", _hex(gains.reference_rad), "its reference lead (rad)"),
        ]
    if learning:
        settings += _learning_settings(policy, seed)
    defines = "\n".join(_define(name, value, doc) for name, value, doc in settings)
    extras = policy.config.get("state_extras", ())
    state = ", ".join((*STATE_NAMES, *extras))
    codes = ", ".join(str(EXTRA_STATE_NAMES.index(name)) for name in extras) or "0"
    table = (
        "mw_weight_t mw_weights[MW_TABLE_SIZE]; /* the table: mw_weights_initial after mw_init() */\n"
        "extern const mw_weight_t mw_weights_initial[MW_TABLE_SIZE]"
        if learning
        else "const mw_weight_t mw_weights[MW_TABLE_SIZE]"
    )
    max_runs = max(len(r) for r in action_runs(coder.action_coords)[0])
    bits_doc = (
        "the table's precision: 64 double, 32 float (updated in place)"
        if learning
        else "16: IEEE half, 32: single, 64: double precision bit patterns"
    )
    return f"""/*
 * metawalker policy: sizes and settings (generated by `metawalker export`; do not edit).
 *
 * Problem {config.get("problem", "?")!s}, seed {config.get("seed", "?")!s}, \
{float(policy.metadata.get("learning_time_s", 0.0)) / 60:.2f} simulated minutes of learning,
 * policy checksum {policy.metadata.get("checksum", "")[:16]}.
 * State order: {state} (rad, rad/s; the extras m, s or a count).
 */
#ifndef METAWALKER_POLICY_H
#define METAWALKER_POLICY_H

#include <stdint.h>

#define MW_N_STATE {coder.config.n_state} /* the stance/swing state's 6 and the extras */
{_extra_codes()}
#define MW_EXTRA_CODES {{{codes}}} /* each extra's code, in the state's order */
#define MW_N_TILINGS {coder.n_tilings}
#define MW_N_ACTIONS {len(coder.actions)}
#define MW_TABLE_SIZE UINT32_C({coder.config.table_size})
#define MW_WEIGHT_BITS {bits} /* {bits_doc} */
#define MW_LEARNING {int(learning)} /* 1: Watkins' Q(lambda) on board (export --learning) */
#define MW_EXPORT_ID {export_id} /* this export's; metawalker_policy.c refuses to build with another */

{defines}

{_end_codes()}

typedef {c_type} mw_weight_t;

extern const double mw_lows[MW_N_STATE];
extern const double mw_inv_widths[MW_N_STATE];
extern const double mw_offsets[MW_N_TILINGS][MW_N_STATE];
extern const int64_t mw_tiles[MW_N_STATE];
#define MW_MAX_RUNS {max_runs} /* the most runs of equal action tile coordinates in a tiling */
extern const int32_t mw_run_coords[MW_N_TILINGS][MW_MAX_RUNS];
extern const int32_t mw_n_runs[MW_N_TILINGS];
extern const uint16_t mw_action_feature[MW_N_ACTIONS][MW_N_TILINGS];
extern const double mw_actions[MW_N_ACTIONS];
extern {table};
extern const char mw_policy_json[]; /* the policy learning starts from, for `metawalker import` */

#endif /* METAWALKER_POLICY_H */
"""


_TABLE_ALIGN = """/* The learned table on a 2 MiB boundary, so that huge pages can hold all of it (a compiler
 * extension; any other compiler places it as it likes). */
#if defined(__GNUC__) && !defined(MW_TABLE_ALIGN)
#define MW_TABLE_ALIGN __attribute__((aligned(2097152)))
#elif !defined(MW_TABLE_ALIGN)
#define MW_TABLE_ALIGN
#endif

"""


def _data(
    policy: Policy, precision: str, learning: bool, seed: int | None, export_id: str
) -> tuple[str, int, int]:
    coder = policy.coder
    n_state = coder.config.n_state
    _, bits_type = _weight_type(precision)
    value_type, _ = WEIGHT_TYPES[precision]
    rounded = rounded_weights(policy.weights, precision)  # refuses weights beyond the precision's range
    with np.errstate(over="ignore"):  # rounded_weights refused any overflow
        patterns = np.asarray(policy.weights, dtype=np.float64).astype(value_type).view(bits_type)
    if learning:  # a mutable table of exact hexadecimal literals (float ones suffixed f)
        suffix = "f" if precision == "float32" else ""
        weight_text = _rows([_hex(float(v), suffix) for v in rounded], 6)
        # The learned table is uninitialised data (anonymous memory, which the host may back by
        # huge pages: a table read at random costs a page walk per read on small pages).
        table = (
            "MW_TABLE_ALIGN mw_weight_t mw_weights[MW_TABLE_SIZE];\n"
            "const mw_weight_t mw_weights_initial[MW_TABLE_SIZE]"
        )
    else:
        digits = {"float16": "{:d}u", "float32": "0x{:08x}u", "float64": "UINT64_C(0x{:016x})"}[precision]
        weight_text = _rows([digits.format(int(b)) for b in patterns], 16 if precision == "float16" else 8)
        table = "const mw_weight_t mw_weights[MW_TABLE_SIZE]"
    offsets = coder.offsets[:, :n_state]
    coords = coder.action_coords
    if coords.min() < -(2**31) or coords.max() >= 2**31:
        raise ValueError("action tile coordinates beyond 32 bits")
    align = _TABLE_ALIGN if learning else ""
    offset_rows = ",\n".join("    {" + ", ".join(_hex(v) for v in row) + "}" for row in offsets)
    runs, action_feature = action_runs(coords)
    max_runs = max(len(r) for r in runs)
    run_rows = ",\n".join(
        "    {" + ", ".join(str(int(v)) for v in (*r, *[0] * (max_runs - len(r)))) + "}" for r in runs
    )
    feature_rows = ",\n".join(
        "    {" + ", ".join(str(t * max_runs + int(j)) for t, j in enumerate(row)) + "}"
        for row in action_feature
    )
    text = f"""/*
 * metawalker policy: the tile coder, the actions and the weights
 * (generated by `metawalker export`; do not edit). Doubles are exact hexadecimal
 * literals; the weights are {precision} bit patterns.
 */
#include "metawalker_policy.h"

#if MW_EXPORT_ID != {export_id}
#error "metawalker_policy.c and metawalker_policy.h are of different exports: export the policy again"
#endif

{align}const double mw_lows[MW_N_STATE] = {{{", ".join(_hex(v) for v in coder.lows[:n_state])}}};
const double mw_inv_widths[MW_N_STATE] = {{{", ".join(_hex(v) for v in coder.inv_widths[:n_state])}}};
const double mw_offsets[MW_N_TILINGS][MW_N_STATE] = {{
{offset_rows}
}};
const int64_t mw_tiles[MW_N_STATE] = {{{", ".join(str(int(v)) for v in coder.tiles[:n_state])}}};
const int32_t mw_run_coords[MW_N_TILINGS][MW_MAX_RUNS] = {{
{run_rows}
}};
const int32_t mw_n_runs[MW_N_TILINGS] = {{{", ".join(str(len(r)) for r in runs)}}};
const uint16_t mw_action_feature[MW_N_ACTIONS][MW_N_TILINGS] = {{
{feature_rows}
}};
const double mw_actions[MW_N_ACTIONS] = {{
{_rows([_hex(v) for v in coder.actions], 4)}
}};
{table} = {{
{weight_text}
}};
const char mw_policy_json[] =
{_c_string(_policy_json(policy, seed))};
"""
    weight_bytes = patterns.nbytes
    data_bytes = (
        weight_bytes + 8 * (2 * n_state + offsets.size + n_state + len(coder.actions)) + 4 * coords.size
    )
    return text, weight_bytes, data_bytes


def export_c(
    policy: Policy,
    out_dir: str | Path,
    *,
    weights: str | None = None,
    gait: GaitLogic | None = None,
    robot: RobotParams = META,
    learning: bool = False,
    seed: int | None = None,
) -> CExport:
    """Write ``policy`` as a C99 controller into ``out_dir`` (created if needed; files replaced atomically).

    :param policy: a loaded policy file.
    :param out_dir: the folder.
    :param weights: the weights' precision: ``float16`` (the greedy default), ``float32`` or
        ``float64`` (the learning default; learning takes ``float64`` or ``float32``).
    :param learning: the controller keeps learning on board (Watkins' Q(lambda), the
        policy's rewards, exploration schedule and episode limits, ``mw_save_state``).
    :param seed: with ``learning``: the exploration stream's seed (default: the policy's, as
        ``OnboardController`` and ``metawalker learn --from`` continue).
    :param gait: the robot logic's thresholds (default: the simulator's, with the policy's
        ``knee_release_delay_s`` and ``min_step_length_m``).
    :param robot: the robot, for its leg lengths.
    """
    weights = weights if weights is not None else ("float64" if learning else DEFAULT_WEIGHTS)
    _weight_type(weights)
    if learning and weights not in LEARNING_WEIGHTS:
        raise ValueError(
            f"a learning export updates its table in place: weights float64 or float32, not {weights}"
        )
    if seed is not None and not learning:
        raise ValueError("an exploration seed needs a learning export (--learning)")
    check_exportable(policy)
    if learning and policy.task_spec().scheme().work_measure not in WORK_MEASURE_CODES:
        raise ValueError(f"unknown work measure {policy.task_spec().scheme().work_measure!r}")
    gait = gait if gait is not None else policy.task_spec().gait()
    out = Path(out_dir)
    source = resources.files("metawalker.runtime") / "c"
    texts = {name: (source / name).read_text() for name in STATIC_FILES}
    export_id = _export_id(policy, weights, gait, robot, learning, seed)
    texts["metawalker_policy.h"] = _header(policy, weights, gait, robot, learning, seed, export_id)
    texts["metawalker_policy.c"], weight_bytes, data_bytes = _data(policy, weights, learning, seed, export_id)
    for name, text in texts.items():  # all refusals before the first file is written
        _check_replaceable(out / name, text)
    out.mkdir(parents=True, exist_ok=True)
    files = tuple(write_text_atomic(out / name, text) for name, text in texts.items())
    return CExport(files, weights, weight_bytes, data_bytes)


def _extra_codes() -> str:
    """The extra state dimensions' codes (``robot.logic.EXTRA_*``) as ``#define`` lines."""
    return "\n".join(
        f"#define MW_EXTRA_{name.upper()} {code} /* {doc}; {unit or 'a count'} */"
        for code, (name, unit, doc) in enumerate(EXTRA_STATE_LAYOUT)
    )


def _end_codes() -> str:
    """The C enum of episode ends, from the rulebook (:data:`~metawalker.robot.ends.END_CODES`)."""
    codes = ", ".join(f"MW_END_{outcome.name} = {code}" for outcome, code in END_CODES.items())
    return (
        "/* What ended an episode (mw_controller.outcome), the rulebook's codes (END_CODES): 0 while\n"
        " * it goes on, then in the order in which ends win (OUTCOME_ORDER), so the smaller code wins. */\n"
        f"enum {{ MW_GOING = 0, {codes} }};"
    )


GENERATED = "generated by `metawalker export`; do not edit"
"""The phrase in the first lines of every generated file."""


def _export_id(
    policy: Policy, precision: str, gait: GaitLogic, robot: RobotParams, learning: bool, seed: int | None
) -> str:
    """60 bits of a SHA-256 over what the generated files depend on, as a C literal."""
    what = json.dumps(
        [
            policy.metadata.get("checksum", ""),
            weights_digest(policy.weights),
            precision,
            repr((gait, robot)),
            learning,
            seed,
        ],
        sort_keys=True,
    )
    return "0x" + hashlib.sha256(what.encode()).hexdigest()[:15]


def _check_replaceable(path: Path, text: str) -> None:
    """Refuse (``ValueError``) to replace a file that no export wrote: a user's own file of that name."""
    if path.is_dir():
        raise ValueError(f"{path} is a folder; choose another --c folder")
    if not path.exists():
        return
    try:
        old = path.read_text(errors="replace")
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from None
    first = text.split("\n", 3)[:3]
    if old == text or (GENERATED in "".join(first) and GENERATED in "".join(old.split("\n", 3)[:3])):
        return
    raise ValueError(
        f"{path} is a file metawalker export did not write (it differs from this export's "
        f"{path.name}); move it away or choose another --c folder: it is never replaced"
    )


__all__ = [
    "BUILD",
    "BUILD_ROBOT",
    "DEFAULT_WEIGHTS",
    "WEIGHT_TYPES",
    "CExport",
    "export_c",
    "rounded_weights",
]
