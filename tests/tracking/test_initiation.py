"""Initiation (core/tracking/initiation.py): its compiled steps against the plain NumPy code they
replaced, bit for bit, on the tracker's own inputs.

The reference (``_reference_initiate`` and its helpers below) is the NumPy implementation the
compiled steps replaced, unchanged: it locates every report with
``measurement.ground_from_measurement``, searches each road with ``RoadTable.nearest_samples``
and allocates with ``pool.allocate``. The inputs are captured from real tracker runs (the
clutter scenario, shortened, gnn and mht, with and without bias-corrected static tracks), then
varied: one new report alone (NumPy's einsum sums a one-row batch in pairs), bias estimates of
exactly +0 and -0 (the zero-bias locations are shared), and crowded pools (families and slots
run out). Every pool array and the report-to-track numbers must be equal (np.array_equal), for
``initiate`` (its steps one call each) and for ``initiate_reports`` (the fused dwell's one call).
"""
import copy
import dataclasses

import numba
import numpy as np
import pytest

from core import api
from core.estimation.results import TENTATIVE
from core.kernels.bundles import SensorState
from core.models.bias_dynamics import N_BIAS
from core.models.measurement import ground_from_measurement, horizontal_covariance_from_measurement, measure
from core.tracking import initiation
from core.tracking import tracker as tracker_module
from core.tracking.bundles import LeafStart
from core.tracking.gating import Pb_gate
from core.tracking.pool import allocate

# ---------------------------------------------------------------------------------------------
# the reference: the NumPy implementation the compiled steps replaced


def _reference_initiate(pool, cfg, lanes, lane_of, table, frame, dwell, reports, used_rep, b_use, Pb_use,
                        rep_track_k, rid):
    nb_, nj_ = np.nonzero(reports.z_ok & ~used_rep)
    if not nb_.size:
        return
    new = _reference_locate(cfg, lanes, lane_of, frame, dwell, reports.z, nb_, nj_, b_use, Pb_use)
    order, ok_road, cand_s = _reference_road_candidates(cfg, table, new)
    want = new.is_st | ok_road.any(axis=1)
    g, bf, ff = _reference_start_families(pool, new, want, dwell.k)
    if not g.size:
        return
    s0 = np.log(cfg.pd * cfg.new_target_density_per_km2 / cfg.fa_density)
    rep_track_k[bf, nj_[g]] = pool.f_uid[bf, ff]
    _reference_start_static_leaves(pool, new, g, bf, ff, s0, rid)
    _reference_start_road_leaves(pool, cfg, table, dwell, new, g, bf, ff, s0, rid, order, ok_road, cand_s)


def _reference_locate(cfg, lanes, lane_of, frame, dwell, z, nb_, nj_, b_use, Pb_use):
    Xs, Rs, Vs = dwell.X_s, dwell.R_s, dwell.V_s
    zn = z[nb_, nj_]
    bias_n = b_use[nb_]
    corr = lanes.estimates[lane_of[nb_]] & (not cfg.feedback)
    n_corr = int(corr.sum())
    en_both = ground_from_measurement(np.concatenate([zn, zn[corr]]),
                                      np.concatenate([bias_n, np.zeros((n_corr, N_BIAS))]), Xs, Rs, frame)
    en_m = en_both[:nb_.size]
    en_s = en_m
    if n_corr:
        en_s = en_m.copy()
        en_s[corr] = en_both[nb_.size:]
    Pen0, Pgate, Pinv, lam = _covariances(cfg, lanes, lane_of, frame, dwell, zn, nb_, Pb_use)
    X0, _ = frame.ground(en_s)
    rr0 = measure(X0, np.zeros_like(X0), Xs, Rs, Vs, np.zeros((1, N_BIAS)))[..., 2]
    is_st = np.abs(zn[:, 2] - rr0) <= cfg.init_static_k * cfg.range_rate_sigma_mps
    return initiation.NewReports(nb_, nj_, zn, en_m, en_s, Pen0, Pgate, Pinv, lam, is_st)


def _covariances(cfg, lanes, lane_of, frame, dwell, zn, nb_, Pb_use):
    """(Pen0, Pgate, Pinv, lam) of the new reports: the compiled ``report_covariances``, which
    ``test_report_covariances_are_the_numpy_formulas`` checks against NumPy and LAPACK."""
    n = nb_.size
    out = np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty((n, 2, 2)), np.empty(n)
    initiation.report_covariances(zn, nb_, frame.R_enu_ecef, dwell.R_s, lanes.inflate[lane_of], cfg.R_gate,
                                  cfg.R_meas, Pb_use, *out)
    return out


def _numpy_covariances(cfg, lanes, lane_of, frame, dwell, zn, nb_, Pb_use):
    """The same from the NumPy functions the tracker used before (2 x 2 products through BLAS,
    LAPACK's eigenvalues and inverse)."""
    R_eff = np.where(lanes.inflate[lane_of[nb_]][:, None, None], cfg.R_gate, cfg.R_meas)
    Pen0 = horizontal_covariance_from_measurement(zn, R_eff, dwell.X_s, dwell.R_s, frame)
    Pgate = (horizontal_covariance_from_measurement(zn, cfg.R_gate, dwell.X_s, dwell.R_s, frame)
             + Pb_gate(Pb_use[nb_], zn))
    return Pen0, Pgate, np.linalg.inv(Pgate), np.linalg.eigvalsh(Pgate)[:, -1]


def _reference_road_candidates(cfg, table, new):
    en_m, Pgate = new.en_m, new.Pgate
    n, W = en_m.shape[0], table.count.size
    cand_d2 = np.full((n, W), np.inf)
    cand_s = np.zeros((n, W))
    reach = np.sqrt(cfg.gate1 * new.lam)
    near_all = np.all((en_m[:, None] > cfg.box_lo - reach[:, None, None])
                      & (en_m[:, None] < cfg.box_hi + reach[:, None, None]), axis=2)
    for w in np.flatnonzero(near_all.any(axis=0)):
        lo = table.offset[w]
        idx = np.flatnonzero(near_all[:, w])
        i = table.nearest_samples(w, en_m[idx], Pgate[idx], lam=new.lam[idx], Pinv=new.Pinv[idx])
        tan = table.tangent_en[lo + i]
        nrm = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
        off = np.einsum("ni,ni->n", en_m[idx] - table.en[lo + i], nrm)
        var = np.einsum("ni,nij,nj->n", nrm, Pgate[idx], nrm)
        d2 = off**2 / var
        ok = d2 <= cfg.gate1
        cand_d2[idx[ok], w] = d2[ok]
        cand_s[idx[ok], w] = i[ok] * table.ds_m
    order = np.argsort(cand_d2, axis=1, kind="stable")[:, :cfg.n_roads_init]
    ok_road = np.take_along_axis(cand_d2, order, axis=1) < np.inf
    if not cfg.mht:
        ok_road &= ~new.is_st[:, None]
    return order, ok_road, cand_s


def _reference_start_families(pool, new, want, k):
    B = pool.n_problems
    nb_ = new.nb
    fslot = allocate(~pool.f_active, nb_, want)
    got = fslot >= 0
    pool.dropped += np.bincount(nb_[want & ~got], minlength=B)
    g = np.flatnonzero(got)
    if not g.size:
        return g, g, g
    bf, ff = nb_[g], fslot[g]
    pool.f_active[bf, ff] = True
    pool.f_uid[bf, ff] = pool.next_uid[bf] + np.arange(g.size) - np.searchsorted(bf, bf)
    np.add.at(pool.next_uid, bf, 1)
    pool.f_status[bf, ff] = TENTATIVE
    pool.f_bits[bf, ff] = 1
    pool.f_chances[bf, ff] = 1
    pool.f_misses[bf, ff] = 0
    pool.f_best[bf, ff] = -1
    pool.f_amb[bf, ff] = True
    pool.f_sv[bf, ff] = -1
    pool.f_rn[bf, ff] = 0
    pool.f_born[bf, ff] = k
    return g, bf, ff


def _reference_start_static_leaves(pool, new, g, bf, ff, s0, rid):
    Ps = pool.Ps
    sl = allocate(~pool.active[:, :Ps], bf, new.is_st[g])
    gs = np.flatnonzero(sl >= 0)
    if not gs.size:
        return
    b2, p2, n2 = bf[gs], sl[gs], g[gs]
    pool.start_leaf(b2, p2, ff[gs], s0, new.nj[n2] + rid, new.nj[n2], -1)
    fl = b2 * Ps + p2
    pool.xs[fl] = new.en_s[n2]
    pool.Pcs[fl] = new.Pen0[n2]
    pool.zp_s[fl] = new.z[n2]
    pool.f_best[b2, ff[gs]] = p2


def _reference_start_road_leaves(pool, cfg, table, dwell, new, g, bf, ff, s0, rid, order, ok_road, cand_s):
    Ps, Pm = pool.Ps, pool.Pm
    Xs, Rs, Vs = dwell.X_s, dwell.R_s, dwell.V_s
    zero_b = np.zeros((1, N_BIAS))
    for c in range(order.shape[1]):
        sl = allocate(~pool.active[:, Ps:], bf, ok_road[g, c])
        gr = np.flatnonzero(sl >= 0)
        if not gr.size:
            continue
        b2, p2, n2 = bf[gr], sl[gr] + Ps, g[gr]
        w2 = order[n2, c]
        pool.start_leaf(b2, p2, ff[gr], s0, new.nj[n2] + rid, new.nj[n2], w2)
        fl = b2 * Pm + p2 - Ps
        s_0 = cand_s[n2, w2]
        Xr, dXr, d2Xr, e0, tan0 = table.evaluate(w2, s_0)
        zr0 = measure(Xr, np.zeros_like(Xr), Xs, Rs, Vs, zero_b)[..., 2]
        gain = measure(Xr, dXr / np.linalg.norm(dXr, axis=1, keepdims=True), Xs, Rs, Vs, zero_b)[..., 2] - zr0
        fast = np.abs(gain) > 0.2
        v0 = np.where(fast, (new.z[n2, 2] - zr0) / np.where(fast, gain, 1.0), 0.0)
        sv = np.where(fast, np.minimum(cfg.range_rate_sigma_mps / np.maximum(np.abs(gain), 1e-3),
                                       cfg.initial_speed_sigma_mps), cfg.initial_speed_sigma_mps)
        var_s = np.einsum("ni,nij,nj->n", tan0, new.Pen0[n2], tan0)
        xi = np.stack([s_0, v0], axis=-1)
        Pi0 = np.zeros((gr.size, 2, 2))
        Pi0[:, 0, 0] = var_s
        Pi0[:, 1, 1] = sv**2
        pool.xr[fl] = xi[:, None]
        pool.Pr[fl] = Pi0[:, None]
        pool.mu[fl] = 0.5
        pool.xc[fl] = xi
        pool.Pc[fl] = Pi0
        pool.row_c[fl] = np.concatenate([Xr, dXr, d2Xr, e0, tan0], axis=-1)
        nobest = pool.f_best[b2, ff[gr]] < 0
        pool.f_best[b2[nobest], ff[gr][nobest]] = p2[nobest]


# ---------------------------------------------------------------------------------------------
# captured inputs


def _capture(monkeypatch, association, feedback=False, every=7):
    """(args) of every ``every``-th initiate call of a short clutter run (5 modes, 2 runs),
    deep-copied before the call; the run itself goes on with the module's initiate."""
    calls = []

    def grab(*args):
        if len(calls) < 400 and tracker_module.initiate.count % every == 0:
            calls.append(copy.deepcopy(args))
        tracker_module.initiate.count += 1
        initiation.initiate(*args)

    grab.count = 0
    monkeypatch.setattr(tracker_module, "initiate", grab)
    monkeypatch.setattr(tracker_module, "FUSED", False)  # the fused dwell calls initiate_reports instead
    over = {"tracker.association": association, "time.start_s": 150.0, "time.end_s": 400.0,
            "detection.false_alarm_density_per_km2": 0.05}
    if feedback:
        over["tracker.static_fiducial_tracks"] = "bias_corrected"
    scn = api.with_overrides(api.load_scenario(api.SCENARIO_DIR / "paper_eds1_clutter.toml"), **over)
    api.run(scn, api.PAPER_MODES, runs=2, seed=5)
    monkeypatch.undo()
    assert len(calls) > 5
    return calls


def _pool_arrays(pool):
    return {f.name: getattr(pool, f.name) for f in dataclasses.fields(pool) if isinstance(getattr(pool, f.name),
                                                                                          np.ndarray)}


def _initiate_in_one_call(pool, cfg, lanes, lane_of, table, frame, dwell, reports, used_rep, b_use, Pb_use,
                          rep_track_k, rid):
    """``initiate`` through the fused dwell's one compiled call (``initiation.initiate_reports``),
    its inputs built as the tracker builds them."""
    rule = LeafStart(float(np.log(cfg.pd * cfg.new_target_density_per_km2 / cfg.fa_density)), rid, dwell.k,
                     TENTATIVE, cfg.range_rate_sigma_mps, cfg.initial_speed_sigma_mps)
    inputs = initiation.InitiationReports(reports.z, reports.z_ok, used_rep, np.ascontiguousarray(b_use, float),
                                          np.ascontiguousarray(Pb_use))
    initiation.initiate_reports(inputs, initiation.initiation_setup(cfg, lanes, lane_of),
                                SensorState(dwell.X_s, dwell.R_s, dwell.V_s), frame.kernel_arrays,
                                initiation.initiation_roads(cfg, table), rule, pool.families, pool.leaves,
                                pool.static_slots, pool.road_slots, rep_track_k, numba.get_num_threads())


def _run_both(args):
    """Run the reference, the module's initiate and its one-call form (``initiate_reports``) on
    copies of args; assert every pool array and rep_track_k equal. Returns (reference pool, pool
    before) for the caller's checks."""
    ref, got, one = copy.deepcopy(args), copy.deepcopy(args), copy.deepcopy(args)
    _reference_initiate(*ref)
    initiation.initiate(*got)
    _initiate_in_one_call(*one)
    a = _pool_arrays(ref[0])
    for other in (got, one):
        b = _pool_arrays(other[0])
        bad = [k for k in a if not np.array_equal(a[k], b[k], equal_nan=True)]
        assert not bad, bad
        assert np.array_equal(ref[-2], other[-2])  # rep_track_k
    return ref[0], args[0]


def _with(args, **kw):
    """args with some of initiate's arguments replaced (by name)."""
    names = ["pool", "cfg", "lanes", "lane_of", "table", "frame", "dwell", "reports", "used_rep", "b_use", "Pb_use",
             "rep_track_k", "rid"]
    out = list(copy.deepcopy(args))
    for k, v in kw.items():
        out[names.index(k)] = v
    return tuple(out)


@pytest.fixture(scope="module")
def captured():
    mp = pytest.MonkeyPatch()
    try:
        return {"mht": _capture(mp, "mht"), "gnn": _capture(mp, "gnn"), "mht_fb": _capture(mp, "mht", feedback=True)}
    finally:
        mp.undo()


@pytest.mark.parametrize("case", ["mht", "gnn", "mht_fb"])
def test_initiate_equals_the_numpy_reference_on_the_trackers_inputs(captured, case):
    """Every captured dwell: the same families, leaves, states and report-to-track numbers as
    the NumPy reference. The inputs must exercise what is compared: new families, static and
    road leaves (checked on the reference's pools)."""
    fams = static = road = 0
    for args in captured[case]:
        after, before = _run_both(args)
        Ps = after.Ps
        fams += int(after.f_active.sum() - before.f_active.sum())
        static += int(after.active[:, :Ps].sum() - before.active[:, :Ps].sum())
        road += int(after.active[:, Ps:].sum() - before.active[:, Ps:].sum())
    assert fams > 0 and static > 0 and road > 0, (fams, static, road)


def test_a_single_new_report_and_zero_biases(captured):
    """One new report alone (each road's batch, and each rank's road leaves, are one row: NumPy's
    einsum then sums in pairs), on many reports of several dwells; and bias estimates of exactly
    +0 and -0 in the estimating lanes (+0 shares the zero-bias locations, -0 does not)."""
    rng = np.random.default_rng(4)
    single_road = 0
    for args in captured["mht"][::3]:
        reports, used = args[7], args[8]
        free = np.argwhere(reports.z_ok & ~used)
        for b, j in free[rng.permutation(len(free))[:12]]:
            only = np.ones_like(used)
            only[b, j] = False
            after, before = _run_both(_with(args, used_rep=only))
            single_road += int(after.active[:, after.Ps:].sum() > before.active[:, before.Ps:].sum())
        b_use = args[9].copy()
        est = args[2].estimates[args[3]]
        pick = est & (rng.random(b_use.shape[0]) < 0.5)
        b_use[pick] = 0.0
        b_use[est & ~pick, rng.integers(0, N_BIAS)] = -0.0
        _run_both(_with(args, b_use=b_use))
    assert single_road > 0


def test_crowded_pools(captured):
    """Pools with most families and slots taken (random, per problem): families are counted as
    dropped, static and road leaves run out of slots, in the reference's order."""
    rng = np.random.default_rng(7)
    dropped = 0
    for args in captured["mht"][::2]:
        pool = copy.deepcopy(args[0])
        for frac in (0.9, 0.99):
            p = copy.deepcopy(pool)
            p.f_active |= rng.random(p.f_active.shape) < frac
            p.active |= rng.random(p.active.shape) < frac
            after, before = _run_both(_with(args, pool=p))
            dropped += int(after.dropped.sum() - before.dropped.sum())
    assert dropped > 0


def test_report_covariances_are_the_numpy_formulas(captured):
    """``initiation.report_covariances`` (compiled, closed forms) against the NumPy code the
    tracker ran before on every captured dwell: G R G' (``measurement.horizontal_covariance_from_measurement``,
    whose 2 x 2 products go to BLAS) plus ``gating.Pb_gate``, LAPACK's inverse and larger
    eigenvalue. Same values to rounding: Pen0, Pgate and the eigenvalue within 1e-14 of the
    larger eigenvalue (measured at most 4e-16); the inverse within 4 cond eps of its largest
    entry, cond the gate covariance's condition number (up to about 1500 here), as any two
    inversions of a 2 x 2 matrix may differ (measured at most 0.66 cond eps); and exactly
    symmetric, which BLAS's products need not be. The inputs span inflated and plain lanes."""
    checked = inflated = 0
    eps = np.finfo(float).eps
    for case in ("mht", "gnn", "mht_fb"):
        for args in captured[case]:
            pool, cfg, lanes, lane_of, table, frame, dwell, reports, used_rep, b_use, Pb_use = args[:11]
            nb_, nj_ = np.nonzero(reports.z_ok & ~used_rep)
            if not nb_.size:
                continue
            zn = reports.z[nb_, nj_]
            got = _covariances(cfg, lanes, lane_of, frame, dwell, zn, nb_, Pb_use)
            want = _numpy_covariances(cfg, lanes, lane_of, frame, dwell, zn, nb_, Pb_use)
            ev = np.linalg.eigvalsh(want[1])
            cond = ev[:, -1] / ev[:, 0]
            for name, g, w, tol in (("Pen0", got[0], want[0], 1e-14 * ev[:, -1]),
                                    ("Pgate", got[1], want[1], 1e-14 * ev[:, -1]),
                                    ("Pinv", got[2], want[2], 4 * cond * eps * np.abs(want[2]).max(axis=(1, 2)))):
                err = np.max(np.abs(g - w), axis=(1, 2))
                assert np.all(err <= tol), (case, name, float(np.max(err / tol)))
                assert np.array_equal(g, np.swapaxes(g, 1, 2)), name
            assert np.all(np.abs(got[3] - want[3]) <= 1e-14 * want[3])
            checked += nb_.size
            inflated += int(lanes.inflate[lane_of[nb_]].sum())
    assert checked > 1000 and 0 < inflated < checked, (checked, inflated)


def test_closed_form_eigenvalue_and_inverse_on_known_matrices():
    """The closed forms on matrices whose answers are known exactly: a diagonal gate (its larger
    entry, its reciprocals) and a rotated one, R diag(l1, l2) R' (larger eigenvalue l1 and inverse
    R diag(1/l1, 1/l2) R', to rounding), through one report with a zero-bias covariance."""
    eye3 = np.eye(3)
    for l1, l2, ang in ((400.0, 9.0, 0.0), (2.5e5, 16.0, 0.7), (1.0, 1.0, 1.1)):
        # A = identity in the plane: G = [[c, -s r], [s, c r]] for azimuth th, range r
        r, th = 1.0, ang
        R = np.diag([l2, l1 / r**2, 1.0]) if ang else np.diag([l1, l2, 1.0])
        out = np.empty((1, 2, 2)), np.empty((1, 2, 2)), np.empty((1, 2, 2)), np.empty(1)
        initiation.report_covariances(np.array([[r, th, 0.0]]), np.array([0]), eye3, eye3, np.array([False]), R, R,
                                      np.zeros((1, 5, 5)), *out)
        c, s = np.cos(th), np.sin(th)
        G = np.array([[c, -s * r], [s, c * r]])
        P = G @ R[:2, :2] @ G.T
        assert np.allclose(out[1][0], P, rtol=0, atol=1e-12 * l1)
        assert abs(out[3][0] - max(l1, l2)) <= 1e-12 * l1
        assert np.allclose(out[2][0], np.linalg.inv(P), rtol=0, atol=1e-12 / min(l1, l2))


def test_block_arrays_are_each_roads_blocks():
    """``RoadTable.block_arrays`` (the initiation kernels' view of every road's search blocks)
    slices back to ``RoadTable._blocks`` road by road."""
    from core.estimation.parameters import road_table

    table = road_table(api.prepare(api.load_scenario(api.DEFAULT_SCENARIO)))
    b_off, centre, reach, s_off, s_centre, s_reach = table.block_arrays
    for w in range(table.count.size):
        c, r, sc, sr = table._blocks(w)
        assert np.array_equal(centre[b_off[w]:b_off[w + 1]], c) and np.array_equal(reach[b_off[w]:b_off[w + 1]], r)
        assert np.array_equal(s_centre[s_off[w]:s_off[w + 1]], sc)
        assert np.array_equal(s_reach[s_off[w]:s_off[w + 1]], sr)
        # the centres are the road's middle samples' (e, n): block i's sample min(8 i + 4, count - 1),
        # superblock i's min(64 i + 32, count - 1) (COARSE_STRIDE 8), copied out of the table
        lo, n = table.offset[w], table.count[w]
        assert np.array_equal(c, table.en[lo + np.minimum(np.arange(0, n, 8) + 4, n - 1)])
        assert np.array_equal(sc, table.en[lo + np.minimum(np.arange(0, n, 64) + 32, n - 1)])


def test_the_block_pruned_mahalanobis_search_equals_the_full_one():
    """``roads.mahalanobis_nearest_blocks1`` (skips blocks outside the radius) against
    ``roads.mahalanobis_nearest1`` (every coarse sample; tested against NumPy in
    tests/geometry/test_roads.py): the same sample for 3000 points up to 3 km about the paper
    scenario's roads, long thin covariances of every orientation, radii from 1 m to the search
    limit, and the nearest sample in metres from ``nearest_sample1``; the points and radii reach
    where blocks are skipped and where they are not."""
    from core.estimation.parameters import road_table
    from core.geometry.roads import (
        CHI2_2DOF_999,
        COARSE_STRIDE,
        MAX_SEARCH_M,
        mahalanobis_nearest1,
        mahalanobis_nearest_blocks1,
        nearest_sample,
    )

    table = road_table(api.prepare(api.load_scenario(api.DEFAULT_SCENARIO)))
    b_off, centre, reach, s_off, s_centre, s_reach = table.block_arrays
    rng = np.random.default_rng(23)
    skipped = 0
    for w in range(table.count.size):
        lo, count = int(table.offset[w]), int(table.count[w])
        road = table.en[lo:lo + count]
        blocks = (centre[b_off[w]:b_off[w + 1]], reach[b_off[w]:b_off[w + 1]], s_centre[s_off[w]:s_off[w + 1]],
                  s_reach[s_off[w]:s_off[w + 1]])
        en = road[rng.integers(0, count, 1000)] + rng.normal(size=(1000, 2)) * rng.choice([5.0, 300.0, 3000.0], 1000)[
            :, None]
        ang = rng.uniform(0, np.pi, 1000)
        rot = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1), np.stack([np.sin(ang), np.cos(ang)], -1)], -2)
        sig = np.exp(rng.uniform(np.log(0.3), np.log(1500.0), (1000, 2)))
        P = rot @ (sig[:, :, None] ** 2 * np.eye(2)) @ np.swapaxes(rot, 1, 2)
        Pinv = np.linalg.inv(P)
        radius = np.minimum(np.sqrt(CHI2_2DOF_999 * np.linalg.eigvalsh(P)[:, -1]), MAX_SEARCH_M)
        nearest, _ = nearest_sample(road, *table._blocks(w), COARSE_STRIDE, en)
        for i in range(en.shape[0]):
            want = mahalanobis_nearest1(road, en[i, 0], en[i, 1], Pinv[i], nearest[i], radius[i], COARSE_STRIDE)
            got = mahalanobis_nearest_blocks1(road, *blocks, en[i, 0], en[i, 1], Pinv[i], nearest[i], radius[i],
                                              COARSE_STRIDE)
            assert got == want, (w, i)
        skipped += int(np.sum(np.hypot(*(blocks[0][None] - en[:, None]).transpose(2, 0, 1))
                              > radius[:, None] + blocks[1][None]))
    assert skipped > 0
