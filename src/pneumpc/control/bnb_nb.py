"""Compiled exact DVMPC solver: depth-first branch and bound over the move tree (SPEC 5, 9, 13).

The production solver (``solver = "bnb"``). It predicts with the same
compiled step as :func:`pneumpc.control.predict_nb.rollout_nb` (``_advance``
and ``stage_cost_nb``, costs summed in the same order), so its optimum and
cost equal the exhaustive reference's bit for bit (tests/control/test_solvers.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pneumpc.control.layout import M_DECAY, M_TS, X_EP, X_ECV, X_EV, X_PC, X_SIZE
from pneumpc.control.predict_nb import _advance, delay_steps_nb, rollout_nb, stage_cost_nb

__all__ = ["bnb_solve_nb"]

INF = math.inf


@njit(cache=True)
def _lex_less(a, b, n):  # pragma: no cover - compiled
    """True if a[:n] < b[:n] lexicographically."""
    for q in range(n):
        if a[q] < b[q]:
            return True
        if a[q] > b[q]:
            return False
    return False


@njit(inline="always")
def _dominates(a, b):  # pragma: no cover - compiled
    """True if state ``a`` makes every continuation at most as expensive as from ``b``:
    the same state in every slot that shapes the future, and no more coil power (the
    coil powers only add energy cost; SPEC 2.5 decays them identically)."""
    for i in range(X_SIZE):
        if X_PC <= i < X_PC + 4:
            if a[i] > b[i]:
                return False
        elif i == X_EV or i == X_ECV or i == X_EP:
            continue
        elif a[i] != b[i]:
            return False
    return True


@njit(cache=True)
def bnb_solve_nb(x0, committed, committed_sp, nm, ndelta, yd, wabs, wE, circuit, mp, tab,
                 incumbents, best_seq, max_nodes, info):  # pragma: no cover - compiled
    """Exact DVMPC solve by depth-first branch and bound over the move tree.

    Shared prefixes are predicted once: a node holds the state after its
    move, its children are the 5 modes of the next move. Each stage cost is
    >= 0, so a node's partial cost is a lower bound of all its completions;
    the bound adds the valve-coil energy the remaining steps must still
    spend however they switch (the coil powers decay at most geometrically,
    SPEC 2.5).
    The rows of ``incumbents`` (e.g. the previous optimum and its shift) are
    rolled out first and the best becomes the incumbent. Children are
    visited cheapest-first; the result is still the unique optimum of the
    order (cost, then the mode sequence lexicographically, M1 first),
    because a leaf replaces the incumbent only if it is cheaper, or equally
    cheap and lexicographically smaller, and a node is pruned only when no
    completion can win by that rule.

    Returns ``(cost, nodes)``; ``best_seq`` (``nm`` ints) receives the
    optimum. ``nodes`` counts moves predicted (Ndelta steps each), including
    the incumbent rollouts.

    ``max_nodes > 0`` bounds the search (``controller.time_budget_ms``, SPEC
    13): it stops before expanding a node that would pass the budget and
    returns the best sequence found -- never worse than the incumbents, which
    are rolled out first. ``info`` (2 floats) receives ``[proven, lower
    bound]``: 1 if the search finished (the result is the optimum), and the
    least bound of every subtree left unexplored (the cost itself if
    proven), so ``cost - bound`` is the optimality gap. ``max_nodes <= 0``:
    unbounded, the search and its result are exactly as without a budget.
    """
    d = committed.size
    np_ = nm * ndelta
    # the delay steps: shared by every candidate
    dtraj = np.empty((d + 1, X_SIZE))
    delay_steps_nb(x0, committed, committed_sp, circuit, mp, tab, dtraj)
    root = dtraj[d].copy()
    nodes = 0
    best = INF
    traj = np.empty((np_ + 1, X_SIZE))
    empty = np.empty(0, dtype=np.int64)
    for r in range(incumbents.shape[0]):
        c = rollout_nb(root, empty, committed_sp, incumbents[r], ndelta, yd, wabs, wE, circuit,
                       mp, tab, traj)
        nodes += nm
        if c < best or (c == best and _lex_less(incumbents[r], best_seq, nm)):
            best = c
            best_seq[:] = incumbents[r]
    if incumbents.shape[0] == 0:
        for q in range(nm):
            best_seq[q] = 0
    # explicit DFS stack: per depth the 5 children's states, costs and visiting order
    st = np.empty((nm, 5, X_SIZE))
    cc = np.empty((nm, 5))
    cb = np.empty((nm, 5))     # cc + a lower bound of the remaining valve-coil energy cost
    # geometric sums G[r] = sum_{s=1..r} decay^s: with every command >= 0 the coil
    # powers r steps on are at least decay^r times today's (SPEC 2.5)
    dec = mp[M_DECAY]
    G = np.zeros(np_ + 1)
    g = 1.0
    for r in range(1, np_ + 1):
        g *= dec
        G[r] = G[r - 1] + g
    Ts = mp[M_TS]
    order = np.empty((nm, 5), dtype=np.int64)
    dom = np.zeros((nm, 5), dtype=np.bool_)
    ptr = np.zeros(nm, dtype=np.int64)
    prefix = np.zeros(nm, dtype=np.int64)
    a = np.empty(X_SIZE)
    b = np.empty(X_SIZE)
    depth = 0
    expand = True
    stopped = False
    while depth >= 0:
        if expand:
            if max_nodes > 0 and nodes + 5 > max_nodes:
                stopped = True           # the budget: this node stays unexplored
                break
            # predict the 5 children of the node at this depth
            parent_cost = 0.0
            if depth > 0:
                parent_cost = cc[depth - 1, prefix[depth - 1]]
            for mo in range(5):
                if depth == 0:
                    a[:] = root
                else:
                    a[:] = st[depth - 1, prefix[depth - 1]]
                cost = parent_cost
                i0 = depth * ndelta
                for s in range(ndelta):
                    _advance(a, b, mo, circuit, mp, tab)
                    cost += stage_cost_nb(b, yd[i0 + s], wabs[i0 + s], wE[0], wE[1], wE[2])
                    a[:] = b
                st[depth, mo, :] = a
                cc[depth, mo] = cost
                rem = (nm - 1 - depth) * ndelta
                if rem == 0 or not math.isfinite(cost):
                    # a non-finite partial cost (a +inf stage) is its own bound: the
                    # margins below would give inf - inf = NaN, which breaks the sort
                    # and the early exit (every completion costs +inf anyway)
                    cb[depth, mo] = cost
                else:
                    pc4 = a[X_PC] + a[X_PC + 1] + a[X_PC + 2] + a[X_PC + 3]
                    lb = (wE[0] * pc4 + wE[2] * (a[X_PC] + a[X_PC + 1])) * Ts * G[rem]
                    # safety margins far above the rounding of the cost sums
                    cb[depth, mo] = cost + lb * (1.0 - 1e-9) - 1e-13 * abs(cost) * (rem + 1)
                nodes += 1
            # dominance: a child with a lower mode number, a cost no higher and the same
            # state (coil powers no higher) beats every continuation of a higher one
            # (cost <= and lexicographically smaller), so the higher one is dropped
            for hi_ in range(5):
                dom[depth, hi_] = False
                for lo_ in range(hi_):
                    if cc[depth, lo_] <= cc[depth, hi_] and _dominates(st[depth, lo_], st[depth, hi_]):
                        dom[depth, hi_] = True
                        break
            # cheapest first (insertion sort, stable: ties keep mode order)
            for mo in range(5):
                order[depth, mo] = mo
            for p in range(1, 5):
                key = order[depth, p]
                q = p - 1
                while q >= 0 and cb[depth, order[depth, q]] > cb[depth, key]:
                    order[depth, q + 1] = order[depth, q]
                    q -= 1
                order[depth, q + 1] = key
            ptr[depth] = 0
            expand = False
        if ptr[depth] >= 5:
            depth -= 1
            if depth >= 0:
                ptr[depth] += 1
            continue
        mo = order[depth, ptr[depth]]
        if dom[depth, mo]:
            ptr[depth] += 1
            continue
        prefix[depth] = mo
        c = cc[depth, mo]
        bound = cb[depth, mo]          # <= the cost of every completion of this node
        if bound > best or (bound == best and _lex_less(best_seq, prefix, depth + 1)):
            # sorted by bound: every later sibling is bounded at least as high
            if bound > best:
                depth -= 1
                if depth >= 0:
                    ptr[depth] += 1
                continue
            ptr[depth] += 1
            continue
        if depth == nm - 1:
            if c < best or _lex_less(prefix, best_seq, nm):
                best = c
                best_seq[:] = prefix
            ptr[depth] += 1
            continue
        depth += 1
        expand = True
    info[0] = 0.0 if stopped else 1.0
    info[1] = best
    if stopped:
        # least bound of what is left: the node being expanded, the siblings not yet visited
        lb = 0.0 if depth == 0 else cb[depth - 1, prefix[depth - 1]]
        for dd in range(depth):
            for q in range(ptr[dd] + 1, 5):
                mo_ = order[dd, q]
                if not dom[dd, mo_] and cb[dd, mo_] < lb:
                    lb = cb[dd, mo_]
        info[1] = min(lb, best)
    return best, nodes
