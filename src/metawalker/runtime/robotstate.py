"""What a robot learned, brought home: the C learner's saved state as a policy file.

A learning C controller (``metawalker export POLICY --c DIR --learning``) writes
what it learned with ``mw_save_state``: a *robot-state file* of three parts,

1. the line ``metawalker-robot-state 1``;
2. one line of JSON: ``policy`` (what the export embedded of the policy learning
   started from: its config, initial-weight recipe, checksum, learning time and
   runs, the exploration seed and the tile coder's SHA-256), the learning time
   behind the weights now (``learning_time_s_bits``, the double's bit pattern in
   hex), ``learning_runs``, ``runs_on_board``, ``discarded``, ``random_draws``, the
   exploration stream's PCG64 ``rng_state`` and ``rng_inc``, ``table_size``,
   ``table_bits`` (the table's precision on board: 64 or 32), ``byte_order`` and
   ``weights_checksum`` (the table's checksum, :func:`table_checksum`);
3. the weight table: ``table_size`` float64 values in that byte order.

:func:`import_robot_state` checks all of it and writes a policy file through the
package's own ``save_policy``: the weights, the start policy's config and
initial-weight recipe, its learning time and runs plus those added on board,
its summary. Nothing is unpickled; a file that fails a check is refused with a
:class:`RobotStateError` that names the problem.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from metawalker.configtools import ConfigError, from_dict
from metawalker.io.policyfile import init_from_metadata, save_policy
from metawalker.learning.qlambda import WeightInit
from metawalker.learning.tilecoding import TileCoder, TileCodingConfig, mix

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
"""The golden-ratio constant of the table checksum (SplitMix64's)."""

MAGIC = b"metawalker-robot-state 1\n"
"""The first line of a robot-state file (format version 1)."""

MAX_HEADER_BYTES = 4 << 20
"""The longest JSON line accepted (bytes)."""


class RobotStateError(ValueError):
    """A file that is not a usable robot state; the message says why and what to do."""


@dataclass(frozen=True)
class RobotState:
    """A robot-state file, read and checked.

    :param policy: what the export embedded of the start policy (config, ``initial_weights``,
        ``checksum``, ``learning_time_s``, ``learning_runs``, ``summary``, ``exploration_seed``,
        ``coder_sha256``).
    :param weights: the table (float64, ``table_size``).
    :param learning_time_s: learning time behind the weights (s), the start policy's included.
    :param learning_runs: learning episodes behind the weights, the start policy's included.
    :param runs_on_board: episodes learned on board.
    :param discarded: of those, episodes whose last transition was discarded (faults).
    :param random_draws: random numbers the robot drew from its exploration stream.
    :param table_bits: the table's precision on board (64 or 32).
    """

    policy: dict[str, Any]
    weights: np.ndarray
    learning_time_s: float
    learning_runs: int
    runs_on_board: int
    discarded: int
    random_draws: int
    table_bits: int


def table_checksum(bits: np.ndarray) -> int:
    """The table's checksum, as ``mw_save_state`` computes it: the sum (mod 2^64) over the
    weights of SplitMix64's finaliser of each weight's bit pattern XOR (index + 1) x the golden ratio."""
    index = np.arange(1, bits.size + 1, dtype=np.uint64)
    with np.errstate(over="ignore"):
        return int(np.sum(mix(bits.astype(np.uint64) ^ (index * GOLDEN)), dtype=np.uint64))


def _hex_int(header: dict[str, Any], name: str, bits: int, path: Path) -> int:
    text = header.get(name)
    if not (isinstance(text, str) and text.startswith("0x") and len(text) == 2 + bits // 4):
        raise RobotStateError(f"{path}: {name} must be {bits // 4} hex digits after 0x, got {text!r}")
    try:
        return int(text, 16)
    except ValueError:
        raise RobotStateError(f"{path}: {name} is not hexadecimal: {text!r}") from None


def _count(header: dict[str, Any], name: str, path: Path) -> int:
    v = header.get(name)
    if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**63):
        raise RobotStateError(f"{path}: {name} must be a count >= 0, got {v!r}")
    return v


def read_robot_state(path: str | Path) -> RobotState:
    """Read and check a robot-state file; :class:`RobotStateError` names any problem."""
    path = Path(path)
    hint = "use the file a learning C controller wrote with mw_save_state"
    if not path.is_file():
        raise RobotStateError(
            f"robot-state file {path} does not exist" + (" (a folder)" if path.is_dir() else "")
        )
    with path.open("rb") as f:
        magic = f.read(len(MAGIC))
        if magic != MAGIC:
            raise RobotStateError(
                f"{path} is not a metawalker robot state (no '{MAGIC.decode().strip()}' line); {hint}"
            )
        line = f.readline(MAX_HEADER_BYTES + 1)
        if not line.endswith(b"\n"):
            raise RobotStateError(
                f"{path}: its JSON line is unterminated or longer than {MAX_HEADER_BYTES} bytes"
            )
        try:
            header = json.loads(line.decode("ascii"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise RobotStateError(f"{path}: its JSON line is not valid JSON (corrupt file); {hint}") from None
        if not isinstance(header, dict) or not isinstance(header.get("policy"), dict):
            raise RobotStateError(f"{path}: its JSON line lacks the start policy ('policy'); {hint}")
        size = _count(header, "table_size", path)
        if not 1024 <= size <= 2**28:
            raise RobotStateError(f"{path}: table_size {size} is outside [1024, 2^28]")
        order = header.get("byte_order")
        if order not in ("little", "big"):
            raise RobotStateError(f"{path}: byte_order must be 'little' or 'big', got {order!r}")
        table = f.read(8 * size + 1)
    if len(table) != 8 * size:
        raise RobotStateError(
            f"{path}: the table holds {len(table)} bytes, not the {8 * size} of {size} float64 weights "
            "(truncated or corrupt)"
        )
    weights = np.frombuffer(table, dtype="<f8" if order == "little" else ">f8").astype(np.float64)
    if table_checksum(weights.view(np.uint64)) != _hex_int(header, "weights_checksum", 64, path):
        raise RobotStateError(f"{path}: the table's checksum does not match (corrupt file)")
    if not np.all(np.isfinite(weights)):
        raise RobotStateError(f"{path}: the table holds weights that are not finite (the learning diverged)")
    bits = _count(header, "table_bits", path)
    if bits not in (32, 64):
        raise RobotStateError(f"{path}: table_bits must be 64 or 32, got {bits}")
    (time_s,) = struct.unpack("<d", _hex_int(header, "learning_time_s_bits", 64, path).to_bytes(8, "little"))
    if not (math.isfinite(time_s) and time_s >= 0):
        raise RobotStateError(f"{path}: learning time {time_s} s is not a finite time >= 0")
    for name in ("rng_state", "rng_inc"):
        _hex_int(header, name, 128, path)
    return RobotState(
        policy=header["policy"],
        weights=weights,
        learning_time_s=time_s,
        learning_runs=_count(header, "learning_runs", path),
        runs_on_board=_count(header, "runs_on_board", path),
        discarded=_count(header, "discarded", path),
        random_draws=_count(header, "random_draws", path),
        table_bits=bits,
    )


class _Learned:
    """What ``save_policy`` reads of a learner: its tile coder, weights and initial recipe."""

    def __init__(self, coder: Any, weights: np.ndarray, init: WeightInit | None) -> None:
        self.coder = coder
        self.weights = weights
        self.init = init


def import_robot_state(path: str | Path, out: str | Path) -> tuple[Path, RobotState]:
    """Write the robot state at ``path`` as a policy file ``out`` (atomically); returns it and the state.

    The policy's config, initial-weight recipe and summary are the start policy's;
    the learning time and runs are the robot's (the start policy's plus those on
    board). The tile coder is rebuilt from the config's tiles, seed and the
    embedded actions, and must be the one the export embedded (its SHA-256), or
    the weights would index other tiles.
    """
    from metawalker.runtime.cexport import coder_digest

    state = read_robot_state(path)
    start = state.policy
    try:
        config = start["config"]
        tiles = from_dict(TileCodingConfig, config.get("tiles", {}), "config.tiles")
        actions = np.array(start["actions"], dtype=np.float64)
        coder = TileCoder(tiles, actions, seed=int(config["seed"]))
    except (ConfigError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise RobotStateError(f"{path}: the start policy's config is not usable ({exc})") from None
    if coder_digest(coder) != start.get("coder_sha256"):
        raise RobotStateError(
            f"{path}: the tile coder this metawalker builds from the config differs from the robot's "
            "(coder_sha256); import it with the metawalker release that exported it"
        )
    if coder.config.table_size != state.weights.size:
        raise RobotStateError(
            f"{path}: {state.weights.size} weights, the config's table has {coder.config.table_size}"
        )
    try:
        init = (
            None
            if start.get("initial_weights") is None
            else init_from_metadata(start, coder.config.table_size)
        )
    except ValueError as exc:
        raise RobotStateError(f"{path}: {exc}") from None
    written = save_policy(
        out,
        _Learned(coder, state.weights, init),
        start["config"],
        learning_time_s=state.learning_time_s,
        learning_runs=state.learning_runs,
        summary=start.get("summary") or None,
    )
    return written, state


__all__ = [
    "MAGIC",
    "RobotState",
    "RobotStateError",
    "import_robot_state",
    "read_robot_state",
    "table_checksum",
]
