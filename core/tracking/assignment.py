"""Linear assignment for many small problems at once (compiled).

One dwell of a tracker, or one time step of a set metric, poses an assignment problem per
(mode, run); there are thousands per dwell and each is small. ``assign_batch`` solves them
all in one compiled loop with the shortest-augmenting-path Hungarian method (Kuhn-Munkres
with potentials, O(n^2 m) for n <= m), so no Python loop runs over modes or runs. scipy's
``linear_sum_assignment`` solves the same problem one at a time; the tests check that the
two agree on the total cost.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from core.kernels.bundles import kernel_array


@njit(cache=True, error_model="numpy")
def _hungarian(a, n, m, row_to_col):  # pragma: no cover - compiled
    """Minimum-cost assignment of the n rows of a (n <= m) to distinct columns; fills row_to_col."""
    INF = np.inf
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, np.int64)  # p[j]: row (1-based) assigned to column j; 0 = none
    way = np.zeros(m + 1, np.int64)
    minv = np.empty(m + 1)
    used = np.empty(m + 1, np.bool_)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv[:] = INF
        used[:] = False
        while True:
            used[j0] = True
            i0 = p[j0]
            delta = INF
            j1 = 0
            for j in range(1, m + 1):
                if not used[j]:
                    cur = a[i0 - 1, j - 1] - u[i0] - v[j]
                    if cur < minv[j]:
                        minv[j] = cur
                        way[j] = j0
                    if minv[j] < delta:
                        delta = minv[j]
                        j1 = j
            for j in range(m + 1):
                if used[j]:
                    u[p[j]] += delta
                    v[j] -= delta
                else:
                    minv[j] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while True:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
            if j0 == 0:
                break
    for j in range(1, m + 1):
        if p[j] != 0:
            row_to_col[p[j] - 1] = j - 1


@njit(cache=True, error_model="numpy")
def _assign_batch(cost, row_ok, col_ok, unassigned_cost, out):  # pragma: no cover - compiled
    B, N, M = cost.shape
    rows = np.empty(N, np.int64)
    cols = np.empty(M, np.int64)
    for b in range(B):
        assign_one(cost[b], row_ok[b], col_ok[b], unassigned_cost[b], out[b], rows, cols)


@njit(cache=True, error_model="numpy")
def assign_one(cost, row_ok, col_ok, unassigned_cost, out, rows, cols):  # pragma: no cover - compiled
    """One problem of ``assign_batch``, for compiled callers: cost (N, M), row_ok (N,), col_ok (M,),
    unassigned_cost (N,) (+inf: none); fills out (N,) with each row's column (-1: none); rows (N,)
    and cols (M,) int64 are scratch."""
    N, M = cost.shape
    out[:] = -1
    nr = 0
    for i in range(N):
        if row_ok[i]:
            rows[nr] = i
            nr += 1
    nc = 0
    for j in range(M):
        if col_ok[j]:
            cols[nc] = j
            nc += 1
    if nr == 0 or nc == 0:
        return
    dummy = False
    for r in range(nr):
        if unassigned_cost[rows[r]] < np.inf:
            dummy = True
    # with an unassigned cost every row may also take a private dummy column at that cost
    mc = nc + (nr if dummy else 0)
    transpose = nr > mc
    n, m = (mc, nr) if transpose else (nr, mc)
    a = np.empty((n, m))
    for r in range(nr):
        for c in range(mc):
            if c < nc:
                x = cost[rows[r], cols[c]]
            else:
                x = unassigned_cost[rows[r]] if c - nc == r else np.inf
            if transpose:
                a[c, r] = x
            else:
                a[r, c] = x
    # forbidden pairs (inf) cost more than any feasible set of pairs
    big = 1.0
    for r in range(n):
        for c in range(m):
            if a[r, c] < np.inf:
                big += abs(a[r, c])
    for r in range(n):
        for c in range(m):
            if not a[r, c] < np.inf:
                a[r, c] = big * (n + 1)
    r2c = np.full(n, -1, np.int64)
    _hungarian(a, n, m, r2c)
    for r in range(n):
        c = r2c[r]
        if c < 0 or a[r, c] >= big * (n + 1):
            continue
        ri, ci = (c, r) if transpose else (r, c)
        if ci < nc:
            out[rows[ri]] = cols[ci]


def assign_batch(cost, row_ok=None, col_ok=None, unassigned_cost=None) -> np.ndarray:
    """Minimum-cost assignment of rows to columns for a batch of problems.

    cost : (B, N, M) pair costs; +inf forbids a pair (outside a gate).
    row_ok, col_ok : (B, N), (B, M) bool, which rows / columns take part (default all).
    unassigned_cost : None, or a scalar, (B,) or (B, N): the cost of leaving a row unassigned;
        a pair is then taken only where it is cheaper than leaving its row out (the usual GNN
        rule: the gate's cost of a missed track). Without it, as many pairs as possible are made.
    Returns (B, N) int: the column of each row, -1 where none.
    """
    cost = kernel_array(cost, np.shape(cost))  # one specialisation of the kernel (``kernel_array``)
    if cost.ndim != 3:
        raise ValueError(f"cost: shape {cost.shape}; must be (B, N, M)")
    B, N, M = cost.shape
    if np.isnan(cost).any():
        raise ValueError("cost: contains NaN; use +inf for forbidden pairs")
    row_ok = np.ones((B, N), bool) if row_ok is None else kernel_array(row_ok, (B, N), bool)
    col_ok = np.ones((B, M), bool) if col_ok is None else kernel_array(col_ok, (B, M), bool)
    if unassigned_cost is None:
        u = np.full((B, N), np.inf)
    else:
        u = np.asarray(unassigned_cost, float)
        u = kernel_array(u[:, None] if u.ndim == 1 else u, (B, N))
    out = np.empty((B, N), np.int64)
    _assign_batch(cost, row_ok, col_ok, u, out)
    return out


def assignment_cost(cost, assign) -> np.ndarray:
    """(B,) total cost of the pairs of an assignment from assign_batch."""
    B, N, _ = cost.shape
    b, i = np.nonzero(assign >= 0)
    total = np.zeros(B)
    np.add.at(total, b, cost[b, i, assign[b, i]])
    return total


def k_best_assignments(cost, unassigned_cost, k: int):
    """The k lowest-cost assignments of one problem (Murty 1968), best first.

    cost : (N, M) pair costs (+inf forbids a pair); unassigned_cost : scalar or (N,), the
    cost of leaving a row without a column. An assignment gives each row a distinct column
    or none. Returns a list of up to k (total_cost, assign (N,) int with -1 for none).

    Murty's partitioning: after the best assignment (r_i -> c_i, i = 1..N, "none" included as
    a private dummy column per row), the rest of its subproblem splits into N parts, the i-th
    keeping the choices of rows 1..i-1 and forbidding row i's choice; each part's best is
    solved (all parts of a step in one ``assign_batch`` call) and queued. The k-best global
    hypotheses of a track-oriented MHT are drawn this way.
    """
    import heapq

    cost = np.asarray(cost, float)
    N, M = cost.shape
    if k < 1:
        raise ValueError(f"k = {k}: must be >= 1")
    u = np.broadcast_to(np.asarray(unassigned_cost, float), (N,))
    if N == 0:
        return [(0.0, np.zeros(0, np.int64))]
    aug = np.full((N, M + N), np.inf)  # private dummy column M + i for "row i unassigned"
    aug[:, :M] = cost
    aug[np.arange(N), M + np.arange(N)] = u

    def solve(problems):
        """Best assignment of each augmented problem; None where infeasible."""
        out = assign_batch(np.stack(problems))
        res = []
        for a, cols in zip(problems, out, strict=True):  # the parts of one step, a few
            if np.any(cols < 0):
                res.append(None)
                continue
            res.append((float(a[np.arange(N), cols].sum()), cols))
        return res

    first = solve([aug])[0]
    if first is None:
        return []
    heap = [(first[0], 0, aug, first[1])]
    serial = 1
    found = []
    while heap and len(found) < k:
        total, _, prob, cols = heapq.heappop(heap)
        found.append((total, np.where(cols < M, cols, -1)))
        parts = []
        fixed = prob.copy()
        for i in range(N):  # part i: rows < i keep their choice, row i's choice is forbidden
            part = fixed.copy()
            part[i, cols[i]] = np.inf
            parts.append(part)
            keep = fixed[i, cols[i]]
            fixed[i, :] = np.inf
            fixed[:, cols[i]] = np.inf
            fixed[i, cols[i]] = keep
        for part, sol in zip(parts, solve(parts), strict=True):
            if sol is not None:
                heapq.heappush(heap, (sol[0], serial, part, sol[1]))
                serial += 1
    return found
