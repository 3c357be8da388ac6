"""The learner's arithmetic compiled with Numba: what the agent runs in simulation.

:mod:`metawalker.learning.tilecoding` and :mod:`metawalker.learning.qlambda`
write the tile hashing and Watkins' Q(lambda) once, as plain Python over NumPy
arrays; this module compiles those very functions (their callees through
``register_jitable``, so that a compiled function calls compiled callees), and
the on-board runtime runs them uncompiled. Only this module imports Numba.

Numba's cache sees only the file that defines a compiled function
(``qlambda.py``); it is dropped when ``tilecoding.py`` changes
(:func:`metawalker.jitcache.drop_stale_cache`).
"""

from __future__ import annotations

import numba
from numba.extending import register_jitable

from metawalker.jitcache import drop_stale_cache
from metawalker.learning import qlambda, tilecoding

drop_stale_cache(qlambda.__file__, [tilecoding.__file__])

register_jitable(inline="always")(tilecoding.mix)
for _fn in (
    tilecoding.all_features,
    qlambda.q_all,
    qlambda.q_one,
    qlambda.argmax,
    qlambda.choose,
    qlambda.clear_trace,
    qlambda.update,
    qlambda.decay_trace,
):
    register_jitable(_fn)

all_features = numba.njit(cache=True)(tilecoding.all_features)
"""Compiled :func:`metawalker.learning.tilecoding.all_features`."""
step = numba.njit(cache=True)(qlambda.step)
"""Compiled :func:`metawalker.learning.qlambda.step`."""
greedy_action = numba.njit(cache=True)(qlambda.greedy_action)
"""Compiled :func:`metawalker.learning.qlambda.greedy_action`."""
clear_trace = numba.njit(cache=True)(qlambda.clear_trace)
"""Compiled :func:`metawalker.learning.qlambda.clear_trace`."""

__all__ = ["all_features", "clear_trace", "greedy_action", "step"]
