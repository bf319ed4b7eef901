"""The tracker's record of a dwell (core/tracking/truth.py, ``TrackerLog.record``: one compiled
pass, ``_record_dwell``) against the NumPy implementation it replaced (``record_reference``,
kept here as the reference), bit for bit: on random track pools over several dwells (the
track-to-truth hysteresis carries over), and on a real MHT run of the paper clutter scenario."""
import dataclasses

import numpy as np
import pytest

from core import api
from core.estimation.interfaces import Record
from core.estimation.results import CONFIRMED, FREE, nees2
from core.evaluation.metrics import GOSPA_CUTOFF_M, gospa_batch
from core.kernels.bundles import ROW_EN, ROW_TANGENT, ROW_WIDTH
from core.tracking.assignment import assign_batch
from core.tracking.pool import TrackPool
from core.tracking.truth import TRACK_CONTINUITY, TRUTH_GATE_M, TrackerLog

TRACK_FIELDS = ("track_en", "track_ven", "track_P_en", "track_valid", "manoeuvre_prob", "track_nees",
                "track_nees_position")
"""The record's arrays that ``TrackerLog.record`` writes."""


def record_reference(log, k, pool, out):
    """``TrackerLog.record`` as it was in NumPy before the compiled pass (git history of
    core/tracking/truth.py), on a TrackerLog ``log``."""
    Ps, Pm = pool.Ps, pool.Pm
    B, F = pool.f_active.shape
    f_uid, f_best = pool.f_uid, pool.f_best
    disp = np.where(f_best >= 0, f_best, pool.best_leaf())
    dp = np.maximum(disp, 0)
    is_st_d = dp < Ps
    fl_s = np.arange(B)[:, None] * Ps + np.minimum(dp, Ps - 1)
    fl_r = np.arange(B)[:, None] * Pm + np.clip(dp - Ps, 0, Pm - 1)
    en_f = np.where(is_st_d[..., None], pool.xs[fl_s], pool.row_c[fl_r, ROW_EN:ROW_EN + 2])
    ven_f = np.where(is_st_d[..., None], 0.0, pool.row_c[fl_r, ROW_TANGENT:ROW_TANGENT + 2] * pool.xc[fl_r, 1, None])
    shown = pool.f_active & (disp >= 0)
    confirmed = shown & (pool.f_status == CONFIRMED)
    bt, tt, fc = _assign_to_truth_reference(log, k, en_f, confirmed, f_uid)
    lt, rt = log.lane_of[bt], log.run_of[bt]
    out.track_en[k, lt, rt, tt] = en_f[bt, fc]
    out.track_ven[k, lt, rt, tt] = ven_f[bt, fc]
    out.track_valid[k, lt, rt, tt] = True
    out.track_nees[k, lt, rt, tt], out.track_nees_position[k, lt, rt, tt] = _nees_reference(log, k, pool, bt, tt,
                                                                                            dp[bt, fc])
    cov = rt < log.Rc
    if cov.any():
        bcv, fcv = bt[cov], fc[cov]
        pcv = dp[bcv, fcv]
        st_c = pcv < Ps
        Pst = pool.Pcs[bcv * Ps + np.minimum(pcv, Ps - 1)]
        ir = bcv * Pm + np.clip(pcv - Ps, 0, Pm - 1)
        tanr = pool.row_c[ir, ROW_TANGENT:ROW_TANGENT + 2]
        Prd = pool.Pc[ir, 0, 0, None, None] * tanr[:, :, None] * tanr[:, None, :]
        out.track_P_en[k, lt[cov], rt[cov], tt[cov]] = np.where(st_c[:, None, None], Pst, Prd)
        out.manoeuvre_prob[k, lt[cov], rt[cov], tt[cov]] = np.where(st_c, np.nan, pool.mu[ir, 1])
    log.n_confirmed[k] = confirmed.sum(axis=1)
    assigned = np.zeros((B, F), bool)
    assigned[bt, fc] = True
    log.n_false_conf[k] = (confirmed & ~assigned).sum(axis=1)
    road_conf = confirmed & ~is_st_d
    g = gospa_batch(en_f, road_conf, log.mover_truth[k][None].repeat(B, 0),
                    np.ones((B, log.mover_truth.shape[1]), bool), GOSPA_CUTOFF_M)
    for name, arr in log.gospa.items():
        arr[k] = g[name]
    r0 = log.run_of == 0
    log.view_en[k] = np.where(shown[r0][..., None], en_f[r0], np.nan)
    log.view_status[k] = np.where(shown[r0], pool.f_status[r0], FREE)
    log.view_uid[k] = np.where(shown[r0], f_uid[r0], -1)


def _nees_reference(log, k, pool, bt, tt, leaf):
    Ps, Pm = pool.Ps, pool.Pm
    world = log.world
    Ts = world.static_index.size
    out = np.full(bt.size, np.nan)
    pos = np.full(bt.size, np.nan)
    st = (leaf < Ps) & world.is_static[tt]
    if st.any():
        i = bt[st] * Ps + leaf[st]
        out[st] = pos[st] = nees2(pool.xs[i] - world.truth_en_m[k, tt[st]], pool.Pcs[i])
    rd = (leaf >= Ps) & ~world.is_static[tt]
    rd[rd] = pool.road_key[bt[rd], leaf[rd]] == tt[rd] - Ts
    if rd.any():
        i = bt[rd] * Pm + leaf[rd] - Ps
        e = pool.xc[i] - world.truth_road_state[k, tt[rd] - Ts]
        out[rd] = nees2(e, pool.Pc[i])
        pos[rd] = e[:, 0] ** 2 / pool.Pc[i, 0, 0]
    return out, pos


def _assign_to_truth_reference(log, k, en_f, confirmed, f_uid):
    B, T = log.prev_col.shape
    truth = np.broadcast_to(log.world.truth_en_m[k], (B, T, 2))
    d = np.linalg.norm(truth[:, :, None, :] - en_f[:, None, :, :], axis=-1)
    prev_col, prev_uid = log.prev_col, log.prev_uid
    bp, tp = np.nonzero(prev_col >= 0)
    still = f_uid[bp, prev_col[bp, tp]] == prev_uid[bp, tp]
    d_eff = d.copy()
    d_eff[bp[still], tp[still], prev_col[bp[still], tp[still]]] *= TRACK_CONTINUITY
    col = assign_batch(np.minimum(d_eff, TRUTH_GATE_M) ** 2, np.ones((B, T), bool), confirmed)
    bt, tt = np.nonzero(col >= 0)
    far = d[bt, tt, col[bt, tt]] >= TRUTH_GATE_M
    col[bt[far], tt[far]] = -1
    bt, tt = np.nonzero(col >= 0)
    fc = col[bt, tt]
    log.tgt_track[k, bt, tt] = f_uid[bt, fc]
    log.prev_col = col
    log.prev_uid = np.where(col >= 0, f_uid[np.arange(B)[:, None], np.maximum(col, 0)], -1)
    return bt, tt, fc


@dataclasses.dataclass
class _World:
    truth_en_m: np.ndarray
    truth_road_state: np.ndarray
    is_static: np.ndarray

    n_targets = property(lambda self: self.is_static.size)
    static_index = property(lambda self: np.flatnonzero(self.is_static))
    mover_index = property(lambda self: np.flatnonzero(~self.is_static))


class _Pool:
    """The TrackPool fields the record reads, with TrackPool's own best_leaf and bundles; the
    fields it does not read are placeholders of TrackPool's dtypes and dimensions."""

    best_leaf, n_problems, n_families = TrackPool.best_leaf, TrackPool.n_problems, TrackPool.n_families
    leaves, families = TrackPool.leaves, TrackPool.families
    static_slots, road_slots = TrackPool.static_slots, TrackPool.road_slots

    def __init__(self, **fields):
        B, F = fields["f_active"].shape
        P = fields["active"].shape[1]
        unread = {"report": np.full((B, P), -1, np.int64), "hist": np.full((B, P, 1), -1, np.int64),
                  "zp_s": np.zeros((0, 3)), "H_s": np.zeros((0, 3, 2)), "Rm_s": np.zeros((0, 3, 3)),
                  "Hb_s": np.zeros((0, 3, 5)), "infl_s": np.zeros(0, bool), "xr": np.zeros((0, 2, 2)),
                  "Pr": np.zeros((0, 2, 2, 2)), "c_r": np.zeros((0, 2)), "zp_r": np.zeros((0, 2, 3)),
                  "H_r": np.zeros((0, 2, 3, 2)), "Rm_r": np.zeros((0, 2, 3, 3)), "Hb_r": np.zeros((0, 2, 3, 5)),
                  "infl_m": np.zeros(0, bool), "f_bits": np.zeros((B, F), np.uint64),
                  "f_chances": np.zeros((B, F), np.int64), "f_misses": np.zeros((B, F), np.int64),
                  "f_amb": np.zeros((B, F), bool), "f_sv": np.full((B, F), -1, np.int64), "f_rv": np.zeros((B, F, 1)),
                  "f_rvar": np.ones((B, F, 1)), "f_rn": np.zeros((B, F), np.int64),
                  "f_born": np.zeros((B, F), np.int64), "next_uid": np.zeros(B, np.int64),
                  "dropped": np.zeros(B, np.int64)}
        self.__dict__.update(unread)
        self.__dict__.update(fields)


def _spd(rng, n, scale):
    A = rng.normal(0, scale, (n, 2, 2))
    P = A @ np.swapaxes(A, 1, 2) + 0.1 * scale**2 * np.eye(2)
    P[rng.random(n) < 0.05] *= -1.0  # some not positive definite: NaN NEES
    return P


def _random_pool(rng, world, k, B, F, Ps, Pm, uid):
    """Leaves scattered about the targets: most within the gate of one, some in the hysteresis
    band (TRUTH_GATE_M .. 2 TRUTH_GATE_M) or beyond; ties and NaN among the scores."""
    P, T = Ps + Pm, world.n_targets
    near = world.truth_en_m[k][rng.integers(0, T, 2 * B * P)]
    off_m = rng.choice([30.0, 200.0, 700.0, 3000.0], 2 * B * P, p=[0.5, 0.3, 0.15, 0.05])
    pos = near + rng.normal(0, 1, (2 * B * P, 2)) * off_m[:, None]
    row_c = rng.normal(0, 1, (B * Pm, ROW_WIDTH))
    row_c[:, ROW_EN:ROW_EN + 2] = pos[:B * Pm]
    score = np.round(rng.normal(0, 2, (B, P)) * 2) / 2
    score[rng.random((B, P)) < 0.03] = np.nan
    f_best = np.where(rng.random((B, F)) < 0.5, rng.integers(0, P, (B, F)), -1)
    return _Pool(Ps=Ps, Pm=Pm, f_active=rng.random((B, F)) < 0.85, f_uid=uid, f_best=f_best,
                 f_status=rng.choice([0, 1, CONFIRMED], (B, F), p=[0.1, 0.2, 0.7]), active=rng.random((B, P)) < 0.6,
                 score=score, family=rng.integers(0, F, (B, P)), xs=pos[B * Pm:B * Pm + B * Ps],
                 Pcs=_spd(rng, B * Ps, 20.0),
                 row_c=row_c, xc=rng.normal(0, 30, (B * Pm, 2)) + world.truth_road_state[k, 0],
                 Pc=_spd(rng, B * Pm, 20.0), mu=rng.random((B * Pm, 2)), road_key=rng.integers(-1, 3, (B, P)))


def _compare(log, ref, out, out_ref):
    for name in ("tgt_track", "n_confirmed", "n_false_conf", "view_en", "view_status", "view_uid", "prev_col",
                 "prev_uid"):
        a, b = getattr(log, name), getattr(ref, name)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name
    for name in log.gospa:
        assert np.array_equal(log.gospa[name], ref.gospa[name], equal_nan=True), name
    for name in TRACK_FIELDS:
        assert np.array_equal(getattr(out, name), getattr(out_ref, name), equal_nan=True), name


def test_compiled_record_equals_the_numpy_reference_on_random_pools():
    rng = np.random.default_rng(14)
    K, L, R, Rc, F, Ps, Pm = 8, 3, 4, 2, 10, 6, 7
    B = L * R
    is_static = np.array([True, True, True, False, False])
    T = is_static.size
    centres = np.array([[0.0, 0.0], [700.0, 0.0], [3000.0, 0.0], [0.0, 2500.0], [2600.0, 2600.0]])  # 0, 1 close
    world = _World(truth_en_m=centres + rng.normal(0, 5, (K, T, 2)), truth_road_state=rng.normal(0, 50, (K, 2, 2)),
                   is_static=is_static)
    log, ref = TrackerLog(world, K, L, R, F, 4, Rc), TrackerLog(world, K, L, R, F, 4, Rc)
    out, out_ref = Record.allocate(K, L, R, Rc, T, 1), Record.allocate(K, L, R, Rc, T, 1)
    uid = np.tile(np.arange(F), (B, 1))
    kept = 0
    for k in range(K):
        renew = rng.random((B, F)) < 0.15  # new tracks in some slots; the others keep their number
        uid = np.where(renew, uid + 100 * (k + 1), uid)
        pool = _random_pool(rng, world, k, B, F, Ps, Pm, uid)
        if k:
            still = (ref.prev_col >= 0) & (uid[np.arange(B)[:, None], np.maximum(ref.prev_col, 0)] == ref.prev_uid)
            kept += still.sum()
        log.record(k, pool, out)
        record_reference(ref, k, pool, out_ref)
        _compare(log, ref, out, out_ref)
    # the cases the record distinguishes all occur
    assert kept > 0 and (ref.tgt_track >= 0).sum() > 0 and (ref.n_false_conf > 0).any()
    nees = out_ref.track_nees
    assert np.isfinite(nees[..., :3]).any() and np.isfinite(nees[..., 3:]).any()
    assert (out_ref.track_valid & np.isnan(nees)).any() and np.isfinite(out_ref.manoeuvre_prob).any()
    assert (ref.gospa["missed"] < 2).any() and np.isfinite(ref.view_en).any() and np.isnan(ref.view_en).any()


def test_record_rejects_a_nan_position_as_the_reference_did():
    """A NaN track position: the NumPy assignment refused NaN costs; so does the kernel."""
    rng = np.random.default_rng(3)
    world = _World(truth_en_m=rng.normal(0, 100, (1, 2, 2)), truth_road_state=np.zeros((1, 1, 2)),
                   is_static=np.array([True, False]))
    pool = _random_pool(rng, world, 0, 2, 3, 2, 2, np.tile(np.arange(3), (2, 1)))
    pool.xs[:] = np.nan
    pool.row_c[:, ROW_EN:ROW_EN + 2] = np.nan
    for rec in (lambda lg, o: lg.record(0, pool, o), lambda lg, o: record_reference(lg, 0, pool, o)):
        with pytest.raises(ValueError, match="NaN"):
            rec(TrackerLog(world, 1, 1, 2, 3, 2, 1), Record.allocate(1, 1, 2, 1, 2, 1))


def test_targets_of_unknown_truth_are_never_assigned():
    """A recorded mission has no truth (NaN): its targets are at infinite distance from every
    track, so no track is assigned to one and nothing raises (the same pools, with the truth
    known, do get assignments: the random-pool test above)."""
    rng = np.random.default_rng(5)
    known = _World(truth_en_m=rng.normal(0, 100, (1, 2, 2)), truth_road_state=np.zeros((1, 1, 2)),
                   is_static=np.array([True, False]))
    unknown = _World(truth_en_m=np.full((1, 2, 2), np.nan), truth_road_state=np.zeros((1, 1, 2)),
                     is_static=known.is_static)
    pool = _random_pool(rng, known, 0, 2, 3, 2, 2, np.tile(np.arange(3), (2, 1)))
    pool.f_status[:] = CONFIRMED
    pool.f_active[:] = True
    pool.active[:] = True
    assigned = {}
    for name, world in (("known", known), ("unknown", unknown)):
        log = TrackerLog(world, 1, 1, 2, 3, 2, 1)
        log.record(0, pool, Record.allocate(1, 1, 2, 1, 2, 1))
        assigned[name] = int((log.tgt_track >= 0).sum())
    assert assigned["known"] > 0 and assigned["unknown"] == 0


@pytest.mark.slow
def test_compiled_record_equals_the_numpy_reference_on_a_real_run(monkeypatch):
    """The paper clutter scenario with the MHT, recorded by the kernel and by the reference:
    every record array and tracker figure the same."""
    scn = api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml")
    scn = api.with_overrides(scn, **{"tracker.association": "mht"})
    got = api.run(scn, api.PAPER_MODES, runs=3, seed=2, covariance_runs=2)
    monkeypatch.setattr(TrackerLog, "record", record_reference)
    ref = api.run(scn, api.PAPER_MODES, runs=3, seed=2, covariance_runs=2)
    for name in TRACK_FIELDS + ("bias_est",):
        assert np.array_equal(getattr(got.est, name), getattr(ref.est, name), equal_nan=True), name
    gt, rt = got.est.tracker, ref.est.tracker
    for name in ("target_track", "tracks_confirmed", "false_tracks", "identity_switches", "report_track"):
        assert np.array_equal(getattr(gt, name), getattr(rt, name)), name
    for name, v in rt.gospa.as_dict().items():
        assert np.array_equal(gt.gospa.as_dict()[name], v, equal_nan=True), name
    for name in ("en", "status", "uid"):
        assert np.array_equal(getattr(gt.view, name), getattr(rt.view, name), equal_nan=True), name
    assert (rt.target_track >= 0).mean() > 0.5 and np.isfinite(ref.est.track_P_en).any()


def test_separate_pairs_give_the_hungarian_assignment_within_the_cut_off():
    """``truth._separate_pairs`` (the assignment without a search, where every target has at most
    one track inside the cut-off and every track at most one target) against the Hungarian method
    (``assignment.assign_one``, itself checked against scipy): wherever it answers, the Hungarian's
    pairs inside the cut-off (cost < g2) are its pairs, and its other targets have none; where a
    target or a track has two inside, it declines. Random cases of both kinds, more tracks than
    targets and fewer, unconfirmed tracks among them."""
    from core.tracking.assignment import assign_one
    from core.tracking.truth import _separate_pairs

    rng = np.random.default_rng(3)
    g2 = TRUTH_GATE_M**2
    answered = declined = 0
    for _ in range(400):
        T, F = rng.integers(1, 7), rng.integers(1, 9)
        near = rng.random((T, F)) < rng.choice([0.1, 0.3, 0.6])
        cost = np.where(near, rng.uniform(0.0, TRUTH_GATE_M, (T, F)) ** 2, g2)
        col_ok = rng.random(F) < 0.8
        out = np.empty(T, np.int64)
        ok = _separate_pairs(cost, col_ok, g2, np.empty(F, np.int64), out)
        inside = near & col_ok
        assert ok == (inside.sum(axis=1).max() <= 1 and inside.sum(axis=0).max() <= 1)
        if not ok:
            declined += 1
            continue
        answered += 1
        hung = np.empty(T, np.int64)
        assign_one(cost, np.ones(T, bool), col_ok, np.full(T, np.inf), hung, np.empty(T, np.int64),
                   np.empty(F, np.int64))
        kept = np.array([c if c >= 0 and cost[t, c] < g2 else -1 for t, c in enumerate(hung)])
        assert out.tolist() == kept.tolist()
    assert answered > 50 and declined > 50
