"""The 2-D assignment (linear sum assignment) compiled, for calling from inside other kernels.

:func:`scipy.optimize.linear_sum_assignment` is the reference: association (eq. 13) and
allocation (eq. 28-31) solve tiny problems (a few targets by a few detections), where the
solver is a small part of the time and the Python calls around it are the rest. This is the
same algorithm scipy runs (the shortest augmenting path of Crouse, "On implementing 2D
rectangular assignment algorithms", IEEE TAES 52(4), 2016, in the installed scipy's order of
operations: the costs as given, the remaining columns scanned in the same order and a tie
between equal path costs broken towards a free column), so it returns the same assignment,
ties included: tests/test_assignment.py compares it with scipy's on random, tied and
forbidden-entry matrices (4800 of them agreed in full with scipy 1.17; a variant that first
shifted the costs by their least entry, as some scipy sources do, differed in 1 tie of 960).

Costs are float64 (any units); NaN or -inf entries and infeasible problems (a row with no
finite entry left) are reported by a negative status, as scipy raises.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.kernel_config import jit

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

INVALID = -1  # a NaN or -inf cost
INFEASIBLE = -2  # no complete assignment of finite cost


@jit
def _augment(
    nc: int,
    cost: FloatArray,
    u: FloatArray,
    v: FloatArray,
    path: IntArray,
    row4col: IntArray,
    spc: FloatArray,
    i: int,
    sr: NDArray[np.bool_],
    sc: NDArray[np.bool_],
    remaining: IntArray,
) -> tuple[int, float]:
    """The shortest augmenting path from free row ``i``: (sink column, its cost), sink -1 where
    none of finite cost exists."""
    min_val = 0.0
    num_remaining = nc
    for it in range(nc):  # reverse order: a constant matrix gives the identity
        remaining[it] = nc - it - 1
    sr[:] = False
    sc[:] = False
    spc[:] = np.inf
    sink = -1
    while sink == -1:
        index = -1
        lowest = np.inf
        sr[i] = True
        for it in range(num_remaining):
            j = remaining[it]
            r = min_val + cost[i, j] - u[i] - v[j]
            if r < spc[j]:
                path[j] = i
                spc[j] = r
            if spc[j] < lowest or (spc[j] == lowest and row4col[j] == -1):
                lowest = spc[j]
                index = it
        min_val = lowest
        if min_val == np.inf:
            return -1, min_val
        j = remaining[index]
        if row4col[j] == -1:
            sink = j
        else:
            i = row4col[j]
        sc[j] = True
        num_remaining -= 1
        remaining[index] = remaining[num_remaining]
    return sink, min_val


@jit
def lsa(cost_in: FloatArray) -> tuple[IntArray, IntArray, int]:
    """Minimum-cost assignment of the (R, C) ``cost_in``: (rows, columns, status), min(R, C)
    pairs, rows ascending (as scipy's ``linear_sum_assignment``); status 0, or
    :data:`INVALID` / :data:`INFEASIBLE` with empty pairs."""
    nr, nc = cost_in.shape
    empty = np.zeros(0, np.int64)
    if nr == 0 or nc == 0:
        return empty, empty, 0
    transpose = nc < nr
    if transpose:
        cost = cost_in.T.copy()
        nr, nc = nc, nr
    else:
        cost = cost_in.copy()
    for i in range(nr):
        for j in range(nc):
            x = cost[i, j]
            if x != x or x == -np.inf:
                return empty, empty, INVALID
    u = np.zeros(nr)
    v = np.zeros(nc)
    spc = np.empty(nc)
    path = np.full(nc, -1, np.int64)
    col4row = np.full(nr, -1, np.int64)
    row4col = np.full(nc, -1, np.int64)
    sr = np.zeros(nr, np.bool_)
    sc = np.zeros(nc, np.bool_)
    remaining = np.empty(nc, np.int64)
    for cur in range(nr):
        sink, min_val = _augment(nc, cost, u, v, path, row4col, spc, cur, sr, sc, remaining)
        if sink < 0:
            return empty, empty, INFEASIBLE
        u[cur] += min_val
        for i in range(nr):
            if sr[i] and i != cur:
                u[i] += min_val - spc[col4row[i]]
        for j in range(nc):
            if sc[j]:
                v[j] -= min_val - spc[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            col4row[i], j = j, col4row[i]
            if i == cur:
                break
    a = np.empty(nr, np.int64)
    b = np.empty(nr, np.int64)
    if transpose:  # rows of the original ascending: sort by the transposed problem's columns
        order = np.argsort(col4row)
        for k in range(nr):
            a[k] = col4row[order[k]]
            b[k] = order[k]
    else:
        for k in range(nr):
            a[k] = k
            b[k] = col4row[k]
    return a, b, 0


def linear_sum_assignment(cost: FloatArray) -> tuple[IntArray, IntArray]:
    """:func:`lsa` as scipy's function: (rows, columns); ValueError where scipy raises one."""
    kernel: Any = lsa
    a, b, status = kernel(np.ascontiguousarray(cost, np.float64))
    if status == INVALID:
        raise ValueError("matrix contains invalid numeric entries")
    if status == INFEASIBLE:
        raise ValueError("cost matrix is infeasible")
    return a, b
