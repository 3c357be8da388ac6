"""The robot in the loop: the on-board runtime driving the simulated robot through a hardware link.

Without delay and noise, :class:`SimLink` must make the runtime walk exactly as
the simulator's own greedy run: the same footsteps, distance and final state,
bit for bit. The delay must shift the applied command by whole ticks, and the
command line must run the loop and refuse bad input in one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from metawalker.cli import main
from metawalker.io.policyfile import load_policy
from metawalker.robot.logic import Command
from metawalker.runs import RunConfig, make_episode
from metawalker.runtime import OnboardController, RobotLink, run_loop
from metawalker.sim.link import SimLink
from metawalker.sim.walker import InitialCondition
from metawalker.task.episode import run_episode
from metawalker.task.spec import Outcome
from recorded_walks import fresh_policy, policy_with


def _walker(policy_file: Path):
    return make_episode(RunConfig.from_dict(load_policy(policy_file).config), "flat").walker


def _compare_with_the_simulator(policy_file: Path, initial: InitialCondition) -> tuple:
    policy = load_policy(policy_file)
    episode = make_episode(RunConfig.from_dict(policy.config), "flat")
    sim = run_episode(episode, policy.greedy_controller(), initial=initial)
    link = SimLink(_walker(policy_file), initial)
    ctl = OnboardController(policy, episode_limits=True)  # the simulator's episode ends at its limits too
    report = run_loop(link, ctl, sim.time_s + 5.0)
    assert report.footsteps == sim.footsteps
    assert report.outcome == sim.outcome.value
    # The simulator counts an episode in control steps; the physics stopped at the same tick.
    assert link.walker.data.time == episode.walker.data.time
    assert report.time_s == pytest.approx(link.walker.data.time, abs=1e-9)
    assert sim.time_s - ctl.control_dt_s < report.time_s <= sim.time_s + 1e-9
    assert link.walker.distance_m == sim.distance_m  # bit for bit
    assert report.distance_m == sim.distance_m  # readings.hip_x_m, from the same state
    assert ctl.motor_work_j == sim.motor_work_j
    assert np.array_equal(link.walker.data.qpos, episode.walker.data.qpos)
    assert np.array_equal(link.walker.data.qvel, episode.walker.data.qvel)
    return sim, report


def test_simlink_walks_exactly_as_the_simulators_greedy_run(learned_policy_file: Path) -> None:
    sim, report = _compare_with_the_simulator(learned_policy_file, InitialCondition())
    assert sim.outcome is Outcome.FOOTSTEPS and sim.footsteps == 16  # a real walk, knees latched and released
    assert report.distance_m > 4.0


def test_simlink_falls_exactly_as_the_simulator(tmp_path: Path) -> None:
    path = fresh_policy(tmp_path / "fresh.npz", problem="walk", seed=3)
    sim, _ = _compare_with_the_simulator(path, InitialCondition(stance="R"))
    assert sim.outcome is Outcome.FELL


def test_simlink_is_a_robot_link(tmp_path: Path) -> None:
    link = SimLink(_walker(fresh_policy(tmp_path / "p.npz")))
    assert isinstance(link, RobotLink)
    assert link.tick_s == 0.0005
    link.close()
    with pytest.raises(RuntimeError, match="closed"):
        link.read()


@pytest.mark.parametrize("delay", [0, 1, 7])
def test_the_delay_shifts_the_applied_command_by_whole_ticks(tmp_path: Path, delay: int) -> None:
    link = SimLink(_walker(fresh_policy(tmp_path / "p.npz")), delay_steps=delay)
    written = [Command(0.01 * (k + 1), k % 3 != 0, k % 2 == 0) for k in range(20)]
    latch = [link.walker.model.equality(f"latch_{s}").id for s in "LR"]
    for k, command in enumerate(written):
        link.write(command)
        expected = written[k - delay] if k >= delay else Command(0.0, True, True)
        assert link.applied == tuple(expected), f"tick {k}"
        assert link.walker.data.ctrl[0] == expected.hip_torque_nm
        assert tuple(bool(link.walker.data.eq_active[i]) for i in latch) == expected[1:]
    link.restart()
    link.write(Command(0.5, True, True))
    assert link.applied == ((0.5, True, True) if delay == 0 else (0.0, True, True))


def test_a_delay_changes_the_walk_and_noise_is_seeded(learned_policy_file: Path) -> None:
    policy = load_policy(learned_policy_file)

    def walk(**options) -> float:
        link = SimLink(_walker(learned_policy_file), **options)
        return run_loop(link, OnboardController(policy), 2.0).distance_m

    exact = walk()
    assert walk(delay_steps=4) != exact
    assert walk(noise_sigma=1e-3, seed=5) == walk(noise_sigma=1e-3, seed=5) != exact
    link = SimLink(_walker(learned_policy_file), noise_sigma=0.01, seed=1)
    truth = link.walker.readings()
    noisy = np.array([link.read().body_rad - truth.body_rad for _ in range(2000)])
    assert 0.009 < noisy.std() < 0.011
    assert link.read().foot_switch_l == truth.foot_switch_l and link.read().hip_x_m == truth.hip_x_m


def test_learning_on_board_restarts_after_a_fall(tmp_path: Path) -> None:
    path = fresh_policy(tmp_path / "fresh.npz", problem="walk", seed=3)
    ctl = OnboardController.from_file(path, keep_learning=True)
    link = SimLink(_walker(path))
    report = run_loop(link, ctl, 6.0)
    assert report.episodes >= 2 and len(report.outcomes) >= report.episodes - 1
    assert report.ticks == 12000 and report.time_s == pytest.approx(6.0)
    assert ctl.learning_runs > 0 and ctl.learning_time_s > 0


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["onboard", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_the_command_line_runs_the_loop_and_prints_json(
    learned_policy_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = _cli(
        capsys,
        "--link",
        "sim",
        "--policy",
        str(learned_policy_file),
        "--seconds",
        "2",
        "--no-realtime",
        "--json",
    )
    assert code == 0
    result = json.loads(out)
    assert result["ticks"] == 4000 and result["time_s"] == pytest.approx(2.0)
    assert result["footsteps"] >= 2 and result["distance_m"] > 0.5 and result["outcome"] == "time"
    assert result["missed_deadlines"] == 0 and result["realtime"] is False
    assert len(err.strip().splitlines()) == 2  # the live lines, once per simulated second, on stderr


def test_the_command_line_learns_and_saves(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = fresh_policy(tmp_path / "fresh.npz", problem="walk", seed=3)
    saved = tmp_path / "onboard.npz"
    argv = ["--link", "sim", "--policy", str(path), "--seconds", "3", "--no-realtime", "--keep-learning"]
    code, out, _ = _cli(capsys, *argv, "--save", str(saved), "--json")
    assert code == 0 and json.loads(out)["saved"] == str(saved)
    assert load_policy(saved).metadata["learning_time_s"] > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--link", "robot", "--policy", "{p}"], "--link"),
        (["--link", "sim", "--policy", "{missing}"], "does not exist"),
        (["--link", "sim", "--policy", "{p}", "--delay-ms", "-1"], "--delay-ms"),
        (["--link", "sim", "--policy", "{p}", "--delay-ms", "0.3"], "whole number"),
        (["--link", "sim", "--policy", "{p}", "--noise", "-0.1"], "--noise"),
        (["--link", "sim", "--policy", "{p}", "--save", "x.npz"], "--keep-learning"),
    ],
)
def test_bad_input_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    p = fresh_policy(tmp_path / "p.npz")
    argv = [a.format(p=p, missing=tmp_path / "none.npz") for a in argv]
    code, out, err = _cli(capsys, *argv, "--no-realtime", "--seconds", "0.1")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and message in err


def _sunk_walks(policy_file: Path, control_step: int) -> tuple:
    """The simulator's greedy walk and the runtime's through SimLink, both with the body pushed
    5 cm into the floor before the last physics step of ``control_step``: the ends and the control
    steps they came in (the link's counted from its ticks)."""
    policy = load_policy(policy_file)
    episode = make_episode(RunConfig.from_dict(policy.config), "flat")
    walker = episode.walker
    n, q_z = walker.n_substeps, walker.qpos_address("root_z")
    sink_after = control_step * n - 1  # physics steps

    def sink(w: object) -> None:
        nonlocal done
        done += 1
        if done == sink_after:
            walker.data.qpos[q_z] -= 0.05

    done = 0
    episode.on_physics_step = sink
    sim = run_episode(episode, policy.greedy_controller())
    link = SimLink(_walker(policy_file))
    ctl = OnboardController(policy, episode_limits=True)
    command = ctl.start(link.read(), link.stance)
    while ctl.outcome is None:
        if link.ticks == sink_after:
            link.walker.data.qpos[q_z] -= 0.05
        link.write(command)
        readings = link.read()
        command = ctl.on_control_tick(readings, end=Outcome.BLEW_UP) if link.fault else ctl.tick(readings)
    return sim.outcome, walker.control_steps, ctl.outcome, -(-link.ticks // n)


def test_the_link_reports_a_blowup_in_the_walkers_control_step(learned_policy_file: Path) -> None:
    """A foot too deep in the floor at the end of a control step is the rulebook's blow-up for the
    Walker and for the robot link alike, in the same control step."""
    sim_end, sim_step, link_end, link_step = _sunk_walks(learned_policy_file, control_step=30)
    assert sim_end is Outcome.BLEW_UP and sim_step == 30
    assert (link_end, link_step) == (sim_end, sim_step)


def test_the_simulator_and_the_runtime_end_alike(learned_policy_file: Path, tmp_path: Path) -> None:
    """The same walks through the Episode (Walker) and the on-board runtime (SimLink) end with the
    same outcome at the same tick: footsteps, a fall, the time limit and a blow-up."""
    ends = {}
    sim, _ = _compare_with_the_simulator(learned_policy_file, InitialCondition())
    ends[sim.outcome] = sim
    fall = fresh_policy(tmp_path / "fresh.npz", problem="walk", seed=3)
    sim, _ = _compare_with_the_simulator(fall, InitialCondition(stance="R"))
    ends[sim.outcome] = sim
    short = policy_with(learned_policy_file, tmp_path / "short.npz", episode_timeout_s=3.0)
    sim, _ = _compare_with_the_simulator(short, InitialCondition())
    ends[sim.outcome] = sim
    assert sim.time_s == pytest.approx(3.0)
    sim_end, sim_step, link_end, link_step = _sunk_walks(learned_policy_file, control_step=12)
    assert (link_end, link_step) == (sim_end, sim_step)
    ends[sim_end] = sim_step
    assert set(ends) == {Outcome.FOOTSTEPS, Outcome.FELL, Outcome.TIMED_OUT, Outcome.BLEW_UP}


def test_the_link_ends_a_walk_where_the_floor_ends_as_the_simulator(tmp_path: Path) -> None:
    """On a floor that ends, the simulator's episode ends with FLOOR_ENDED at a control step; the
    on-board runtime on the robot link, and the C controller in its own process, end in the same
    control step with the same footsteps and physics (the end bootstraps: learning goes on)."""
    import shutil

    from metawalker.robot.terrain import TileTerrain
    from metawalker.runtime.cloop import CControllerProcess, build_robot_program, run_c_loop
    from metawalker.sim.walker import Walker
    from metawalker.task.episode import Episode
    from metawalker.task.spec import TaskSpec

    policy = load_policy(Path(__file__).parents[1] / "docs" / "policies" / "residual_robust_tiles1p5cm.npz")
    spec = TaskSpec(max_footsteps=100, episode_timeout_s=30.0)

    def walker() -> Walker:
        return Walker(
            terrain=TileTerrain(0.005, seed=2, extent_m=4.0), hip_torque_limit_nm=spec.torque_limit_nm
        )

    episode = Episode(walker(), spec)
    sim = run_episode(episode, policy.greedy_controller())
    assert sim.outcome is Outcome.FLOOR_ENDED and sim.footsteps >= 5
    link = SimLink(walker())
    ctl = OnboardController(policy)
    report = run_loop(link, ctl, 30.0)
    assert report.outcome == Outcome.FLOOR_ENDED.value and link.floor_ended
    assert report.footsteps == sim.footsteps and ctl.control_steps == episode.walker.control_steps
    assert link.walker.data.qpos.tobytes() == episode.walker.data.qpos.tobytes()
    if shutil.which("cc") is None:
        return
    program = build_robot_program(policy, tmp_path / "c", learning=False)
    c_link = SimLink(walker())
    process = CControllerProcess(program, None)
    try:
        got = run_c_loop(c_link, process, 30.0, realtime=False)
    finally:
        process.close()
    assert got.outcome == Outcome.FLOOR_ENDED.value and got.footsteps == sim.footsteps
    assert c_link.walker.data.qpos.tobytes() == link.walker.data.qpos.tobytes()
