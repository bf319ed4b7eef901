"""The MHT's compiled branching and global-hypothesis kernels, and GNN's assignment, against their
earlier versions.

``core.tracking.hypotheses.mht_branch`` and ``mht_select`` were rewritten for speed (a family's
leaves listed once, scratch arrays allocated once per call, no per-cluster allocation). The
expected values come from the kernels as they were (``reference_hypotheses``, a verbatim copy of
commit 84b00ca), run on the same inputs: every real dwell of a short clutter-file MHT run (five
modes, two runs), where clusters, merges, N-scan and the slot pools all occur, must give the
same outputs bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from core import api
from core.tracking import hypotheses, tracker
from core.tracking.bundles import LeafScores, Leaves, ReportWindow, SelectRule
from tests.tracking import reference_hypotheses as ref


def _copies(args):
    return [a.copy() if isinstance(a, np.ndarray) else a for a in args]


def _branch_flat(ll, leaves, z_ok, scores, rid, n_ps, max_children, src_out, dropped_out):
    """mht_branch's bundled arguments as the reference takes them, one by one (the same arrays)."""
    return [ll, *leaves, z_ok, *scores, rid, n_ps, max_children, src_out, dropped_out]


def _branch_bundled(ll, active, family, score, report, hist, road_key, z_ok, ln_pd, ln_miss, ln_beta, rid, n_ps,
                    max_children, src_out, dropped_out):
    """The reference's arguments bundled as mht_branch takes them (the same arrays)."""
    return (ll, Leaves(active, family, score, report, hist, road_key), z_ok, LeafScores(ln_pd, ln_miss, ln_beta), rid,
            n_ps, max_children, src_out, dropped_out)


def _select_flat(leaves, f_active, rule, window, f_best, f_amb):
    """mht_select's bundled arguments as the reference takes them, one by one (the same arrays)."""
    k_best, prune_gap, amb_gap, max_leaves, max_enum = rule
    return [*leaves, f_active, k_best, prune_gap, amb_gap, max_leaves, *window, max_enum, f_best, f_amb]


def _select_bundled(active, family, score, report, hist, road_key, f_active, k_best, prune_gap, amb_gap, max_leaves,
                    rid, rid_lo, stride, max_enum, f_best, f_amb):
    """The reference's arguments bundled as mht_select takes them (the same arrays)."""
    return (Leaves(active, family, score, report, hist, road_key), f_active,
            SelectRule(k_best, prune_gap, amb_gap, max_leaves, max_enum), ReportWindow(rid, rid_lo, stride), f_best,
            f_amb)


def _same(new, old, what):
    for i, (a, b) in enumerate(zip(new, old, strict=True)):
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b, equal_nan=True), f"{what}: argument {i} differs from the reference"


@pytest.fixture(scope="module")
def checked_calls():
    """Run the tracker with both kernels compared at every call; returns the calls made."""
    calls = {"branch": 0, "select": 0, "clusters": 0}
    branch, select = hypotheses.mht_branch, hypotheses.mht_select

    def mht_branch(*args):  # the tracker passes n_chunks last; the reference has no such argument
        flat = _branch_flat(*args[:-1])
        old = _copies(flat)
        ref.mht_branch(*old)
        branch(*args)
        _same(flat, old, "mht_branch")
        calls["branch"] += 1

    def mht_select(*args):
        flat = _select_flat(*args[:-1])
        old = _copies(flat)
        ref.mht_select(*old)
        select(*args)
        _same(flat, old, "mht_select")
        calls["select"] += 1
        calls["clusters"] += int((args[-3] >= 0).sum())  # f_best

    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"),
                             **{"tracker.association": "mht", "time.end_s": 700.0})
    hypotheses.mht_branch, hypotheses.mht_select = mht_branch, mht_select
    tracker.FUSED = False  # the phase-by-phase path (test_dwell: the fused one equals it)
    try:
        api.run(scn, api.PAPER_MODES, runs=2, seed=4)
    finally:
        hypotheses.mht_branch, hypotheses.mht_select = branch, select
        tracker.FUSED = True
    return calls


def test_branching_and_global_hypotheses_match_the_reference_on_a_clutter_run(checked_calls):
    """Every dwell's call agreed (the wrappers assert); and the run did exercise them."""
    assert checked_calls["branch"] > 100
    assert checked_calls["select"] == checked_calls["branch"]
    assert checked_calls["clusters"] > 1000  # families with a best leaf, summed over the calls


def test_kernels_match_the_reference_on_random_pools():
    """Random pools (families of several leaves sharing reports in the window, big enough for
    Murty's fallback in some problems) give the same outputs, run serially and with the six
    problems in 4 uneven chunks (``core.tracking.parallel``)."""
    rng = np.random.default_rng(5)
    B, F, Ps, Pm, N, J = 6, 12, 30, 30, 3, 7
    P = Ps + Pm
    for trial in range(20):
        active = rng.random((B, P)) < 0.5
        family = np.where(active, rng.integers(0, F, (B, P)), -1)
        score = rng.normal(0.0, 3.0, (B, P))
        report = np.where(active, rng.integers(-1, J, (B, P)), -1)
        rid = 10 * J
        hist = np.where(rng.random((B, P, N)) < 0.7, rid - J * np.arange(N) + rng.integers(0, J, (B, P, N)), -1)
        hist[..., 0] = np.where(report >= 0, rid + report, -1)
        road = np.where(np.arange(P) < Ps, -1, rng.integers(0, 3, (B, P)))
        f_active = np.ones((B, F), bool)
        max_enum = 50.0 if trial % 2 else hypotheses.MAX_ENUMERATED  # odd trials: Murty on the larger clusters
        args = (active, family, score, report, hist, road, f_active, 4, 9.2, 2.0, 3, rid, rid - (N - 1) * J, J,
                max_enum, np.empty((B, F), np.int64), np.empty((B, F), bool))
        old = _copies(args)
        ref.mht_select(*old)
        for n_chunks in (1, 4):
            new = _copies(args)
            hypotheses.mht_select(*_select_bundled(*new), n_chunks)
            _same(new, old, f"mht_select, {n_chunks} chunks")
        ll = np.where(rng.random((B, P, J)) < 0.3, rng.normal(-5.0, 2.0, (B, P, J)), -np.inf)
        bargs = (ll, active, family, score, report, hist, road, rng.random((B, J)) < 0.9, np.log(0.9),
                 np.log(0.1), rng.normal(-8.0, 1.0, (B, J)), rid + J, Ps, 4, np.empty((B, P), np.int64),
                 np.zeros(B, np.int64))
        old = _copies(bargs)
        ref.mht_branch(*old)
        for n_chunks in (1, 4):
            new = _copies(bargs)
            hypotheses.mht_branch(*_branch_bundled(*new), n_chunks)
            _same(new, old, f"mht_branch, {n_chunks} chunks")


def test_one_family_clusters_match_the_reference():
    """Pools whose families share no report (every cluster one family, ``_best_of_one``'s path):
    the reference's branch and bound gives the same outputs, with tied scores, scores of 0 (tied
    with "none"), non-finite scores (+-inf: the bound's running total then turns NaN, NaN) and
    families of fewer and of more leaves than the k best."""
    rng = np.random.default_rng(11)
    B, F, Ps, Pm, N = 5, 10, 20, 20, 3
    P, J = Ps + Pm, 3 * F  # each family its own three reports per dwell
    rid = 10 * J
    specials = np.array([0.0, -0.0, np.inf, -np.inf, np.nan])
    n_single = 0
    for trial in range(30):
        active = rng.random((B, P)) < 0.6
        family = np.where(active, rng.integers(0, F, (B, P)), -1)
        score = np.round(rng.normal(0.0, 2.0, (B, P)))  # whole numbers: ties
        if trial % 3 == 0:
            odd = rng.random((B, P)) < 0.1
            score[odd] = specials[rng.integers(0, specials.size, odd.sum())]
        own = 3 * np.maximum(family, 0)[..., None] + rng.integers(0, 3, (B, P, N))  # a family's reports only
        hist = np.where(rng.random((B, P, N)) < 0.7, rid - J * np.arange(N) + own, -1)
        report = np.where(active & (hist[..., 0] >= rid), hist[..., 0] - rid, -1)
        road = np.where(np.arange(P) < Ps, -1, rng.integers(0, 3, (B, P)))
        args = (active, family, score, report, hist, road, np.ones((B, F), bool), 1 + trial % 5, 9.2, 2.0, 4, rid,
                rid - (N - 1) * J, J, hypotheses.MAX_ENUMERATED, np.empty((B, F), np.int64), np.empty((B, F), bool))
        old = _copies(args)
        ref.mht_select(*old)
        new = _copies(args)
        hypotheses.mht_select(*_select_bundled(*new), 2)
        _same(new, old, "mht_select on one-family clusters")
        n_single += int((old[-2] >= 0).sum())
    assert n_single > 300  # families with a leaf in the best hypothesis: the path ran


def test_gnn_assignment_matches_the_batched_assignment_it_replaced():
    """``gnn_assign`` against GNN as it was (commit 84b00ca): the costs -(ln Pd + ll - ln beta)
    over the whole (B, P, J) array into ``assignment.assign_batch`` (itself checked against
    scipy's linear_sum_assignment), then the scores; random gates with clutter columns."""
    from core.tracking.assignment import assign_batch

    rng = np.random.default_rng(8)
    B, P, J = 7, 20, 9
    ln_pd, ln_miss = np.log(0.9), np.log(0.1)
    for _ in range(10):
        active = rng.random((B, P)) < 0.6
        ll = np.where(rng.random((B, P, J)) < 0.3, rng.normal(-6.0, 2.0, (B, P, J)), -np.inf)
        z_ok = rng.random((B, J)) < 0.8
        ln_beta = rng.normal(-9.0, 1.0, (B, J))
        score = rng.normal(0.0, 3.0, (B, P))
        cost = -(ln_pd + ll - ln_beta[:, None, :])
        assign = assign_batch(cost, active, z_ok, unassigned_cost=np.full((B, P), -ln_miss))
        report_ref = np.where(active, assign, -1)
        score_ref = score + np.where(active, np.where(
            report_ref >= 0,
            ln_pd + np.take_along_axis(ll, np.maximum(report_ref, 0)[..., None], axis=2)[..., 0]
            - np.take_along_axis(ln_beta, np.maximum(report_ref, 0), axis=1), ln_miss), 0.0)
        assert (report_ref >= 0).sum() > 10
        for n_chunks in (1, 3):
            report, sc = np.full((B, P), 5, np.int64), score.copy()
            hypotheses.gnn_assign(ll, active, z_ok, ln_beta, ln_pd, ln_miss, sc, report, n_chunks)
            assert np.array_equal(report, report_ref) and np.array_equal(sc, score_ref), n_chunks
