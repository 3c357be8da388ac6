"""Numba's on-disk cache, kept fresh when code a compiled function calls from another file changes.

Numba keys its cache on the source of the file that defines the compiled
function only. The physics loop (``sim/kernel.py``) and the learner's compiled
arithmetic (defined in ``learning/arithmetic.py``) call plain Python functions from
other files (``robot/logic.py``, ``learning/tilecoding.py``); after an edit
there, Numba would load the old machine code. :func:`drop_stale_cache` removes
those cached compilations when a dependency's source differs from the one they
were compiled with.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path


def drop_stale_cache(entry_file: str, dependencies: Sequence[str]) -> bool:
    """Remove Numba's cache of ``entry_file``'s functions unless ``dependencies`` are unchanged.

    :param entry_file: the source file that defines the compiled functions.
    :param dependencies: source files of the plain functions they call.
    :returns: whether a stale cache was removed. A read-only install is left alone.
    """
    entry = Path(entry_file)
    cache = entry.parent / "__pycache__"
    digest = hashlib.sha256()
    for dep in dependencies:
        digest.update(Path(dep).read_bytes())
    stamp = cache / f"{entry.stem}.deps.sha256"
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    try:
        stale = [*cache.glob(f"{entry.stem}.*.nbi"), *cache.glob(f"{entry.stem}.*.nbc")]
        for path in stale:
            path.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        return False
    return bool(stale)


__all__ = ["drop_stale_cache"]
