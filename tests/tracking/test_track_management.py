"""Track management rules on scripted hit/miss sequences, gates and speed histories; the
expected states are worked out by hand from the rules in core.tracking.track_management's docstring."""
import numpy as np
import pytest

from core.tracking.pool import TrackPool
from core.tracking.track_management import (
    CONFIRMED,
    FREE,
    TENTATIVE,
    ambiguous_tracks,
    recognised_static,
    update_status,
)


def run_script(hits, observable=None, m=3, n=4, max_misses=3):
    """Start a track with a hit, then apply the scripted dwells; returns the status after each."""
    status, history, chances, misses = np.array(TENTATIVE), np.uint64(1), np.array(1), np.array(0)
    observable = [True] * len(hits) if observable is None else observable
    out = []
    for h, o in zip(hits, observable, strict=True):
        status, history, chances, misses = update_status(status, history, chances, misses, np.array(h),
                                                         np.array(o), m, n, max_misses)
        out.append(int(status))
    return out


def test_three_of_four_confirms():
    # start hit + hit, miss, hit: 3 hits in 4 chances -> confirmed at the 4th chance
    assert run_script([1, 0, 1]) == [TENTATIVE, TENTATIVE, CONFIRMED]
    # start hit + hit + hit: confirmed at the 3rd
    assert run_script([1, 1]) == [TENTATIVE, CONFIRMED]


def test_a_tentative_track_that_cannot_reach_m_is_dropped():
    # start hit, miss (1 hit, 2 chances: 1 + 2 left = 3 still possible), miss (3 chances:
    # 1 + 1 left = 2 < 3) -> dropped
    assert run_script([0, 0]) == [TENTATIVE, FREE]


def test_confirmed_track_is_deleted_after_consecutive_misses_only():
    # confirmed after [1, 1]; then miss, miss, hit (reset), miss, miss, miss -> deleted at the 3rd
    assert run_script([1, 1, 0, 0, 1, 0, 0, 0]) == [TENTATIVE, CONFIRMED, CONFIRMED, CONFIRMED, CONFIRMED,
                                                    CONFIRMED, CONFIRMED, FREE]


def test_dwells_that_could_not_see_the_track_do_not_count():
    # a sensor in its turn: two unobservable misses change nothing, then two hits confirm
    assert run_script([0, 0, 1, 1], observable=[False, False, True, True]) == [TENTATIVE, TENTATIVE, TENTATIVE,
                                                                              CONFIRMED]


def test_many_slots_at_once_and_free_slots_stay_free():
    status = np.array([[TENTATIVE, CONFIRMED, FREE]] * 2)
    history = np.array([[0b11, 0b1111, 0]] * 2, np.uint64)
    chances = np.array([[2, 9, 0]] * 2)
    misses = np.array([[0, 2, 0]] * 2)
    hit = np.array([[True, False, True], [False, True, True]])
    s, h, c, mi = update_status(status, history, chances, misses, hit, np.ones_like(hit))
    # row 0: tentative 0b111 -> confirmed; confirmed 3rd miss -> free; free stays free
    # row 1: tentative 0b110 (2 hits, 1 chance left: 3 possible) stays; confirmed hit keeps
    assert s.tolist() == [[CONFIRMED, FREE, FREE], [TENTATIVE, CONFIRMED, FREE]]
    assert mi[1, 1] == 0 and c[0, 2] == 0


def test_bad_rule_parameters_are_named():
    with pytest.raises(ValueError, match="m = 5, n = 4"):
        update_status(np.array(1), np.uint64(1), np.array(1), np.array(0), np.array(True), np.array(True), 5, 4)
    with pytest.raises(ValueError, match="max_misses = 0"):
        update_status(np.array(1), np.uint64(1), np.array(1), np.array(0), np.array(True), np.array(True),
                      max_misses=0)


def test_ambiguity_rule():
    # 3 tracks, 3 reports. Track 0's gate holds reports 0 and 1 (crowded); report 1 is also in
    # track 1's gate (shared); track 2 has report 2 alone in its gate; track 1 took report 1.
    in_gate = np.array([[1, 1, 0], [0, 1, 0], [0, 0, 1]], bool)
    assign = np.array([0, 1, 2])
    assert ambiguous_tracks(in_gate, assign).tolist() == [True, True, False]
    # a track without a report is never ambiguous
    assert ambiguous_tracks(in_gate, np.array([-1, 1, 2])).tolist() == [False, True, False]
    # batched over leading axes
    out = ambiguous_tracks(np.stack([in_gate, np.eye(3, dtype=bool)]), np.stack([assign, assign]))
    assert out.tolist() == [[True, True, False], [False, False, False]]


def test_static_recognition():
    """The window mean against its standard error sqrt(sum sigma^2) / W, worked by hand:
    W = 10, sigma = 2 m/s each -> standard error 0.632 m/s, 3 of them 1.90 m/s, capped at 1 m/s."""
    W = 12
    sig = np.full((W, 4), 2.0)
    speed = np.zeros((W, 4))
    speed[:, 0] = np.array([1.0, -1.0] * 6)  # noisy but zero on average: static
    speed[:, 1] = 2.5  # a mover just over the MDV: every single entry is within 3 sigma of zero
    speed[-10:, 2] = 0.9  # mean 0.9 m/s: within 3 standard errors and under 1 m/s
    speed[-10:, 3] = 1.1  # mean 1.1 m/s: within 3 standard errors but over 1 m/s
    upd = np.ones((W, 4), bool)
    assert np.all(np.abs(speed[:, 1]) <= 3 * sig[:, 1])
    assert recognised_static(speed, sig, upd, window=10).tolist() == [True, False, True, False]
    # the same with a larger cap: the 1.1 m/s track passes, the 2.5 m/s one does not (> 1.90)
    assert recognised_static(speed, sig, upd, window=10, max_speed_mps=5.0).tolist() == [True, False, True, True]
    # a gap in the updates: not enough evidence yet
    upd[-1, 0] = False
    assert not recognised_static(speed, sig, upd, window=10)[0]
    with pytest.raises(ValueError, match="window = 20"):
        recognised_static(speed, sig, upd, window=20)


def manage_reference(pool, cfg, z, ll, srr, rep_track_k):
    """The NumPy track-management phase that track_management.manage compiles (its code before
    the kernel, kept as the reference): the array rules above on the best leaves, in place."""
    from core.tracking.track_management import FREE as FREE_

    Ps = pool.Ps
    B, F = pool.f_active.shape
    f_best, f_active = pool.f_best, pool.f_active
    has_best = f_best >= 0
    best_p = np.maximum(f_best, 0)
    best_rep = np.where(has_best, np.take_along_axis(pool.report, best_p, axis=1), -1)  # (B, F)
    in_gate = np.take_along_axis(ll, best_p[..., None], axis=1) > -np.inf  # (B, F, J)
    in_gate &= (f_active & has_best)[..., None]
    pool.f_amb |= ambiguous_tracks(in_gate, best_rep)
    st_upd = has_best & (best_rep >= 0) & (f_best < Ps) & f_active
    if st_upd.any():
        bb, ff = np.nonzero(st_upd)
        pp = f_best[bb, ff]
        v = z[bb, best_rep[bb, ff], 2] - pool.zp_s[bb * Ps + pp, 2]
        slot = pool.f_rn[bb, ff] % cfg.static_window
        pool.f_rv[bb, ff, slot] = v
        pool.f_rvar[bb, ff, slot] = srr[bb, pp]
        pool.f_rn[bb, ff] += 1
    hit = has_best & (best_rep >= 0)
    pool.f_status, pool.f_bits, pool.f_chances, pool.f_misses = update_status(
        pool.f_status, pool.f_bits, pool.f_chances, pool.f_misses, hit, f_active, cfg.confirm_m, cfg.confirm_n,
        cfg.delete_misses)
    active, family = pool.active, pool.family
    has_leaf = np.zeros((B, F), bool)
    bb, pp = np.nonzero(active)
    has_leaf[bb, family[bb, pp]] = True
    gone = f_active & ((pool.f_status == FREE_) | ~has_leaf)
    if gone.any():
        kill = gone[np.arange(B)[:, None], np.maximum(family, 0)] & active
        active &= ~kill
        f_active &= ~gone
        pool.f_status[gone] = FREE_
        f_best[gone] = -1
        pool.f_sv[gone] = -1
    bb, ff = np.nonzero(f_active & (f_best >= 0) & (best_rep >= 0))
    rep_track_k[bb, best_rep[bb, ff]] = pool.f_uid[bb, ff]
    used_rep = np.zeros((B, z.shape[1]), bool)
    bb, pp = np.nonzero(active & (pool.report >= 0))
    used_rep[bb, pool.report[bb, pp]] = True
    return best_rep, used_rep


MANAGE_FIELDS = ("active", "family", "report", "f_active", "f_best", "f_amb", "f_status", "f_bits", "f_chances",
                 "f_misses", "f_sv", "f_uid", "f_rn", "f_rv", "f_rvar", "zp_s")


def _random_pool(rng, B=8, Ps=6, F=5, J=7, W=4, n=4, max_misses=3):
    """A pool of the fields manage reads, with the tracker's invariants (an occupied slot's
    family is active; an active family's best leaf is one of its leaves or none) and some
    families outside them (active without leaves, inactive with a best slot)."""
    from types import SimpleNamespace

    P = 2 * Ps
    active = rng.random((B, P)) < 0.5
    family = np.where(active, rng.integers(0, F, (B, P)), -1)
    f_active = np.zeros((B, F), bool)
    f_best = np.full((B, F), -1, np.int64)
    for b in range(B):
        for f in range(F):
            leaves = np.flatnonzero(active[b] & (family[b] == f))
            f_active[b, f] = leaves.size > 0 or rng.random() < 0.2
            if leaves.size and rng.random() < 0.85:
                f_best[b, f] = rng.choice(leaves)
            elif not f_active[b, f] and rng.random() < 0.3:
                f_best[b, f] = rng.integers(0, P)
    status = np.where(f_active, rng.integers(0, 3, (B, F)), FREE)
    class Pool(SimpleNamespace):  # TrackPool's bundles of these fields (and placeholders manage does not read)
        leaves, families, static_slots = TrackPool.leaves, TrackPool.families, TrackPool.static_slots

    pool = Pool(
        score=np.zeros((B, P)), hist=np.full((B, P, 1), -1, np.int64), road_key=np.full((B, P), -1, np.int64),
        f_born=np.zeros((B, F), np.int64), next_uid=np.zeros(B, np.int64), dropped=np.zeros(B, np.int64),
        xs=np.zeros((B * Ps, 2)), Pcs=np.zeros((B * Ps, 2, 2)), H_s=np.zeros((B * Ps, 3, 2)),
        Rm_s=np.zeros((B * Ps, 3, 3)), Hb_s=np.zeros((B * Ps, 3, 5)), infl_s=np.zeros(B * Ps, bool),
        Ps=Ps, active=active, family=family, report=rng.integers(-1, J, (B, P)), f_active=f_active, f_best=f_best,
        f_amb=rng.random((B, F)) < 0.2, f_status=status,
        f_bits=rng.integers(0, 2**n, (B, F)).astype(np.uint64), f_chances=rng.integers(1, 2 * n, (B, F)),
        f_misses=rng.integers(0, max_misses + 1, (B, F)), f_sv=rng.integers(-1, 3, (B, F)),
        f_uid=rng.permutation(B * F).reshape(B, F), f_rn=rng.integers(0, 2 * W, (B, F)),
        f_rv=rng.normal(0, 2, (B, F, W)), f_rvar=rng.uniform(1, 5, (B, F, W)), zp_s=rng.normal(0, 3, (B * Ps, 3)))
    cfg = SimpleNamespace(static_window=W, confirm_m=3, confirm_n=n, delete_misses=max_misses)
    ll = np.where(rng.random((B, P, J)) < 0.6, -np.inf, rng.normal(-5, 2, (B, P, J)))
    return pool, cfg, rng.normal(0, 3, (B, J, 3)), ll, rng.uniform(1, 5, (B, P))


def test_compiled_manage_matches_the_numpy_reference():
    """manage (one compiled pass) against manage_reference (the NumPy phase) on random pools:
    every field it writes, best_rep, used_rep and the report-to-track row equal exactly. The
    random pools make every rule fire (counted on the reference's results)."""
    import copy

    from core.tracking.track_management import manage

    rng = np.random.default_rng(14)
    fired = dict.fromkeys(("confirmed", "dropped", "deleted", "no_leaf", "ambiguous"), 0)
    for _ in range(30):
        pool, cfg, z, ll, srr = _random_pool(rng)
        ref = copy.deepcopy(pool)
        rt, rt_ref = np.full((8, 7), -1, np.int32), np.full((8, 7), -1, np.int32)
        out = manage(pool, cfg, z, ll, srr, rt)
        out_ref = manage_reference(ref, cfg, z, ll, srr, rt_ref)
        for name in MANAGE_FIELDS:
            assert np.array_equal(getattr(pool, name), getattr(ref, name)), name
        assert all(np.array_equal(a, b) for a, b in zip(out, out_ref, strict=True))
        assert np.array_equal(rt, rt_ref)
    # every rule fired somewhere (re-run a few pools on the reference and count its transitions)
    rng = np.random.default_rng(14)
    for _ in range(30):
        pool, cfg, z, ll, srr = _random_pool(rng)
        s0, a0, amb0 = pool.f_status.copy(), pool.f_active.copy(), pool.f_amb.copy()
        has_leaf = np.zeros_like(a0)
        bb, pp = np.nonzero(pool.active)
        has_leaf[bb, pool.family[bb, pp]] = True
        manage_reference(pool, cfg, z, ll, srr, np.full((8, 7), -1, np.int32))
        fired["confirmed"] += int(((s0 == TENTATIVE) & (pool.f_status == CONFIRMED)).sum())
        fired["dropped"] += int(((s0 == TENTATIVE) & ~pool.f_active & has_leaf).sum())
        fired["deleted"] += int(((s0 == CONFIRMED) & ~pool.f_active & has_leaf).sum())
        fired["no_leaf"] += int((a0 & ~has_leaf).sum())
        fired["ambiguous"] += int((pool.f_amb & ~amb0).sum())
    assert min(fired.values()) > 0, fired
