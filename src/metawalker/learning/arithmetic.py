"""The arithmetic of Watkins' Q(lambda), as plain Python over NumPy arrays, written once.

:func:`step` (one transition: Watkins' update, the trace decayed or cut, the
next action chosen epsilon-greedily) and :func:`greedy_action`, with what they
call. :mod:`metawalker.learning.compiled` compiles these very functions with
Numba for simulation; the on-board runtime runs them as they are. The agent
around them is :class:`metawalker.learning.qlambda.QLambdaAgent`. This module
imports neither Numba nor MuJoCo, nor any other module of the room but the
tile coder.
"""

from __future__ import annotations

import enum

from metawalker.learning.tilecoding import all_features

# Indices into the integer state vector ``ist`` of the compiled agent.
I_NTRACE = 0  # entries in the trace
I_ACTION = 1  # current action index
I_RAND = 2  # next unused random number in the block
I_LAST_EXPLORED = 3  # 1 if the action just chosen was exploratory
I_SIZE = 4


class StepMode(enum.IntEnum):
    """What one call of the compiled agent does with a transition."""

    CONTINUE = 0  # learn from it and choose the next action
    TERMINAL = 1  # learn from it with target r (the next state is absorbing)
    TRUNCATED = 2  # learn from it with a bootstrapped target, then end
    BEGIN = 3  # no transition yet: choose the first action of an episode


_CONTINUE, _TERMINAL, _TRUNCATED = int(StepMode.CONTINUE), int(StepMode.TERMINAL), int(StepMode.TRUNCATED)
_BEGIN = int(StepMode.BEGIN)


def q_all(w, feats, q):
    """``q[a]``: the average of action a's weights (summed in tiling order, times 1/n)."""
    n_actions, n_tilings = feats.shape
    inv = 1.0 / n_tilings
    for a in range(n_actions):
        s = 0.0
        for t in range(n_tilings):
            s += w[feats[a, t]]
        q[a] = s * inv


def q_one(w, feats_row):
    """The average of the weights ``feats_row`` names (summed in order, divided by n)."""
    s = 0.0
    for t in range(feats_row.shape[0]):
        s += w[feats_row[t]]
    return s / feats_row.shape[0]


def argmax(q):
    """Index of the largest ``q``; the first of equal ones."""
    best = 0
    for a in range(1, q.shape[0]):
        if q[a] > q[best]:
            best = a
    return best


def choose(q, epsilon, rand, ist):
    """Epsilon-greedy; consumes two random numbers; sets I_LAST_EXPLORED."""
    k = ist[I_RAND]
    u_explore, u_action = rand[k], rand[k + 1]
    ist[I_RAND] = k + 2
    best = argmax(q)
    a = best
    if u_explore < epsilon:
        a = min(int(u_action * q.shape[0]), q.shape[0] - 1)
    ist[I_LAST_EXPLORED] = 1 if q[a] < q[best] else 0
    return a


def clear_trace(trace_idx, slot_of, ist):
    """Empty the eligibility trace."""
    for k in range(ist[I_NTRACE]):
        slot_of[trace_idx[k]] = -1
    ist[I_NTRACE] = 0


def update(w, sa_feats, target, alpha, trace_idx, trace_e, slot_of, ist):
    """Replace the trace of (s, a), then move every traced weight by alpha*delta*e."""
    delta = target - q_one(w, sa_feats)
    n = ist[I_NTRACE]
    for t in range(sa_feats.shape[0]):
        f = sa_feats[t]
        s = slot_of[f]
        if s >= 0:
            trace_e[s] = 1.0
        else:
            trace_idx[n] = f
            trace_e[n] = 1.0
            slot_of[f] = n
            n += 1
    ist[I_NTRACE] = n
    step = alpha * delta
    for k in range(n):
        w[trace_idx[k]] += step * trace_e[k]
    return delta


def decay_trace(decay, threshold, trace_idx, trace_e, slot_of, ist):
    """Multiply every trace by ``decay`` and drop those below ``threshold``."""
    n = ist[I_NTRACE]
    j = 0
    for k in range(n):
        e = trace_e[k] * decay
        f = trace_idx[k]
        if e >= threshold:
            trace_idx[j] = f
            trace_e[j] = e
            slot_of[f] = j
            j += 1
        else:
            slot_of[f] = -1
    ist[I_NTRACE] = j


def step(
    w,
    state,
    reward,
    epsilon,
    mode,
    alpha,
    gamma,
    lam,
    threshold,
    lows,
    inv_widths,
    offsets,
    tiles,
    action_coords,
    table_size,
    feats,
    sa_feats,
    q,
    trace_idx,
    trace_e,
    slot_of,
    rand,
    ist,
):
    """One transition; ``mode`` is a :class:`StepMode`."""
    if mode == _TERMINAL:
        update(w, sa_feats, reward, alpha, trace_idx, trace_e, slot_of, ist)
        clear_trace(trace_idx, slot_of, ist)
        return -1
    all_features(state, lows, inv_widths, offsets, tiles, action_coords, table_size, feats)
    q_all(w, feats, q)
    if mode == _TRUNCATED:
        update(w, sa_feats, reward + gamma * q[argmax(q)], alpha, trace_idx, trace_e, slot_of, ist)
        clear_trace(trace_idx, slot_of, ist)
        return -1
    a = choose(q, epsilon, rand, ist)
    if mode == _CONTINUE:
        # Watkins: the target uses the greedy action's value; an exploratory next
        # action cuts the trace after this update.
        update(w, sa_feats, reward + gamma * q[argmax(q)], alpha, trace_idx, trace_e, slot_of, ist)
        if ist[I_LAST_EXPLORED] == 1:
            clear_trace(trace_idx, slot_of, ist)
        else:
            decay_trace(gamma * lam, threshold, trace_idx, trace_e, slot_of, ist)
    for t in range(sa_feats.shape[0]):
        sa_feats[t] = feats[a, t]
    ist[I_ACTION] = a
    return a


def greedy_action(w, state, lows, inv_widths, offsets, tiles, action_coords, table_size, feats, q):
    """Index of the greedy action in ``state``; fills ``feats`` and ``q`` on the way.

    The tile coder's arrays come from :meth:`TileCoder.kernel_args`; ``feats``
    (n_actions x n_tilings, int64) and ``q`` (n_actions) are scratch space.
    """
    all_features(state, lows, inv_widths, offsets, tiles, action_coords, table_size, feats)
    q_all(w, feats, q)
    return argmax(q)
