"""Hostile policy files and Gymnasium actions: checked against the config and the action space."""

from __future__ import annotations

import contextlib
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from metawalker.envs.meta import MetaEnv
from metawalker.io.policyfile import PolicyFileError, _checksum, load_policy, save_policy
from metawalker.learning.qlambda import QLambdaAgent
from metawalker.learning.tilecoding import TileCodingConfig
from metawalker.runs import RunConfig, make_coder


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    config = RunConfig(seed=3, tiles=TileCodingConfig(table_size=4096))
    agent = QLambdaAgent(make_coder(config), config.learner, config.seed)
    agent.weights[[5, 17, 18, 4000]] = [-1.5, 2.0, -0.0, 7.25]  # as if learned
    path = tmp_path_factory.mktemp("policy") / "policy.npz"
    return save_policy(path, agent, config.to_dict(), learning_time_s=60.0, learning_runs=3)


def _rewrite(src: Path, dest: Path, edit_meta=None, edit_arrays=None, extra=None) -> Path:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop("metadata").tobytes())
    if edit_meta:
        edit_meta(meta)
    if edit_arrays:
        edit_arrays(arrays)
    meta["checksum"] = _checksum(meta, arrays)  # a consistent file: only the content is wrong
    body = {"metadata": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays, **(extra or {})}
    np.savez_compressed(dest, **body)
    return dest


def test_a_good_policy_loads(policy: Path) -> None:
    assert load_policy(policy).coder.config.table_size == 4096


def _set(key: str, value):
    def edit(meta):
        *parents, last = key.split(".")
        d = meta["config"]
        for p in parents:
            d = d[p]
        d[last] = value

    return edit


def _scale(name: str, value):
    def edit(arrays):
        arrays[name] = np.full_like(arrays[name], value) if np.isscalar(value) else value

    return edit


@pytest.mark.parametrize(
    ("edit_meta", "edit_arrays", "needle"),
    [
        (_set("learner.n_actions", 30), None, "60 actions, config.learner.n_actions is 30"),
        (
            _set("tiles.state_tiles", [9, 5, 5, 5, 5, 5]),
            None,
            "the config says [9, 5, 5, 5, 5, 5, 6]",
        ),
        (_set("torque_limit_nm", 2.0), None, "actions must be finite torques within +-2 N m"),
        (None, _scale("coder_lows", np.nan), "coder_lows must be finite"),
        (None, _scale("coder_inv_widths", 0.0), "coder_inv_widths must be finite and > 0"),
        (None, _scale("coder_inv_widths", np.inf), "coder_inv_widths must be finite and > 0"),
        (None, _scale("actions", np.linspace(-1e6, 1e6, 60)), "within +-8 N m"),
        (None, _scale("coder_offsets", np.nan), "coder_offsets must be in [0, 1)"),
        (lambda m: m.update(learning_time_s=float("nan")), None, "learning_time_s must be a number >= 0"),
        # issue 27, item 4: accepted before
        (None, _scale("coder_lows", 1e300), "coder_lows differ from the ranges config.tiles.state_ranges"),
        (None, _scale("coder_inv_widths", 1e-300), "coder_inv_widths differ from"),
        (_set("tiles.state_ranges", [[-1, 1]] * 6), None, "coder_lows differ from"),
        (_set("bogus", 1), None, "policy.config.bogus: unknown key"),
        (_set("learner.bogus", 1), None, "policy.config.learner.bogus: unknown key"),
        (_set("minutes", -5), None, "policy.config.minutes: must be in (0, 100000] min"),
        (_set("seed", 2**70), None, "policy.config.seed: must be an integer in [0, 2^63 - 1]"),
        (_set("seed", "3"), None, "policy.config.seed: expected an integer"),
        (lambda meta: meta["config"].pop("seed"), None, "policy.config.seed: expected an integer, got None"),
        (_set("control_hz", float("nan")), None, "policy.config.control_hz"),
        (_set("test_every", 0), None, "policy.config.test_every"),
        (_set("randomize", "all"), None, "policy.config.randomize"),
    ],
)
def test_arrays_that_contradict_the_config_are_refused(
    policy: Path, tmp_path: Path, edit_meta, edit_arrays, needle: str
) -> None:
    bad = _rewrite(policy, tmp_path / "bad.npz", edit_meta, edit_arrays)
    with pytest.raises(PolicyFileError) as info:
        load_policy(bad)
    assert needle in str(info.value) and str(bad) in str(info.value)


def test_the_fixture_stores_its_changed_weights(policy: Path) -> None:
    loaded = load_policy(policy)
    assert loaded.metadata["changed_weights"] == 4
    assert loaded.weights[5] == -1.5 and loaded.weights[4000] == 7.25
    assert np.signbit(loaded.weights[18])  # -0.0 differs from the initial weight bit for bit


def _index(values):
    return _scale("changed_index", np.array(values, dtype=np.uint32))


def _value(values):
    return _scale("changed_value", np.array(values, dtype=np.float64))


def _init(key: str, value):
    return lambda meta: meta["initial_weights"].update({key: value})


@pytest.mark.parametrize(
    ("edit_meta", "edit_arrays", "needle"),
    [
        (None, _index([5, 4000, 17, 18]), "changed_index is not strictly increasing"),
        (None, _index([5, 17, 17, 4000]), "changed_index is not strictly increasing"),
        (None, _index([5, 17, 18, 4096]), "changed_index reaches 4096, outside the table of 4096 weights"),
        (None, _index([5, 17, 18, 2**32 - 1]), "outside the table of 4096 weights"),
        (None, _value([1.0, np.nan, 0.0, 2.0]), "changed_value holds values that are not finite"),
        (None, _value([1.0, np.inf, 0.0, 2.0]), "changed_value holds values that are not finite"),
        (None, _index([5, 17, 18]), "must be one-dimensional and of one length"),
        (
            None,
            lambda a: a.update(changed_index=np.array([[5, 17, 18, 4000]], dtype=np.uint32)),
            "must be one-dimensional",
        ),
        (None, _scale("changed_index", np.array([5, 17, 18, 4000])), "changed_index has dtype int64"),
        (None, _scale("changed_value", np.zeros(4, dtype=np.float32)), "changed_value has dtype float32"),
        (lambda m: m.update(changed_weights=3), None, "metadata changed_weights 3, the arrays hold 4"),
        (
            None,
            lambda a: a.update(changed_index=np.arange(4097, dtype=np.uint32), changed_value=np.zeros(4097)),
            "changed_index unpacks to 16516 bytes, more than the 4 changed weights its metadata declares",
        ),
        (lambda m: m.pop("initial_weights"), None, "initial_weights is missing"),
        (_init("recipe", "random.random()"), None, "is not one this metawalker draws"),
        (_init("seed", -1), None, "initial_weights.seed must be an integer in [0, 2^63)"),
        (_init("seed", 1.5), None, "initial_weights.seed must be an integer"),
        (_init("low", float("nan")), None, "initial_weights.low must be a finite number"),
        (_init("high", -1.0), None, "initial_weights.high (-1.0) must be >= low (0.0)"),
        (_init("size", 2048), None, "initial_weights.size 2048 is not the table size 4096"),
        (_init("size", 4096.0), None, "initial_weights.size 4096.0 is not the table size 4096"),
        (_init("seed", 4), None, "differ from the saved ones (SHA-256)"),
        (lambda m: m.update(weights_sha256="0" * 64), None, "differ from the saved ones (SHA-256)"),
        (lambda m: m.update(format_version=1), None, "lacks the arrays weights"),
        (lambda m: m.update(format_version=2.0), None, "format version 2.0"),
    ],
)
def test_changed_weights_that_do_not_fit_are_refused(
    policy: Path, tmp_path: Path, edit_meta, edit_arrays, needle: str
) -> None:
    bad = _rewrite(policy, tmp_path / "bad.npz", edit_meta, edit_arrays)
    with pytest.raises(PolicyFileError) as info:
        load_policy(bad)
    assert needle in str(info.value)
    assert str(bad) in str(info.value)


def test_a_version_1_array_in_a_version_2_file_is_refused(policy: Path, tmp_path: Path) -> None:
    bad = _rewrite(policy, tmp_path / "mixed.npz", extra={"weights": np.zeros(4096)})
    with pytest.raises(PolicyFileError, match="arrays weights do not belong in a version-2 policy"):
        load_policy(bad)


def test_a_zip_bomb_is_refused_before_unpacking(policy: Path, tmp_path: Path) -> None:
    big = np.zeros(64 << 20, dtype=np.uint8)  # 64 MB that compresses to ~64 kB
    bad = _rewrite(policy, tmp_path / "extra.npz", extra={"extra": big})
    assert bad.stat().st_size < 2 << 20
    with pytest.raises(PolicyFileError, match=r"unexpected member 'extra.npy'"):
        load_policy(bad)
    huge = _rewrite(policy, tmp_path / "weights.npz", extra={"weights": np.zeros(8 << 20)})
    with pytest.raises(PolicyFileError, match=r"weights unpacks to \d+ bytes, more than the 4096 weights of"):
        load_policy(huge)
    for name, big in (
        ("changed_index", np.zeros(8 << 20, dtype=np.uint32)),
        ("changed_value", np.zeros(8 << 20)),
    ):
        huge = _rewrite(policy, tmp_path / f"{name}.npz", edit_arrays=_scale(name, big))
        with pytest.raises(PolicyFileError, match=rf"member {name} unpacks to \d+ bytes, more than the"):
            load_policy(huge)
    meta = _rewrite(policy, tmp_path / "meta.npz", extra={"coder_lows": np.zeros(1 << 20)})
    with pytest.raises(PolicyFileError, match=r"member coder_lows unpacks to \d+ bytes"):
        load_policy(meta)


def test_a_non_npz_file_gets_no_pickle_advice(tmp_path: Path) -> None:
    evil = tmp_path / "evil.npz"
    evil.write_bytes(pickle.dumps({"x": 1}))
    with pytest.raises(PolicyFileError) as info:
        load_policy(evil)
    assert "allow_pickle" not in str(info.value) and "not an .npz archive" in str(info.value)


def test_the_format_doc_says_integrity_not_authenticity() -> None:
    import metawalker.io.policyfile as pf

    assert "integrity, not authenticity" in pf.__doc__


# --------------------------------------------------------------------------- 6. env actions
@pytest.mark.parametrize(
    "action",
    [
        np.zeros(2, dtype=np.float32),
        np.zeros((1, 1), dtype=np.float32),
        np.array([], dtype=np.float32),
        np.array(["3"]),
        "3",
        np.array([True]),
        np.array([np.nan], dtype=np.float32),
        np.array([9.0], dtype=np.float32),
        np.array([-1e6]),
    ],
)
def test_box_actions_outside_the_action_space_are_refused(action) -> None:
    env = MetaEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize("action", [-1, 60, 1.7, "3", np.array([], dtype=np.int64), True, np.array([2, 3])])
def test_discrete_actions_outside_the_action_space_are_refused(action) -> None:
    env = MetaEnv(n_discrete=60)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action|Discrete"):
        env.step(action)


def test_actions_in_the_action_space_are_taken() -> None:
    env = MetaEnv()
    env.reset(seed=0)
    for a in (env.action_space.sample(), np.array([8.0], dtype=np.float32), np.array([-8.0]), [0.5]):
        env.step(a)
    d = MetaEnv(n_discrete=60)
    d.reset(seed=0)
    for a in (0, 59, np.int64(3), np.array(5)):
        d.step(a)


# --------------------------------------------------------------------------- 7. --animate streamed
def test_the_gif_is_streamed_to_disk_frame_by_frame(tmp_path: Path) -> None:
    import weakref

    from PIL import Image

    from metawalker.io.gif import GifWriter
    from metawalker.sim.stickfigure import StickFigureRenderer, snapshot
    from metawalker.sim.walker import Walker

    walker, renderer = Walker(), StickFigureRenderer()
    walker.reset()
    drawn, alive = [], []
    with GifWriter(tmp_path / "walk.gif", 25.0) as gif:
        for i in range(12):
            walker.step(0.0)
            image = renderer.draw(snapshot(walker, renderer, f"frame {i}"))
            drawn.append(np.asarray(image.convert("RGB")))
            gif.add(image)
            alive.append(weakref.ref(image))
            assert gif.tmp.parent == tmp_path and gif.tmp.stat().st_size > 0  # on disk as it goes
            del image
    assert not any(ref() is not None for ref in alive)  # no frame kept in memory
    with Image.open(tmp_path / "walk.gif") as im:
        assert im.n_frames == 12 and im.info["loop"] == 0
        for i, want in enumerate(drawn):
            im.seek(i)
            np.testing.assert_array_equal(np.asarray(im.convert("RGB")), want)


def test_an_interrupted_animation_leaves_no_half_file(tmp_path: Path) -> None:
    from metawalker.io.gif import GifWriter

    with pytest.raises(RuntimeError), GifWriter(tmp_path / "walk.gif", 25.0):
        raise RuntimeError("stopped")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- issue 27, item 1
def _peak_bytes(fn) -> int:
    """Peak of NumPy's and Python's allocations (tracemalloc sees both) while ``fn`` runs."""
    import tracemalloc

    tracemalloc.start()
    with contextlib.suppress(PolicyFileError):
        fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


@pytest.mark.parametrize("table_size", [2**40, "1099511627776", 2.0**40, None, True])
def test_a_bomb_sized_by_its_own_metadata_is_refused_before_unpacking(
    policy: Path, tmp_path: Path, table_size
) -> None:
    big = np.zeros(16 << 20)  # 128 MB of zeros that compress to ~128 kB
    bomb = _rewrite(
        policy,
        tmp_path / "bomb.npz",
        _set("tiles.table_size", table_size),
        _scale("changed_value", big),
    )
    assert bomb.stat().st_size < 2 << 20
    with pytest.raises(PolicyFileError, match=r"table_size"):
        load_policy(bomb)
    assert _peak_bytes(lambda: load_policy(bomb)) < 16 << 20


def test_a_bomb_within_a_valid_table_size_is_refused_past_the_changed_weights_it_declares(
    policy: Path, tmp_path: Path
) -> None:
    big = np.zeros(16 << 20)
    bomb = _rewrite(
        policy, tmp_path / "bomb.npz", _set("tiles.table_size", 2**28), _scale("changed_value", big)
    )
    with pytest.raises(PolicyFileError, match=r"changed_value unpacks to \d+ bytes, more than the 4 changed"):
        load_policy(bomb)
    assert _peak_bytes(lambda: load_policy(bomb)) < 16 << 20


def test_the_absolute_caps_are_stated() -> None:
    import metawalker.io.policyfile as pf

    assert pf.MAX_TABLE_SIZE == 2**28 and "2^28" in pf.__doc__ and "absolute" in pf.__doc__


def test_the_run_configs_randomize_choices_are_the_transfer_conditions() -> None:
    """RANDOMIZE is spelled out (the policy loader must not import MuJoCo): it is the conditions."""
    from metawalker.io.runconfig import RANDOMIZE
    from metawalker.task.perturbations import CONDITIONS

    assert ("none", *(c for c in CONDITIONS if c != "nominal")) == RANDOMIZE
