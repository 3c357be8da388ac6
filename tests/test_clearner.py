"""The learning C controller (``export --c --learning``) against the simulator's learner, bit for bit.

The simulator's own learning loop (``LearningController`` over the Numba-compiled
Watkins' Q(lambda)) runs episodes that are recorded as the hardware saw them;
the compiled C learner, given those readings, must give the same torques, knee
latches, footsteps, rewards, exploration, trace cuts, learning time and final
weights, and what it saves must import as a policy file with those weights.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from metawalker.cli import main
from metawalker.io.policyfile import Policy, load_policy
from metawalker.learning.qlambda import LearningController, QLambdaAgent, agent_rng
from metawalker.learning.tilecoding import TileCodingConfig
from metawalker.runs import RunConfig, make_episode
from metawalker.runtime import OnboardController
from metawalker.runtime.cexport import BUILD, export_c
from metawalker.runtime.cloop import OUTCOMES
from metawalker.runtime.robotstate import RobotStateError, import_robot_state, read_robot_state
from metawalker.sim.walker import InitialCondition
from metawalker.task.spec import Outcome
from recorded_walks import Walk, fresh_policy, record, replay

CC = next((shutil.which(c) for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on this machine")

SMALL = TileCodingConfig(table_size=2**14)
"""A small table: the export compiles in a second."""

FLAT = InitialCondition()


def build(policy: Policy, out: Path, **options: object) -> Path:
    """Export ``policy`` as a learning controller and compile its test program."""
    export_c(policy, out, learning=True, **options)
    command = BUILD.replace("cc ", f"{CC} ", 1) + " -Wall -Wextra -pedantic -Werror -o metawalker_test"
    done = subprocess.run(command, shell=True, cwd=out, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    return out / "metawalker_test"


def _spy(agent: QLambdaAgent) -> list[tuple[str, int, bool, int]]:
    """After every call into the agent: (call, action, explored, trace length)."""
    calls: list[tuple[str, int, bool, int]] = []
    for name in ("begin", "step", "end", "abort"):
        method = getattr(agent, name)

        def spied(*args, _name=name, _method=method, **kwargs):
            a = _method(*args, **kwargs)
            calls.append((_name, -1 if a is None else int(a), agent.last_action_explored, agent.trace_length))
            return a

        setattr(agent, name, spied)
    return calls


def simulate(policy_file: Path, starts: list[tuple[str, InitialCondition]]):
    """The simulator's learner (compiled) through ``starts``, recorded."""
    policy = load_policy(policy_file)
    config = RunConfig.from_dict(policy.config)
    agent = QLambdaAgent(policy.coder, config.learner, config.seed, weights=policy.weights, init=policy.init)
    calls = _spy(agent)
    learner = LearningController(agent, 1.0 / config.control_hz, policy.metadata["learning_time_s"])
    walks = [record(make_episode(config, terrain), learner, initial) for terrain, initial in starts]
    return walks, agent, learner, calls


def script(walks: list[Walk], path: Path) -> tuple[Path, list[int]]:
    """The walks as the C test program's ``learn`` input (op and 14 numbers per line), and the
    line of each episode's start."""
    rows: list[list[float]] = []
    starts: list[int] = []

    def row(op: int, r) -> None:
        rows.append([op, *(np.nan if v is None else float(v) for v in r)])

    for walk in walks:
        starts.append(len(rows))
        row(0 if walk.stance == "L" else 1, walk.start)
        ends = walk.step_ends
        last_begin = ends[-2] if len(ends) > 1 else 0
        if walk.outcome is Outcome.BLEW_UP:
            for r in walk.ticks[:last_begin]:
                row(2, r)
            row(3, walk.ticks[ends[-1] - 1])
            continue
        for r in walk.ticks[: ends[-1] - 1]:
            row(2, r)
        row(4 if walk.outcome is Outcome.FLOOR_ENDED else 2, walk.ticks[ends[-1] - 1])
    np.savetxt(path, np.array(rows), fmt="%.17g")
    return path, starts


def run_learner(program: Path, walks: list[Walk], tmp_path: Path) -> tuple[np.ndarray, list[str], list[int]]:
    """The C learner through ``walks``: its printed lines, its summary line, the episodes' first lines;
    it saves its state to ``tmp_path / "robot.state"``."""
    path, starts = script(walks, tmp_path / "script.txt")
    done = subprocess.run(
        [str(program), "learn", str(path), str(tmp_path / "robot.state")],
        capture_output=True,
        text=True,
        timeout=900,
        check=True,
    )
    lines = [line.split() for line in done.stdout.splitlines()]
    return np.array(lines[:-1], dtype=float), lines[-1], starts


def check(program: Path, policy_file: Path, starts, tmp_path: Path) -> tuple[list[Walk], QLambdaAgent]:
    """Run the C learner on the simulator's walks; assert it learned what the simulator did."""
    walks, agent, learner, calls = simulate(policy_file, starts)
    out, summary, starts_rows = run_learner(program, walks, tmp_path)
    control = out[out[:, 5] == 1]
    # The torques, latches and footsteps of every tick of every episode.
    for walk, s in zip(walks, starts_rows, strict=True):
        assert out[s, 0] == walk.torques[0]
        if walk.outcome is not Outcome.BLEW_UP:
            n = walk.step_ends[-1]
            np.testing.assert_array_equal(out[s + 1 : s + 1 + n, 1:3], np.array(walk.latches, dtype=float))
    # Every control step's reward (a blow-up's last is the simulator's, of physics the robot never saw).
    rewards = [r for w in walks for r in w.rewards]
    seen = [
        not (w.outcome is Outcome.BLEW_UP and k == len(w.rewards) - 1)
        for w in walks
        for k in range(len(w.rewards))
    ]
    np.testing.assert_array_equal(control[seen, 6], np.array(rewards)[seen])
    torques = [t for w in walks for t in w.torques[1:]]
    going = control[control[:, 11] == 0]
    np.testing.assert_array_equal(going[:, 0], torques)  # the torque chosen after each step
    # Exploration and trace cuts: the action, whether it explored, the trace's length, each call.
    choices = [(a, e, n) for name, a, e, n in calls if name in ("begin", "step")]
    c_choices = []
    for k, r in enumerate(out):
        if k in starts_rows or (r[5] == 1 and r[11] == 0):
            c_choices.append((int(r[8]), bool(r[9]), int(r[10])))
    assert c_choices == choices
    assert sum(e for _, e, _ in choices) >= 1  # it explored and cut its trace
    # The ends, by the rulebook's codes: the C learner's are the simulator's (Walker and Episode), and
    # the on-board runtime, given the same readings, ends each walk the same way too.
    ends = [OUTCOMES[int(r[11])] for r in control if r[11] != 0]
    assert ends == [w.outcome for w in walks]
    if load_policy(policy_file).config.get("work_measure") != "decision":  # the NumPy runtime's refusal
        onboard = OnboardController.from_file(policy_file, keep_learning=True)
        for walk in walks:
            replay(walk, onboard)  # asserts the runtime's end is the walk's
        assert onboard.weights.tobytes() == agent.weights.tobytes()
    assert float(summary[1]) == learner.learning_time_s
    state = read_robot_state(tmp_path / "robot.state")
    assert state.weights.tobytes() == agent.weights.tobytes()  # the final weights, bit for bit
    assert state.learning_time_s == learner.learning_time_s
    assert state.runs_on_board == len(walks) and state.discarded == learner.blowups
    assert state.random_draws == 2 * len(choices)
    return walks, agent


@pytest.fixture(scope="module")
def learned_program(learned_policy_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build(load_policy(learned_policy_file), tmp_path_factory.mktemp("clearn"))


def test_the_c_random_stream_is_numpys(learned_program: Path, learned_policy_file: Path) -> None:
    done = subprocess.run(
        [str(learned_program), "random", "5000"], capture_output=True, text=True, check=True
    )
    seed = load_policy(learned_policy_file).config["seed"]
    np.testing.assert_array_equal(np.array(done.stdout.split(), dtype=float), agent_rng(seed).random(5000))


def test_the_c_learner_learns_as_the_simulator_over_ten_episodes(
    learned_program: Path, learned_policy_file: Path, tmp_path: Path
) -> None:
    """Ten episodes in a row from the learned walker: falls, footstep limits, exploration."""
    starts = [
        ("flat", FLAT),
        ("tiles:1:3", FLAT),
        ("flat", InitialCondition(stance="R")),
        ("flat", InitialCondition(0.2, -0.45, 0.6)),
        ("flat", FLAT),
        ("tiles:1:5", InitialCondition(stance="R")),
        ("flat", InitialCondition(0.15, -0.5, 0.5)),
        ("flat", FLAT),
        ("flat", InitialCondition(stance="R")),
        ("tiles:0.5:2", FLAT),
    ]
    walks, agent = check(learned_program, learned_policy_file, starts, tmp_path)
    assert len(walks) == 10
    assert {Outcome.FOOTSTEPS, Outcome.FELL} <= {w.outcome for w in walks}, [w.outcome for w in walks]
    # Home again: a policy file with the weights learned on board.
    out = tmp_path / "home.npz"
    assert main(["import", str(tmp_path / "robot.state"), "--out", str(out), "--json"]) == 0
    home, start = load_policy(out), load_policy(learned_policy_file)
    assert home.weights.tobytes() == agent.weights.tobytes()
    assert home.config == start.config and home.init == start.init
    assert home.metadata["learning_runs"] == start.metadata["learning_runs"] + 10
    assert home.metadata["learning_time_s"] > start.metadata["learning_time_s"]


@pytest.mark.parametrize(
    ("problem", "work_measure", "timeout_s"),
    [
        ("cot", "positive", 1.2),
        ("speed", "motor", 1.0),
        ("speed_cot", "decision", 1.0),
        ("walk", "motor", 0.6),
    ],
)
def test_every_problems_rewards_and_ends(
    problem: str, work_measure: str, timeout_s: float, tmp_path: Path
) -> None:
    """Fresh learners on a small table: per-metre, per-joule (each work measure), per-second rewards,
    timeouts that bootstrap, falls, from both legs."""
    path = fresh_policy(
        tmp_path / "p.npz",
        problem=problem,
        seed=40,
        episode_timeout_s=timeout_s,
        work_measure=work_measure,
        tiles=SMALL,
    )
    program = build(load_policy(path), tmp_path / "c")
    starts = [
        ("flat", FLAT),
        ("flat", InitialCondition(stance="R")),
        ("flat", InitialCondition(0.2, -0.4, 0.7)),
    ]
    walks, _ = check(program, path, starts, tmp_path)
    assert Outcome.TIMED_OUT in {w.outcome for w in walks}


def test_the_exports_ends_and_time_limit_are_the_rulebooks(tmp_path: Path) -> None:
    """The generated header's end codes are END_CODES (in OUTCOME_ORDER), the time limit the
    rulebook's count of control steps."""
    from metawalker.robot.ends import END_CODES, OUTCOME_ORDER, EndRules

    path = fresh_policy(tmp_path / "p.npz", episode_timeout_s=3.3, control_hz=40.0, tiles=SMALL)
    export_c(load_policy(path), tmp_path / "c", learning=True)
    header = " ".join((tmp_path / "c" / "metawalker_policy.h").read_text().split())
    codes = ", ".join(f"MW_END_{o.name} = {k}" for k, o in enumerate(OUTCOME_ORDER, start=1))
    assert f"enum {{ MW_GOING = 0, {codes} }};" in header
    assert {o: k for k, o in OUTCOMES.items()} == END_CODES
    steps = EndRules.of(16, 3.3, 1.0 / 40.0).timeout_steps
    assert steps == 132 and f"#define MW_TIMEOUT_STEPS {steps} " in header


def test_the_exports_extra_state_codes_are_the_logics(tmp_path: Path) -> None:
    """The generated header names each extra state dimension by its code in robot.logic, and lists
    the policy's in its state's order."""
    from metawalker.robot.logic import EXTRA_STATE_NAMES, state_extra_codes

    extras = ("since_heel_strike", "swing_foot_height")
    path = fresh_policy(tmp_path / "p.npz", state_extras=extras, tiles=SMALL)
    export_c(load_policy(path), tmp_path / "c")
    header = (tmp_path / "c" / "metawalker_policy.h").read_text()
    for code, name in enumerate(EXTRA_STATE_NAMES):
        assert f"#define MW_EXTRA_{name.upper()} {code} " in header
    assert "#define MW_N_STATE 8 " in header
    assert f"#define MW_EXTRA_CODES {{{', '.join(map(str, state_extra_codes(extras)))}}} " in header


def test_a_float32_table_learns_within_rounding(tmp_path: Path) -> None:
    path = fresh_policy(tmp_path / "p.npz", problem="cot", seed=41, episode_timeout_s=1.2, tiles=SMALL)
    program = build(load_policy(path), tmp_path / "c", weights="float32")
    walks, agent, _, _ = simulate(path, [("flat", FLAT)])
    run_learner(program, walks, tmp_path)
    state = read_robot_state(tmp_path / "robot.state")
    assert state.table_bits == 32
    np.testing.assert_allclose(state.weights, agent.weights, rtol=0, atol=1e-5)


def test_a_learning_export_refuses_half_precision_and_a_greedy_seed(
    learned_policy_file: Path, tmp_path: Path
) -> None:
    policy = load_policy(learned_policy_file)
    with pytest.raises(ValueError, match="float64 or float32"):
        export_c(policy, tmp_path, learning=True, weights="float16")
    with pytest.raises(ValueError, match="--learning"):
        export_c(policy, tmp_path, seed=3)


def test_a_damaged_robot_state_is_refused(tmp_path: Path, capsys) -> None:
    path = fresh_policy(tmp_path / "p.npz", problem="walk", seed=42, episode_timeout_s=0.6, tiles=SMALL)
    program = build(load_policy(path), tmp_path / "c")
    walks, _, _, _ = simulate(path, [("flat", FLAT)])
    run_learner(program, walks, tmp_path)
    state = tmp_path / "robot.state"
    data = state.read_bytes()
    for name, damaged in [
        ("truncated", data[:-8]),
        ("flipped", data[:-3] + bytes([data[-3] ^ 1]) + data[-2:]),
        ("not a state", b"PK\x03\x04" + data[4:]),
    ]:
        bad = tmp_path / f"{name}.state"
        bad.write_bytes(damaged)
        with pytest.raises(RobotStateError):
            read_robot_state(bad)
        assert main(["import", str(bad), "--out", str(tmp_path / "x.npz")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "metawalker import" in err
    assert not (tmp_path / "x.npz").exists()
    written, read = import_robot_state(state, tmp_path / "ok.npz")
    assert read.runs_on_board == 1 and load_policy(written).metadata["learning_runs"] == 1
    header = json.loads(data.split(b"\n")[1])
    assert header["policy"]["checksum"] == load_policy(path).metadata["checksum"]


# --------------------------------------------------------------------------- closed loop, own process
def _sim_link(policy: Policy):
    from metawalker.sim.link import SimLink

    return SimLink(make_episode(RunConfig.from_dict(policy.config), "flat").walker)


def test_the_c_controller_in_its_own_process_learns_the_in_process_walk(tmp_path: Path) -> None:
    """Unpaced (no command late): the learning walk over a pipe is the in-process runtime's, bit for bit."""
    from metawalker.runtime import OnboardController, run_loop
    from metawalker.runtime.cloop import CControllerProcess, build_robot_program, run_c_loop

    path = fresh_policy(tmp_path / "p.npz", problem="cot", seed=43, episode_timeout_s=2.0, tiles=SMALL)
    policy = load_policy(path)
    program = build_robot_program(policy, tmp_path / "c", learning=True)
    python_link, c_link = _sim_link(policy), _sim_link(policy)
    ctl = OnboardController(policy, keep_learning=True)
    expected = run_loop(python_link, ctl, 6.0)
    process = CControllerProcess(program, tmp_path / "robot.state")
    try:
        got = run_c_loop(c_link, process, 6.0, realtime=False, restart_after_end=True)
        process.save()
    finally:
        process.close()
    assert got.episodes == expected.episodes >= 3 and got.outcomes == expected.outcomes
    assert (got.ticks, got.footsteps, got.motor_work_j) == (
        expected.ticks,
        expected.footsteps,
        expected.motor_work_j,
    )
    assert got.distance_m == expected.distance_m
    assert c_link.walker.data.qpos.tobytes() == python_link.walker.data.qpos.tobytes()
    assert read_robot_state(tmp_path / "robot.state").weights.tobytes() == ctl.weights.tobytes()
    assert got.late_commands == 0 and got.compute_us["max"] > 0


def test_onboard_runs_the_c_runtime_paced_and_brings_the_policy_home(tmp_path: Path, capsys) -> None:
    path = fresh_policy(tmp_path / "p.npz", problem="walk", seed=44, episode_timeout_s=2.0, tiles=SMALL)
    out = tmp_path / "home.npz"
    argv = ["onboard", "--link", "sim", "--runtime", "c", "--policy", str(path), "--seconds", "2"]
    assert main([*argv, "--keep-learning", "--save", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["runtime"] == "c" and r["realtime"] and r["ticks"] == 4000
    assert r["latency_us"]["max"] >= r["latency_us"]["p50"] > 0
    assert r["late_commands"] == r["late_compute"] + r["late_hardware"] + r["late_preempted"]
    assert load_policy(out).metadata["learning_runs"] == r["episodes"] - (r["outcome"] == "time")
    assert main([*argv, "--no-realtime"]) == 0  # greedy
    assert "onboard on the sim link (greedy" in capsys.readouterr().out


def test_negative_weights_compile_in_both_learning_precisions(tmp_path: Path) -> None:
    policy = load_policy(fresh_policy(tmp_path / "p.npz", problem="walk", seed=45, tiles=SMALL))
    signed = Policy(policy.weights - 0.5, policy.coder, policy.metadata, policy.init)
    for weights in ("float32", "float64"):
        program = build(signed, tmp_path / weights, weights=weights)
        assert subprocess.run([str(program), "random", "1"], capture_output=True, check=True).stdout


def test_what_the_robot_learned_walks_in_simulate_as_on_the_robot_link(tmp_path: Path, capsys) -> None:
    """Learn on the C controller over the link, import, then the greedy walk: simulate's and the link's."""
    path = fresh_policy(tmp_path / "p.npz", problem="walk", seed=46, episode_timeout_s=2.0, tiles=SMALL)
    home = tmp_path / "home.npz"
    common = ["onboard", "--link", "sim", "--runtime", "c", "--no-realtime", "--json"]
    assert (
        main([*common, "--policy", str(path), "--seconds", "4", "--keep-learning", "--save", str(home)]) == 0
    )
    capsys.readouterr()
    assert main([*common, "--policy", str(home), "--seconds", "10"]) == 0
    link = json.loads(capsys.readouterr().out)
    assert main(["simulate", "--controller", str(home), "--duration", "10", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert link["footsteps"] == sim["footsteps"] >= 1
    assert link["distance_m"] == pytest.approx(sim["distance_m"], abs=1e-12)
