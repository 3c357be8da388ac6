"""Policy files: bit-exact round trip, version 1 still read, refusal of corrupt, truncated, foreign files."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from metawalker.cli import main
from metawalker.io import policyfile
from metawalker.io.policyfile import (
    PolicyFileError,
    _checksum,
    load_policy,
    save_policy,
)
from metawalker.learning.qlambda import QLambdaAgent, WeightInit
from metawalker.runs import LearnResult, RunConfig, learn, make_coder

V1_FIXTURE = Path(__file__).parent / "data" / "policy-v1.npz"
"""By the version-1 writer: ``RunConfig(seed=4, minutes=0.2, tiles=TileCodingConfig(table_size=1024))``."""
V1_WEIGHTS_SHA256 = "8778c6cbef66167cbeb8ce03fd72ec63e22e70eff0aafae7ebde4006b8767f71"


@pytest.fixture(scope="module")
def learned(tmp_path_factory: pytest.TempPathFactory) -> tuple[LearnResult, Path]:
    out = tmp_path_factory.mktemp("policy")
    result = learn(RunConfig(seed=9, minutes=0.5), out_dir=out)
    return result, out / "policy.npz"


@pytest.fixture(scope="module")
def policy_path(learned: tuple[LearnResult, Path]) -> Path:
    return learned[1]


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _rewrite(path: Path, dest: Path, edit_meta=None, edit_arrays=None, fix_checksum: bool = True) -> Path:
    arrays = _arrays(path)
    meta = json.loads(arrays.pop("metadata").tobytes())
    if edit_meta:
        edit_meta(meta)
    if edit_arrays:
        edit_arrays(arrays)
    if fix_checksum:
        meta["checksum"] = _checksum(meta, arrays)
    np.savez(dest, metadata=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)
    return dest


def test_round_trip(policy_path: Path, tmp_path: Path) -> None:
    policy = load_policy(policy_path)
    meta = policy.metadata
    assert meta["format"] == "metawalker-policy" and meta["format_version"] == 2
    assert meta["seed"] == 9 and meta["config"]["problem"] == "walk"
    assert "negated" in meta["symmetry"]
    assert len(policy.coder.actions) == 60
    assert policy.weights.shape == (2**20,)
    # Loading builds the same coder the learner had.
    fresh = RunConfig.from_dict(meta["config"])
    from metawalker.runs import make_coder

    ref = make_coder(fresh)
    np.testing.assert_array_equal(policy.coder.offsets, ref.offsets)
    np.testing.assert_array_equal(policy.coder.action_coords, ref.action_coords)


def test_round_trip_is_bit_exact_and_stores_only_the_changed_weights(
    learned: tuple[LearnResult, Path],
) -> None:
    result, path = learned
    policy = load_policy(path)
    assert policy.weights.dtype == np.float64
    assert np.array_equal(policy.weights.view(np.uint64), result.agent.weights.view(np.uint64))
    # The recipe rebuilds the table a fresh agent of that seed draws, bit for bit...
    config = result.config
    fresh = QLambdaAgent(make_coder(config), config.learner, config.seed).weights
    assert policy.init == WeightInit(9, 0.0, 1.0, 2**20) == result.agent.init
    assert np.array_equal(policy.init.draw(), fresh)
    # ...and the file holds exactly the weights learning moved away from it.
    with np.load(path, allow_pickle=False) as z:
        index, value = z["changed_index"], z["changed_value"]
    moved = np.flatnonzero(result.agent.weights != fresh)
    assert 0 < index.size == policy.metadata["changed_weights"] < 2**20 // 10
    np.testing.assert_array_equal(index, moved)
    np.testing.assert_array_equal(value, result.agent.weights[moved])
    assert path.stat().st_size < 12 * index.size + 8192


def test_a_reloaded_policy_saves_to_the_same_bytes(learned: tuple[LearnResult, Path], tmp_path: Path) -> None:
    result, path = learned
    policy = load_policy(path)
    again = QLambdaAgent(policy.coder, result.config.learner, 123, weights=policy.weights, init=policy.init)
    meta = policy.metadata
    save_policy(
        tmp_path / "again.npz",
        again,
        policy.config,
        learning_time_s=meta["learning_time_s"],
        learning_runs=meta["learning_runs"],
        summary=meta["summary"],
    )
    assert (tmp_path / "again.npz").read_bytes() == path.read_bytes()


def test_an_agent_given_weights_without_a_recipe_is_stored_against_its_configs_seed(
    learned: tuple[LearnResult, Path], tmp_path: Path
) -> None:
    result, path = learned
    weights = load_policy(path).weights
    agent = QLambdaAgent(result.agent.coder, result.config.learner, 0, weights=weights)
    assert agent.init is None
    for seed in (9, 10):  # the table it grew from, and another: stored exactly either way
        out = save_policy(
            tmp_path / f"s{seed}.npz",
            agent,
            result.config.to_dict() | {"seed": seed},
            learning_time_s=1.0,
            learning_runs=1,
        )
        loaded = load_policy(out)
        assert loaded.init.seed == seed and np.array_equal(loaded.weights, weights)
    assert load_policy(tmp_path / "s10.npz").metadata["changed_weights"] == 2**20


def test_a_version_1_file_still_loads_bit_for_bit() -> None:
    import hashlib

    policy = load_policy(V1_FIXTURE)
    assert policy.metadata["format_version"] == 1
    assert hashlib.sha256(policy.weights.tobytes()).hexdigest() == V1_WEIGHTS_SHA256
    assert policy.init == WeightInit(4, 0.0, 1.0, 1024)
    with np.load(V1_FIXTURE, allow_pickle=False) as z:
        assert "weights" in z.files and "changed_index" not in z.files


def test_learning_continues_from_a_version_1_file_and_writes_version_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "more"
    argv = [
        "learn",
        "--from",
        str(V1_FIXTURE),
        "--minutes",
        "0.1",
        "--seed",
        "7",
        "--out",
        str(out),
        "--quiet",
    ]
    assert main(argv) == 0
    capsys.readouterr()
    policy = load_policy(out / "policy.npz")
    assert policy.metadata["format_version"] == 2 and policy.init == WeightInit(4, 0.0, 1.0, 1024)
    assert policy.metadata["learning_runs"] > load_policy(V1_FIXTURE).metadata["learning_runs"]


def test_simulate_runs_a_policy_file(policy_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--controller", str(policy_path), "--duration", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"].startswith("learned")


def _refused(path: Path, match: str) -> None:
    with pytest.raises(PolicyFileError, match=match):
        load_policy(path)


def test_truncated_file_is_refused(policy_path: Path, tmp_path: Path) -> None:
    data = policy_path.read_bytes()
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(data[: len(data) // 2])
    _refused(bad, "corrupt or truncated")


def test_corrupt_bytes_are_refused(policy_path: Path, tmp_path: Path) -> None:
    data = bytearray(policy_path.read_bytes())
    with zipfile.ZipFile(policy_path) as z:
        info = z.getinfo("changed_value.npy")
    pos = info.header_offset + 200  # inside the compressed weights
    data[pos] ^= 0xFF
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(bytes(data))
    _refused(bad, "corrupt")


@pytest.mark.parametrize("name", ["changed_value", "changed_index"])
def test_edited_weights_fail_the_checksum(policy_path: Path, tmp_path: Path, name: str) -> None:
    def edit(arrays: dict) -> None:
        arrays[name] = arrays[name].copy()
        arrays[name][123] += 1

    bad = _rewrite(policy_path, tmp_path / "edited.npz", edit_arrays=edit, fix_checksum=False)
    _refused(bad, "checksum mismatch, the file is corrupt or was edited")


def test_edited_v1_weights_fail_the_checksum(tmp_path: Path) -> None:
    def edit(arrays: dict) -> None:
        arrays["weights"] = arrays["weights"].copy()
        arrays["weights"][123] += 1.0

    bad = _rewrite(V1_FIXTURE, tmp_path / "edited.npz", edit_arrays=edit, fix_checksum=False)
    _refused(bad, "checksum mismatch")


def test_wrong_version_is_refused(policy_path: Path, tmp_path: Path) -> None:
    bad = _rewrite(policy_path, tmp_path / "v99.npz", edit_meta=lambda m: m.update(format_version=99))
    _refused(bad, "format version 99")


def test_foreign_files_are_refused(tmp_path: Path) -> None:
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    _refused(other, "not a metawalker policy")
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    _refused(text, "corrupt or truncated")
    _refused(tmp_path / "missing.npz", "does not exist")
    meta = tmp_path / "meta.npz"
    np.savez(meta, metadata=np.frombuffer(b'{"format": "something-else"}', dtype=np.uint8))
    _refused(meta, "not a metawalker policy")


def test_pickled_content_is_never_loaded(tmp_path: Path) -> None:
    evil = tmp_path / "evil.npz"
    np.savez(evil, metadata=np.array([{"format": "metawalker-policy"}], dtype=object))
    _refused(evil, "corrupt or truncated|not valid JSON")


def test_cli_reports_bad_policy_files_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"\x00" * 100)
    for argv in (["simulate", "--controller", str(bad)], ["learn", "--from", str(bad), "--minutes", "1"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "policy" in err


def test_save_is_atomic(policy_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A save that fails half-way through writing leaves the old file whole and no partial file behind."""
    result = learn(RunConfig(seed=9, minutes=0.2))
    target = tmp_path / "p.npz"
    target.write_bytes(policy_path.read_bytes())
    real = np.savez_compressed

    def dies_half_way(file, **arrays):
        real(file, **{k: arrays[k] for k in list(arrays)[:2]})  # some bytes reach the disk...
        raise OSError("disk full")  # ...then the write fails

    monkeypatch.setattr(policyfile.np, "savez_compressed", dies_half_way)
    with pytest.raises(OSError, match="disk full"):
        save_policy(target, result.agent, result.config.to_dict(), learning_time_s=1.0, learning_runs=1)
    assert [p.name for p in tmp_path.iterdir()] == ["p.npz"]
    assert target.read_bytes() == policy_path.read_bytes()
    load_policy(target)


def test_a_file_from_before_work_measure_reads_as_learned_charging_all_motor_work() -> None:
    from metawalker.runs import RunConfig

    old = load_policy(V1_FIXTURE)
    assert "work_measure" not in old.metadata["config"]
    assert old.config["work_measure"] == "motor"
    assert RunConfig.from_dict(old.config).scheme().work_measure == "motor"
    assert RunConfig().work_measure == "positive"


@pytest.mark.parametrize(("name", "value"), [("knee_release_delay_s", 2.0), ("min_step_length_m", -0.1)])
def test_a_robot_logic_setting_out_of_range_is_refused_at_load(
    tmp_path: Path, name: str, value: float
) -> None:
    run = RunConfig()
    agent = QLambdaAgent(make_coder(run), run.learner, run.seed)
    path = save_policy(
        tmp_path / "odd.npz",
        agent,
        run.to_dict() | {name: value},
        learning_time_s=0.0,
        learning_runs=0,
    )
    _refused(path, f"{name}: must be in")


RELEASE_0_1_0 = Path(__file__).parent / "data" / "policy-0.1.0.npz"
"""A policy file written by metawalker 0.1.0 (``metawalker learn --problem walk --seed 31
--minutes 1``), whose final greedy test run walked 16 footsteps at 0.5229213146699282 m/s."""


def test_a_policy_file_of_release_0_1_0_loads_and_walks_as_it_did() -> None:
    from metawalker import __version__
    from metawalker.runs import make_episode
    from metawalker.runtime import OnboardController
    from metawalker.task.episode import run_episode

    policy = load_policy(RELEASE_0_1_0)
    assert policy.metadata["metawalker"] == "0.1.0" and __version__ != "0.1.0"
    walk = run_episode(make_episode(RunConfig.from_dict(policy.config), "flat"), policy.greedy_controller())
    assert (walk.footsteps, walk.hip_speed_mps) == (16, 0.5229213146699282)  # bit for bit
    assert OnboardController(policy).policy is policy


def test_the_release_is_named_alike_everywhere() -> None:
    """pyproject.toml, ``metawalker.__version__``, the changelog's newest entry and CITATION.cff."""
    import tomllib

    from metawalker import __version__

    root = Path(__file__).resolve().parents[1]
    assert tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"] == __version__
    changelog = (root / "CHANGELOG.md").read_text()
    assert changelog.split("\n## ", 2)[1].split("\n", 1)[0] == __version__
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((root / "CITATION.cff").read_text())
    assert cff["version"] == __version__ and cff["title"].startswith("metawalker")
    paper = cff["references"][0]
    assert paper["title"].startswith("Using a controller based on reinforcement learning")
    names = [a["family-names"] for a in paper["authors"]]
    assert names == ["Schuitema", "Hobbelen", "Jonker", "Wisse", "Karssen"]
