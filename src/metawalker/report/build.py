"""Write the reproduction report: Markdown, PNG figures and the best walkers' policy files.

``build_report(OUT)`` reads ``OUT/manifest.json`` and the finished runs under
``OUT/runs`` and writes ``OUT/report/report.md`` (tables, figures, the configs
and software versions), the figures beside it, and ``OUT/best/<problem>/``
(the best walkers' policy files with their scores). It can be rerun at any
time, also on a partly finished sweep: missing runs are reported as missing.
"""

from __future__ import annotations

import platform
import shutil
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib
import mujoco
import numba
import numpy as np

from metawalker import __version__
from metawalker.control.gains import PDGains
from metawalker.experiments.config import REPORT_SECTIONS
from metawalker.experiments.floors import kept_outcomes, verdict_floors_of
from metawalker.experiments.heights import META_PD, SUCCESS_AT, HeightsSettings, pd_key
from metawalker.experiments.transfer import cached_candidate, candidate_settings
from metawalker.io.files import read_json, write_json_atomic, write_text_atomic
from metawalker.io.store import FolderBusyError, ResultsStore, check_ours, folder_lock
from metawalker.report import analysis, beyond, paper, plots
from metawalker.report.against import AgainstSettings, against_baseline
from metawalker.report.stats import Interval, wilson_interval
from metawalker.task.spec import Outcome

BEST_PER_PROBLEM = 3

SECTION_TITLES = {
    "learning_speed": "Learning speed",
    "ranking": "Ranking",
    "performance": "Speed and cost of transport",
}
"""Sub-headings of the sections that follow another one in an experiment's part of the report."""


def _config_path(exp: dict[str, Any]) -> str:
    """Where an experiment's file was (results folders written before paths were kept: configs/)."""
    return exp.get("path") or f"configs/{exp['file']}"


def _f(x: Any, fmt: str = ".3f") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not np.isfinite(x):
        return "-"
    return format(x, fmt)


def _ci(ci: list[float] | None, fmt: str = ".3f") -> str:
    """``[low, high]`` of a 95 % interval, or nothing."""
    return "" if ci is None else f"[{format(ci[0], fmt)}, {format(ci[1], fmt)}]"


def _pct(x: float | None) -> str:
    """A relative change in percent with its sign, or "-"."""
    return _f(None if x is None else 100 * x, "+.1f")


def _pct_ci(interval: Interval) -> str:
    """``est [low, high]`` of a relative change, in percent."""
    return f"{100 * interval.estimate:+.1f} [{100 * interval.low:+.1f}, {100 * interval.high:+.1f}]"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _by_problem(runs: list[analysis.Run]) -> dict[str, list[analysis.Run]]:
    groups: dict[str, list[analysis.Run]] = defaultdict(list)
    for r in runs:
        groups[r.problem].append(r)
    return dict(groups)


class _Report:
    def __init__(self, out: Path) -> None:
        self.out = out
        self.dir = out / "report"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.parts: list[str] = []
        self.results: dict[str, Any] = {}
        self.experiment = ""
        self.verdict_floors = 0
        self._figures: set[str] = set()

    def figure_path(self, stem: str) -> Path:
        """``stem.png`` in the report folder; ``stem_EXPERIMENT.png`` when an earlier
        experiment of the folder already drew one of that name (two ablations of one kind)."""
        name = stem if stem not in self._figures else f"{stem}_{self.experiment}"
        self._figures.add(name)
        return self.dir / f"{name}.png"

    def put(self, key: str, value: Any, top: bool | None = None) -> None:
        """Keep ``value`` for ``results.json`` under the current experiment's name, and at the top
        level under ``key`` when ``top`` (by default: for the first experiment with that section)."""
        self.results.setdefault("experiments", {}).setdefault(self.experiment, {})[key] = value
        if top or (top is None and key not in self.results):
            self.results[key] = value

    def add(self, text: str) -> None:
        self.parts.append(text.rstrip() + "\n")

    def figure(self, path: Path, caption: str) -> None:
        self.add(f"![{caption}]({path.name})\n\n*{caption}*")


def _learning_curves(rep: _Report, name: str, runs: list[analysis.Run]) -> None:
    groups = _by_problem(runs)
    rep.figure(
        plots.learning_curves(
            groups,
            "footsteps",
            rep.dir / f"{name}_footsteps.png",
            ylabel="test-run footsteps",
            title="Footsteps in the test runs",
        ),
        "Test-run footsteps against learning time: mean over seeds (line), 25-75 % of the seeds "
        "(band). The paper's Fig. 5 averages 50 seeds per problem.",
    )
    rep.figure(
        plots.learning_curves(
            groups,
            "hip_speed_mps",
            rep.dir / f"{name}_speed.png",
            walking_only=True,
            ylabel="hip speed (m/s)",
            title="Hip speed of 16-footstep test runs",
            paper_lines={k: v[0] for k, v in paper.TABLE_II.items()},
        ),
        "Average hip speed of the test runs that walked 16 footsteps (mean over the seeds walking "
        "at that time); dotted: the paper's Table II average for the problem.",
    )
    rep.figure(
        plots.learning_curves(
            groups,
            "cost_of_transport",
            rep.dir / f"{name}_cot.png",
            walking_only=True,
            ylabel="cost of transport",
            title="Cost of transport of 16-footstep test runs",
            paper_lines={k: v[2] for k, v in paper.TABLE_II.items()},
        ),
        "Specific cost of transport of the walking test runs; dotted: the paper's Table II average.",
    )


def _table2(rep: _Report, runs: list[analysis.Run]) -> None:
    rows, data = [], {}
    for problem, group in _by_problem(runs).items():
        t = analysis.table2_row(group)
        data[problem] = t
        p = paper.TABLE_II.get(problem, (None,) * 4)
        rows.append(
            [
                paper.PROBLEM_TITLES.get(problem, problem),
                f"{t['converged']}/{t['seeds']} {_ci(t['converged_ci'], '.2f')}",
                f"{_f(t['avg_speed'])} {_ci(t['avg_speed_ci'])} ({_f(p[0])})",
                f"{_f(t['max_speed'])} ({_f(p[1])})",
                f"{_f(t['avg_cot'])} {_ci(t['avg_cot_ci'])} ({_f(p[2])})",
                f"{_f(t['min_cot'])} ({_f(p[3])})",
                f"{_f(t['avg_cot_positive'])} / {_f(t['min_cot_positive'])}",
            ]
        )
    # Several experiments may show Table II; the top level keeps the one with the most seeds.
    best = rep.results.get("table2", {})
    rep.put(
        "table2", data, top=sum(t["seeds"] for t in data.values()) >= sum(t["seeds"] for t in best.values())
    )
    rep.add(
        _table(
            [
                "optimization on",
                "converged / seeds",
                "avg speed [m/s] (paper)",
                "max speed [m/s] (paper)",
                "avg CoT (paper)",
                "min CoT (paper)",
                "positive-work CoT avg / min",
            ],
            rows,
        )
    )
    rep.add(
        "A run has *converged* when its final test run walks 16 footsteps; its speed and cost of "
        "transport are the means over its 16-footstep test runs in the last quarter of its learning "
        "time; brackets: 95 % intervals (Wilson for the converged share, a seeded bootstrap over the "
        f"converged runs for the averages). The paper: {paper.SEEDS} seeds per problem; "
        f"{paper.COT_FAILURES}. CoT is motor work "
        "(the integral of |torque x hip angular velocity|: a motor that pays for braking too) over m g d; "
        "the positive-work CoT counts positive work only, the mechanical CoT that Collins et al. (Science "
        "2005) report for the Delft and Cornell bipeds (about 0.08 and 0.055). The paper says 'motor "
        "energy used' without saying which of the two it is."
    )


def _learning_speed(rep: _Report, runs: list[analysis.Run]) -> None:
    rows, data = [], {}
    for problem, group in _by_problem(runs).items():
        s = analysis.learning_speed(group)
        data[problem] = s
        rows.append(
            [
                paper.PROBLEM_TITLES.get(problem, problem),
                f"{s['walked']}/{s['runs']}",
                _f(s.get("median"), ".1f"),
                f"{_f(s.get('q1'), '.1f')} - {_f(s.get('q3'), '.1f')}",
                f"{_f(s.get('min'), '.1f')} - {_f(s.get('max'), '.1f')}",
                str(s.get("under_3", 0)),
                str(s.get("under_30", 0)),
                str(s["failures"]),
            ]
        )
    rep.put("learning_speed", data)
    rep.add(
        _table(
            [
                "problem",
                "walked",
                "median [min]",
                "quartiles [min]",
                "range [min]",
                "< 3 min",
                "< 30 min",
                "never walked",
            ],
            rows,
        )
    )
    rep.add(
        f"Simulated learning minutes to the first 16-footstep test run. The paper: {paper.LEARNING_SPEED}."
    )


def _ranking(rep: _Report, runs: list[analysis.Run], exp: dict[str, Any]) -> None:
    best_root = rep.out / "best"
    data = {}
    for problem, group in _by_problem(runs).items():
        ranked = analysis.ranking(group)
        data[problem] = ranked
        key = analysis.OBJECTIVES[problem][0]
        rows = [
            [
                str(r["rank"]),
                str(r["seed"]),
                r["run_id"],
                _f(r["speed"]),
                _f(r["cot"]),
                _f(r["return"], ".1f"),
            ]
            for r in ranked[:5]
        ]
        rep.add(
            f"**{paper.PROBLEM_TITLES.get(problem, problem)}**, ranked on {key} "
            f"({len(ranked)} converged walkers; top 5):\n"
        )
        rep.add(_table(["rank", "seed", "run", "speed [m/s]", "CoT", "return"], rows))
        if problem not in analysis.OBJECTIVES:  # a name from task.json; never a path
            continue
        folder = best_root / problem
        folder.mkdir(parents=True, exist_ok=True)
        for old in folder.glob("rank*-seed*.npz"):  # only what an earlier report wrote here
            old.unlink()
        for r in ranked[:BEST_PER_PROBLEM]:
            src = rep.out / "runs" / r["run_id"] / "policy.npz"
            if src.is_file():
                shutil.copyfile(src, folder / f"rank{r['rank']}-seed{r['seed']}.npz")
        write_json_atomic(folder / "ranking.json", ranked)
    rep.put("ranking", {p: [r["run_id"] for r in v[:BEST_PER_PROBLEM]] for p, v in data.items()})
    rep.add(
        f"The best {BEST_PER_PROBLEM} walkers of each problem are copied to `best/<problem>/` "
        "(policy files, with `ranking.json`): the candidates to download into the robot. Run one "
        "with `metawalker simulate --controller best/<problem>/rank1-seedN.npz --animate walk.gif`."
    )
    _download_candidates(rep, runs, exp)


def _half_width(n: int) -> float:
    """Half the width of the 95 % Wilson interval of a success rate of one half in ``n`` trials."""
    ci = wilson_interval(n // 2, n)
    return 0.0 if ci is None else (ci.high - ci.low) / 2


def _long_walk(row: dict[str, Any]) -> str:
    """A candidate's long walk for the table: its footsteps, and what stopped it if something did."""
    if "long_walk_all" not in row:
        return "-"
    steps = f"{row['long_walk_footsteps']} footsteps"
    if row["long_walk_all"]:
        return steps
    how = {Outcome.FELL.value: "fell", Outcome.BLEW_UP.value: "simulation failed"}.get(
        row.get("long_walk_ended_by"), "stopped walking"
    )
    return f"{how} after {steps}, {row['long_walk_time_s']:.1f} s"


def _download_candidates(rep: _Report, runs: list[analysis.Run], exp: dict[str, Any]) -> None:
    top, settings = candidate_settings(exp.get("experiment", {}))
    if top == 0:
        return
    rep.add("\n### Download candidates\n")
    rows, data, missing = [], {}, 0
    for problem, ranked in analysis.candidates(runs, top).items():
        evaluations = [cached_candidate(rep.out, r["run_id"], settings) for r in ranked]
        order = analysis.download_order(ranked, evaluations)
        data[problem] = order
        missing += sum(ev is None for ev in evaluations)
        for r in order["rows"]:
            ci = r.get("mix_success_ci")
            rows.append(
                [
                    paper.PROBLEM_TITLES.get(problem, problem),
                    _f(r["download_rank"], "d"),
                    str(r["nominal_rank"]),
                    str(r["seed"]),
                    r["run_id"],
                    f"{r['mix_successes']}/{r['mix_episodes']} {_ci(ci, '.2f')}"
                    if "mix_success" in r
                    else "-",
                    f"{_f(r['speed'])} / {_f(r.get('mix_speed'))}",
                    f"{_f(r['cot'])} / {_f(r.get('mix_cot'))}",
                    _long_walk(r),
                ]
            )
        if problem in analysis.OBJECTIVES and order["complete"]:
            write_json_atomic(rep.out / "best" / problem / "download_candidates.json", order)
    rep.put("download_candidates", data)
    if not rows:
        rep.add("No converged walkers to test yet.")
        return
    rep.add(
        _table(
            [
                "problem",
                "download rank",
                "nominal rank",
                "seed",
                "run",
                "walks under the mix [95 %]",
                "speed [m/s] nominal / mix",
                "CoT nominal / mix",
                "long walk",
            ],
            rows,
        )
    )
    ordered = {p: d for p, d in data.items() if d["kendall_tau"] is not None}
    agree = sum(bool(d["nominal_first_is_best"]) for d in ordered.values())
    taus = ", ".join(f"{paper.PROBLEM_TITLES.get(p, p)} {d['kendall_tau']:+.2f}" for p, d in ordered.items())
    text = (
        f"The best {top} walkers of each problem on the nominal ranking, each run greedily on the same "
        f"{settings.episodes} robots drawn from the transfer mix (seed {settings.seed}: every perturbation "
        "of `metawalker transfer` at once, see docs/experiments.md), ranked by how often they walk 16 "
        "footsteps there; speed and CoT under the mix are the means over the walks that succeeded. "
        f"Each also walks the nominal robot for {settings.long_walk_s:g} s with no footstep limit "
        "(long walk: its footsteps, or when it fell); one that falls there is ranked after all that "
        "keep walking. "
    )
    if ordered:
        text += (
            f"The nominal first is also the most likely to walk under the mix in {agree} of {len(ordered)} "
            f"problems; Kendall's tau-b between the nominal order and the success under the mix: {taus} "
            f"(+1: the same order, -1: reversed). With {settings.episodes} episodes a success rate is known "
            f"to about +-{_half_width(settings.episodes):.2f}, so only large differences order the "
            "candidates."
        )
    elif not missing:
        text += "With one candidate per problem there are no two rankings to compare."
    if missing:
        text += f" {missing} candidate(s) not evaluated yet: `metawalker report DIR` evaluates them."
    rep.add(text)


def _robustness(rep: _Report, runs: list[analysis.Run], exp: dict[str, Any]) -> None:
    floors = verdict_floors_of(exp, rep.verdict_floors)
    retests = {}
    if floors:
        for r in runs:
            if r.evaluation is not None and (kept := kept_outcomes(rep.out, r.run_id, floors)) is not None:
                retests[r.run_id] = kept
    rob = analysis.robustness(runs, retests)
    rep.put("robustness", rob)
    if not rob["rows"]:
        rep.add("No finished robustness runs yet.")
        return
    rep.figure(
        plots.robustness_plot(rob, rep.figure_path("robustness")),
        "Success rate (16 footsteps) on fixed random tile floors: learned walkers, each having "
        "learned on floors of that height, against Meta's PD controller on the same floors.",
    )
    on_more = floors > 0
    rows = []
    for r in rob["rows"]:
        row = [
            _f(r["height_cm"], "g"),
            f"{r['learned_walked']}/{r['learned_runs']}",
            f"{_f(r['learned_mean'], '.2f')} {_ci(r.get('learned_mean_ci'), '.2f')}",
            _f(r["learned_best"], ".2f"),
            f"{_f(r['pd'], '.2f')} {_ci(r.get('pd_ci'), '.2f')}",
        ]
        if on_more:
            v = r["verdict_floors"]
            row += (
                ["not tested (see the warnings of metawalker report)"] * 3
                if v is None
                else [
                    f"{_f(v['learned_mean'], '.3f')} {_ci(v['learned_mean_ci'], '.3f')}",
                    f"{_f(v['pd'], '.3f')} {_ci(v['pd_ci'], '.3f')}",
                    f"{_f(v['learned_minus_pd'], '+.3f')} {_ci(v['learned_minus_pd_ci'], '+.3f')}",
                ]
            )
        rows.append([*row, r["versus_pd"]])
    eval_floors = max(r["floors"] for r in rob["rows"])
    header = [
        "max tile height [cm]",
        "learned to walk",
        f"learned: mean success, {eval_floors} floors",
        "learned: best seed",
        f"PD: success, {eval_floors} floors",
    ]
    if on_more:
        header += [
            f"learned, {floors} floors",
            f"PD, {floors} floors",
            f"learned - PD, {floors} floors",
        ]
    rep.add(_table([*header, "learned against PD"], rows))
    judged = (
        f"Learned against PD: judged on the {floors} verdict floors where they were tested (the "
        f"experiment's own {eval_floors} come first and repeat the runs' outcomes; the learned mean's "
        f"interval there resamples seeds and floors), else on the {eval_floors}: better or worse when the "
        "two intervals do not overlap"
        if on_more
        else "Learned against PD: better or worse when the two intervals do not overlap"
    )
    rep.add(
        "Brackets: 95 % intervals (a bootstrap over the learned seeds; Wilson over the PD's floors). "
        f"{judged}, undecided with fewer than {analysis.MIN_VERDICT_N} learned seeds. "
        + (
            "Learned - PD, paired on the floors, is the sharper test, given beside the verdict: its "
            "interval can exclude 0 where the two intervals overlap. "
            if on_more
            else ""
        )
        + f"Largest height coped with (success rate >= {rob['threshold']:.0%}): learned "
        f"{_f(rob['learned_copes_cm'], 'g')} cm, PD {_f(rob['pd_copes_cm'], 'g')} cm. The paper: learning "
        f"copes up to {paper.ROBUSTNESS_CM:g} cm, slightly better than the real robot with its PD controller."
    )


def _ramp(rep: _Report, exp: dict[str, Any], runs: list[analysis.Run]) -> None:
    change = float(exp["experiment"]["flat_minutes"])
    groups: dict[float, list[analysis.Run]] = defaultdict(list)
    for r in runs:
        slope = float(r.config["terrain_changes"][0]["terrain"].split(":")[1])
        groups[slope].append(r)
    if not groups:
        rep.add("No finished ramp runs yet.")
        return
    rep.figure(
        plots.ramp_plot(dict(groups), change, rep.figure_path("ramp")),
        "Learning curves through the appearance of the ramp (dashed line): mean and 25-75 % band.",
    )
    rows, data = [], {}
    for slope in sorted(groups):
        ad = [analysis.adaptivity(r, change) for r in groups[slope]]
        data[slope] = ad
        walked = [a for a in ad if a["walked_before"]]
        rec = [a["recovery_min"] for a in walked if a["recovery_min"] is not None]
        dropped = [
            a
            for a in walked
            if a["after_min_footsteps"] is not None and a["after_min_footsteps"] < a["before_footsteps"]
        ]
        rows.append(
            [
                f"{slope:+g}",
                f"{len(walked)}/{len(ad)}",
                _f(np.mean([a["before_footsteps"] for a in walked]) if walked else None, ".1f"),
                _f(np.mean([a["after_min_footsteps"] for a in walked]) if walked else None, ".1f"),
                f"{len(dropped)}/{len(walked)}",
                _f(float(np.median(rec)) if rec else None, ".1f"),
                f"{len(rec)}/{len(walked)}",
            ]
        )
    rep.put("ramp", {str(k): v for k, v in data.items()})
    rep.add(
        _table(
            [
                "slope [deg]",
                "walking before",
                "footsteps before",
                "lowest after",
                "dropped",
                "median recovery [min]",
                "recovered",
            ],
            rows,
        )
    )
    rep.add(
        "Before: mean test-run footsteps over the 5 minutes before the ramp appears; lowest after: the "
        "lowest in the 5 minutes after; recovery: learning minutes from the change to the first test "
        "run back at the level before (0 when there was no drop). Only runs that walked before the "
        "change are counted."
    )


def _convergence(rep: _Report, runs: list[analysis.Run]) -> None:
    if not runs:
        rep.add("No finished long runs yet.")
        return
    rep.figure(
        plots.convergence_plot(runs, rep.figure_path("convergence")),
        "Long learning runs: every test run (dots), footsteps smoothed over 15 tests (line).",
    )
    rows, data = [], {}
    for r in runs:
        c = analysis.convergence(r)
        data[r.run_id] = c
        for k, q in enumerate(c["quarters"]):
            rows.append(
                [
                    paper.PROBLEM_TITLES.get(r.problem, r.problem),
                    f"Q{k + 1}",
                    f"{q['from_min'] / 60:.1f}-{q['to_min'] / 60:.1f} h",
                    _f(q["walking_fraction"], ".2f"),
                    _f(q["speed"]),
                    _f(q["cot"]),
                    _f(q["step_m"]),
                ]
            )
    rep.put("convergence", data)
    summary = analysis.drift_summary(data.values())
    rep.put(
        "drift_summary",
        {
            problem: {
                "n": v["n"],
                "speed": [v["speed"].estimate, v["speed"].low, v["speed"].high],
                "cot": [v["cot"].estimate, v["cot"].low, v["cot"].high],
                "step": None if v["step"] is None else [v["step"].estimate, v["step"].low, v["step"].high],
                "verdict": v["verdict"],
            }
            for problem, v in summary.items()
        },
    )
    rep.add(
        _table(
            ["problem", "quarter", "time", "walking test runs", "speed [m/s]", "CoT", "m per footstep"],
            rows,
        )
    )
    drift_rows = []
    for r in runs:
        c = data[r.run_id]
        if "drift" not in c:
            continue
        h, last, d = c["one_hour"], c["quarters"][-1], c["drift"]
        verdict = {True: "no drift", False: "drifts", None: "undecided"}[d["within_tolerance"]]
        drift_rows.append(
            [
                f"{paper.PROBLEM_TITLES.get(r.problem, r.problem)} (seed {r.config.get('seed', '-')})",
                f"{_f(h['speed'])} / {_f(h['cot'])}",
                f"{_f(last['speed'])} / {_f(last['cot'])}",
                _pct(d["speed"]),
                _pct(d["cot"]),
                _pct(d["step"]),
                verdict,
            ]
        )
    if drift_rows:
        lo, hi = analysis.ONE_HOUR_WINDOW_MIN
        rep.add(
            f"Drift: the last quarter's walking test runs against those of minutes {lo:g}-{hi:g} "
            f"(the end of a Table II run); no drift when speed and CoT stay within "
            f"{100 * analysis.DRIFT_TOLERANCE:g} %."
        )
        rep.add(
            _table(
                [
                    "problem",
                    "1 h speed / CoT",
                    "last quarter speed / CoT",
                    "speed [%]",
                    "CoT [%]",
                    "distance per footstep [%]",
                    "verdict",
                ],
                drift_rows,
            )
        )
    if any(v["n"] > 1 for v in summary.values()):
        rep.add("Drift over the seeds of each problem: mean relative change [95 % bootstrap interval].")
        rep.add(
            _table(
                ["problem", "seeds", "speed [%]", "CoT [%]", "distance per footstep [%]", "verdict"],
                [
                    [
                        paper.PROBLEM_TITLES.get(problem, problem),
                        str(v["n"]),
                        _pct_ci(v["speed"]),
                        _pct_ci(v["cot"]),
                        "-" if v["step"] is None else _pct_ci(v["step"]),
                        v["verdict"],
                    ]
                    for problem, v in summary.items()
                ],
            )
        )
    rep.add(f"The paper: runs of {paper.CONVERGENCE_HOURS:g} simulated hours showed no performance drop.")


def _gains(g: PDGains) -> str:
    """A PD's name in the report's tables."""
    name = "Meta's PD" if g == META_PD else "PD"
    return f"{name} (Kp {g.kp_nm_per_rad:g}, Kd {g.kd_nms_per_rad:g}, {g.reference_rad:g} rad)"


def _est_ci(triple: list[float], fmt: str = ".3f") -> str:
    """``est [low, high]`` of an (estimate, low, high) triple."""
    return f"{format(triple[0], fmt)} {_ci(triple[1:], fmt)}"


def _footsteps(x: float) -> str:
    """Footsteps to a fall for a table: three figures, or "no fall"."""
    if not np.isfinite(x):
        return "no fall"
    return f"{x:.0f}" if x >= 100 else f"{x:.1f}"


def _success_table(rep: _Report, study: beyond.Study) -> None:
    s, rows = study.settings, study.rows
    pds = s.all_pds
    seeds = rows[0]["seeds"]
    table = []
    for r in rows:
        per_seed = r["learned_per_seed"]
        cells = [
            _f(r["height_cm"], "g"),
            _est_ci(r["learned"]),
            f"{min(per_seed):.3f}-{max(per_seed):.3f}",
        ]
        cells += [_est_ci(r[pd_key(g)]) for g in pds]
        for g in pds:
            d = r[f"learned_minus_{pd_key(g)}"]
            cells.append(f"{_est_ci(d, '+.3f')}: {beyond.paired_verdict(d, seeds)}")
        table.append(cells)
    header = [
        "tile height [cm]",
        f"learned: mean success, {seeds} seeds x {s.floors} floors",
        "learned: per seed",
        *(f"{_gains(g)}, {s.floors} floors" for g in pds),
        *(f"learned - {_gains(g)}, paired" for g in pds),
    ]
    lag = f", every controller with a motor lag of {s.motor_lag_ms:g} ms" if s.motor_lag_ms else ""
    if lag:
        rep.add(f"With the actuator's lag: every controller walks with a motor lag of {s.motor_lag_ms:g} ms.")
    rep.add(_table(header, table))
    rep.figure(
        plots.heights_plot(
            rows,
            {"learned": f"{rep.experiment} ({seeds} seeds)"} | {pd_key(g): _gains(g) for g in pds},
            rep.figure_path("beyond_heights" + (f"_lag{s.motor_lag_ms:g}ms" if s.motor_lag_ms else "")),
        ),
        f"Success (16 footsteps) against tile height on the first {s.floors} evaluation floors of seed "
        f"{s.eval_seed}{lag}: the learned walkers (mean over seeds) and the PDs on the same floors, 95 % "
        "intervals.",
    )


def _first_passage_table(rep: _Report, study: beyond.Study) -> None:
    s, rows = study.settings, study.rows
    seeds = rows[0]["seeds"]
    table = []
    for r in rows:
        table.append(
            [
                _f(r["height_cm"], "g"),
                f"learned, {seeds} seeds",
                f"{_footsteps(r['learned_mfpt'][0])} "
                f"[{_footsteps(r['learned_mfpt'][1])}, {_footsteps(r['learned_mfpt'][2])}]",
                _est_ci(r["learned"]),
                "-",
            ]
        )
        for g in s.all_pds:
            m = r[f"{pd_key(g)}_mfpt"]
            table.append(
                [
                    _f(r["height_cm"], "g"),
                    _gains(g),
                    f"{_footsteps(m[0])} [{_footsteps(m[1])}, {_footsteps(m[2])}]",
                    _est_ci(r[pd_key(g)]),
                    beyond.intervals_verdict(r["learned_mfpt"], m, seeds),
                ]
            )
    rep.add(
        f"\nBeyond 16 footsteps: footsteps to a fall on the first {s.floors} evaluation floors of seed "
        f"{s.eval_seed}, walks capped at {s.cap} footsteps"
        + (f", every controller with a motor lag of {s.motor_lag_ms:g} ms" if s.motor_lag_ms else "")
        + ":\n"
    )
    rep.add(
        _table(
            [
                "tile height [cm]",
                "controller",
                f"footsteps to a fall [95 %], {s.floors} floors",
                f"success at {SUCCESS_AT} footsteps [95 %]",
                "learned against it",
            ],
            table,
        )
    )
    rep.add(
        "Footsteps to a fall: the footsteps walked over the falls, every walk counted and the capped ones "
        "censored (the maximum-likelihood mean of a constant fall rate per footstep, which extrapolates "
        "past the cap), with a bootstrap over seeds and floors (over floors for a PD). Learned against it: "
        "better or worse when the two intervals do not overlap, undecided with fewer than "
        f"{analysis.MIN_VERDICT_N} learned seeds."
    )


def _command(s: HeightsSettings, heights: list[float]) -> str:
    """The ``metawalker report`` options that walk a study's ``heights``."""
    text = f"--heights {' '.join(f'{h:g}' for h in heights)} --floors {s.floors}"
    if s.eval_seed != 1000:
        text += f" --eval-seed {s.eval_seed}"
    text += "".join(f" --pd {g.kp_nm_per_rad:g},{g.kd_nms_per_rad:g},{g.reference_rad:g}" for g in s.pds)
    if s.cap != SUCCESS_AT:
        text += f" --max-footsteps {s.cap}"
    if s.motor_lag_ms:
        text += f" --motor-lag-ms {s.motor_lag_ms:g}"
    return text


def _beyond(rep: _Report, manifest: dict[str, Any], corrupt: dict[str, list[str]]) -> None:
    """The heights studies of the experiments beyond the paper (:mod:`metawalker.report.beyond`)."""
    parts = []
    for exp in beyond.beyond_experiments(manifest["experiments"]):
        walkers = beyond.learned_walkers(rep.out, exp, corrupt)
        studies = beyond.kept_studies(rep.out, exp["name"], walkers) if walkers else []
        if studies:
            parts.append((exp, studies))
    if not parts:
        return
    rep.add("\n## Beyond the paper\n")
    rep.add(
        "The robustness experiments whose runs learn with a preset (their file's `[run] preset`; the "
        "paper's learner has none), at tile heights other than they learned on: each finished learned "
        "walker walks greedily on the first N evaluation floors of a seed at every height of a study, "
        "beside Meta's PD with its default gains and with other gains, on the same floors. `metawalker "
        "report DIR --heights H [H ...] [--floors N] [--pd KP,KD,REF ...] [--max-footsteps C] "
        "[--motor-lag-ms L]` walks what a study misses and keeps it in "
        "`heights-floors<N>-seed<S>[-cap<C>][-lag<L>ms]/` (with a lag every controller walks with it); "
        "every study kept there is shown. Brackets: 95 % intervals (a bootstrap over the learned seeds "
        "and the floors for the learned mean; Wilson over the floors for a PD; the same bootstrap, "
        "paired on the floors, for learned - PD). Learned - PD: better or worse when its interval "
        "excludes 0, level "
        f"when it holds 0, undecided with fewer than {analysis.MIN_VERDICT_N} learned seeds: a preset "
        "beats a PD only where it is better."
    )
    for exp, studies in parts:
        rep.experiment = exp["name"]
        learned_on = (exp.get("experiment") or {}).get("heights_cm") or []
        on = f", learned on {', '.join(f'{h:g}' for h in learned_on)} cm tiles" if learned_on else ""
        rep.add(f"\n### {exp['name']}: preset `{exp['run']['preset']}`{on}\n")
        kept = []
        for study in studies:
            s = study.settings
            if study.rows:
                (_success_table if s.cap == SUCCESS_AT else _first_passage_table)(rep, study)
            if study.missing:
                rep.add(
                    f"Not walked yet at {', '.join(f'{h:g}' for h in study.missing)} cm in "
                    f"`{s.folder(rep.out).name}/` (some controller's outcomes are missing): `metawalker "
                    f"report DIR {_command(s, study.missing)}` walks them."
                )
            kept.append(
                {
                    "floors": s.floors,
                    "eval_seed": s.eval_seed,
                    "max_footsteps": s.cap,
                    "pds": [pd_key(g) for g in s.all_pds],
                    "rows": study.rows,
                    "missing_heights_cm": study.missing,
                }
                | ({"motor_lag_ms": s.motor_lag_ms} if s.motor_lag_ms else {})
            )
        rep.put("beyond_heights", kept)


def _against(rep: _Report, tables: dict[str, list[dict[str, Any]]], settings: AgainstSettings) -> None:
    """The "Against the baseline" section (:mod:`metawalker.report.against`)."""
    base = settings.baseline
    rep.add(f"\n## Against the baseline: {base}\n")
    rep.results["against_baseline"] = {"baseline": base, **tables}
    rep.add(
        f"Each experiment set against `{base}`, paired over the seeds both have: a difference whose 95 % "
        "interval excludes 0 is one the seeds agree on, even where the two experiments' own intervals "
        "overlap."
    )

    def paired(row: dict[str, Any], show: Callable[[list[float]], str]) -> str:
        """A row's difference from the baseline's, shown by ``show``, or why there is none."""
        if row["experiment"] == base:
            return "(the baseline)"
        if "not_paired" in row:
            return f"not paired: {row['not_paired']}"
        if row.get("against_baseline") is None:
            return "no seeds in common"
        return f"{show(row['against_baseline'])} ({_seeds(row['paired_seeds'])})"

    if "learning_speed" in tables:
        rep.add("\n### Minutes to the first walk\n")
        rep.add(
            _table(
                [
                    "experiment",
                    "problem",
                    "walked",
                    "median minutes [95 %]",
                    f"minus {base}'s",
                    "first / later",
                ],
                [
                    [
                        r["experiment"],
                        r["problem"],
                        f"{r['walked']}/{r['seeds']}",
                        _est_ci(r["median"], ".1f") if r["median"] else "-",
                        paired(r, lambda t: _est_ci(t, "+.1f")),
                        f"{r['walked_first']} / {r['walked_later']}" if "walked_first" in r else "-",
                    ]
                    for r in tables["learning_speed"]
                ],
            )
        )
        rep.add(
            "The median over all seeds, a seed that never walked counting as its run's length (a lower "
            "bound of its time); first / later: the paired seeds in which the experiment walked first "
            "(or walked where the baseline never did) and later."
        )
    if "windows" in tables:
        (a_lo, a_hi), (b_lo, b_hi) = settings.windows
        rep.add(f"\n### Over learning time: minutes {a_lo:g}-{a_hi:g} and {b_lo:g}-{b_hi:g}\n")
        rep.add(
            _table(
                [
                    "experiment",
                    "problem",
                    "measure",
                    "walk in both",
                    "first",
                    "second",
                    "change [95 %]",
                    f"change minus {base}'s, points",
                ],
                [
                    [
                        r["experiment"],
                        r["problem"],
                        r["measure"],
                        f"{r['seeds']}/{r['runs']}",
                        _f(r["first"], ".4g"),
                        _f(r["second"], ".4g"),
                        _pct_triple(r["change"]),
                        paired(r, _pct_triple),
                    ]
                    for r in tables["windows"]
                ],
            )
        )
        rep.add(
            "The walking test runs' means in each window, over the seeds that walk in both; the change is "
            "relative (per cent), and set against the baseline's change in percentage points."
        )
    if "robustness" in tables:
        rep.add("\n### Success on tile floors\n")
        rep.add(
            _table(
                [
                    "experiment",
                    "max tile height [cm]",
                    "floors",
                    "seeds x floors",
                    "mean success [95 %]",
                    f"minus {base}'s",
                ],
                [
                    [
                        r["experiment"],
                        _f(r["height_cm"], "g"),
                        "the runs' own" if r["judged_on"] == "own" else "verdict",
                        f"{r['seeds']} x {r['floors']}",
                        _est_ci(r["learned"]) if r["learned"] else "-",
                        paired(r, lambda t: _est_ci(t, "+.3f")),
                    ]
                    for r in tables["robustness"]
                ],
            )
        )
        rep.add(
            "On the runs' own evaluation floors, and on the experiment's verdict floors where the folder "
            "keeps every walker's outcomes there (`metawalker report DIR --verdict-floors N` tests every "
            "walker on N); a difference is over the floors both were tested on. The intervals resample "
            "the seeds (on verdict floors the seeds and the floors)."
        )


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _pct_triple(t: list[float] | None) -> str:
    if t is None:
        return "-"
    return f"{100 * t[0]:+.1f} [{100 * t[1]:+.1f}, {100 * t[2]:+.1f}]"


def versions() -> dict[str, str]:
    """Software versions and machine behind the report."""
    from metawalker.sim.machine import machine_info

    info = machine_info()
    return {
        "metawalker": __version__,
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "matplotlib": matplotlib.__version__,
        "platform": platform.platform(),
        "cpu": str(info["cpu"]),
        "cores": str(info["cores"]),
    }


def check_runs(store: ResultsStore, notify: Callable[[str], None] | None = None) -> dict[str, list[str]]:
    """Verify every finished run; move the corrupt ones to ``quarantine/`` if no sweep holds the folder.

    Returns the corrupt runs with their problems (each names its file); ``notify`` is
    told of each in one line (which run, why, where it went).
    """
    corrupt = store.verify_all()
    if not corrupt:
        return corrupt
    try:
        with folder_lock(store.root):
            for run_id, problems in corrupt.items():
                moved = store.quarantine(run_id, problems)
                if notify is not None:
                    where = moved.relative_to(store.root)
                    notify(f"run {run_id} is corrupt ({'; '.join(problems)}): moved to {where}/")
    except FolderBusyError:
        if notify is not None:  # a live sweep owns the folder: it quarantines them when it next starts
            for run_id, problems in corrupt.items():
                notify(f"run {run_id} is corrupt ({'; '.join(problems)}): counted as missing")
    return corrupt


def build_report(
    out: str | Path,
    notify: Callable[[str], None] | None = None,
    *,
    verdict_floors: int = 0,
    against: AgainstSettings | None = None,
) -> Path:
    """Write ``report/report.md`` (and figures, ``best/``) for the results folder ``out``.

    :param notify: told, one line each, of the corrupt runs found (and quarantined).
    :param verdict_floors: judge every robustness experiment on this many floors where the folder
        keeps its walkers' outcomes there (0: each experiment's own ``verdict_floors``).
    :param against: the experiments against a baseline (:mod:`metawalker.report.against`).
    """
    out = Path(out)
    if not out.is_dir():
        raise FileNotFoundError(
            f"{out} does not exist or is not a folder: give the results folder of a 'metawalker "
            "reproduce' or 'metawalker sweep'"
        )
    check_ours(out / "report" / "report.md", "report/report.md")
    check_ours(out / "report" / "results.json", "report/results.json")
    manifest_path = out / "manifest.json"
    if not manifest_path.is_file():
        raise FileNotFoundError(
            f"{out} has no manifest.json: run 'metawalker reproduce' or 'metawalker sweep' into it first"
        )
    manifest = read_json(manifest_path)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("experiments"), list):
        raise ValueError(
            f"{manifest_path}: not a metawalker manifest (expected an object with 'experiments')"
        )
    store = ResultsStore(out)
    corrupt = check_runs(store, notify)
    tables = None
    if against is not None:
        tables = against_baseline(
            out,
            manifest,
            against,
            corrupt,
            {e["name"]: verdict_floors_of(e, verdict_floors) for e in manifest["experiments"]},
        )
    rep = _Report(out)
    rep.verdict_floors = verdict_floors
    rep.add(f"# metawalker reproduction report ({manifest.get('mode', '?')})\n")
    rep.add(
        "Schuitema, Hobbelen, Jonker, Wisse, Karssen (2005), *Using a controller based on reinforcement "
        "learning for a passive dynamic walking robot*, reproduced on the metawalker MuJoCo model of Meta. "
        "Our numbers first, the paper's in parentheses."
    )
    sweeps = manifest.get("sweeps", [])
    if sweeps:
        wall = sum(s.get("wall_s", 0.0) for s in sweeps)
        runs_done = sum(len(s.get("finished", [])) for s in sweeps)
        sim_min = sum(s.get("simulated_minutes", 0.0) for s in sweeps)
        workers = sweeps[-1].get("workers") or 1
        rep.add(
            f"Sweeps: {runs_done} runs, {sim_min:,.0f} simulated minutes in {wall / 60:.1f} wall minutes "
            f"on {workers} worker(s) ({sweeps[-1].get('backend', 'local')} backend): "
            f"{runs_done / (wall / 3600) if wall else 0:.0f} runs per hour, "
            f"{sim_min * 60 / wall / workers if wall else 0:.0f}x real time per worker."
        )
    failures = store.failures()
    for exp in manifest["experiments"]:
        runs = analysis.load_runs(out, [r for r in exp["run_ids"] if r not in corrupt])
        missing = len(exp["run_ids"]) - len(runs)
        rep.add(f"\n## {exp['name']}: {exp['description']}\n")
        rep.add(
            f"`{_config_path(exp)}`, {len(runs)} of {len(exp['run_ids'])} runs finished"
            + (f" ({missing} missing or failed)" if missing else "")
            + "."
        )
        name = rep.experiment = exp["name"]
        sections = exp.get("sections") or REPORT_SECTIONS.get(exp["kind"], ())
        for i, section in enumerate(sections):
            if i and section in SECTION_TITLES:
                rep.add(f"\n### {SECTION_TITLES[section]}\n")
            if section == "curves":
                _learning_curves(rep, name, runs)
            elif section == "performance":
                _table2(rep, runs)
            elif section == "learning_speed":
                _learning_speed(rep, runs)
            elif section == "ranking":
                _ranking(rep, runs, exp)
            elif section == "long_runs":
                _convergence(rep, runs)
            elif section == "robustness":
                _robustness(rep, runs, exp)
            elif section == "ramp":
                _ramp(rep, exp, runs)
    verdicts = [
        {**v, "experiment": name}
        for name, results in rep.results.get("experiments", {}).items()
        for v in analysis.claims(results, paper.TABLE_II, paper.ROBUSTNESS_CM)
    ]
    rep.results["claims"] = verdicts
    if verdicts:
        rep.add("\n## The paper's claims\n")
        rep.add(
            _table(
                ["claim (the paper)", "experiment", "ours", "95 % interval", "verdict"],
                [[v["claim"], v["experiment"], _f(v["ours"]), _ci(v["ci"]), v["verdict"]] for v in verdicts],
            )
        )
        rep.add(
            "*holds*: the paper's value lies in our 95 % interval (robustness: the interval of the mean "
            "success lies above 0.5, or above the PD's interval); *fails*: it lies outside (below); "
            f"*undecided*: fewer than {analysis.MIN_VERDICT_N} runs, or (robustness) the intervals overlap."
        )
    if tables is not None:
        _against(rep, tables, against)
    _beyond(rep, manifest, corrupt)
    if corrupt:
        rep.add("\n## Corrupt runs\n")
        rep.add(
            "Finished runs whose files no longer match their `files.json` (counted as missing above; "
            "moved to `quarantine/`, so the next sweep on this folder does them again):\n"
        )
        rep.add(_table(["run", "problem"], [[k, "; ".join(v)] for k, v in sorted(corrupt.items())]))
    if failures:
        rep.add("\n## Failed runs\n")
        rep.add(_table(["run", "error"], [[k, v.get("error", "")] for k, v in sorted(failures.items())]))
    rep.add("\n## Configuration and software\n")
    rep.add(_table(["", "version"], [[k, v] for k, v in versions().items()]))
    for exp in manifest["experiments"]:
        rep.add(f"\n`{_config_path(exp)}`:\n\n```toml\n{exp['config_text'].rstrip()}\n```")
    text = "\n".join(rep.parts)
    write_text_atomic(rep.dir / "report.md", text)
    write_json_atomic(rep.dir / "results.json", rep.results)
    return rep.dir / "report.md"
