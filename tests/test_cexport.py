"""The C99 export: compiled with the system's C compiler, it chooses what Python chooses.

On at least 10,000 states of greedy walks of a learned policy the exported
controller's greedy action is Python's with the same rounded weights; on the
readings of a recorded walk its torques, knee latches and footsteps are the
on-board runtime's (and, with float64 weights, the simulator's), tick for tick.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from metawalker.cli import main
from metawalker.io.policyfile import Policy, load_policy
from metawalker.learning.qlambda import kernels
from metawalker.learning.tilecoding import TileCodingConfig
from metawalker.runs import RunConfig, make_episode
from metawalker.runtime import OnboardController
from metawalker.runtime.cexport import BUILD, export_c, rounded_weights
from metawalker.sim.walker import InitialCondition
from metawalker.task.episode import Episode, run_episode
from recorded_walks import Walk, fresh_policy, record, replay

CC = next((shutil.which(c) for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on this machine")

N_STATES = 10_000


def build(policy: Policy, out: Path, weights: str) -> Path:
    """Export ``policy`` and compile the test program; returns the program."""
    export_c(policy, out, weights=weights)
    command = BUILD.replace("cc ", f"{CC} ", 1) + " -Wall -Wextra -pedantic -Werror -o metawalker_test"
    done = subprocess.run(command, shell=True, cwd=out, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out / "metawalker_test"


def run(program: Path, *args: str) -> list[list[str]]:
    done = subprocess.run([str(program), *args], capture_output=True, text=True, timeout=600, check=True)
    return [line.split() for line in done.stdout.splitlines()]


def greedy_states(policy: Policy, n: int) -> np.ndarray:
    """``n`` states that greedy walks of ``policy`` act on (the paper's start, then perturbed ones)."""
    config = RunConfig.from_dict(policy.config | {"max_footsteps": 10**9, "episode_timeout_s": 200.0})
    episode = make_episode(config, scheme=False)
    states: list[np.ndarray] = []
    rng = np.random.default_rng(0)
    initial = InitialCondition()

    def keep(ep: Episode) -> None:
        states.append(ep.walker.obs.copy())

    while len(states) < n:
        run_episode(episode, policy.greedy_controller(), initial=initial, on_step=keep)
        states.pop()  # the last state was not acted on
        initial = InitialCondition(0.17 + rng.uniform(-0.03, 0.03), -0.5, 0.55 + rng.uniform(-0.1, 0.1))
    return np.array(states[:n])


def python_actions(policy: Policy, weights: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Python's greedy actions (compiled: the same arithmetic as the plain form, bit for bit)."""
    greedy = kernels().greedy_action
    feats = np.zeros((len(policy.coder.actions), policy.coder.n_tilings), dtype=np.int64)
    q = np.zeros(len(policy.coder.actions))
    args = policy.coder.kernel_args()
    return np.array([greedy(weights, s, *args, feats, q) for s in states])


def ticks_file(walk: Walk, path: Path) -> Path:
    rows = [walk.start, *walk.ticks]
    np.savetxt(path, np.array([[float(v) for v in r[:13]] for r in rows]), fmt="%.17g")
    return path


@pytest.fixture(scope="module")
def learned(learned_policy_file: Path) -> Policy:
    return load_policy(learned_policy_file)


@pytest.fixture(scope="module")
def states(learned: Policy) -> np.ndarray:
    return greedy_states(learned, N_STATES)


@pytest.fixture(scope="module")
def walk(learned: Policy) -> Walk:
    """A recorded greedy walk of the learned policy: 16 footsteps."""
    return record(
        make_episode(RunConfig.from_dict(learned.config)), learned.greedy_controller(), InitialCondition()
    )


@pytest.fixture(scope="module")
def float16_program(learned: Policy, tmp_path_factory: pytest.TempPathFactory) -> Path:
    if CC is None:
        pytest.skip("no C compiler (cc, gcc or clang) on this machine")
    return build(learned, tmp_path_factory.mktemp("c16"), "float16")


@needs_cc
def test_the_c_controller_chooses_pythons_action_on_10000_states(
    float16_program: Path, learned: Policy, states: np.ndarray, tmp_path: Path
) -> None:
    np.savetxt(tmp_path / "states.txt", states, fmt="%.17g")
    out = run(float16_program, "states", str(tmp_path / "states.txt"))
    c_actions = np.array([int(a) for a, _ in out])
    assert len(c_actions) == N_STATES
    np.testing.assert_array_equal(
        c_actions, python_actions(learned, rounded_weights(learned.weights, "float16"), states)
    )
    torques = np.array([float(t) for _, t in out])
    np.testing.assert_array_equal(torques, learned.coder.actions[c_actions])
    assert len(set(c_actions)) >= 10  # the walks use many actions


@needs_cc
def test_the_c_controller_runs_the_robots_logic_as_the_runtime_does(
    float16_program: Path, learned: Policy, walk: Walk, tmp_path: Path
) -> None:
    """Readings of a recorded walk, tick by tick: torques, knee latches, footsteps, stance."""
    out = np.array(run(float16_program, "ticks", str(ticks_file(walk, tmp_path / "ticks.txt"))), dtype=float)
    ctl = OnboardController(
        Policy(rounded_weights(learned.weights, "float16"), learned.coder, learned.metadata)
    )
    expected = [ctl.start(walk.start)]
    stance = [0]
    footsteps = [0]
    for r in walk.ticks:
        expected.append(ctl.tick(r))
        stance.append(0 if ctl.stance == "L" else 1)
        footsteps.append(ctl.footsteps)
    np.testing.assert_array_equal(out[:, :3], np.array(expected, dtype=float))
    np.testing.assert_array_equal(out[:, 3], footsteps)
    np.testing.assert_array_equal(out[:, 4], stance)
    assert footsteps[-1] == 16


@needs_cc
@pytest.mark.parametrize("weights", ["float64", "float32"])
def test_every_weight_precision_decodes_exactly(weights: str, tmp_path: Path) -> None:
    """A small fresh policy in float64 gives the simulator's own commands; float32 Python's rounded ones."""
    path = fresh_policy(
        tmp_path / "fresh.npz", problem="cot", seed=4, tiles=TileCodingConfig(table_size=2**14)
    )
    policy = load_policy(path)
    program = build(policy, tmp_path / "c", weights)
    initial = InitialCondition(stance="R")
    walk = record(make_episode(RunConfig.from_dict(policy.config)), policy.greedy_controller(), initial)
    out = np.array(run(program, "ticks", str(ticks_file(walk, tmp_path / "ticks.txt")), "R"), dtype=float)
    rounded = Policy(rounded_weights(policy.weights, weights), policy.coder, policy.metadata)
    ctl = OnboardController(rounded)
    if weights == "float64":
        replay(walk, OnboardController(rounded))  # the rounded policy is the policy itself
    expected = [ctl.start(walk.start, stance="R"), *(ctl.tick(r) for r in walk.ticks)]
    np.testing.assert_array_equal(out[:, :3], np.array(expected, dtype=float))
    states = np.array(walk.states[:-1])
    np.savetxt(tmp_path / "states.txt", states, fmt="%.17g")
    c_actions = [int(a) for a, _ in run(program, "states", str(tmp_path / "states.txt"))]
    np.testing.assert_array_equal(c_actions, python_actions(policy, rounded.weights, states))


@needs_cc
def test_a_control_step_takes_microseconds(float16_program: Path, walk: Walk, tmp_path: Path) -> None:
    out = run(float16_program, "bench-ticks", str(ticks_file(walk, tmp_path / "ticks.txt")), "5")
    us = float(out[0][1])
    assert 0.0 < us < 200.0  # a generous bound for a shared machine; docs/runtime.md has the figure


def test_export_from_the_command_line(learned_policy_file: Path, tmp_path: Path, capsys) -> None:
    assert main(["export", str(learned_policy_file), "--c", str(tmp_path / "c"), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["weights"] == "float16" and r["weight_bytes"] == 2**21
    assert sorted(r["files"]) == sorted(p.name for p in (tmp_path / "c").iterdir())
    header = (tmp_path / "c" / "metawalker_policy.h").read_text()
    assert "#define MW_TICKS_PER_CONTROL 80" in header and "#define MW_N_ACTIONS 60" in header
    assert main(["export", str(learned_policy_file), "--c", str(tmp_path / "c"), "--weights", "float8"]) == 2
    assert main(["export", str(tmp_path / "missing.npz"), "--c", str(tmp_path / "c")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_weights_beyond_half_precision_are_refused(learned: Policy, tmp_path: Path) -> None:
    big = Policy(learned.weights * 1e5, learned.coder, learned.metadata)
    with pytest.raises(ValueError, match="float16"):
        export_c(big, tmp_path, weights="float16")
    assert rounded_weights(big.weights, "float32").max() > 6e4


# --------------------------------------------------------------------------- issue 27, item 2
def test_a_refused_export_writes_nothing(learned: Policy, tmp_path: Path) -> None:
    out = tmp_path / "c"
    export_c(learned, out, weights="float64")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    big = Policy(learned.weights * 1e5, learned.coder, learned.metadata)
    with pytest.raises(ValueError, match="float16"):
        export_c(big, out, weights="float16")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_header_and_data_of_two_exports_do_not_build_together(learned: Policy, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    export_c(learned, a, weights="float16")
    export_c(learned, b, weights="float32")
    header = (a / "metawalker_policy.h").read_text()
    data = (b / "metawalker_policy.c").read_text()
    ida = re.search(r"#define MW_EXPORT_ID (0x[0-9a-f]+)", header).group(1)
    assert ida not in data and "#error" in data and "MW_EXPORT_ID" in data


@needs_cc
def test_a_mixed_export_fails_to_build(learned: Policy, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    export_c(learned, a, weights="float16")
    export_c(Policy(learned.weights + 1.0, learned.coder, learned.metadata | {"checksum": "f" * 64}), b)
    (a / "metawalker_policy.c").write_text((b / "metawalker_policy.c").read_text())
    r = subprocess.run(
        [CC, "-std=c99", "-w", "-c", "metawalker_policy.c"], cwd=a, capture_output=True, text=True
    )
    assert r.returncode != 0 and "different exports" in r.stderr


def test_export_never_replaces_a_users_file(learned_policy_file: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "c"
    out.mkdir()
    (out / "metawalker_test.c").write_text("int main(void) { return 0; } /* my own */\n")
    assert main(["export", str(learned_policy_file), "--c", str(out)]) == 2
    err = capsys.readouterr().err
    assert "metawalker_test.c" in err and "did not write" in err and err.count("\n") == 1
    assert [p.name for p in out.iterdir()] == ["metawalker_test.c"]
    assert "my own" in (out / "metawalker_test.c").read_text()
    again = tmp_path / "again"
    assert main(["export", str(learned_policy_file), "--c", str(again)]) == 0
    assert main(["export", str(learned_policy_file), "--c", str(again), "--weights", "float32"]) == 0


def test_export_to_an_empty_folder_name_is_refused(
    learned_policy_file: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["export", str(learned_policy_file), "--c", ""]) == 2
    assert "--c needs a folder" in capsys.readouterr().err and list(tmp_path.iterdir()) == []
