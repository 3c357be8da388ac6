"""Sensing as the robot senses: encoder counts, differenced rates, the body's angle from the stance ankle.

The exact sensing must leave the link's walk the simulator's (so a walk through
the link with sensing options differs only by what the sensing changes); counts
must be whole counts, the differenced rate the counts' difference per tick and
the filter its first-order low-pass; the ankle's estimate must be the body's
angle less the reference foot's; the transfer through the link with exact
sensing must give the simulator's evaluation, for a policy and for Meta's PD.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from metawalker.cli import main
from metawalker.control.gains import PDGains
from metawalker.control.pd import PDController
from metawalker.experiments.transfer import (
    TransferSettings,
    evaluate,
    evaluate_on_link,
    pd_policy,
    policy_spec,
)
from metawalker.io.policyfile import load_policy
from metawalker.robot.logic import Command
from metawalker.robot.sensing import JointTruth, Sensing, Sensor
from metawalker.runs import RunConfig, make_episode
from metawalker.sim.link import SimLink
from metawalker.task.spec import TaskSpec

ROOT = Path(__file__).resolve().parents[1]
RESIDUAL = ROOT / "docs" / "policies" / "residual_robust_tiles1p5cm.npz"


def _link(sensing: Sensing | None = None) -> SimLink:
    walker = make_episode(RunConfig.from_dict(load_policy(RESIDUAL).config), "flat").walker
    return SimLink(walker, sensing=sensing)


def _foot_angle(link: SimLink, side: int) -> float:
    a = link.walker.joint_angles()
    return a.thighs[side] + a.knees[side] + a.ankles[side]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"counts_per_rev": 3}, "counts per revolution"),
        ({"counts_per_rev": 2**30}, "counts per revolution"),
        ({"counts_per_rev": 4096.0}, "counts per revolution"),
        ({"rate_filter_hz": 100.0}, "needs encoder counts"),
        ({"counts_per_rev": 4096, "rate_filter_hz": -1.0}, "cut-off"),
        ({"counts_per_rev": 4096, "rate_filter_hz": math.nan}, "cut-off"),
        ({"body_from": "gyro"}, "body_from"),
    ],
)
def test_impossible_sensing_is_refused_naming_the_setting(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Sensing(**kwargs)


def test_exact_sensing_leaves_the_readings_as_the_simulator_gives_them() -> None:
    plain, exact = _link(), _link(Sensing())
    for _ in range(200):
        for link in (plain, exact):
            link.write(Command(1.0, True, True))
        assert plain.read() == exact.read()


def test_counts_are_whole_counts_and_rates_their_difference_per_tick() -> None:
    sensing = Sensing(counts_per_rev=4096)
    link = _link(sensing)
    q = sensing.quantum_rad
    before = link.restart()
    for _ in range(100):
        link.write(Command(2.0, True, True))
        now = link.read()
        for name in ("hip_l_rad", "hip_r_rad", "knee_l_rad", "knee_r_rad"):
            counts = getattr(now, name) / q
            assert counts == pytest.approx(round(counts), abs=1e-9)
        for angle, rate in (("hip_l_rad", "hip_rate_l_rps"), ("knee_r_rad", "knee_rate_r_rps")):
            diff = (getattr(now, angle) - getattr(before, angle)) / link.tick_s
            assert getattr(now, rate) == pytest.approx(diff, abs=1e-9)
        assert now.body_rad == link.walker.readings().body_rad  # the inclinometer stays exact
        before = now


def test_the_filter_follows_a_steady_rate_as_a_first_order_low_pass() -> None:
    """A joint turning at a steady 3 rad/s: the filtered difference of its counts converges to
    3 rad/s, and after one time constant it has made 1 - 1/e of the step from its start at 0."""
    dt, fc, rate = 0.0005, 50.0, 3.0
    sensor = Sensor(Sensing(counts_per_rev=2**20, rate_filter_hz=fc), dt)
    still = JointTruth(0.0, 0.0, 0.0, 0.0)
    r0 = _link().read()._replace(hip_l_rad=0.0, hip_rate_l_rps=0.0)
    sensor.reset(r0, still, 0)
    tau_ticks = round(1 / (2 * math.pi * fc) / dt)
    seen = []
    for k in range(1, 20 * tau_ticks):
        seen.append(sensor.read(r0._replace(hip_l_rad=rate * k * dt), still).hip_rate_l_rps)
    assert seen[-1] == pytest.approx(rate, rel=1e-3)
    assert seen[tau_ticks - 1] == pytest.approx(rate * (1 - math.exp(-1)), rel=0.05)


def test_the_ankle_gives_the_body_angle_less_the_reference_foots() -> None:
    link = _link(Sensing(body_from="ankle"))
    truth = _link()
    refs = set()
    for k in range(1500):
        for x in (link, truth):
            x.write(Command(1.5 if k < 300 else 0.0, True, k < 600))
        seen, exact = link.read(), truth.read()
        ref = link._sensor.reference_leg
        refs.add(ref)
        assert seen.body_rad == pytest.approx(exact.body_rad - _foot_angle(truth, ref), abs=1e-12)
        assert seen.hip_l_rad == exact.hip_l_rad and seen.knee_r_rad == exact.knee_r_rad
    assert refs == {0, 1}  # both feet served as the reference


def test_the_transfer_through_the_link_with_exact_sensing_is_the_simulators() -> None:
    policy = load_policy(RESIDUAL)
    settings = TransferSettings(episodes=2, conditions=("nominal", "tiles", "masses"))
    sim = evaluate(policy.greedy_controller(), policy_spec(policy), settings)
    link = evaluate_on_link(policy, policy_spec(policy), settings, Sensing())
    assert link["conditions"] == sim["conditions"]
    pd_sim = evaluate(PDController(), TaskSpec(), settings)
    pd_link = evaluate_on_link(pd_policy(PDGains()), TaskSpec(), settings, Sensing(), "Meta's PD")
    assert pd_link["conditions"] == pd_sim["conditions"]


def test_the_link_refuses_what_it_does_not_model() -> None:
    policy = load_policy(RESIDUAL)
    settings = TransferSettings(episodes=1, conditions=("nominal", "mix"))
    with pytest.raises(ValueError, match=r"condition 'mix' perturbs .*torque_ripple"):
        evaluate_on_link(policy, policy_spec(policy), settings, Sensing(4096))


def test_transfer_and_onboard_take_the_sensing_options(capsys: pytest.CaptureFixture[str]) -> None:
    sensing = ["--encoder-cpr", "4096", "--rate-filter-hz", "100", "--body-from", "ankle"]
    argv = ["transfer", str(RESIDUAL), "--pd", "--episodes", "1", "--conditions", "nominal", *sensing]
    assert main([*argv, "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for c in r["controllers"]:
        assert c["sensing"] == {"counts_per_rev": 4096, "rate_filter_hz": 100.0, "body_from": "ankle"}
        assert c["conditions"][0]["success_rate"] == 1.0
    assert r["controllers"][1]["controller"] == "Meta's PD"
    onboard = ["onboard", "--link", "sim", "--policy", str(RESIDUAL), "--no-realtime", "--seconds", "2"]
    assert main([*onboard, *sensing, "--json"]) == 0
    o = json.loads(capsys.readouterr().out)
    assert o["sensing"]["body_from"] == "ankle" and o["footsteps"] >= 2


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--rate-filter-hz", "50"], "needs encoder counts"),
        (["--encoder-cpr", "3"], "counts per revolution"),
        (["--encoder-cpr", "-1"], "--encoder-cpr"),
        (["--body-from", "gyro"], "--body-from"),
        (["--encoder-cpr", "4096", "--conditions", "mix"], "does not model"),
        (["--encoder-cpr", "4096", "--long-walk", "10"], "--long-walk"),
    ],
)
def test_bad_sensing_options_are_one_line(
    argv: list[str], match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["transfer", str(RESIDUAL), "--episodes", "1", *argv])
    assert code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert match in err


def test_transfer_takes_other_pd_gains(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["transfer", "--pd", "--pd-gains", "40,2,0.7", "--conditions", "nominal", "--json"]
    assert main(argv) == 0
    default, robust = json.loads(capsys.readouterr().out)["controllers"]
    assert (default["source"], robust["source"]) == ("pd", "pd 40,2,0.7")
    # The robust gains pay about 3.4 times the default's motor work on the flat floor.
    assert robust["conditions"][0]["cost_of_transport"] > 3 * default["conditions"][0]["cost_of_transport"]
    for bad in ("40,2", "40,2,5", "a,b,c"):
        assert main(["transfer", "--pd-gains", bad]) == 2
        assert "--pd-gains" in capsys.readouterr().err
