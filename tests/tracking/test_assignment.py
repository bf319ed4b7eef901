"""The batched assignment solver against scipy's linear_sum_assignment, problem by problem."""
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from core.tracking.assignment import assign_batch, assignment_cost


def scipy_cost(c):
    r, k = linear_sum_assignment(c)
    return c[r, k].sum(), len(r)


@pytest.mark.parametrize("N,M", [(1, 1), (3, 3), (5, 8), (8, 5), (12, 12)])
def test_square_and_rectangular_problems_match_scipy(N, M):
    rng = np.random.default_rng(N * 100 + M)
    cost = rng.exponential(size=(200, N, M))
    out = assign_batch(cost)
    got = assignment_cost(cost, out)
    for b in range(cost.shape[0]):  # the reference, one problem at a time
        ref, npairs = scipy_cost(cost[b])
        assert got[b] == pytest.approx(ref, rel=1e-12)
        assert (out[b] >= 0).sum() == npairs == min(N, M)
        cols = out[b][out[b] >= 0]
        assert len(set(cols.tolist())) == cols.size  # distinct columns


def test_integer_costs_with_ties_reach_the_optimum():
    rng = np.random.default_rng(7)
    cost = rng.integers(0, 3, size=(300, 6, 6)).astype(float)
    got = assignment_cost(cost, assign_batch(cost))
    ref = np.array([scipy_cost(c)[0] for c in cost])
    np.testing.assert_array_equal(got, ref)


def test_masked_rows_and_columns_take_no_part():
    rng = np.random.default_rng(3)
    cost = rng.exponential(size=(100, 6, 7))
    row_ok = rng.random((100, 6)) < 0.7
    col_ok = rng.random((100, 7)) < 0.7
    out = assign_batch(cost, row_ok, col_ok)
    for b in range(100):
        r, k = np.flatnonzero(row_ok[b]), np.flatnonzero(col_ok[b])
        assert np.all(out[b][~row_ok[b]] == -1)
        assert np.all(col_ok[b][out[b][out[b] >= 0]])
        ref = scipy_cost(cost[b][np.ix_(r, k)])[0] if r.size and k.size else 0.0
        assert assignment_cost(cost[b:b + 1], out[b:b + 1])[0] == pytest.approx(ref, rel=1e-12)


def test_gated_pairs_and_the_cost_of_leaving_a_row_out():
    """Hand-worked: rows are tracks, columns reports; track 0 may take only report 1 (cost 2),
    track 1 report 0 (5) or report 1 (1); leaving a track out costs 4. The candidates:
    {0->1, 1->0} = 7, {0->1, 1 out} = 6, {0 out, 1->1} = 5, {0 out, 1->0} = 9, both out = 8:
    the best is track 1 -> report 1 with track 0 left out (5)."""
    inf = np.inf
    cost = np.array([[[inf, 2.0], [5.0, 1.0]]])
    out = assign_batch(cost, unassigned_cost=4.0)
    assert out.tolist() == [[-1, 1]]
    # without the option of leaving a row out, both are paired: 2 + 5 = 7
    assert assign_batch(cost).tolist() == [[1, 0]]
    # a row whose every pair is forbidden stays out
    assert assign_batch(np.array([[[inf, inf], [1.0, 2.0]]])).tolist() == [[-1, 0]]


def test_empty_and_bad_input():
    assert assign_batch(np.zeros((3, 0, 4))).shape == (3, 0)
    assert (assign_batch(np.zeros((2, 3, 0))) == -1).all()
    with pytest.raises(ValueError, match="NaN"):
        assign_batch(np.full((1, 2, 2), np.nan))
    with pytest.raises(ValueError, match=r"\(B, N, M\)"):
        assign_batch(np.zeros((2, 2)))


def test_leaving_rows_out_matches_scipy_on_the_augmented_problem():
    """Reference: scipy on [C | D] with D = diag(u) (a private 'no report' column per row, the
    off-diagonal of D forbidden by a large cost) and gated pairs given the same large cost."""
    rng = np.random.default_rng(11)
    B, N, M = 150, 5, 4
    cost = rng.exponential(size=(B, N, M)) * 3
    cost[rng.random(cost.shape) < 0.3] = np.inf
    u = rng.uniform(0.5, 3.0, size=B)
    out = assign_batch(cost, unassigned_cost=u)
    big = 1e9
    for b in range(B):
        aug = np.full((N, M + N), big)
        aug[:, :M] = np.where(np.isfinite(cost[b]), cost[b], big)
        aug[np.arange(N), M + np.arange(N)] = u[b]
        r, k = linear_sum_assignment(aug)
        ref = aug[r, k].sum()
        paired = out[b] >= 0
        got = cost[b][np.flatnonzero(paired), out[b][paired]].sum() + u[b] * (~paired).sum()
        assert got == pytest.approx(ref, rel=1e-12)
        assert np.isfinite(cost[b][np.flatnonzero(paired), out[b][paired]]).all()


def brute_force(cost, u):
    """Every assignment (each row a distinct column or none), as sorted costs."""
    import itertools

    N, M = cost.shape
    totals = []
    for choice in itertools.product(range(-1, M), repeat=N):
        cols = [c for c in choice if c >= 0]
        if len(cols) != len(set(cols)):
            continue
        t = sum(u[i] if c < 0 else cost[i, c] for i, c in enumerate(choice))
        if np.isfinite(t):
            totals.append(t)
    return sorted(totals)


@pytest.mark.parametrize("seed", range(6))
def test_k_best_assignments_match_brute_force(seed):
    from core.tracking.assignment import k_best_assignments

    rng = np.random.default_rng(seed)
    N, M = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    cost = rng.exponential(size=(N, M)) * 3
    cost[rng.random(cost.shape) < 0.25] = np.inf
    u = rng.uniform(0.5, 3.0, size=N)
    ref = brute_force(cost, u)
    got = k_best_assignments(cost, u, k=12)
    assert len(got) == min(12, len(ref))
    np.testing.assert_allclose([g[0] for g in got], ref[:len(got)], rtol=1e-12)
    # each is a valid assignment with the cost stated, and they are distinct
    seen = set()
    for total, a in got:
        cols = a[a >= 0]
        assert len(set(cols.tolist())) == cols.size
        t = sum(u[i] if c < 0 else cost[i, c] for i, c in enumerate(a))
        assert t == pytest.approx(total, rel=1e-12)
        seen.add(tuple(a.tolist()))
    assert len(seen) == len(got)


def test_k_best_edge_cases():
    from core.tracking.assignment import k_best_assignments

    empty = k_best_assignments(np.zeros((0, 3)), 1.0, 3)  # no rows: one (empty) assignment
    assert len(empty) == 1 and empty[0][0] == 0.0 and empty[0][1].size == 0
    # one row, one column: take it (1) or leave it (2)
    got = k_best_assignments(np.array([[1.0]]), 2.0, 5)
    assert [(c, a.tolist()) for c, a in got] == [(1.0, [0]), (2.0, [-1])]
    with pytest.raises(ValueError, match="k = 0"):
        k_best_assignments(np.ones((1, 1)), 1.0, 0)


def test_a_cost_of_leaving_out_per_row():
    """Rows 0 and 1 both want column 0 (costs 1 and 2). Leaving row 0 out costs 10, row 1 only
    1.5: the best is row 0 -> 0 and row 1 out (1 + 1.5 = 2.5 < 2 + 10)."""
    cost = np.array([[[1.0, np.inf], [2.0, np.inf]]])
    assert assign_batch(cost, unassigned_cost=np.array([[10.0, 1.5]])).tolist() == [[0, -1]]
    # a scalar or one cost per problem apply to every row alike
    assert assign_batch(cost, unassigned_cost=1.5).tolist() == [[0, -1]]
    assert assign_batch(cost, unassigned_cost=np.array([0.5])).tolist() == [[-1, -1]]
