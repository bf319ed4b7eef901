"""The MHT's two hypothesis rules in core/tracking/tracker.py, each against a reference built in the test.

* ``mht_select``: global hypotheses of random small clusters, from the exact branch and bound
  (``max_enum`` = ``MAX_ENUMERATED``) and from the Murty fallback with its conflict repair
  (``max_enum`` = 0: no cluster is enumerated), against a brute-force enumeration written here
  with ``itertools.product``; and the two paths against each other where the fallback is exact.
* ``mht_branch``: two branches of one track tree that reach the same hypothesis, built by hand,
  are merged into one leaf with the larger score (not the log-sum-exp of the two).
"""
import itertools
import math

import numpy as np
import pytest

from core.tracking.bundles import LeafScores, Leaves, ReportWindow, SelectRule
from core.tracking.hypotheses import MAX_ENUMERATED, mht_branch, mht_select

# ---------------------------------------------------------------------------------------------
# mht_select against brute force

N = 3  # report-history window (N-scan 3): this dwell, the dwell before and the one before that
STRIDE = 6  # report ids per dwell: dwell d has ids d * STRIDE .. d * STRIDE + 5
J = 3  # reports at this dwell (ids RID + 0..2), shared by every family
RID = 2 * STRIDE  # this dwell's first id; the window starts at id 0 (rid_lo)
PRUNE, AMB, MAX_LEAVES = 9.2, 4.6, 2  # the scenario's prune and ambiguity gaps; a cap that binds


def _problem(rng, private=False, distinct=False, positive_miss=False):
    """A random cluster problem: 2-6 families, 1-3 leaves each, leaves (family, score, report, hist, road).

    hist = (this dwell's id or -1, the id one dwell ago or -1, two dwells ago or -1). This dwell's
    reports are shared by all families; the earlier ids too unless ``private`` (then family f
    can only have id d * STRIDE + f at dwell d: no conflict before this dwell). ``distinct``:
    a family's leaves have different reports at this dwell; ``positive_miss``: miss leaves
    score > 0. A family has no two leaves with the same history and road (mht_branch merges them).
    """
    F = int(rng.integers(2, 7))
    leaves = []
    for f in range(F):
        want = int(rng.integers(1, 4))
        keys = set()
        while len(keys) < want:
            j = int(rng.integers(-1, J))
            if distinct and any(k[0] == j for k in keys):
                continue
            older = []
            for dwell in (1, 0):
                pool = [-1, dwell * STRIDE + f] if private else [-1] + [dwell * STRIDE + x for x in range(J)]
                older.append(int(rng.choice(pool)))
            key = (j, *older, int(rng.integers(0, 2)))
            if key in keys:
                continue
            keys.add(key)
            s = float(rng.normal(3.0, 4.0))
            if positive_miss and j < 0:
                s = abs(s) + 0.1
            leaves.append((f, s, j, (RID + j if j >= 0 else -1, older[0], older[1]), key[3]))
    return F, leaves


def _run_select(F, leaves, k, max_enum, prune=PRUNE):
    """mht_select on one problem (two extra inactive slots, which must stay inactive)."""
    P = len(leaves) + 2
    active = np.zeros((1, P), bool)
    active[0, :len(leaves)] = True
    family = np.zeros((1, P), np.int64)
    score = np.zeros((1, P))
    report = np.full((1, P), -1, np.int64)
    hist = np.full((1, P, N), -1, np.int64)
    road = np.zeros((1, P), np.int64)
    for p, (f, s, j, h, rd) in enumerate(leaves):
        family[0, p], score[0, p], report[0, p], hist[0, p], road[0, p] = f, s, j, h, rd
    f_best = np.empty((1, F), np.int64)
    f_amb = np.empty((1, F), bool)
    mht_select(Leaves(active, family, score, report, hist, road), np.ones((1, F), bool),
               SelectRule(k, prune, AMB, MAX_LEAVES, float(max_enum)), ReportWindow(RID, 0, STRIDE), f_best, f_amb,
               1)  # one chunk (core.tracking.parallel)
    assert not active[0, len(leaves):].any()
    return f_best[0].tolist(), f_amb[0].tolist(), active[0, :len(leaves)].tolist()


def _ids(leaves, p):
    return [r for r in leaves[p][3] if r >= 0]


def _clusters(F, leaves):
    """Each family's cluster root: families sharing any report id in the window are joined."""
    root = list(range(F))

    def find(x):
        while root[x] != x:
            x = root[x]
        return x

    owner = {}
    for p, leaf in enumerate(leaves):
        for r in _ids(leaves, p):
            if r in owner:
                a, b = find(owner[r]), find(leaf[0])
                root[max(a, b)] = min(a, b)
            else:
                owner[r] = leaf[0]
    return [find(f) for f in range(F)]


def _feasible(leaves, choice):
    ids = [r for p in choice if p >= 0 for r in _ids(leaves, p)]
    return len(ids) == len(set(ids))


def _total(leaves, choice):
    return sum(leaves[p][1] for p in choice if p >= 0)


def _exact_hypotheses(leaves, rows):
    """Every global hypothesis of a cluster, best first: each family one leaf or none (-1), no
    report id twice in the window (module docstring, step 4)."""
    opts = [[p for p, leaf in enumerate(leaves) if leaf[0] == f] + [-1] for f in rows]
    hyps = [(_total(leaves, c), c) for c in itertools.product(*opts) if _feasible(leaves, c)]
    return sorted(hyps, key=lambda t: -t[0])


def _column_options(leaves, f):
    """Murty's options for family f: (column, leaf), the best leaf per report of this dwell and
    the family's "no report" column, which holds its best miss leaf if that scores > 0 (else no
    leaf: the track is absent, score 0)."""
    best = {}
    for p, leaf in enumerate(leaves):
        if leaf[0] == f and (leaf[2] not in best or leaf[1] > leaves[best[leaf[2]]][1]):
            best[leaf[2]] = p
    none = best.pop(-1, -1)
    if none >= 0 and leaves[none][1] <= 0.0:
        none = -1
    return [(j, p) for j, p in best.items()] + [(-1, none)]


def _murty_hypotheses(leaves, rows):
    """Every assignment of Murty's problem, best first: a column per family, no report of this
    dwell twice (earlier reports are not looked at)."""
    hyps = []
    for c in itertools.product(*[_column_options(leaves, f) for f in rows]):
        cols = [j for j, _ in c if j >= 0]
        if len(cols) == len(set(cols)):
            hyps.append((_total(leaves, [p for _, p in c]), [p for _, p in c], [j for j, _ in c]))
    return sorted(hyps, key=lambda t: -t[0])


def _reference(F, leaves, k, murty, prune=PRUNE):
    """mht_select's documented rule (module docstring step 4 and its docstring), by brute force.

    Per cluster the k best hypotheses (exact: all joint choices; murty: Murty's assignments);
    leaves in one within ``prune`` of the best are kept; the best gives f_best; a family is
    ambiguous when a hypothesis within AMB gives it another choice (exact: another report or road,
    or none vs a leaf; murty: another column). Then each family's best leaf stays, N-scan (agree
    with the reference leaf on the report N - 1 dwells ago), at most MAX_LEAVES (the worst go);
    murty only: conflicts on earlier reports repaired in score order, each family taking its
    next-best kept leaf (or none) and becoming ambiguous.
    """
    P = len(leaves)
    sc = [leaf[1] for leaf in leaves]
    keep = [False] * P
    f_best, f_amb = [-1] * F, [False] * F
    roots = _clusters(F, leaves)
    for root in sorted(set(roots)):
        rows = [f for f in range(F) if roots[f] == root]
        if murty:  # what a hypothesis gives each family: its column
            hyps = _murty_hypotheses(leaves, rows)[:k]
        else:  # its (report, road), or None
            hyps = [(t, c, [(leaves[p][2], leaves[p][4]) if p >= 0 else None for p in c])
                    for t, c in _exact_hypotheses(leaves, rows)[:k]]
        for h, (tot, choice, what) in enumerate(hyps):
            if tot < hyps[0][0] - prune:
                break
            for i, f in enumerate(rows):
                if choice[i] >= 0:
                    keep[choice[i]] = True
                if h == 0:
                    f_best[f] = choice[i]
                elif tot >= hyps[0][0] - AMB and what[i] != hyps[0][2][i]:
                    f_amb[f] = True
    for f in range(F):
        mine = [p for p in range(P) if leaves[p][0] == f]
        best_any = max(mine, key=lambda p: sc[p])
        keep[best_any] = True
        ref = f_best[f] if f_best[f] >= 0 else best_any
        for p in mine:
            if keep[p] and p != ref and leaves[p][3][N - 1] != leaves[ref][3][N - 1]:
                keep[p] = False
        kept = sorted((p for p in mine if keep[p] and p != ref), key=lambda p: sc[p])
        for p in kept[:max(0, len(kept) + 1 - MAX_LEAVES)]:
            keep[p] = False
    if murty:
        used = set()
        for f in sorted((f for f in range(F) if f_best[f] >= 0), key=lambda f: -sc[f_best[f]]):
            cand = f_best[f]
            while cand >= 0 and used & set(_ids(leaves, cand)):
                f_amb[f] = True
                lower = [q for q in range(P) if keep[q] and leaves[q][0] == f and sc[q] < sc[cand]]
                cand = max(lower, key=lambda q: sc[q]) if lower else -1
            f_best[f] = cand
            if cand >= 0:
                keep[cand] = True
                used |= set(_ids(leaves, cand))
    return f_best, f_amb, keep


def test_exact_hypothesis_search_matches_brute_force():
    """The exact path (every cluster has at most 4^6 joint choices <= MAX_ENUMERATED) on 300
    random problems (one or more clusters each) with shared reports at all three dwells of the
    window: each family's leaf in the best global hypothesis, the ambiguity flags and the leaves
    kept (prune gap, k = 5 best, N-scan, at most 2 leaves) equal those of ``_reference``, which
    enumerates every joint choice with itertools.product and applies the documented rule."""
    rng = np.random.default_rng(20)
    for _ in range(300):
        F, leaves = _problem(rng)
        assert _run_select(F, leaves, 5, MAX_ENUMERATED) == _reference(F, leaves, 5, murty=False), leaves


def test_murty_fallback_follows_its_documented_rule():
    """The fallback path (max_enum = 0: no cluster is enumerated) on 300 random problems equals
    ``_reference`` with murty=True: Murty's k = 5 best assignments found by enumerating every
    assignment of its problem (rows families, columns this dwell's reports plus "no report",
    costs minus the best leaf score), then the same pruning, then the repair of conflicts on the
    earlier reports in score order."""
    rng = np.random.default_rng(21)
    for _ in range(300):
        F, leaves = _problem(rng)
        assert _run_select(F, leaves, 5, 0) == _reference(F, leaves, 5, murty=True), leaves


def test_murty_fallback_is_exact_where_no_repair_is_needed():
    """The fallback against the exact search (and both against brute force) on 400 random
    clusters, 300 with shared earlier reports and 100 without.

    What the fallback guarantees: its best global hypothesis is feasible (no report twice in the
    window) and scores at most the exact best (the brute-force maximum over all joint choices).
    When Murty's best assignment uses no earlier report twice, no repair is needed and it is the
    exact best: Murty's problem relaxes the exact one (it ignores earlier reports), so its best,
    when feasible, is optimal. When the repair was needed it may fall short of the exact best
    (it is a greedy step), and the repaired families are marked ambiguous. Expected values: the
    brute-force maximum (``_exact_hypotheses``) and Murty's best by enumeration (``_murty_hypotheses``).
    """
    rng = np.random.default_rng(22)
    n_exact = n_repaired = n_short = 0
    for i in range(400):
        F, leaves = _problem(rng, private=i >= 300)
        best_m, amb_m, _ = _run_select(F, leaves, 5, 0)
        best_x, _, _ = _run_select(F, leaves, 5, MAX_ENUMERATED)
        roots = _clusters(F, leaves)
        brute = sum(_exact_hypotheses(leaves, [f for f in range(F) if roots[f] == r])[0][0] for r in set(roots))
        assert math.isclose(_total(leaves, best_x), brute, rel_tol=1e-12, abs_tol=1e-9)
        assert all(p < 0 or leaves[p][0] == f for f, p in enumerate(best_m))
        assert _feasible(leaves, best_m)
        assert _total(leaves, best_m) <= brute + 1e-9
        relaxed = [None] * F  # Murty's best assignment, before the repair
        for r in set(roots):
            rows = [f for f in range(F) if roots[f] == r]
            for f, p in zip(rows, _murty_hypotheses(leaves, rows)[0][1], strict=True):
                relaxed[f] = p
        if _feasible(leaves, relaxed):
            n_exact += 1
            assert best_m == relaxed == best_x, leaves
        else:
            n_repaired += 1
            assert all(amb_m[f] for f in range(F) if best_m[f] != relaxed[f])
            n_short += _total(leaves, best_m) < brute - 1e-9
    # both cases exercised; the repair is not exact (measured, this seed: 199 problems needed no
    # repair, 201 did, and 97 of those fell below the exact best)
    assert n_exact >= 150 and n_repaired >= 150 and n_short >= 50


def test_murty_fallback_keeps_what_the_exact_search_keeps_when_its_problem_is_the_same():
    """On 200 problems where Murty's assignments are the exact joint choices (no report shared
    before this dwell, a family's leaves have different reports at this dwell, miss leaves score
    > 0, so "no report" is the miss leaf) the two paths keep the same leaves, pick the same best
    hypothesis and flag the same families with a report as ambiguous (a family without one is
    never a fiducial; the exact path also flags "miss leaf" against "absent", Murty cannot).
    k = 64 with a prune gap of 4 so that every hypothesis within the gap is among the k best
    (checked on the brute-force enumeration): the k-best lists then agree within the gap."""
    rng = np.random.default_rng(23)
    for _ in range(200):
        F, leaves = _problem(rng, private=True, distinct=True, positive_miss=True)
        roots = _clusters(F, leaves)
        for r in set(roots):
            hyps = _exact_hypotheses(leaves, [f for f in range(F) if roots[f] == r])
            assert sum(t >= hyps[0][0] - 4.0 for t, _ in hyps) < 64
        best_m, amb_m, keep_m = _run_select(F, leaves, 64, 0, prune=4.0)
        best_x, amb_x, keep_x = _run_select(F, leaves, 64, MAX_ENUMERATED, prune=4.0)
        assert best_m == best_x and keep_m == keep_x, leaves
        with_report = [f for f in range(F) if best_x[f] >= 0 and leaves[best_x[f]][2] >= 0]
        assert [amb_m[f] for f in with_report] == [amb_x[f] for f in with_report], leaves


# ---------------------------------------------------------------------------------------------
# mht_branch: the merge of identical branches, by hand

LN_PD, LN_MISS = math.log(0.9), math.log(0.1)
LN_BETA = -5.0  # ln of the false-report density of both reports


def _branch(hist1=(4, 1), road1=0, family1=0, ll1=-2.0):
    """Two leaves of one track tree at dwell 2 (ids 6, 7 this dwell; 3..5 the dwell before; 0..2
    the one before that), N = 2. Leaf 0: score 10, history (4, 0) (report 1 of the last dwell,
    report 0 of the one before), ln N(y; 0, S) = -3 for report 0. Leaf 1: score 8, history
    ``hist1``, ``ll1`` for report 0. Report 1 is in neither gate. Four road slots, two free."""
    ll = np.full((1, 4, 2), -np.inf)
    ll[0, 0, 0], ll[0, 1, 0] = -3.0, ll1
    active = np.array([[True, True, False, False]])
    family = np.array([[0, family1, 0, 0]], np.int64)
    score = np.array([[10.0, 8.0, 0.0, 0.0]])
    report = np.array([[1, hist1[0] - 3, -1, -1]], np.int64)
    hist = np.array([[[4, 0], list(hist1), [-1, -1], [-1, -1]]], np.int64)
    road = np.array([[0, road1, -1, -1]], np.int64)
    src, dropped = np.empty((1, 4), np.int64), np.zeros(1, np.int64)
    mht_branch(ll, Leaves(active, family, score, report, hist, road), np.ones((1, 2), bool),
               LeafScores(LN_PD, LN_MISS, np.full((1, 2), LN_BETA)), 6, 0, 3, src, dropped, 1)
    assert dropped.tolist() == [0]
    return active[0].tolist(), score[0], report[0].tolist(), hist[0].tolist(), src[0].tolist()


def test_branches_reaching_the_same_hypothesis_merge_to_the_best_score():
    """Leaves 0 and 1 differ only in the report of two dwells ago, which leaves the N = 2 window
    now: their children with the same report this dwell (or both missed) have the same road and
    report history, the same hypothesis. By hand (score + ln Pd + ln N - ln beta_FA for a hit,
    score + ln(1 - Pd) for a miss, Pd = 0.9):
    leaf 0: hit 10 + ln 0.9 - 3 + 5 = 11.8946, miss 10 + ln 0.1 = 7.6974;
    leaf 1: hit 8 + ln 0.9 - 2 + 5 = 10.8946, miss 8 + ln 0.1 = 5.6974.
    Leaf 0 branches first (slot order): its hit stays in slot 0, its miss takes free slot 2.
    Leaf 1's children merge into those; the larger score stays (max, not the log-sum-exp
    11.8946 + ln(1 + e^-1) = 12.2079), and leaf 1's slot is freed: two leaves, not four."""
    active, score, report, hist, src = _branch()
    assert active == [True, False, True, False]
    assert score[0] == pytest.approx(10 + LN_PD - 3 + 5, abs=1e-12)
    assert score[0] == pytest.approx(11.894639, abs=1e-6)
    assert score[2] == pytest.approx(10 + LN_MISS, abs=1e-12)
    assert report[0] == 0 and report[2] == -1
    assert hist[0] == [6, 4] and hist[2] == [-1, 4]
    assert src == [-1, -1, 0, -1]  # slot 2 takes leaf 0's predicted state; slot 0 keeps its own


def test_merge_keeps_the_better_branch_with_its_state():
    """As above, but leaf 1 fits report 0 better (ln N = +0.5): its hit scores
    8 + ln 0.9 + 0.5 + 5 = 13.3946 > 11.8946, so the merged leaf (slot 0) takes that score, not
    the log-sum-exp 13.3946 + ln(1 + e^-1.5) = 13.5960, and leaf 1's predicted state
    (src = 1: the caller copies slot 1's filter into slot 0). The misses merge as before (7.6974
    from leaf 0 stays)."""
    active, score, report, hist, src = _branch(ll1=0.5)
    assert active == [True, False, True, False]
    assert score[0] == pytest.approx(8 + LN_PD + 0.5 + 5, abs=1e-12)
    assert score[0] == pytest.approx(13.394639, abs=1e-6)
    assert score[2] == pytest.approx(10 + LN_MISS, abs=1e-12)
    assert hist[0] == [6, 4] and report[0] == 0
    assert src == [1, -1, 0, -1]


@pytest.mark.parametrize("change", ["report in the window", "road", "family"])
def test_branches_that_differ_are_not_merged(change):
    """The same two leaves, but leaf 1 has another report at the last dwell (history (5, 1): it
    stays in the window), or another road, or belongs to another track: the children are
    different hypotheses and all four stay, with the scores computed by hand above
    (leaf 0's hit in slot 0, leaf 1's in slot 1, the misses in free slots 2 and 3)."""
    kw = {"report in the window": {"hist1": (5, 1)}, "road": {"road1": 1}, "family": {"family1": 1}}[change]
    active, score, report, hist, src = _branch(**kw)
    assert active == [True, True, True, True]
    np.testing.assert_allclose(score, [10 + LN_PD + 2, 8 + LN_PD + 3, 10 + LN_MISS, 8 + LN_MISS], rtol=0, atol=1e-12)
    assert report == [0, 0, -1, -1]
    assert src == [-1, -1, 0, 1]


def test_allocate_gives_each_request_the_next_free_slot_of_its_problem():
    """By hand: problem 0 has slots 1 and 3 free, problem 1 only slot 0. Requests in order
    (0, 0, 0, 1, 1), the fourth not wanted: problem 0 gets 1 then 3 then none (-1, its row is
    full), problem 1 gets 0 for the fifth request; the free rows are updated."""
    from core.tracking.pool import allocate

    free = np.array([[False, True, False, True], [True, False, False, False]])
    got = allocate(free, np.array([0, 0, 0, 1, 1]), np.array([True, True, True, False, True]))
    assert got.tolist() == [1, 3, -1, -1, 0]
    assert not free.any()
