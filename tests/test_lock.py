"""The documented numbers come from one locked set of versions: the locks pin them with hashes,
and the environment the tests run in is that set (unless run unlocked on purpose)."""

from __future__ import annotations

import os
import re
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PINNED = {"mujoco": "4.0.1", "numpy": "2.4.6", "numba": "0.68.1"}
"""The versions every documented figure was made with (requirements/pins.in)."""


def _locked(path: Path) -> dict[str, str]:
    """``{package: version}`` of a pip lock file; each entry must carry at least one sha256 hash."""
    text = path.read_text()
    entries = re.findall(
        r"^([A-Za-z0-9_.\-]+)==([^\s\\]+)((?:\s*\\\n\s+--hash=sha256:[0-9a-f]{64})+)", text, re.M
    )
    names = re.findall(r"^([A-Za-z0-9_.\-]+)==", text, re.M)
    assert len(entries) == len(names), f"{path.name}: every pinned package needs its hashes"
    return {name.lower().replace("_", "-"): version for name, version, _ in entries}


@pytest.mark.parametrize("lock", ["lock.txt", "lock-test.txt"])
def test_the_locks_pin_the_documented_versions_with_hashes(lock: str) -> None:
    locked = _locked(ROOT / "requirements" / lock)
    for name, version in PINNED.items():
        assert locked[name] == version, f"{lock}: {name} {locked.get(name)}, documented {version}"
    pins = (ROOT / "requirements" / "pins.in").read_text()
    for name, version in PINNED.items():
        assert f"{name}=={version}" in pins
    if lock == "lock-test.txt":
        assert locked["torch"].endswith("+cpu")  # not the multi-GB CUDA build


@pytest.mark.skipif(bool(os.environ.get("METAWALKER_UNLOCKED")), reason="running unlocked on purpose")
def test_the_environment_is_the_locked_one() -> None:
    locked = _locked(ROOT / "requirements" / "lock-test.txt")
    for name in PINNED:
        assert metadata.version(name) == locked[name], (
            f"{name} {metadata.version(name)} is installed, the lock has {locked[name]}: set up with ./run, "
            "or set METAWALKER_UNLOCKED=1 to run on other versions knowingly"
        )
