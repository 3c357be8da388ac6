"""The report's intervals on cases with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from metawalker.report.analysis import Run, convergence, drift_summary
from metawalker.report.stats import bootstrap_interval, spread, wilson_interval


def test_wilson_matches_the_textbook_values() -> None:
    # 0 of 10: [0, 0.2775]; 10 of 10: [0.7225, 1]; 5 of 10: [0.2366, 0.7634] (Wilson 1927; Newcombe 1998).
    assert wilson_interval(0, 10).high == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(10, 10).low == pytest.approx(0.7225, abs=1e-4)
    half = wilson_interval(5, 10)
    assert (half.low, half.high) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(49, 50).estimate == 0.98
    assert wilson_interval(0, 0) is None
    with pytest.raises(ValueError):
        wilson_interval(11, 10)


def test_bootstrap_of_a_normal_sample_matches_the_t_interval() -> None:
    """For 200 normal values the bootstrap interval of the mean is about mean +- 1.96 s / sqrt(n)."""
    x = np.random.default_rng(1).normal(5.0, 2.0, 200)
    ci = bootstrap_interval(x, seed=3)
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert ci.estimate == pytest.approx(x.mean())
    assert ci.low == pytest.approx(x.mean() - half, rel=0.02)
    assert ci.high == pytest.approx(x.mean() + half, rel=0.02)
    assert ci.n == 200
    # Seeded: the same interval twice; a constant sample has a zero-width interval.
    assert bootstrap_interval(x, seed=3) == ci
    const = bootstrap_interval([2.0] * 7, np.median)
    assert (const.low, const.estimate, const.high) == (2.0, 2.0, 2.0)
    assert bootstrap_interval([]) is None


def test_intervals_overlap_or_not() -> None:
    a, b = wilson_interval(18, 20), wilson_interval(2, 20)
    assert not a.overlaps(b) and a.overlaps(wilson_interval(15, 20))


def test_claims_hold_fail_or_stay_undecided() -> None:
    from metawalker.report.analysis import claims

    table = {"speed": (0.554, 0.582, 0.175, 0.120)}
    results = {
        "table2": {
            "speed": {
                "seeds": 50,
                "converged": 50,
                "converged_ci": [0.93, 1.0, 50],
                "avg_speed": 0.551,
                "avg_speed_ci": [0.545, 0.557, 50],
                "avg_cot": 0.18,
                "avg_cot_ci": [0.178, 0.182, 50],
            }
        },
        "robustness": {
            "rows": [
                {
                    "height_cm": 1.0,
                    "learned_mean": 0.3,
                    "learned_mean_ci": [0.2, 0.4, 10],
                    "pd": 0.25,
                    "pd_ci": [0.1, 0.47, 20],
                }
            ]
        },
    }
    verdicts = {v["claim"]: v["verdict"] for v in claims(results, table, 1.0)}
    assert verdicts["Table II, speed: average speed 0.554"] == "holds"
    assert verdicts["Table II, speed: average CoT 0.175"] == "fails"
    assert verdicts["speed: 100% of the runs converge"] == "holds"
    assert verdicts["learning copes with 1 cm tiles"] == "fails"
    assert verdicts["learning copes better than Meta's PD at 1 cm"] == "undecided"
    results["table2"]["speed"]["avg_speed_ci"] = [0.5, 0.51, 3]
    assert {v["claim"]: v["verdict"] for v in claims(results, table, 1.0)}[
        "Table II, speed: average speed 0.554"
    ] == "undecided"


def test_learned_against_pd_per_height_by_non_overlapping_intervals() -> None:
    from metawalker.report.analysis import versus_pd

    def row(learned: list[float], pd: list[float], n: int = 10) -> dict:
        return {"learned_mean_ci": [*learned, n], "pd_ci": [*pd, 20]}

    assert versus_pd(row([0.6, 0.8], [0.2, 0.5])) == "better"
    assert versus_pd(row([0.1, 0.3], [0.58, 0.92])) == "worse"
    assert versus_pd(row([0.52, 0.75], [0.58, 0.92])) == "overlap"
    assert versus_pd(row([0.6, 0.8], [0.2, 0.5], n=2)) == "undecided"  # too few seeds
    assert versus_pd({"learned_mean_ci": [0.6, 0.8, 10], "pd_ci": None}) == "undecided"


def _floor_run(run_id: str, kind: str, seed: int, footsteps: list[int]) -> tuple[Run, dict]:
    """A robustness run whose own evaluation is its first 2 floors, and its outcomes on all."""
    ev = {
        "height_cm": 1.0,
        "floors": len(footsteps),
        "eval_seed": 1000,
        "runs": [{"footsteps": f} for f in footsteps],
    }
    own = {
        "height_cm": 1.0,
        "floors": 2,
        "runs": ev["runs"][:2],
        "successes": sum(f >= 16 for f in footsteps[:2]),
    }
    own["success_rate"] = own["successes"] / 2
    task = {"kind": kind, "config": {"problem": "walk", "seed": seed, "max_footsteps": 16}}
    return Run(run_id, task, {"first_walk_minutes": 1.0}, [], own), ev


def test_robustness_is_judged_on_the_verdict_floors_when_every_run_has_them() -> None:
    from metawalker.report.analysis import robustness

    # Six walkers walk both of their own floors and then 14 of 38 more; the PD loses one of its own
    # two and walks all the rest: on 2 floors learned 1.0 against PD 0.5 (better), on 40 floors
    # learned 0.4 against PD 0.975 (worse).
    pairs = [_floor_run(f"w{s}", "learn_eval", s, [16] * 16 + [3] * 24) for s in range(6)]
    pairs.append(_floor_run("pd", "pd_eval", 0, [16, 2] + [16] * 38))
    runs = [r for r, _ in pairs]
    (own,) = robustness(runs)["rows"]
    assert own["verdict_floors"] is None and own["versus_pd"] == "better" and own["floors"] == 2
    (row,) = robustness(runs, {r.run_id: ev for r, ev in pairs})["rows"]
    v = row["verdict_floors"]
    assert v["floors"] == 40 and v["learned_mean"] == pytest.approx(0.4) and v["pd"] == pytest.approx(0.975)
    assert v["pd_counts"] == (39, 40) and v["learned_minus_pd"] == pytest.approx(-0.575)
    assert v["learned_minus_pd_ci"][1] < 0 and row["versus_pd"] == "worse"
    assert row["learned_mean"] == 1.0  # the runs' own floors stay in the row
    # A height where one run lacks its verdict floors is judged on the runs' own floors.
    (part,) = robustness(runs, {r.run_id: ev for r, ev in pairs[1:]})["rows"]
    assert part["verdict_floors"] is None and part["versus_pd"] == "better"


def _long_run(speed_of_min, test_time_s=None) -> Run:
    curve = [
        {
            "learning_time_min": t,
            "footsteps": 16,
            "hip_speed_mps": speed_of_min(t),
            "cost_of_transport": 0.1 * speed_of_min(t) / 0.5,
            "return": 100.0,
            "test_time_s": None if test_time_s is None else test_time_s(t),
        }
        for t in range(1, 901)
    ]
    return Run("cot-s100", {"kind": "learn", "config": {"problem": "cot"}}, None, curve)


def test_long_run_drift_against_the_one_hour_value() -> None:
    steady = convergence(_long_run(lambda t: 0.5))
    assert steady["hours"] == 15.0
    assert steady["drift"]["speed"] == 0.0 and steady["drift"]["within_tolerance"] is True
    # Speed and CoT fall by 10 % after the first two hours: the last quarter drifts by -10 %.
    falling = convergence(_long_run(lambda t: 0.5 if t <= 120 else 0.45))
    assert falling["one_hour"]["speed"] == 0.5
    assert falling["quarters"][-1]["speed"] == pytest.approx(0.45)
    assert falling["drift"]["speed"] == pytest.approx(-0.1)
    assert falling["drift"]["cot"] == pytest.approx(-0.1)
    assert falling["drift"]["within_tolerance"] is False
    # A run shorter than four hours has quarters but no drift verdict.
    short = convergence(
        Run("x", {"kind": "learn", "config": {"problem": "cot"}}, None, _long_run(lambda t: 0.5).curve[:200])
    )
    assert "drift" not in short


def test_drift_over_seeds_has_an_interval_and_a_verdict() -> None:
    # Six seeds whose speed falls by 10 % after two hours, six that keep it.
    falling = [convergence(_long_run(lambda t: 0.5 if t <= 120 else 0.45)) for _ in range(6)]
    steady = [convergence(_long_run(lambda t: 0.5)) for _ in range(6)]
    summary = drift_summary(falling)["cot"]
    assert summary["n"] == 6
    assert summary["speed"].estimate == pytest.approx(-0.1)
    assert summary["speed"].high == pytest.approx(-0.1)
    assert summary["verdict"] == "drifts"
    assert drift_summary(steady)["cot"]["verdict"] == "no drift"
    # Half of each: the interval spans both, so no verdict; too few seeds: none either.
    assert drift_summary(falling[:3] + steady[:3])["cot"]["verdict"] == "undecided"
    assert drift_summary(falling[:2])["cot"]["verdict"] == "undecided"


def test_drift_of_the_distance_per_footstep() -> None:
    # 16 footsteps in 10 s at 0.48 m/s: 0.3 m a footstep; after two hours 0.4 m/s for 15 s: 0.375 m.
    slower_longer = convergence(
        _long_run(lambda t: 0.48 if t <= 120 else 0.4, test_time_s=lambda t: 10.0 if t <= 120 else 15.0)
    )
    assert slower_longer["one_hour"]["step_m"] == pytest.approx(0.3)
    assert slower_longer["quarters"][-1]["step_m"] == pytest.approx(0.375)
    assert slower_longer["drift"]["step"] == pytest.approx(0.25)
    # The step does not enter the verdict, which is the paper's speed and CoT.
    summary = drift_summary([slower_longer] * 6)["cot"]
    assert summary["step"].estimate == pytest.approx(0.25)
    # Curves written without test times give no step, and say so instead of guessing.
    assert drift_summary([convergence(_long_run(lambda t: 0.5))] * 6)["cot"]["step"] is None


def test_two_way_bootstrap_known_cases() -> None:
    from metawalker.report.stats import two_way_bootstrap_interval

    def triple(ci):
        return (ci.estimate, ci.low, ci.high)

    assert triple(two_way_bootstrap_interval(np.ones((3, 5)))) == (1.0, 1.0, 1.0)
    assert triple(two_way_bootstrap_interval(np.ones((3, 5)), np.zeros(5))) == (1.0, 1.0, 1.0)
    # Every walker the same, floors half and half: the floors' sampling alone sets the interval,
    # that of the mean of 200 fair coins, +-1.96 * 0.5 / sqrt(200) = +-0.069.
    half = np.tile(np.r_[np.ones(100), np.zeros(100)], (4, 1))
    ci = two_way_bootstrap_interval(half)
    assert ci.estimate == 0.5 and ci.n == 4
    assert ci.low == pytest.approx(0.431, abs=0.012) and ci.high == pytest.approx(0.569, abs=0.012)
    # The same floors for the other controller: the difference is 0 in every resample.
    assert triple(two_way_bootstrap_interval(half, half[0])) == (0.0, 0.0, 0.0)
    # Walkers that differ, every floor alike: the walkers' sampling alone, a plain bootstrap of them.
    rates = np.array([0.2, 0.4, 0.6, 0.8, 1.0])
    by_walker = np.repeat(rates[:, None], 4, axis=1)
    plain = bootstrap_interval(rates)
    two_way = two_way_bootstrap_interval(by_walker)
    assert two_way.estimate == pytest.approx(0.6)
    assert two_way.low == pytest.approx(plain.low, abs=0.02) and two_way.high == pytest.approx(
        plain.high, abs=0.02
    )
    assert two_way_bootstrap_interval(np.ones((3, 5)), seed=1) == two_way_bootstrap_interval(
        np.ones((3, 5)), seed=1
    )
    assert two_way_bootstrap_interval(np.empty((0, 3))) is None
    with pytest.raises(ValueError, match="one value per floor"):
        two_way_bootstrap_interval(np.ones((2, 3)), np.ones(4))
    with pytest.raises(ValueError, match="walkers x floors"):
        two_way_bootstrap_interval(np.ones(3))


def test_spread_of_a_known_sample_and_of_none() -> None:
    out = spread([4.0, 1.0, 3.0, float("nan"), 2.0, 5.0])
    assert out == {"n": 5, "min": 1.0, "p5": pytest.approx(1.2), "median": 3.0, "max": 5.0}
    assert spread([]) == {"n": 0, "min": None, "p5": None, "median": None, "max": None}
