"""Policy files: a learned controller as a safe, versioned, checksummed ``.npz``.

A policy file holds everything a robot controller needs to run the learned
walker greedily, or to keep learning from it: the weights, the tile coder
(ranges, widths, displacements, table size), the action set (hip torques), the
symmetry convention, and the configuration and seed it came from. It is a
plain NumPy ``.npz`` archive, read with ``allow_pickle=False``: nothing in it
is ever unpickled. The metadata is UTF-8 JSON stored as a byte array; a SHA-256
over the metadata and every array detects corruption.

The SHA-256 is for integrity, not authenticity: it is not keyed, so anyone
who can edit a file can recompute it. Load policy files you trust. Loading
checks, before any array is decompressed, that the archive holds only the
arrays below, that its config is a valid run configuration (every key known,
every value in range: :func:`check_config`), and that each array is no larger
than that validated config allows (a compressed "bomb" is refused): the
table's arrays at most the weights the file declares (version 2: its
``changed_weights``; version 1: the table), which are at most the table size,
whose absolute cap is 2^28 weights (:data:`MAX_TABLE_SIZE`, 2 GiB of float64);
the metadata at most 4 MiB, every other array at most 1 MiB. Then that every
array fits the configuration: shapes, finite values, the tile coder's ranges
and widths those of the config's ``tiles.state_ranges`` and tile counts, the
number of actions and the torque limit.

Format version 2 (written) stores the weights sparsely. Learning changes only
the weights of the tiles it visits, a small part of the table; the rest keep
the values the agent's seed drew. So the file keeps the recipe of that
initial table (metadata ``initial_weights``: seed, bounds, size, and the
NumPy generator in words, :class:`~metawalker.learning.qlambda.WeightInit`)
and the weights that differ from it, bit for bit. Loading draws the initial
table again, writes the changed values back, and checks the SHA-256 of the
whole table (metadata ``weights_sha256``), so the loaded weights are the saved
ones, bit for bit, or the file is refused (as it would be under a NumPy that
draws the initial table differently):

==================  ==========  ==============================================
array               dtype       meaning
==================  ==========  ==============================================
``metadata``        uint8       UTF-8 JSON (format, version, config, the initial
                                weights' recipe, the number of changed weights,
                                the table's SHA-256, the NumPy version, checksum)
``changed_index``   uint32      the weights that differ from the initial table,
                                strictly increasing, ``(n_changed,)``
``changed_value``   float64     their values, ``(n_changed,)``
``coder_lows``      float64     lower end of each input range, ``(7,)``
``coder_inv_widths`` float64    tiles per unit of each input, ``(7,)``
``coder_offsets``   float64     displacement of each tiling, in tile widths, ``(n, 7)``
``coder_tiles``     int64       tiles per input range, ``(7,)``
``actions``         float64     the hip torques in N m, ``(n_actions,)``
==================  ==========  ==============================================

Format version 1 (still read) has ``weights``, float64, the whole table
``(table_size,)``, in place of ``changed_index`` and ``changed_value``, and
no ``initial_weights`` or ``weights_sha256``.

Inputs are the stance/swing state in the order of
:data:`metawalker.learning.tilecoding.STATE_NAMES`, then the torque; the
torque is the swing leg's, so the motor gets it negated when the right leg
stands.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metawalker import __version__
from metawalker.configtools import ConfigError, from_dict
from metawalker.control.gains import residual_inner_pd
from metawalker.io.files import atomic_path
from metawalker.io.runconfig import RunConfig
from metawalker.learning.qlambda import GreedyPolicy, LearnerParams, QLambdaAgent, WeightInit
from metawalker.learning.tilecoding import (
    MAX_TABLE_SIZE,
    STATE_NAMES,
    TileCoder,
    TileCodingConfig,
    action_tile_coords,
)
from metawalker.task.spec import GAIT_SETTINGS, TaskSpec, setting_docs

FORMAT = "metawalker-policy"
FORMAT_VERSION = 2
"""The version this module writes."""
SYMMETRY = "stance/swing state; swing-leg torque, negated on the motor when the right leg stands"

CODER_ARRAYS = {
    "coder_lows": np.float64,
    "coder_inv_widths": np.float64,
    "coder_offsets": np.float64,
    "coder_tiles": np.int64,
    "actions": np.float64,
}
ARRAYS_BY_VERSION = {
    1: {"weights": np.float64, **CODER_ARRAYS},
    2: {"changed_index": np.uint32, "changed_value": np.float64, **CODER_ARRAYS},
}
"""The arrays of each format version this module reads, with their dtypes."""
BYTES_PER_WEIGHT = {"weights": 8, "changed_index": 4, "changed_value": 8}
"""Bytes per weight of the table's arrays: each unpacks to at most this times the weights it holds."""


class PolicyFileError(ValueError):
    """A file that is not a usable metawalker policy; the message says why and what to do."""


def _checksum(meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    body = {k: v for k, v in meta.items() if k != "checksum"}
    h.update(json.dumps(body, sort_keys=True).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def weights_digest(weights: np.ndarray) -> str:
    """SHA-256 of a weight table's float64 bytes (little-endian), as ``weights_sha256`` records it."""
    return hashlib.sha256(np.ascontiguousarray(weights, dtype="<f8").tobytes()).hexdigest()


@dataclass
class Policy:
    """A loaded policy: weights, tile coder, actions and where it came from.

    ``init`` is the recipe of the table the weights grew from: stored in a
    version-2 file; for a version-1 file, the table its config's seed draws (a
    fresh run's). Continued learning passes it on, so that the next policy file
    again stores only what differs from it.
    """

    weights: np.ndarray
    coder: TileCoder
    metadata: dict[str, Any]
    init: WeightInit | None = None

    @property
    def config(self) -> dict[str, Any]:
        """The run configuration the policy was learned with (a dict).

        Files written before ``work_measure`` existed were learned charging all motor
        work: their config reads ``work_measure = "motor"``.
        """
        config = self.metadata["config"]
        return config if "work_measure" in config else {**config, "work_measure": "motor"}

    def walker_settings(self) -> dict[str, Any]:
        """Control rate, physics step and (when set) robot-logic settings and actuator lag the policy
        was learned at: the robot to run it on."""
        robot = {k: self.config[k] for k in (*GAIT_SETTINGS, "motor_lag_ms") if k in self.config}
        return {"control_hz": self.config["control_hz"], "physics_dt_s": self.config["physics_dt_s"]} | robot

    def task_spec(self) -> TaskSpec:
        """The task settings the policy was learned with (its problem, rates, limits, robot logic)."""
        task = {k: self.config[k] for k in setting_docs(TaskSpec) if k in self.config}
        return from_dict(TaskSpec, task, "policy.config")

    def greedy_controller(self) -> GreedyPolicy:
        """A controller that runs the policy greedily (no learning, no exploration)."""
        problem = self.config.get("problem", "")
        name = f"learned ({problem})" if problem else "learned"
        extras = tuple(self.config.get("state_extras", ()))
        return GreedyPolicy(self.weights, self.coder, name, residual_inner_pd(self.config), extras)


def config_init(config: dict[str, Any], table_size: int) -> WeightInit:
    """The initial table a fresh run of ``config`` (a ``RunConfig`` dict) draws."""
    learner = from_dict(LearnerParams, config.get("learner", {}), "policy.config.learner")
    return WeightInit(int(config["seed"]), learner.init_low, learner.init_high, table_size)


def changed_weights(weights: np.ndarray, init: WeightInit) -> tuple[np.ndarray, np.ndarray]:
    """Indices (uint32, increasing) and values of the weights whose bits differ from ``init``'s table."""
    base = init.draw()
    if base.shape != weights.shape:
        raise ValueError(f"init draws {base.size} weights, the table has {weights.size}")
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    index = np.flatnonzero(weights.view(np.uint64) != base.view(np.uint64)).astype(np.uint32)
    return index, weights[index]


def save_policy(
    path: str | Path,
    agent: QLambdaAgent,
    config: dict[str, Any],
    *,
    learning_time_s: float,
    learning_runs: int,
    summary: dict[str, Any] | None = None,
) -> Path:
    """Write a learner's weights and tile coder as a policy file (format version 2, atomically).

    The weights are stored as the recipe of the agent's initial table
    (``agent.init``; for an agent given weights without one, the table
    ``config``'s seed draws) and the weights that differ from it.

    :param path: the ``.npz`` file to write.
    :param agent: the learner.
    :param config: the run configuration it learned with, as a dict (``RunConfig.to_dict()``).
    :param learning_time_s: simulated learning time behind the weights (s).
    :param learning_runs: learning runs behind the weights.
    :param summary: the session's summary (its ``final`` and ``first_walk_minutes`` are kept).
    """
    coder = agent.coder
    summary = summary or {}
    init = agent.init or config_init(config, coder.config.table_size)
    index, value = changed_weights(agent.weights, init)
    arrays = {
        "changed_index": index,
        "changed_value": value,
        "coder_lows": coder.lows,
        "coder_inv_widths": coder.inv_widths,
        "coder_offsets": coder.offsets,
        "coder_tiles": coder.tiles,
        "actions": coder.actions,
    }
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "metawalker": __version__,
        "numpy": np.__version__,
        "symmetry": SYMMETRY,
        "state": [*STATE_NAMES, *config.get("state_extras", ())],
        "config": config,
        "seed": config["seed"],
        "learning_time_s": learning_time_s,
        "learning_runs": learning_runs,
        "summary": {k: summary.get(k) for k in ("final", "first_walk_minutes")},
        "initial_weights": init.to_dict(),
        "changed_weights": int(index.size),
        "weights_sha256": weights_digest(agent.weights),
    }
    meta["checksum"] = _checksum(meta, arrays)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, metadata=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)
    return Path(path)


MAX_METADATA_BYTES = 4 << 20
"""The largest metadata member (bytes, uncompressed)."""
MAX_SMALL_ARRAY_BYTES = 1 << 20
"""The largest tile-coder or action array (bytes, uncompressed)."""
NPY_HEADER_BYTES = 4096
"""Room for a ``.npy`` member's header."""


def _member_sizes(path: Path, hint: str) -> dict[str, int]:
    """Uncompressed size of each array of the archive, read from the zip directory (nothing inflated)."""
    if not zipfile.is_zipfile(path):
        raise PolicyFileError(
            f"{path} is not a readable policy file (not an .npz archive, or corrupt or truncated); {hint}"
        )
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise PolicyFileError(f"{path} is not a readable policy file (corrupt zip: {exc}); {hint}") from None
    known = {f"{name}.npy" for arrays in ARRAYS_BY_VERSION.values() for name in (*arrays, "metadata")}
    sizes = {}
    for info in infos:
        if info.filename not in known:
            raise PolicyFileError(
                f"{path}: unexpected member {info.filename!r} (not a metawalker policy); {hint}"
            )
        sizes[info.filename[:-4]] = info.file_size
    for name, size in sizes.items():
        limit = MAX_METADATA_BYTES if name == "metadata" else MAX_SMALL_ARRAY_BYTES
        if name not in BYTES_PER_WEIGHT and size > limit:
            raise PolicyFileError(f"{path}: member {name} unpacks to {size} bytes, more than a policy has")
    return sizes


def load_policy(path: str | Path) -> Policy:
    """Load and verify a policy file (format version 1 or 2); :class:`PolicyFileError` names any problem."""
    path = Path(path)
    hint = "use a policy.npz written by 'metawalker learn'"
    if path.is_dir():
        raise PolicyFileError(f"{path} is a folder, not a policy file")
    if not path.is_file():
        raise PolicyFileError(f"policy file {path} does not exist")
    sizes = _member_sizes(path, hint)
    if "metadata" not in sizes:
        raise PolicyFileError(f"{path} is not a metawalker policy (no metadata); {hint}")
    try:
        with np.load(path, allow_pickle=False) as z:
            try:
                meta = json.loads(z["metadata"].tobytes().decode())
            except (UnicodeDecodeError, json.JSONDecodeError, AttributeError):
                raise PolicyFileError(
                    f"{path}: its metadata is not valid JSON (corrupt file); {hint}"
                ) from None
            _check_sizes(path, meta, sizes, hint)
            data = {name: z[name] for name in sizes if name != "metadata"}
    except PolicyFileError:
        raise
    except Exception as exc:  # foreign bytes can fail inside numpy in many ways
        raise PolicyFileError(
            f"{path} is not a readable policy file (corrupt or truncated: {type(exc).__name__}); {hint}"
        ) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyFileError(f"{path} is not a metawalker policy (format {meta.get('format')!r}); {hint}")
    version = meta.get("format_version")
    if not _int(version) or version not in ARRAYS_BY_VERSION:
        raise PolicyFileError(
            f"{path} has policy format version {version}; this metawalker ({__version__}) reads "
            f"versions {', '.join(map(str, ARRAYS_BY_VERSION))}: use a matching metawalker release"
        )
    arrays = ARRAYS_BY_VERSION[version]
    missing = sorted(set(arrays) - set(data))
    if missing:
        raise PolicyFileError(f"{path} lacks the arrays {', '.join(missing)} (corrupt file); {hint}")
    extra = sorted(set(data) - set(arrays))
    if extra:
        raise PolicyFileError(
            f"{path}: arrays {', '.join(extra)} do not belong in a version-{version} policy "
            f"(corrupt file); {hint}"
        )
    for name, dtype in arrays.items():
        if data[name].dtype != dtype:
            raise PolicyFileError(
                f"{path}: array {name} has dtype {data[name].dtype}, expected "
                f"{np.dtype(dtype)} (corrupt file)"
            )
    if meta.get("checksum") != _checksum(meta, data):
        raise PolicyFileError(f"{path}: checksum mismatch, the file is corrupt or was edited; {hint}")
    try:
        check_arrays(meta, data)
        coder = coder_from_arrays(meta, data)
        guess = config_init(meta["config"], coder.config.table_size) if version == 1 else None
    except (ConfigError, ValueError, KeyError, TypeError) as exc:
        raise PolicyFileError(f"{path}: inconsistent with its config ({exc}); {hint}") from None
    if version == 1:
        weights = data["weights"]
        if weights.shape != (coder.config.table_size,) or not np.all(np.isfinite(weights)):
            raise PolicyFileError(f"{path}: weights do not fit the tile coder or are not finite")
        return Policy(weights=weights, coder=coder, metadata=meta, init=guess)
    try:
        init = init_from_metadata(meta, coder.config.table_size)
        weights = rebuild_weights(init, data["changed_index"], data["changed_value"], meta)
    except ValueError as exc:
        raise PolicyFileError(f"{path}: {exc} (corrupt or hostile file); {hint}") from None
    if weights_digest(weights) != meta.get("weights_sha256"):
        why = (
            "the file is corrupt or was edited (written and read with NumPy "
            f"{np.__version__}, which draws the same initial table)"
            if meta.get("numpy") == np.__version__
            else f"this NumPy ({np.__version__}) may draw the initial table differently from the one "
            f"that wrote the file ({meta.get('numpy')}): load it with that NumPy"
        )
        raise PolicyFileError(
            f"{path}: the weights rebuilt from the initial-weight recipe and the changed weights differ "
            f"from the saved ones (SHA-256); {why}"
        )
    return Policy(weights=weights, coder=coder, metadata=meta, init=init)


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def init_from_metadata(meta: dict[str, Any], table_size: int) -> WeightInit:
    """The initial-weight recipe of a version-2 file's metadata; ``ValueError`` says what is wrong."""
    rec = meta.get("initial_weights")
    if not isinstance(rec, dict):
        raise ValueError("metadata initial_weights is missing or not a table")
    if rec.get("recipe") != WeightInit.RECIPE:
        raise ValueError(f"initial_weights.recipe {rec.get('recipe')!r} is not one this metawalker draws")
    seed, low, high, size = (rec.get(k) for k in ("seed", "low", "high", "size"))
    if not (_int(seed) and 0 <= seed < 2**63):
        raise ValueError(f"initial_weights.seed must be an integer in [0, 2^63), got {seed!r}")
    for name, v in (("low", low), ("high", high)):
        if not (isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)):
            raise ValueError(f"initial_weights.{name} must be a finite number, got {v!r}")
    if not low <= high:
        raise ValueError(f"initial_weights.high ({high}) must be >= low ({low})")
    if not _int(size) or size != table_size:
        raise ValueError(f"initial_weights.size {size!r} is not the table size {table_size}")
    return WeightInit(seed, float(low), float(high), size)


def rebuild_weights(
    init: WeightInit, index: np.ndarray, value: np.ndarray, meta: dict[str, Any] | None = None
) -> np.ndarray:
    """The weight table: ``init``'s table with ``value`` written at ``index``.

    ``ValueError`` unless the indices are one-dimensional, strictly increasing
    and inside the table, the values finite and as many (and as many as the
    metadata's ``changed_weights``, when given).
    """
    if index.ndim != 1 or value.shape != index.shape:
        raise ValueError(
            f"changed_index {index.shape} and changed_value {value.shape} must be one-dimensional and "
            "of one length"
        )
    if index.size > init.size:
        raise ValueError(f"{index.size} changed weights, more than the table of {init.size}")
    if meta is not None and meta.get("changed_weights") != index.size:
        raise ValueError(
            f"metadata changed_weights {meta.get('changed_weights')!r}, the arrays hold {index.size}"
        )
    if index.size and int(index[-1]) >= init.size:
        raise ValueError(f"changed_index reaches {int(index[-1])}, outside the table of {init.size} weights")
    if np.any(index[1:] <= index[:-1]):
        raise ValueError("changed_index is not strictly increasing")
    if not np.all(np.isfinite(value)):
        raise ValueError("changed_value holds values that are not finite")
    weights = init.draw()
    weights[index] = value
    return weights


def _check_sizes(path: Path, meta: Any, sizes: dict[str, int], hint: str) -> None:
    """Refuse a table array larger than the weights the (validated) metadata declares, before it unpacks."""
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        return  # refused by name once read
    try:
        tiles = check_config(meta.get("config"))
    except (ConfigError, ValueError) as exc:
        raise PolicyFileError(
            f"{path}: its config is not a valid run configuration ({exc}); {hint}"
        ) from None
    table = min(tiles.table_size, MAX_TABLE_SIZE)
    declared = meta.get("changed_weights", table) if "weights" not in sizes else table
    if not (_int(declared) and 0 <= declared <= table):
        raise PolicyFileError(
            f"{path}: metadata changed_weights {declared!r} is not a count in [0, {tiles.table_size}] "
            f"(the table size); {hint}"
        )
    what = "weights of the table" if "weights" in sizes else "changed weights its metadata declares"
    for name, per_weight in BYTES_PER_WEIGHT.items():
        if sizes.get(name, 0) > per_weight * declared + NPY_HEADER_BYTES:
            raise PolicyFileError(
                f"{path}: member {name} unpacks to {sizes[name]} bytes, more than the {declared} {what} "
                "need (corrupt or hostile file)"
            )


def check_config(config: Any) -> TileCodingConfig:
    """Raise :class:`ConfigError` unless ``config`` is a valid run configuration; its tile coding.

    The config is read as a :class:`~metawalker.io.runconfig.RunConfig` (every key known, every
    value in its declared range, the run's own checks), so a policy file's config is one that
    ``metawalker learn`` could have run. Older files kept the torque limit as
    ``learner.torque_limit_nm``; it is read there too.
    """
    return run_config(config).tiles


def run_config(config: Any) -> RunConfig:
    """A policy file's config as the :class:`~metawalker.io.runconfig.RunConfig` it records;
    :class:`ConfigError` naming the key (``policy.config.KEY``) of the first problem."""
    if not isinstance(config, dict):
        raise ConfigError(f"policy.config: expected a table, got {config!r}")
    if not _int(config.get("seed")):  # the tile coder's seed: a run's config always records it
        raise ConfigError(f"policy.config.seed: expected an integer, got {config.get('seed')!r}")
    if "preset" in config:  # a preset is expanded before a run is made: a config never holds one
        raise ConfigError(
            "policy.config.preset: unknown key (a run's config holds its settings, not a preset)"
        )
    return RunConfig.from_dict(config, "policy.config")


def check_arrays(meta: dict[str, Any], data: dict[str, np.ndarray]) -> None:
    """Raise ``ValueError`` unless the arrays fit the policy's own config (and its config is valid).

    Actions: as many as ``learner.n_actions``, finite, increasing, within the
    torque limit; tile coder: finite lows, finite positive inverse widths,
    offsets in [0, 1), tile counts as configured; the learning time and runs
    finite and not negative.
    """
    config = meta["config"]
    if not isinstance(config, dict):
        raise ValueError("config is not a table")
    run = run_config(config)
    state = [*STATE_NAMES, *run.state_extras]
    if meta.get("state", state) != state:
        raise ValueError(f"state {meta['state']!r}, the config says {state} (config.state_extras)")
    n_actions, limit, residual = run.learner.n_actions, run.torque_limit_nm, run.residual_pd_nm
    actions = data["actions"]
    if actions.shape != (n_actions,):
        raise ValueError(f"{actions.size} actions, config.learner.n_actions is {n_actions}")
    if not np.all(np.isfinite(actions)) or np.any(np.abs(actions) > limit * (1 + 1e-9)):
        raise ValueError(f"actions must be finite torques within +-{limit:g} N m (config.torque_limit_nm)")
    if residual > 0:
        if not np.array_equal(actions, run.actions()):
            raise ValueError(
                f"actions must be the residual's {n_actions} offsets within +-{residual:g} N m "
                "(config.residual_pd_nm), 0 first"
            )
    elif np.any(np.diff(actions) <= 0):
        raise ValueError("actions must be increasing torques")
    if not np.all(np.isfinite(data["coder_lows"])):
        raise ValueError("coder_lows must be finite")
    widths = data["coder_inv_widths"]
    if not (np.all(np.isfinite(widths)) and np.all(widths > 0)):
        raise ValueError("coder_inv_widths must be finite and > 0")
    offsets = data["coder_offsets"]
    if not (np.all(np.isfinite(offsets)) and np.all((offsets >= 0) & (offsets < 1))):
        raise ValueError("coder_offsets must be in [0, 1) tile widths")
    tiles = run.tiles
    want = np.array([*tiles.state_tiles, tiles.action_tiles])
    if data["coder_tiles"].shape != want.shape or np.any(data["coder_tiles"] != want):
        raise ValueError(f"coder_tiles {data['coder_tiles'].tolist()}, the config says {want.tolist()}")
    for name in ("learning_time_s", "learning_runs"):
        v = meta.get(name, 0)
        if not (isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) and v >= 0):
            raise ValueError(f"metadata {name} must be a number >= 0, got {v!r}")


def coder_from_arrays(meta: dict[str, Any], data: dict[str, np.ndarray]) -> TileCoder:
    """Rebuild the tile coder exactly as stored (independent of how it was seeded)."""
    tiles = from_dict(TileCodingConfig, meta["config"].get("tiles", {}), "policy.config.tiles")
    coder = TileCoder(tiles, data["actions"], seed=int(meta["config"]["seed"]))
    n, dims = tiles.n_tilings, tiles.n_state + 1
    shapes = {
        "coder_lows": (dims,),
        "coder_inv_widths": (dims,),
        "coder_offsets": (n, dims),
        "coder_tiles": (dims,),
    }
    for name, shape in shapes.items():
        if data[name].shape != shape:
            raise ValueError(f"{name} has shape {data[name].shape}, expected {shape}")
    for name, own in (("coder_lows", coder.lows), ("coder_inv_widths", coder.inv_widths)):
        if not np.array_equal(data[name], own):
            raise ValueError(
                f"{name} differ from the ranges config.tiles.state_ranges, tile counts and actions give "
                f"({data[name].tolist()} against {own.tolist()})"
            )
    coder.lows = data["coder_lows"]
    coder.inv_widths = data["coder_inv_widths"]
    coder.offsets = data["coder_offsets"]
    coder.tiles = data["coder_tiles"]
    coder.action_coords = action_tile_coords(
        coder.actions, coder.lows[-1], coder.inv_widths[-1], coder.offsets[:, -1], int(coder.tiles[-1])
    )
    return coder
