"""The learner's arithmetic compiled with Numba: what the agent runs in simulation.

:mod:`metawalker.learning.tilecoding` and :mod:`metawalker.learning.arithmetic`
write the tile hashing and Watkins' Q(lambda) once, as plain Python over NumPy
arrays; this module compiles those very functions (their callees through
``register_jitable``, so that a compiled function calls compiled callees), and
the on-board runtime runs them uncompiled. Only this module imports Numba, and
it imports only the arithmetic, never the agent
(:mod:`metawalker.learning.qlambda` imports it on first use).

Numba's cache sees only the file that defines a compiled function
(``arithmetic.py``); it is dropped when ``tilecoding.py`` changes
(:func:`metawalker.jitcache.drop_stale_cache`).
"""

from __future__ import annotations

import numba
from numba.extending import register_jitable

from metawalker.jitcache import drop_stale_cache
from metawalker.learning import arithmetic, tilecoding

drop_stale_cache(arithmetic.__file__, [tilecoding.__file__])

register_jitable(inline="always")(tilecoding.mix)
for _fn in (
    tilecoding.all_features,
    arithmetic.q_all,
    arithmetic.q_one,
    arithmetic.argmax,
    arithmetic.choose,
    arithmetic.clear_trace,
    arithmetic.update,
    arithmetic.decay_trace,
):
    register_jitable(_fn)

all_features = numba.njit(cache=True)(tilecoding.all_features)
"""Compiled :func:`metawalker.learning.tilecoding.all_features`."""
step = numba.njit(cache=True)(arithmetic.step)
"""Compiled :func:`metawalker.learning.arithmetic.step`."""
greedy_action = numba.njit(cache=True)(arithmetic.greedy_action)
"""Compiled :func:`metawalker.learning.arithmetic.greedy_action`."""
clear_trace = numba.njit(cache=True)(arithmetic.clear_trace)
"""Compiled :func:`metawalker.learning.arithmetic.clear_trace`."""

__all__ = ["all_features", "clear_trace", "greedy_action", "step"]
